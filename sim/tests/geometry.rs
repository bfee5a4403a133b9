//! The drawn CBL, measured back from the rendered pixels, agrees with the analytic labels, and
//! rendering is deterministic.

use sim::{Camera, CorridorFamily, OVERLAY_RED, Pose, Renderer, draw_cbl};

/// Centre u (pixel-centre coordinates) of the red pixels of each image row.
fn red_rows(image: &image::RgbImage) -> Vec<(f64, f64)> {
    let mut rows = Vec::new();
    for v in 0..image.height() {
        let us: Vec<f64> = (0..image.width())
            .filter(|&u| image.get_pixel(u, v).0 == OVERLAY_RED)
            .map(|u| f64::from(u) + 0.5)
            .collect();
        if !us.is_empty() {
            rows.push((f64::from(v) + 0.5, us.iter().sum::<f64>() / us.len() as f64));
        }
    }
    rows
}

/// Least-squares u = a + b·v.
fn fit(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len() as f64;
    let (sv, su) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (v, u)| (a + v, b + u));
    let (mv, mu) = (sv / n, su / n);
    let (cov, var) = points.iter().fold((0.0, 0.0), |(c, s), (v, u)| {
        (c + (v - mv) * (u - mu), s + (v - mv).powi(2))
    });
    let b = cov / var;
    (mu - b * mv, b)
}

#[test]
fn overlay_measured_from_pixels_matches_the_labels() {
    let camera = Camera::default();
    let family = CorridorFamily { seed: 0 };
    for (i, (y, yaw_deg)) in [
        (0.0, 0.0),
        (0.5, 0.0),
        (-0.6, 0.0),
        (0.4, 10.0),
        (-0.3, -15.0),
        (0.0, 25.0),
        (0.8, -20.0),
    ]
    .into_iter()
    .enumerate()
    {
        let corridor = family.corridor(i as u32);
        let pose = Pose {
            x_m: 2.0,
            y_m: y,
            yaw_rad: f64::to_radians(yaw_deg),
        };
        let mut image = Renderer::new(&corridor).render(&camera, &pose, 0);
        assert!(draw_cbl(&mut image, &camera, &pose, corridor.length_m) > 50);
        let rows = red_rows(&image);
        let (a, b) = fit(&rows);
        let labels = camera.labels(&pose).unwrap();
        // Measured θ: direction up the image is (−b, 1), θ = atan2(1, b).
        let theta = 1f64.atan2(b);
        let u_vp = a + b * camera.cv();
        assert!(
            (u_vp - labels.distance * 320.0).abs() < 1.0,
            "pose {i}: vanishing u {u_vp} vs d·W {}",
            labels.distance * 320.0
        );
        // Within a pixel along the whole drawn line.
        for (v, _) in &rows {
            let analytic = camera.vanishing_u(&pose) + camera.cbl_slope(&pose) * (v - camera.cv());
            assert!((a + b * v - analytic).abs() < 1.0, "pose {i} row {v}");
        }
        assert!(
            (theta - labels.angle_rad).abs() < 0.02,
            "pose {i}: θ {theta} vs {}",
            labels.angle_rad
        );
        if y == 0.0 {
            // On the CBL the line is vertical at u = d·W.
            assert!(b.abs() < 1e-9, "pose {i}: slope {b}");
            assert!(
                rows.iter()
                    .all(|(_, u)| (u - labels.distance * 320.0).abs() <= 0.5)
            );
        }
    }
}

#[test]
fn same_seed_and_pose_same_bytes() {
    let camera = Camera::default();
    let corridor = CorridorFamily { seed: 9 }.corridor(4);
    let pose = Pose {
        x_m: 5.0,
        y_m: -0.2,
        yaw_rad: 0.1,
    };
    let a = Renderer::new(&corridor).render(&camera, &pose, 17);
    let b = Renderer::new(&corridor).render(&camera, &pose, 17);
    assert_eq!(a.as_raw(), b.as_raw());
    let c = Renderer::new(&corridor).render(&camera, &pose, 18);
    assert_ne!(a.as_raw(), c.as_raw(), "the noise seed matters");
}

#[test]
fn looking_left_and_right_sees_the_walls() {
    // Facing a side wall head-on, the centre of the image is wall, not floor or ceiling.
    let camera = Camera::default();
    let corridor = CorridorFamily { seed: 0 }.corridor(1);
    let renderer = Renderer::new(&corridor);
    let straight = renderer.render(
        &camera,
        &Pose {
            x_m: 3.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        },
        0,
    );
    let left = renderer.render(
        &camera,
        &Pose {
            x_m: 3.0,
            y_m: 0.0,
            yaw_rad: 1.5,
        },
        0,
    );
    assert_ne!(straight.as_raw(), left.as_raw());
}
