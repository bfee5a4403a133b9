//! Recorder overhead: the time the flight loop spends per frame handing a frame and its
//! messages to the recorder, and the writer's sustained throughput against writing the same
//! messages with the bare `mcap` crate (same chunk size, zstd, one thread).
//! `cargo run --release -p recorder --example recorder_bench -- [FRAMES] [ROUNDS]` (default 3000
//! frames, 7 rounds; medians printed). Each round writes, and then deletes, one file per way.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::time::Instant;

use flightlog::messages::*;
use flightlog::metadata::FlightMetadata;
use recorder::{Recorder, RecorderOptions};
use sim::{Camera, CorridorFamily, Pose, Renderer, encode_jpeg};

struct Frame {
    seq: u64,
    t: u64,
    image: CompressedImage,
    estimate: CblEstimate,
    command: ControlCommand,
    timing: StageTiming,
    truth: TruthState,
}

fn frames(n: usize) -> Vec<Frame> {
    let family = CorridorFamily { seed: 3 };
    let renderers: Vec<Renderer> = (0..4).map(|i| Renderer::new(&family.corridor(i))).collect();
    let jpegs: Vec<Vec<u8>> = (0..60)
        .map(|k| {
            let pose = Pose {
                x_m: 1.0 + k as f64 * 0.1,
                y_m: ((k % 7) as f64 - 3.0) * 0.1,
                yaw_rad: 0.0,
            };
            encode_jpeg(
                &renderers[k % 4].render(&Camera::default(), &pose, k as u64),
                90,
            )
            .expect("jpeg")
        })
        .collect();
    (0..n as u64)
        .map(|seq| {
            let t = 1_577_836_800_000_000_000 + seq * 33_333_333;
            Frame {
                seq,
                t,
                image: CompressedImage {
                    header: Header::new(t, "camera"),
                    format: "jpeg".into(),
                    data: jpegs[seq as usize % jpegs.len()].clone(),
                },
                estimate: CblEstimate {
                    header: Header::new(t, "camera"),
                    frame_seq: seq,
                    angle_rad: 1.5,
                    distance_evaluated: true,
                    distance: 0.5,
                },
                command: ControlCommand {
                    header: Header::new(t, "base_link"),
                    frame_seq: seq,
                    action: Action::Forward,
                    pitch: 0.3,
                    ..Default::default()
                },
                timing: StageTiming {
                    frame_seq: seq,
                    capture_ns: t as i64,
                    ..Default::default()
                },
                truth: TruthState {
                    header: Header::new(t, "corridor"),
                    frame_seq: seq,
                    ..Default::default()
                },
            }
        })
        .collect()
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(3000);
    let frames = frames(n);
    let dir = tempfile::tempdir().expect("temp dir");
    let mean_jpeg =
        frames.iter().map(|f| f.image.data.len()).sum::<usize>() as f64 / n as f64 / 1024.0;
    println!(
        "{n} frames, 320x180 JPEG {mean_jpeg:.1} KiB each, + estimate, command, timing, truth"
    );

    let mut bare_s = Vec::new();
    let mut bare_fsync_s = Vec::new();
    let mut direct_s = Vec::new();
    let mut recorder_s = Vec::new();
    let mut enqueue_us = Vec::new();
    let mut per_frame_us: Vec<f64> = Vec::new();
    let rounds = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(7);
    for round in 0..rounds {
        // Bare mcap: the same messages, CDR-encoded in the loop, one writer.
        let path = dir.path().join(format!("bare-{round}.mcap"));
        let start = Instant::now();
        let file = BufWriter::with_capacity(1 << 20, std::fs::File::create(&path).expect("create"));
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .chunk_size(Some(1 << 20))
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .create(file)
            .expect("writer");
        let mut ids = Vec::new();
        for (topic, ty) in TOPICS {
            let schema = w
                .add_schema(
                    ty,
                    "ros2msg",
                    flightlog::schema::full_definition(ty)
                        .expect("schema")
                        .as_bytes(),
                )
                .expect("schema");
            ids.push(
                w.add_channel(schema, topic, "cdr", &BTreeMap::new())
                    .expect("channel"),
            );
        }
        let mut buf = Vec::new();
        let put = |w: &mut mcap::Writer<_>, id: u16, seq: u64, t: u64, bytes: &[u8]| {
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, bytes).expect("write");
        };
        for f in &frames {
            buf.clear();
            encode_into(&f.image, &mut buf).expect("cdr");
            put(&mut w, ids[0], f.seq, f.t, &buf);
            buf.clear();
            encode_into(&f.estimate, &mut buf).expect("cdr");
            put(&mut w, ids[1], f.seq, f.t, &buf);
            buf.clear();
            encode_into(&f.command, &mut buf).expect("cdr");
            put(&mut w, ids[2], f.seq, f.t, &buf);
            buf.clear();
            encode_into(&f.timing, &mut buf).expect("cdr");
            put(&mut w, ids[3], f.seq, f.t, &buf);
            buf.clear();
            encode_into(&f.truth, &mut buf).expect("cdr");
            put(&mut w, ids[5], f.seq, f.t, &buf);
            if f.seq % 30 == 29 {
                w.flush().expect("flush");
            }
        }
        w.finish().expect("finish");
        let file = w.into_inner().into_inner().expect("flush");
        bare_s.push(start.elapsed().as_secs_f64());
        // Like for like: the flightlog writer fsyncs before it renames the finished file.
        file.sync_all().expect("fsync");
        bare_fsync_s.push(start.elapsed().as_secs_f64());
        drop(file);
        std::fs::remove_file(&path).ok();

        // flightlog's writer alone, on this thread: the recorder minus the queue.
        let path = dir.path().join(format!("direct-{round}.mcap"));
        let start = Instant::now();
        let mut fw =
            flightlog::FlightWriter::create(&path, &FlightMetadata::default()).expect("writer");
        for f in &frames {
            fw.write_image(f.t, f.seq, &f.image).expect("write");
            fw.write(f.t, &f.estimate).expect("write");
            fw.write(f.t, &f.command).expect("write");
            fw.write(f.t, &f.timing).expect("write");
            fw.write(f.t, &f.truth).expect("write");
            if f.seq % 30 == 29 {
                fw.flush().expect("flush");
            }
        }
        fw.finish().expect("finish");
        direct_s.push(start.elapsed().as_secs_f64());
        std::fs::remove_file(&path).ok();

        // The recorder: the loop enqueues, the writer thread encodes and writes.
        let path = dir.path().join(format!("recorder-{round}.mcap"));
        let options = RecorderOptions {
            queue_frames: n + 1,
            wall_clock_flush: false,
            ..RecorderOptions::default()
        };
        let start = Instant::now();
        let recorder =
            Recorder::start(&path, &FlightMetadata::default(), options).expect("recorder");
        let mut in_recorder = 0f64;
        for f in &frames {
            let t0 = Instant::now();
            recorder.image(f.t, f.seq, f.image.clone());
            recorder.estimate(f.t, f.estimate.clone());
            recorder.command(f.t, f.command.clone());
            recorder.timing(f.t, f.timing.clone());
            recorder.truth(f.t, f.truth.clone());
            let us = t0.elapsed().as_secs_f64() * 1e6;
            in_recorder += us;
            per_frame_us.push(us);
        }
        let summary = recorder.finish().expect("finish");
        assert_eq!(summary.frames_dropped, 0);
        recorder_s.push(start.elapsed().as_secs_f64());
        std::fs::remove_file(&path).ok();
        enqueue_us.push(in_recorder / n as f64);
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (bare_nosync, bare, direct, rec, enq) = (
        median(bare_s),
        median(bare_fsync_s),
        median(direct_s),
        median(recorder_s),
        median(enqueue_us),
    );
    println!(
        "bare mcap, no fsync   {:8.0} frames/s",
        n as f64 / bare_nosync
    );
    println!(
        "bare mcap + fsync     {:8.0} frames/s   (the baseline)",
        n as f64 / bare
    );
    println!(
        "FlightWriter          {:8.0} frames/s   ratio {:.2} (against bare without fsync {:.2})",
        n as f64 / direct,
        bare / direct,
        bare_nosync / direct
    );
    println!(
        "cbl recorder          {:8.0} frames/s   ratio {:.2} (against bare without fsync {:.2})",
        n as f64 / rec,
        bare / rec,
        bare_nosync / rec
    );
    per_frame_us.sort_by(f64::total_cmp);
    let p99 = per_frame_us[per_frame_us.len() * 99 / 100];
    let p50 = per_frame_us[per_frame_us.len() / 2];
    println!(
        "enqueue per frame (image + 4 messages, includes cloning the JPEG): mean {enq:.1} µs, median {p50:.1} µs, p99 {p99:.1} µs"
    );
}
