//! What the ROS 2 wire costs on this machine: publish → take latency (p50/p99) of camera
//! frames between two DDS participants on loopback, for 320×180 JPEG `CompressedImage` and
//! 640×360 rgb8 `Image` frames at 30 Hz, and the frame rate sustained without a loss.
//!
//! `cargo run --release --example wire_bench -- [FRAMES]` — run it inside a network namespace
//! (scripts/bench.sh does) or it keeps discovery on 127.0.0.1 itself.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use flightlog::messages::{CompressedImage, Header, Image};
use ros2link::source::wall_ns;
use ros2link::wire::{self, CameraQos, WireOptions, types};

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

struct Run {
    sent: usize,
    received: usize,
    latencies_ms: Vec<f64>,
    seconds: f64,
}

/// Publishes `frames` messages made by `make` at `fps` (0: as fast as the writer takes them)
/// from one participant and takes them on another; latency = take time − stamp.
fn run<M>(
    frames: usize,
    fps: f64,
    qos: CameraQos,
    topic_name: &str,
    ty: (&'static str, &'static str),
    make: impl Fn(u64) -> M + Send + 'static,
    stamp_of: impl Fn(&M) -> u64 + Send + 'static,
) -> Run
where
    M: serde::Serialize + serde::de::DeserializeOwned + Send + 'static,
{
    let options = WireOptions {
        domain: 77,
        loopback_only: true,
        security: None,
    };
    let profile = wire::camera_qos(qos);
    let mut sub_node = wire::node(&options, "bench_sub").expect("subscriber node");
    let sub_topic = wire::topic(&sub_node, topic_name, ty, &profile).expect("topic");
    let subscription = sub_node
        .create_subscription::<M>(&sub_topic, Some(profile.clone()))
        .expect("subscription");
    let done = Arc::new(AtomicBool::new(false));
    let stop = done.clone();
    let topic_name = topic_name.to_string();
    let publisher = std::thread::spawn(move || {
        let mut node = wire::node(&options, "bench_pub").expect("publisher node");
        let topic = wire::topic(&node, &topic_name, ty, &profile).expect("topic");
        let publisher = node
            .create_publisher::<M>(&topic, Some(profile))
            .expect("publisher");
        // Discovery first: frames before the match would only measure discovery.
        std::thread::sleep(Duration::from_millis(1500));
        let start = Instant::now();
        let mut sent = 0;
        for i in 0..frames {
            if fps > 0.0 {
                let due = start + Duration::from_secs_f64(i as f64 / fps);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
            if publisher.publish(make(wall_ns())).is_ok() {
                sent += 1;
            }
        }
        let seconds = start.elapsed().as_secs_f64();
        std::thread::sleep(Duration::from_millis(500));
        stop.store(true, Ordering::Relaxed);
        (sent, seconds, node)
    });
    let mut latencies_ms = Vec::with_capacity(frames);
    while !done.load(Ordering::Relaxed) {
        match subscription.take() {
            Ok(Some((m, _))) => {
                let now = wall_ns();
                latencies_ms.push(now.saturating_sub(stamp_of(&m)) as f64 * 1e-6);
            }
            _ => std::thread::sleep(Duration::from_micros(200)),
        }
    }
    while let Ok(Some((m, _))) = subscription.take() {
        latencies_ms.push(wall_ns().saturating_sub(stamp_of(&m)) as f64 * 1e-6);
    }
    let (sent, seconds, _node) = publisher.join().expect("publisher thread");
    latencies_ms.sort_by(f64::total_cmp);
    Run {
        sent,
        received: latencies_ms.len(),
        latencies_ms,
        seconds,
    }
}

fn jpeg_frame() -> Vec<u8> {
    let corridor = sim::CorridorFamily { seed: 0 }.corridor(15);
    let camera = sim::Camera::default();
    let image = sim::Renderer::new(&corridor).render(
        &camera,
        &sim::Pose {
            x_m: 2.0,
            y_m: 0.1,
            yaw_rad: 0.05,
        },
        0,
    );
    sim::encode_jpeg(&image, 90).expect("JPEG")
}

fn report(what: &str, r: &Run) {
    println!(
        "{what:<34} {:>5} sent {:>5} taken  p50 {:>7.2} ms  p99 {:>7.2} ms  max {:>7.2} ms  {:>7.1} frames/s",
        r.sent,
        r.received,
        quantile(&r.latencies_ms, 0.5),
        quantile(&r.latencies_ms, 0.99),
        r.latencies_ms.last().copied().unwrap_or(f64::NAN),
        r.sent as f64 / r.seconds.max(1e-9)
    );
}

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(300);
    let jpeg = jpeg_frame();
    let raw = vec![128u8; 640 * 360 * 3];
    println!(
        "{frames} frames each; JPEG 320x180 = {} bytes, raw 640x360 rgb8 = {} bytes; two DDS participants on loopback",
        jpeg.len(),
        raw.len()
    );
    let compressed = |jpeg: Vec<u8>| {
        move |stamp: u64| CompressedImage {
            header: Header::new(stamp, "camera"),
            format: "jpeg".into(),
            data: jpeg.clone(),
        }
    };
    let rawf = |raw: Vec<u8>| {
        move |stamp: u64| Image {
            header: Header::new(stamp, "camera"),
            height: 360,
            width: 640,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 640 * 3,
            data: raw.clone(),
        }
    };
    let jpeg30 = run(
        frames,
        30.0,
        CameraQos::BestEffort,
        "/bench/jpeg",
        types::COMPRESSED_IMAGE,
        compressed(jpeg.clone()),
        |m: &CompressedImage| m.header.stamp.as_ns(),
    );
    report("JPEG 320x180, 30 Hz, best effort", &jpeg30);
    let raw30 = run(
        frames,
        30.0,
        CameraQos::BestEffort,
        "/bench/raw",
        types::IMAGE,
        rawf(raw.clone()),
        |m: &Image| m.header.stamp.as_ns(),
    );
    report("raw 640x360, 30 Hz, best effort", &raw30);
    // The rate sustained without a loss: best effort (the camera's QoS), one second of
    // frames at each rate, doubling until frames are lost.
    for (what, ty, topic) in [
        ("JPEG 320x180", types::COMPRESSED_IMAGE, "/bench/jpeg_rate"),
        ("raw 640x360", types::IMAGE, "/bench/raw_rate"),
    ] {
        let mut sustained = 0.0;
        let mut rate = 60.0;
        while rate <= 3840.0 {
            let n = (rate as usize).min(frames * 4);
            let r = if ty == types::IMAGE {
                run(
                    n,
                    rate,
                    CameraQos::BestEffort,
                    topic,
                    ty,
                    rawf(raw.clone()),
                    |m: &Image| m.header.stamp.as_ns(),
                )
            } else {
                run(
                    n,
                    rate,
                    CameraQos::BestEffort,
                    topic,
                    ty,
                    compressed(jpeg.clone()),
                    |m: &CompressedImage| m.header.stamp.as_ns(),
                )
            };
            report(&format!("{what}, {rate:.0} Hz, best effort"), &r);
            if r.received < r.sent {
                break;
            }
            sustained = r.sent as f64 / r.seconds.max(1e-9);
            rate *= 2.0;
        }
        println!("{what}: sustained without a loss up to {sustained:.0} frames/s");
    }
    let paper_ms = 210.0;
    println!(
        "wire p50 / the paper's 0.21 s Wi-Fi transmission: JPEG {:.4}×, raw {:.4}×; raw p50 / JPEG p50 {:.1}×",
        quantile(&jpeg30.latencies_ms, 0.5) / paper_ms,
        quantile(&raw30.latencies_ms, 0.5) / paper_ms,
        quantile(&raw30.latencies_ms, 0.5) / quantile(&jpeg30.latencies_ms, 0.5)
    );
}
