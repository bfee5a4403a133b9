//! Corridor simulator: the embedded "live" source of every flight, the source of the sample
//! models' training data, and the ground truth that keeps analysis honest.
//!
//! * [`Corridor`], [`CorridorFamily`]: procedurally generated corridors, one per seed;
//! * [`Camera`], [`Pose`], [`Labels`]: the pinhole camera and the exact θ and d labels of
//!   docs/CONVENTIONS.md;
//! * [`Renderer`], [`draw_cbl`]: frames of a corridor from a pose, and the paper's bisector
//!   overlay;
//! * [`Vehicle`], [`Link`], [`Simulation`]: AR.Drone-like dynamics with wind and turbulence, the
//!   radio link's delays, and the closed loop on a virtual clock;
//! * [`dataset`]: NITRCorrV1-style labelled image sets.
//!
//! ```
//! use sim::{Camera, Corridor, Pose, Renderer};
//!
//! let corridor = Corridor::generate(7);
//! let camera = Camera::default();
//! let pose = Pose { x_m: 2.0, y_m: 0.0, yaw_rad: 0.0 };
//! let frame = Renderer::new(&corridor).render(&camera, &pose, 0);
//! assert_eq!(frame.dimensions(), (320, 180));
//! let labels = camera.labels(&pose).unwrap();
//! assert!((labels.angle_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
//! assert!((labels.distance - 0.5).abs() < 1e-12);
//! ```
#![deny(missing_docs)]
// The live source of every flight: no hidden panics in library code (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

mod camera;
mod corridor;
pub mod dataset;
mod link;
mod render;
mod vehicle;
mod world;

pub use camera::{Camera, Labels, Pose};
pub use corridor::{Color, Corridor, CorridorFamily, FeatureKind, FloorPattern, Side, WallFeature};
pub use link::{Link, LinkModel};
pub use render::{OVERLAY_RED, Renderer, draw_cbl};
pub use vehicle::{Contact, Setpoint, Vehicle, VehicleModel, VehicleParams, VehicleState};
pub use world::{SIM_EPOCH_NS, SimConfig, SimFrame, Simulation, Truth};

/// Errors of the simulator's file output.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Encoding an image failed.
    #[error("{}: {source}", path.display())]
    Image {
        /// The file.
        path: std::path::PathBuf,
        /// The encoder's error.
        source: image::ImageError,
    },
    /// A configuration that cannot be used.
    #[error("{0}")]
    Config(String),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// JPEG bytes of a frame at `quality` (1–100), as a camera would send it.
pub fn encode_jpeg(image: &image::RgbImage, quality: u8) -> Result<Vec<u8>, image::ImageError> {
    use image::ImageEncoder;
    let mut out = Vec::with_capacity(32 * 1024);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality).write_image(
        image.as_raw(),
        image.width(),
        image.height(),
        image::ExtendedColorType::Rgb8,
    )?;
    Ok(out)
}
