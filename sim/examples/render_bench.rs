//! Rendering speed: frames per second on one core at 320×180 (and the other sizes given),
//! over poses spread through several corridors, with and without JPEG encoding:
//! `cargo run --release -p sim --example render_bench -- [FRAMES]`.

use std::time::Instant;

use image::ImageEncoder;
use sim::{Camera, CorridorFamily, Pose, Renderer};

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(3000);
    let family = CorridorFamily { seed: 0 };
    let renderers: Vec<Renderer> = (0..8).map(|i| Renderer::new(&family.corridor(i))).collect();
    println!("frames per size: {frames} (one thread)");
    for (w, h) in [(320, 180), (640, 360)] {
        let camera = Camera {
            width: w,
            height: h,
            ..Camera::default()
        };
        let pose = |k: usize| Pose {
            x_m: 1.0 + (k % 50) as f64 * 0.15,
            y_m: ((k % 7) as f64 - 3.0) * 0.15,
            yaw_rad: ((k % 11) as f64 - 5.0) * 0.05,
        };
        let start = Instant::now();
        let mut checksum = 0u64;
        for k in 0..frames {
            let img = renderers[k % renderers.len()].render(&camera, &pose(k), k as u64);
            checksum = checksum.wrapping_add(u64::from(img.as_raw()[k % 1000]));
        }
        let render_s = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let mut jpeg_bytes = 0;
        for k in 0..frames {
            let img = renderers[k % renderers.len()].render(&camera, &pose(k), k as u64);
            let mut out = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
                .write_image(img.as_raw(), w, h, image::ExtendedColorType::Rgb8)
                .expect("in-memory JPEG encoding");
            jpeg_bytes += out.len();
        }
        let both_s = start.elapsed().as_secs_f64();
        println!(
            "{w}x{h}: render {:.0} frames/s ({:.1} ns/pixel); render+JPEG q90 {:.0} frames/s, {:.1} KiB/frame  [checksum {checksum}]",
            frames as f64 / render_s,
            render_s * 1e9 / (frames as f64 * f64::from(w * h)),
            frames as f64 / both_s,
            jpeg_bytes as f64 / frames as f64 / 1024.0
        );
    }
}
