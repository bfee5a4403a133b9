//! The paper's method, used unchanged by the live loop and by replay: preprocessing, the two
//! ONNX regression models (through the exact engine, the same bits on every CPU, or ONNX
//! Runtime: [`Engine`]), and Algorithm 1.
//!
//! [`Pilot::step`] is the whole loop for one frame: frame and time in; estimate, decision and
//! measured stage durations out. The pilot never reads the clock to decide: time is handed to
//! it (it only measures how long its own stages took, reported apart).
//!
//! ```no_run
//! use pilot::{ControllerConfig, Engine, EngineKind, FrameData, Pilot};
//! use std::path::Path;
//!
//! let engine = Engine::open(EngineKind::Exact)?;
//! let mut pilot = Pilot::load(
//!     engine,
//!     Path::new("samples/models/angle_v1.onnx"),
//!     Some(Path::new("samples/models/distance_v1.onnx")),
//!     ControllerConfig::default(),
//! )?;
//! let jpeg = std::fs::read("frame.jpg")?;
//! let step = pilot.step(FrameData::Encoded(&jpeg, "frame.jpg"), 1_000_000_000)?;
//! println!("θ = {} rad, action {:?}", step.angle_rad, step.decision.action);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]
// Library code meets untrusted frames, models and files: no hidden panics (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use flightlog::clock::Clock;

use image::RgbImage;

mod controller;
mod engine;
pub mod evaluation;
mod model;
mod observer;
mod preprocess;
mod runtime;

pub use controller::{Controller, ControllerConfig, Decision, Estimates, Hysteresis, Shaping};
pub use engine::{Engine, EngineKind, cpu_description, mlas_kernels, platform_here};
pub use model::{Model, ModelInfo, Prediction, Role};
pub use observer::{Observer, ObserverConfig};
pub use preprocess::{ChannelOrder, Preprocessing, decode_image};
pub use runtime::{ONNXRUNTIME_VERSION, Runtime, search_path};

/// Everything that can go wrong in the pilot.
#[derive(Debug, Clone, thiserror::Error)]
pub enum Error {
    /// ONNX Runtime could not be found or loaded; the message says what to run.
    #[error("{0}")]
    Runtime(String),
    /// A model file that cannot be used.
    #[error("{}: {reason}", path.display())]
    Model {
        /// The model file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Inference failed.
    #[error("{model}: inference failed: {reason}")]
    Inference {
        /// Model file name.
        model: String,
        /// ONNX Runtime's message.
        reason: String,
    },
    /// A frame that is not a decodable image.
    #[error("{what}: {reason}")]
    Image {
        /// Which frame.
        what: String,
        /// Why.
        reason: String,
    },
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::sync::Arc<std::io::Error>,
    },
    /// A configuration that cannot be used.
    #[error("{0}")]
    Config(String),
}

impl Error {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source: std::sync::Arc::new(source),
        }
    }
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A camera frame as it reaches the pilot.
#[derive(Debug, Clone, Copy)]
pub enum FrameData<'a> {
    /// JPEG or PNG bytes, and a name for errors.
    Encoded(&'a [u8], &'a str),
    /// Decoded RGB.
    Rgb(&'a RgbImage),
}

impl<'a> FrameData<'a> {
    /// The frame as RGB: decoded, or borrowed when it already is.
    fn decoded(self) -> Result<std::borrow::Cow<'a, RgbImage>> {
        Ok(match self {
            FrameData::Encoded(bytes, name) => std::borrow::Cow::Owned(decode_image(bytes, name)?),
            FrameData::Rgb(rgb) => std::borrow::Cow::Borrowed(rgb),
        })
    }
}

/// Host compute time of each stage of one step, ns (measured with a monotonic clock; they are
/// never used to decide anything).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MeasuredStages {
    /// JPEG/PNG decoding (0 for RGB input).
    pub decode_ns: u64,
    /// Tensor preparation.
    pub preprocess_ns: u64,
    /// Angle model (for a combined model: both).
    pub angle_ns: u64,
    /// Distance model, when it ran separately.
    pub distance_ns: Option<u64>,
    /// The controller.
    pub control_ns: u64,
}

/// The pilot's output for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// θ, radians (NaN if the model gave a non-finite value).
    pub angle_rad: f64,
    /// d, when the distance model ran.
    pub distance: Option<f64>,
    /// The controller's decision.
    pub decision: Decision,
    /// How long each stage took on this host.
    pub measured: MeasuredStages,
}

impl Step {
    /// The controller's step on estimates that are given, not computed (a recorded flight's,
    /// or the simulator's exact labels): `distance` is used where the controller wants it,
    /// and the stage timings are those of a step without networks.
    pub fn on_estimates(
        controller: &mut Controller,
        t_ns: u64,
        angle_rad: f64,
        distance: Option<f64>,
    ) -> Self {
        let distance = distance.filter(|_| controller.wants_distance(t_ns, angle_rad));
        Self {
            angle_rad,
            distance,
            decision: controller.decide(t_ns, angle_rad, distance),
            measured: MeasuredStages {
                distance_ns: distance.map(|_| 0),
                ..MeasuredStages::default()
            },
        }
    }
}

/// Where the distance model's input comes from.
enum DistanceInput<'a> {
    /// Made from the decoded frame when the distance model runs (its preprocessing differs).
    From(&'a RgbImage),
    /// Made in advance.
    Ready(&'a [f32]),
    /// The angle model's (the same preprocessing).
    SameAsAngle,
}

/// Decoding and preprocessing for one pilot's models, without the models: `Send`, cheap to
/// clone, so frames can be made ready on another thread while the pilot runs its models
/// ([`Pilot::preparer`]).
#[derive(Debug, Clone)]
pub struct Preparer {
    angle: Preprocessing,
    /// The distance model's preprocessing, when it differs from the angle model's.
    distance: Option<Preprocessing>,
    clock: Arc<dyn Clock>,
}

impl Preparer {
    /// Decodes `frame` and makes the models' input tensors (the distance model's too, when its
    /// preprocessing differs). An error is the one [`Pilot::step`] would give for the frame.
    pub fn prepare(&self, frame: FrameData<'_>) -> Result<PreparedFrame> {
        let start = self.clock.now();
        let rgb = frame.decoded()?;
        let rgb = &*rgb;
        let decode_ns = flightlog::clock::elapsed_ns(&*self.clock, start);
        let start = self.clock.now();
        let angle_input = self.angle.tensor(rgb);
        let distance_input = self.distance.as_ref().map(|p| p.tensor(rgb));
        Ok(PreparedFrame {
            angle_input,
            distance_input,
            decode_ns,
            preprocess_ns: flightlog::clock::elapsed_ns(&*self.clock, start),
        })
    }
}

/// A frame decoded and made into the models' input tensors by a [`Preparer`], ready for
/// [`Pilot::step_prepared`].
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    angle_input: Vec<f32>,
    /// The distance model's input, when its preprocessing differs from the angle model's.
    distance_input: Option<Vec<f32>>,
    decode_ns: u64,
    preprocess_ns: u64,
}

/// Preprocessing, models and controller behind one call.
#[derive(Debug)]
pub struct Pilot {
    angle: Model,
    /// `None` when the angle model also predicts the distance.
    distance: Option<Model>,
    controller: Controller,
    /// The angle model's input tensor, reused frame after frame.
    scratch: Vec<f32>,
    /// The distance model's, when its preprocessing differs.
    distance_scratch: Vec<f32>,
    /// Mirrored tensors, for mirror averaging (`estimates.mirror_average`).
    mirror_scratch: Vec<f32>,
    /// What the measured stage durations are read from.
    clock: Arc<dyn Clock>,
    /// The engine the models run on.
    engine: Engine,
}

impl Pilot {
    /// Loads the models: an angle model and a distance model, or (with `distance_model` None)
    /// one model with outputs `angle` and `distance`.
    pub fn load(
        engine: Engine,
        angle_model: &Path,
        distance_model: Option<&Path>,
        config: ControllerConfig,
    ) -> Result<Self> {
        config.validate().map_err(Error::Config)?;
        let (angle, distance) = match distance_model {
            Some(d) => (
                Model::load(engine, angle_model, Role::Angle)?,
                Some(Model::load(engine, d, Role::Distance)?),
            ),
            None => (Model::load(engine, angle_model, Role::Both)?, None),
        };
        Ok(Self {
            angle,
            distance,
            controller: Controller::new(config),
            scratch: Vec::new(),
            distance_scratch: Vec::new(),
            mirror_scratch: Vec::new(),
            clock: flightlog::clock::wall(),
            engine,
        })
    }

    /// The engine the models run on.
    pub fn engine(&self) -> Engine {
        self.engine
    }

    /// The models, angle first.
    pub fn models(&self) -> Vec<&ModelInfo> {
        std::iter::once(self.angle.info())
            .chain(self.distance.as_ref().map(Model::info))
            .collect()
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Starts a new flight: the controller forgets its timers and state.
    pub fn reset(&mut self) {
        self.controller = Controller::new(self.controller.config().clone());
    }

    /// The `cbl.pilot` metadata record describing this pilot (its `inference.cpu` empty: the
    /// record of a deterministic file holds only what the estimates' bits depend on; a
    /// measured flight adds the host with [`Engine::platform_with_host`]).
    pub fn metadata(&self) -> flightlog::metadata::PilotInfo {
        flightlog::metadata::PilotInfo {
            models: self
                .models()
                .into_iter()
                .map(|m| flightlog::metadata::ModelInfo {
                    role: m.role.name().to_string(),
                    file: m.file_name(),
                    sha256: m.sha256.clone(),
                    input_shape: m.input_shape_text(),
                    output_shape: m.output_shape_text(),
                })
                .collect(),
            onnxruntime_version: self.engine.onnxruntime_version().to_string(),
            inference: Some(self.engine.platform()),
            preprocessing: self.angle.info().preprocessing.describe(),
            controller_toml: self.controller.config().to_toml(),
            extra: Default::default(),
        }
    }

    /// Measures stage durations on `clock` instead of the wall clock (tests pass a manual one).
    pub fn with_clock(mut self, clock: Arc<dyn Clock>) -> Self {
        self.clock = clock;
        self
    }

    /// One frame at flight time `t_ns`: decode, preprocess, angle model, distance model when
    /// the controller wants it (or always, for a combined model), decide.
    pub fn step(&mut self, frame: FrameData<'_>, t_ns: u64) -> Result<Step> {
        let mut measured = MeasuredStages::default();
        let start = self.clock.now();
        let rgb = frame.decoded()?;
        let rgb = &*rgb;
        measured.decode_ns = flightlog::clock::elapsed_ns(&*self.clock, start);

        let start = self.clock.now();
        let mut angle_input = std::mem::take(&mut self.scratch);
        angle_input.clear();
        self.angle
            .info()
            .preprocessing
            .append_tensor(rgb, &mut angle_input);
        measured.preprocess_ns = flightlog::clock::elapsed_ns(&*self.clock, start);
        let step = self.infer(&angle_input, DistanceInput::From(rgb), measured, t_ns);
        self.scratch = angle_input;
        step
    }

    /// The decoding and preprocessing half of [`Pilot::step`], apart from the models: run it
    /// on another thread ahead of the pilot and hand its frames to [`Pilot::step_prepared`].
    pub fn preparer(&self) -> Preparer {
        let angle = self.angle.info().preprocessing.clone();
        let distance = self
            .distance
            .as_ref()
            .map(|m| m.info().preprocessing.clone())
            .filter(|p| *p != angle);
        Preparer {
            angle,
            distance,
            clock: self.clock.clone(),
        }
    }

    /// [`Pilot::step`] of a frame its [`Preparer`] made ready: the same estimate and decision
    /// as `step` of the same frame, bit for bit. The measured decode and preprocessing times
    /// are the preparer's.
    pub fn step_prepared(&mut self, frame: &PreparedFrame, t_ns: u64) -> Result<Step> {
        let measured = MeasuredStages {
            decode_ns: frame.decode_ns,
            preprocess_ns: frame.preprocess_ns,
            ..MeasuredStages::default()
        };
        let distance = match &frame.distance_input {
            Some(input) => DistanceInput::Ready(input),
            None => DistanceInput::SameAsAngle,
        };
        self.infer(&frame.angle_input, distance, measured, t_ns)
    }

    /// The models and the controller on a frame's angle-model input.
    fn infer(
        &mut self,
        angle_input: &[f32],
        distance_input: DistanceInput<'_>,
        mut measured: MeasuredStages,
        t_ns: u64,
    ) -> Result<Step> {
        let mirror = self.controller.config().estimates.mirror_average;
        let start = self.clock.now();
        let prediction = self
            .angle
            .estimate(angle_input, 1, mirror, &mut self.mirror_scratch)?
            .first()
            .copied()
            .unwrap_or_default();
        measured.angle_ns = flightlog::clock::elapsed_ns(&*self.clock, start);
        let angle_rad = prediction.angle_rad.map(f64::from).unwrap_or(f64::NAN);

        let wants = self.controller.wants_distance(t_ns, angle_rad);
        let distance = match &mut self.distance {
            None => prediction.distance.map(f64::from).filter(|_| wants),
            Some(model) if wants => {
                let start = self.clock.now();
                let same_input = model.info().preprocessing == self.angle.info().preprocessing;
                let input = match distance_input {
                    _ if same_input => angle_input,
                    DistanceInput::Ready(input) => input,
                    DistanceInput::SameAsAngle => angle_input,
                    DistanceInput::From(rgb) => {
                        self.distance_scratch.clear();
                        model
                            .info()
                            .preprocessing
                            .append_tensor(rgb, &mut self.distance_scratch);
                        &self.distance_scratch
                    }
                };
                let d = model
                    .estimate(input, 1, mirror, &mut self.mirror_scratch)?
                    .first()
                    .and_then(|p| p.distance);
                measured.distance_ns = Some(flightlog::clock::elapsed_ns(&*self.clock, start));
                d.map(f64::from)
            }
            Some(_) => None,
        };

        let start = self.clock.now();
        let decision = self.controller.decide(t_ns, angle_rad, distance);
        measured.control_ns = flightlog::clock::elapsed_ns(&*self.clock, start);
        Ok(Step {
            angle_rad,
            distance,
            decision,
            measured,
        })
    }

    /// Both models on several frames at once (one model call each, two with mirror averaging),
    /// for replay and evaluation throughput. The controller is not involved.
    pub fn estimate_batch(&mut self, frames: &[RgbImage]) -> Result<Vec<Prediction>> {
        let mirror = self.controller.config().estimates.mirror_average;
        let mut batch = Vec::new();
        for frame in frames {
            self.angle
                .info()
                .preprocessing
                .append_tensor(frame, &mut batch);
        }
        let mut predictions =
            self.angle
                .estimate(&batch, frames.len(), mirror, &mut self.mirror_scratch)?;
        if let Some(model) = &mut self.distance {
            if model.info().preprocessing != self.angle.info().preprocessing {
                batch.clear();
                for frame in frames {
                    model.info().preprocessing.append_tensor(frame, &mut batch);
                }
            }
            let distances =
                model.estimate(&batch, frames.len(), mirror, &mut self.mirror_scratch)?;
            for (p, d) in predictions.iter_mut().zip(distances) {
                p.distance = d.distance;
            }
        }
        Ok(predictions)
    }
}
