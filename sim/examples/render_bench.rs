//! Rendering and JPEG speed on one core, side by side in one run:
//! `cargo run --release -p sim --example render_bench -- [FRAMES]`.
//!
//! Over poses spread through several corridors, at 320×180 (the camera's size) and 640×360:
//! * render: `Renderer::render` (the AVX2 build where the CPU has it) and
//!   `Renderer::render_portable` (the baseline build every other CPU runs), same bytes;
//! * each JPEG encoder of `sim::JpegEncoder` at q90 on the rendered frames: encoding time, size,
//!   decoding time of its output (the `image` crate's decoder, as the pilot) and PSNR against
//!   the rendered pixels (the same quality setting must give the same fidelity);
//! * render + JPEG, frames per second, per encoder.
//!
//! Each figure is the best of 3 passes over the same frames.

use std::time::Instant;

use sim::{Camera, CorridorFamily, JpegEncoder, Pose, Renderer};

fn best_of_3(mut f: impl FnMut()) -> f64 {
    (0..3)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .fold(f64::MAX, f64::min)
}

fn psnr(a: &[u8], b: &[u8]) -> f64 {
    let se: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
        .sum();
    10.0 * (255.0f64.powi(2) / (se / a.len() as f64)).log10()
}

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(2000);
    let family = CorridorFamily { seed: 0 };
    let renderers: Vec<Renderer> = (0..8).map(|i| Renderer::new(&family.corridor(i))).collect();
    let pose = |k: usize| Pose {
        x_m: 1.0 + (k % 50) as f64 * 0.15,
        y_m: ((k % 7) as f64 - 3.0) * 0.15,
        yaw_rad: ((k % 11) as f64 - 5.0) * 0.05,
    };
    println!(
        "frames per size: {frames} (one thread); AVX2: {}",
        std::arch::is_x86_feature_detected!("avx2")
    );
    for (w, h) in [(320u32, 180u32), (640, 360)] {
        let camera = Camera {
            width: w,
            height: h,
            ..Camera::default()
        };
        let render = |k: usize| renderers[k % renderers.len()].render(&camera, &pose(k), k as u64);
        let mut same = true;
        let t_render = best_of_3(|| {
            for k in 0..frames {
                std::hint::black_box(render(k));
            }
        });
        let t_portable = best_of_3(|| {
            for k in 0..frames {
                let r = &renderers[k % renderers.len()];
                std::hint::black_box(r.render_portable(&camera, &pose(k), k as u64));
            }
        });
        for k in 0..50 {
            let r = &renderers[k % renderers.len()];
            same &= r.render(&camera, &pose(k), k as u64)
                == r.render_portable(&camera, &pose(k), k as u64);
        }
        let pixels = f64::from(w * h) * frames as f64;
        println!(
            "{w}x{h}: render {:.0} frames/s ({:.1} ns/pixel); portable build {:.0} frames/s ({:.2}× slower); same bytes: {same}",
            frames as f64 / t_render,
            t_render * 1e9 / pixels,
            frames as f64 / t_portable,
            t_portable / t_render,
        );
        let rendered: Vec<image::RgbImage> = (0..frames.min(400)).map(render).collect();
        let n = frames;
        let mut encode_s = Vec::new();
        for encoder in JpegEncoder::ALL {
            let mut bytes = 0usize;
            let t_encode = best_of_3(|| {
                bytes = 0;
                for k in 0..n {
                    bytes += encoder
                        .encode(&rendered[k % rendered.len()], 90)
                        .expect("in-memory JPEG")
                        .len();
                }
            });
            let jpegs: Vec<Vec<u8>> = rendered
                .iter()
                .map(|f| encoder.encode(f, 90).expect("in-memory JPEG"))
                .collect();
            let decode = |j: &[u8]| {
                image::load_from_memory_with_format(j, image::ImageFormat::Jpeg)
                    .expect("our JPEG decodes")
                    .to_rgb8()
            };
            let t_decode = best_of_3(|| {
                for k in 0..n {
                    std::hint::black_box(decode(&jpegs[k % jpegs.len()]));
                }
            });
            let fidelity: f64 = rendered
                .iter()
                .zip(&jpegs)
                .map(|(f, j)| psnr(f.as_raw(), decode(j).as_raw()))
                .sum::<f64>()
                / rendered.len() as f64;
            let t_both = best_of_3(|| {
                for k in 0..n {
                    std::hint::black_box(encoder.encode(&render(k), 90).expect("in-memory JPEG"));
                }
            });
            encode_s.push(t_encode);
            println!(
                "  {:<12} q90: encode {:.0} µs/frame, {:.1} KiB/frame, decode {:.0} µs/frame, PSNR {:.2} dB; render+JPEG {:.0} frames/s",
                encoder.name(),
                t_encode * 1e6 / n as f64,
                bytes as f64 / n as f64 / 1024.0,
                t_decode * 1e6 / n as f64,
                fidelity,
                n as f64 / t_both,
            );
        }
        println!(
            "  encoding: {} / {} = {:.2}× faster",
            JpegEncoder::ALL[1].name(),
            JpegEncoder::ALL[0].name(),
            encode_s[0] / encode_s[1]
        );
    }
}
