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

/// The JPEG encoder a simulated camera's frames are made with. Two encoders give different
/// bytes for the same frame, so a flight records its encoder (`cbl.sim` key `jpeg_encoder`) and a
/// re-fly encodes with it again. Both write baseline JPEG, 4:4:4 (no chroma subsampling), the
/// standard (Annex K) tables scaled to the quality as libjpeg does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum JpegEncoder {
    /// The `image` crate's encoder: every flight recorded before `cbl.sim` named its encoder.
    Image,
    /// libjpeg-turbo 3.1 (built from the sources bundled with the `turbojpeg` crate), ≈ 5× the
    /// `image` crate's speed (BENCHMARKS.md): the default for new flights. Its SIMD code gives
    /// the bytes of its portable code (checked by tests/jpeg.rs), so frames are the same on
    /// every CPU.
    #[default]
    LibjpegTurbo,
}

impl JpegEncoder {
    /// Every encoder, the default last.
    pub const ALL: [JpegEncoder; 2] = [JpegEncoder::Image, JpegEncoder::LibjpegTurbo];

    /// The name in `cbl.sim` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            JpegEncoder::Image => "image",
            JpegEncoder::LibjpegTurbo => "libjpeg-turbo",
        }
    }

    /// The encoder of a name; `None` for one this version does not have.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|e| e.name() == name)
    }

    /// JPEG bytes of a frame at `quality` (1–100), as a camera would send it.
    pub fn encode(self, image: &image::RgbImage, quality: u8) -> Result<Vec<u8>, String> {
        let quality = quality.clamp(1, 100);
        match self {
            JpegEncoder::Image => {
                use image::ImageEncoder;
                let mut out = Vec::with_capacity(32 * 1024);
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
                    .write_image(
                        image.as_raw(),
                        image.width(),
                        image.height(),
                        image::ExtendedColorType::Rgb8,
                    )
                    .map_err(|e| e.to_string())?;
                Ok(out)
            }
            JpegEncoder::LibjpegTurbo => {
                thread_local! {
                    static COMPRESSOR: std::cell::RefCell<Option<turbojpeg::Compressor>> =
                        const { std::cell::RefCell::new(None) };
                }
                let frame = turbojpeg::Image {
                    pixels: image.as_raw().as_slice(),
                    width: image.width() as usize,
                    pitch: image.width() as usize * 3,
                    height: image.height() as usize,
                    format: turbojpeg::PixelFormat::RGB,
                };
                COMPRESSOR.with(|cell| {
                    let mut slot = cell.borrow_mut();
                    let compressor = match &mut *slot {
                        Some(c) => c,
                        empty => {
                            empty.insert(turbojpeg::Compressor::new().map_err(|e| e.to_string())?)
                        }
                    };
                    compressor
                        .set_quality(i32::from(quality))
                        .and_then(|()| compressor.set_subsamp(turbojpeg::Subsamp::None))
                        .and_then(|()| compressor.compress_to_vec(frame))
                        .map_err(|e| e.to_string())
                })
            }
        }
    }
}

impl std::fmt::Display for JpegEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// JPEG bytes of a frame at `quality` (1–100) with the default encoder, as a camera would send
/// it.
pub fn encode_jpeg(image: &image::RgbImage, quality: u8) -> Result<Vec<u8>, String> {
    JpegEncoder::default().encode(image, quality)
}
