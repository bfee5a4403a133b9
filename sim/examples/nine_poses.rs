//! Renders the paper's 9 poses (centre / extreme left / extreme right × no tilt / left tilt /
//! right tilt) of one corridor with the CBL overlay, as one 3×3 contact sheet:
//! `cargo run --release -p sim --example nine_poses -- OUT_DIR [CORRIDOR_SEED]`.

use std::path::PathBuf;

use sim::{Camera, Corridor, Pose, Renderer, draw_cbl};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().ok_or("usage: nine_poses OUT_DIR [SEED]")?);
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(3);
    std::fs::create_dir_all(&out)?;
    let corridor = Corridor::generate(seed);
    let camera = Camera::default();
    let renderer = Renderer::new(&corridor);
    let side = corridor.width_m / 2.0 - 0.4;
    let tilt = 20f64.to_radians();
    let mut sheet = image::RgbImage::new(camera.width * 3, camera.height * 3);
    for (row, (name_y, y)) in [("centre", 0.0), ("left", side), ("right", -side)]
        .iter()
        .enumerate()
    {
        for (col, (name_yaw, yaw)) in [
            ("straight", 0.0),
            ("tilt-left", tilt),
            ("tilt-right", -tilt),
        ]
        .iter()
        .enumerate()
        {
            let pose = Pose {
                x_m: 2.0,
                y_m: *y,
                yaw_rad: *yaw,
            };
            let mut frame = renderer.render(&camera, &pose, 0);
            draw_cbl(&mut frame, &camera, &pose, corridor.length_m);
            let labels = camera.labels(&pose).ok_or("pose faces backwards")?;
            println!(
                "{name_y:>6} {name_yaw:<10} y={:+.2} m yaw={:+.0}°  θ={:.1}° d={:.3}",
                y,
                yaw.to_degrees(),
                labels.angle_rad.to_degrees(),
                labels.distance
            );
            image::imageops::replace(
                &mut sheet,
                &frame,
                i64::from(camera.width) * col as i64,
                i64::from(camera.height) * row as i64,
            );
        }
    }
    // Two thirds of full size, smoothed: small enough to commit, large enough to read.
    let small = image::imageops::resize(
        &sheet,
        sheet.width() * 2 / 3,
        sheet.height() * 2 / 3,
        image::imageops::FilterType::Triangle,
    );
    small.save(out.join(format!("nine-poses-corridor-{seed}.png")))?;
    Ok(())
}
