//! Writes the synthetic sample flight with real JPEG frames:
//! `cargo run --release -p flightlog --example synthetic_flight -- OUT.mcap [FRAMES]`.
//!
//! Each frame is a flat-shaded corridor seen from the synthetic pose: floor, walls, ceiling
//! meeting at the vanishing point u = d·W, and the CBL drawn in red, as the paper's bisector
//! images. It stands in for the simulator's frames until that exists.

use std::path::PathBuf;

use flightlog::WriterOptions;
use flightlog::messages::TruthState;
use image::{ImageEncoder, Rgb, RgbImage};

const W: u32 = 320;
const H: u32 = 180;

fn render(truth: &TruthState) -> Vec<u8> {
    let vp_u = truth.distance * f64::from(W);
    let horizon = f64::from(H) * 0.5;
    // Where the CBL meets the bottom edge, from θ: the line rises at angle θ from the bottom.
    let bottom_u = vp_u + (f64::from(H) - horizon) / truth.angle_rad.tan();
    let wall_spread = f64::from(W) * 0.9;
    let img = RgbImage::from_fn(W, H, |u, v| {
        let (u, v) = (f64::from(u), f64::from(v));
        let dv = v - horizon;
        if dv.abs() < 1.0 {
            return Rgb([60, 60, 70]);
        }
        // Fraction of the way from the horizon to the image edge.
        let s = dv.abs() / (f64::from(H) - horizon);
        let left_edge = vp_u + (bottom_u - vp_u) * s - wall_spread * s;
        let right_edge = vp_u + (bottom_u - vp_u) * s + wall_spread * s;
        let cbl_u = vp_u + (bottom_u - vp_u) * s;
        if dv > 0.0 && (u - cbl_u).abs() < 1.0 {
            return Rgb([220, 20, 20]);
        }
        let shade = (40.0 + 120.0 * s) as u8;
        if u < left_edge || u > right_edge {
            Rgb([shade, shade.saturating_add(10), shade.saturating_add(30)]) // walls
        } else if dv > 0.0 {
            let tile = ((u / 16.0).floor() as i64 + (v / 8.0).floor() as i64) % 2 == 0;
            let base = if tile {
                shade
            } else {
                shade.saturating_sub(15)
            };
            Rgb([base.saturating_add(40), base.saturating_add(30), base]) // floor
        } else {
            Rgb([
                shade.saturating_add(60),
                shade.saturating_add(60),
                shade.saturating_add(55),
            ])
        }
    });
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 85)
        .write_image(img.as_raw(), W, H, image::ExtendedColorType::Rgb8)
        .expect("encoding an in-memory RGB image as JPEG cannot fail");
    jpeg
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(
        args.next()
            .ok_or("usage: synthetic_flight OUT.mcap [FRAMES]")?,
    );
    let frames: u64 = args.next().map(|f| f.parse()).transpose()?.unwrap_or(150);
    let summary =
        flightlog::synthetic::write_flight(&out, frames, 30, &WriterOptions::default(), render)?;
    println!(
        "{}: {} messages in {} chunks, {} bytes",
        summary.path.display(),
        summary.message_count,
        summary.chunk_count,
        summary.file_bytes
    );
    Ok(())
}
