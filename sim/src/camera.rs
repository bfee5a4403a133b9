//! The pinhole camera and the exact CBL labels of a pose (docs/CONVENTIONS.md).
//!
//! Trigonometry goes through `libm` (pure Rust) rather than the platform's C library, so labels,
//! frames and trajectories are the same bits on every host.

use std::f64::consts::FRAC_PI_2;

use serde::{Deserialize, Serialize};

/// A camera pose in the corridor frame: x forward along the CBL from the corridor start, y to
/// the left of the CBL, yaw counter-clockwise seen from above.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Distance along the corridor, metres.
    pub x_m: f64,
    /// Lateral offset, metres; > 0 left of the CBL.
    pub y_m: f64,
    /// Heading, radians; > 0 turned to the left.
    pub yaw_rad: f64,
}

/// A level pinhole camera looking along the body x axis, principal point at the image centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Horizontal field of view, radians.
    pub hfov_rad: f64,
    /// Height of the optical centre above the floor, metres.
    pub height_m: f64,
}

impl Default for Camera {
    /// 320×180, 90° horizontal field of view, 1 m above the floor.
    fn default() -> Self {
        Self {
            width: 320,
            height: 180,
            hfov_rad: 90f64.to_radians(),
            height_m: 1.0,
        }
    }
}

/// The labels of one pose, exactly as the paper defines them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Labels {
    /// θ: angle of the projected CBL with the bottom image edge, radians, in (0, π).
    pub angle_rad: f64,
    /// d: u of the CBL's vanishing point over the image width.
    pub distance: f64,
}

impl Camera {
    /// Focal length in pixels, from the horizontal field of view.
    pub fn focal_px(&self) -> f64 {
        f64::from(self.width) / 2.0 / libm::tan(self.hfov_rad / 2.0)
    }

    /// Principal point u (the image centre).
    pub fn cu(&self) -> f64 {
        f64::from(self.width) / 2.0
    }

    /// Principal point v (the image centre).
    pub fn cv(&self) -> f64 {
        f64::from(self.height) / 2.0
    }

    /// The exact labels of `pose`; `None` when the UAV faces away from the corridor's far end
    /// (|yaw| ≥ 90°), where the CBL has no vanishing point ahead.
    ///
    /// The CBL (y = 0, z = 0) projects to the line u = u_vp + s·(v − c_v) with
    /// u_vp = c_u + f·tan ψ and s = y / (h·cos ψ); pointing up the image its direction is
    /// (−s, 1), so θ = atan2(1, s) = atan2(h·cos ψ, y).
    pub fn labels(&self, pose: &Pose) -> Option<Labels> {
        if pose.yaw_rad.abs() >= FRAC_PI_2 {
            return None;
        }
        let cos = libm::cos(pose.yaw_rad);
        Some(Labels {
            angle_rad: libm::atan2(self.height_m * cos, pose.y_m),
            distance: self.vanishing_u(pose) / f64::from(self.width),
        })
    }

    /// u of the CBL's vanishing point.
    pub fn vanishing_u(&self, pose: &Pose) -> f64 {
        self.cu() + self.focal_px() * libm::tan(pose.yaw_rad)
    }

    /// du/dv of the projected CBL (`s` above).
    pub fn cbl_slope(&self, pose: &Pose) -> f64 {
        pose.y_m / (self.height_m * libm::cos(pose.yaw_rad))
    }

    /// Image position (u, v) of a corridor-frame point, `None` behind the camera.
    pub fn project(&self, pose: &Pose, point: [f64; 3]) -> Option<(f64, f64)> {
        let (sin, cos) = libm::sincos(pose.yaw_rad);
        let dx = point[0] - pose.x_m;
        let dy = point[1] - pose.y_m;
        let xb = cos * dx + sin * dy;
        let yb = -sin * dx + cos * dy;
        let zb = point[2] - self.height_m;
        if xb <= 1e-9 {
            return None;
        }
        let f = self.focal_px();
        Some((self.cu() - f * yb / xb, self.cv() - f * zb / xb))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-12;

    fn pose(y_m: f64, yaw_deg: f64) -> Pose {
        Pose {
            x_m: 3.0,
            y_m,
            yaw_rad: yaw_deg.to_radians(),
        }
    }

    #[test]
    fn on_the_cbl_pointing_straight() {
        let labels = Camera::default().labels(&pose(0.0, 0.0)).unwrap();
        assert!((labels.angle_rad - FRAC_PI_2).abs() < EPS);
        assert!((labels.distance - 0.5).abs() < EPS);
    }

    #[test]
    fn left_is_acute_right_is_obtuse() {
        let camera = Camera::default();
        for yaw in [-20.0, 0.0, 15.0] {
            assert!(camera.labels(&pose(0.4, yaw)).unwrap().angle_rad < FRAC_PI_2);
            assert!(camera.labels(&pose(-0.4, yaw)).unwrap().angle_rad > FRAC_PI_2);
        }
    }

    #[test]
    fn turned_right_is_below_half_left_above() {
        let camera = Camera::default();
        assert!(camera.labels(&pose(0.0, -10.0)).unwrap().distance < 0.5);
        assert!(camera.labels(&pose(0.0, 10.0)).unwrap().distance > 0.5);
        // With a 90° field of view, a 45° turn puts the vanishing point on the image edge.
        let edge = camera.labels(&pose(0.0, 45.0)).unwrap().distance;
        assert!((edge - 1.0).abs() < 1e-9);
    }

    #[test]
    fn labels_agree_with_projected_cbl_points() {
        let camera = Camera::default();
        for (y, yaw) in [(0.5, 0.0), (-0.7, 12.0), (0.3, -25.0), (0.0, 30.0)] {
            let p = pose(y, yaw);
            let labels = camera.labels(&p).unwrap();
            let near = camera.project(&p, [p.x_m + 4.0, 0.0, 0.0]).unwrap();
            let far = camera.project(&p, [p.x_m + 40.0, 0.0, 0.0]).unwrap();
            let (du, dv_up) = (far.0 - near.0, near.1 - far.1);
            assert!(dv_up > 0.0);
            let theta = dv_up.atan2(-du);
            assert!(
                (theta - labels.angle_rad).abs() < 1e-9,
                "{y} {yaw}: {theta}"
            );
            let vanishing = camera.project(&p, [p.x_m + 1e9, 0.0, 0.0]).unwrap();
            assert!((vanishing.0 / 320.0 - labels.distance).abs() < 1e-6);
            assert!((vanishing.1 - camera.cv()).abs() < 1e-6);
        }
    }

    #[test]
    fn no_labels_facing_backwards() {
        assert!(Camera::default().labels(&pose(0.0, 95.0)).is_none());
    }
}
