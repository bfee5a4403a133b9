//! One ONNX regression model: loaded, checked against what the pilot needs, and run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{TensorElementType, TensorRef, ValueType};

use crate::engine::Engine;
use crate::preprocess::Preprocessing;
use crate::runtime::Runtime;
use crate::{Error, Result};

/// What a model is used for in the pilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Predicts θ.
    Angle,
    /// Predicts d.
    Distance,
    /// Predicts both, as outputs named `angle` and `distance`.
    Both,
}

impl Role {
    /// Its name in metadata and logs.
    pub fn name(self) -> &'static str {
        match self {
            Role::Angle => "angle",
            Role::Distance => "distance",
            Role::Both => "angle+distance",
        }
    }
}

/// What is known about a loaded model.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// The file.
    pub path: PathBuf,
    /// sha256 of its bytes: the model's identity.
    pub sha256: String,
    /// What it is used for.
    pub role: Role,
    /// Input name.
    pub input: String,
    /// Input shape as declared (−1: dynamic).
    pub input_shape: Vec<i64>,
    /// Output names and shapes as declared.
    pub outputs: Vec<(String, Vec<i64>)>,
    /// How frames become its input.
    pub preprocessing: Preprocessing,
    /// `model_version` from its metadata, or empty.
    pub version: String,
    /// Every `metadata_props` entry.
    pub metadata: BTreeMap<String, String>,
}

fn shape_text(shape: &[i64]) -> String {
    shape
        .iter()
        .map(|d| {
            if *d < 0 {
                "N".to_string()
            } else {
                d.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("x")
}

impl ModelInfo {
    /// Input shape as `Nx3x180x320`.
    pub fn input_shape_text(&self) -> String {
        shape_text(&self.input_shape)
    }

    /// Output shapes as `angle:Nx1,distance:Nx1` (just the shape for one output).
    pub fn output_shape_text(&self) -> String {
        match self.outputs.as_slice() {
            [(_, shape)] => shape_text(shape),
            many => many
                .iter()
                .map(|(name, shape)| format!("{name}:{}", shape_text(shape)))
                .collect::<Vec<_>>()
                .join(","),
        }
    }

    /// The file name.
    pub fn file_name(&self) -> String {
        self.path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    }
}

/// A model's predictions for one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Prediction {
    /// θ, radians, when the model predicts it.
    pub angle_rad: Option<f32>,
    /// d, when the model predicts it.
    pub distance: Option<f32>,
}

/// What runs a loaded model.
enum Backend {
    /// The exact engine, the same bits on every CPU, with the positions of the angle and
    /// distance outputs among its outputs.
    Exact {
        network: Box<exact_onnx::Network>,
        angle_at: Option<usize>,
        distance_at: Option<usize>,
    },
    /// ONNX Runtime, a session of fixed threads and sequential execution: the same bits run to
    /// run on one CPU.
    OnnxRuntime(Box<Session>),
}

/// A loaded model: its outputs are the same bits run to run (and, on the exact engine, on
/// every CPU).
pub struct Model {
    backend: Backend,
    info: ModelInfo,
    angle_output: Option<String>,
    distance_output: Option<String>,
    fixed_batch: Option<i64>,
}

/// A tensor of a model's interface, as the engine reports it.
struct Port {
    name: String,
    /// `None` for float32; otherwise the type, for messages.
    not_float: Option<String>,
    shape: Vec<i64>,
}

/// What the engine read of a model before the pilot's checks.
struct Interface {
    inputs: Vec<Port>,
    outputs: Vec<Port>,
    metadata: BTreeMap<String, String>,
}

fn ort_interface(session: &Session) -> Result<Interface, String> {
    let port = |name: &str, dtype: &ValueType| -> Result<Port, String> {
        match dtype {
            ValueType::Tensor { ty, shape, .. } => Ok(Port {
                name: name.to_string(),
                not_float: (!matches!(ty, TensorElementType::Float32)).then(|| format!("{ty:?}")),
                shape: shape.to_vec(),
            }),
            other => Err(format!("{name:?} is {other:?}, not a tensor")),
        }
    };
    let mut metadata = BTreeMap::new();
    if let Ok(meta) = session.metadata()
        && let Ok(keys) = meta.custom_keys()
    {
        for key in keys {
            if let Some(value) = meta.custom(&key) {
                metadata.insert(key, value);
            }
        }
    }
    Ok(Interface {
        inputs: session
            .inputs()
            .iter()
            .map(|i| port(i.name(), i.dtype()))
            .collect::<Result<_, _>>()?,
        outputs: session
            .outputs()
            .iter()
            .map(|o| port(o.name(), o.dtype()))
            .collect::<Result<_, _>>()?,
        metadata,
    })
}

fn exact_interface(model: &exact_onnx::Model) -> Interface {
    let port = |d: &exact_onnx::Declared| Port {
        name: d.name.clone(),
        not_float: (!d.is_float32()).then(|| d.element_type.to_string()),
        shape: d.shape.clone(),
    };
    Interface {
        inputs: model.inputs().iter().map(port).collect(),
        outputs: model.outputs().iter().map(port).collect(),
        metadata: model.metadata().clone(),
    }
}

fn ort_session(runtime: &Runtime, bytes: &[u8]) -> Result<Session, ort::Error> {
    Session::builder(runtime.environment())?
        .with_intra_threads(1)?
        .with_inter_threads(1)?
        .with_parallel_execution(false)?
        .with_deterministic_compute(true)?
        .with_optimization_level(GraphOptimizationLevel::Level3)?
        .commit_from_memory(bytes)
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("info", &self.info)
            .finish_non_exhaustive()
    }
}

fn model_error(path: &Path, reason: impl Into<String>) -> Error {
    Error::Model {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Output dimensions after the batch one multiply to 1 (or are dynamic).
fn is_scalar_per_frame(shape: &[i64]) -> bool {
    matches!(shape.split_first(), Some((_, rest)) if rest.iter().all(|&d| d == 1 || d < 0))
}

impl Model {
    /// Loads `path` for `role`. Everything the pilot relies on is checked here, not at the first
    /// frame: one float32 input of shape [N|1, 3, H, W] matching the declared preprocessing,
    /// one scalar output per frame for each predicted quantity, a `target` in the metadata (if
    /// any) that agrees with `role`.
    pub fn load(engine: Engine, path: &Path, role: Role) -> Result<Model> {
        let bytes = std::fs::read(path).map_err(|source| Error::io(path, source))?;
        if bytes.is_empty() {
            return Err(model_error(path, "empty file, not an ONNX model"));
        }
        let sha256 = {
            use sha2::Digest;
            sha2::Sha256::digest(&bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect::<String>()
        };
        /// A model read by its engine, before the checks.
        enum Read {
            Exact(Box<exact_onnx::Model>),
            OnnxRuntime(Box<Session>),
        }
        let (interface, read) = match engine {
            Engine::OnnxRuntime(runtime) => {
                let session = ort_session(runtime, &bytes)
                    .map_err(|e| model_error(path, format!("ONNX Runtime cannot load it: {e}")))?;
                let interface = ort_interface(&session).map_err(|e| model_error(path, e))?;
                (interface, Read::OnnxRuntime(Box::new(session)))
            }
            Engine::Exact => {
                let model = exact_onnx::Model::decode(&bytes).map_err(|e| {
                    model_error(path, format!("the exact engine cannot load it: {e}"))
                })?;
                (exact_interface(&model), Read::Exact(Box::new(model)))
            }
        };
        let metadata = interface.metadata;
        let preprocessing = Preprocessing::from_metadata(|k| metadata.get(k).cloned())
            .map_err(|e| model_error(path, e))?;

        let inputs = &interface.inputs;
        let [input] = inputs.as_slice() else {
            return Err(model_error(
                path,
                format!("has {} inputs; one image input expected", inputs.len()),
            ));
        };
        if let Some(ty) = &input.not_float {
            return Err(model_error(
                path,
                format!("input {:?} is {ty}, float32 expected", input.name),
            ));
        }
        let input_shape = input.shape.clone();
        let expected = [
            -1,
            3,
            i64::from(preprocessing.height),
            i64::from(preprocessing.width),
        ];
        let fits = match input_shape.as_slice() {
            [batch, rest @ ..] if rest.len() == 3 => {
                (*batch < 0 || *batch >= 1)
                    && rest
                        .iter()
                        .zip(expected.iter().skip(1))
                        .all(|(got, want)| *got < 0 || got == want)
            }
            _ => false,
        };
        if !fits {
            return Err(model_error(
                path,
                format!(
                    "input {:?} has shape {}; the pilot feeds {} (NCHW, {}x{} from the model's metadata or the paper's default)",
                    input.name,
                    shape_text(&input_shape),
                    shape_text(&expected),
                    preprocessing.width,
                    preprocessing.height
                ),
            ));
        }
        let fixed_batch = input_shape.first().copied().filter(|n| *n > 0);
        if let Some(n) = fixed_batch.filter(|n| *n != 1) {
            return Err(model_error(
                path,
                format!("input batch size is fixed at {n}; 1 or dynamic expected"),
            ));
        }

        let mut outputs = Vec::new();
        for outlet in &interface.outputs {
            if let Some(ty) = &outlet.not_float {
                return Err(model_error(
                    path,
                    format!("output {:?} is {ty}, float32 expected", outlet.name),
                ));
            }
            outputs.push((outlet.name.clone(), outlet.shape.clone()));
        }
        let declared = metadata
            .get("target")
            .map(|t| t.trim().to_ascii_lowercase());
        if let Some(target) = &declared {
            let agrees = match role {
                Role::Angle => target == "angle" || target == "angle+distance",
                Role::Distance => target == "distance" || target == "angle+distance",
                Role::Both => target == "angle+distance",
            };
            if !agrees {
                let given = match role {
                    Role::Both => "it was given alone, and a model given alone must predict both \
                                   (outputs named \"angle\" and \"distance\")"
                        .to_string(),
                    _ => format!("it was given as the {} model", role.name()),
                };
                return Err(model_error(
                    path,
                    format!("its metadata says target={target}, but {given}"),
                ));
            }
        }
        let named = |name: &str| {
            outputs
                .iter()
                .find(|(n, _)| n == name)
                .map(|(n, _)| n.clone())
        };
        let pick = |quantity: &str| -> Result<String> {
            let chosen = match outputs.as_slice() {
                [(only, _)] => Some(only.clone()),
                _ => named(quantity),
            };
            let chosen = chosen.ok_or_else(|| {
                model_error(
                    path,
                    format!(
                        "has outputs {:?}; one output, or one named {quantity:?}, expected",
                        outputs.iter().map(|(n, _)| n).collect::<Vec<_>>()
                    ),
                )
            })?;
            let shape = &outputs
                .iter()
                .find(|(n, _)| *n == chosen)
                .map(|(_, s)| s.clone())
                .unwrap_or_default();
            if !is_scalar_per_frame(shape) {
                return Err(model_error(
                    path,
                    format!(
                        "output {chosen:?} has shape {}; one value per frame (Nx1) expected",
                        shape_text(shape)
                    ),
                ));
            }
            Ok(chosen)
        };
        let (angle_output, distance_output) = match role {
            Role::Angle => (Some(pick("angle")?), None),
            Role::Distance => (None, Some(pick("distance")?)),
            Role::Both => {
                let (a, d) = (named("angle"), named("distance"));
                let (Some(_), Some(_)) = (&a, &d) else {
                    return Err(model_error(
                        path,
                        "a combined model needs outputs named \"angle\" and \"distance\"",
                    ));
                };
                (Some(pick("angle")?), Some(pick("distance")?))
            }
        };
        let backend = match read {
            Read::OnnxRuntime(session) => Backend::OnnxRuntime(session),
            Read::Exact(model) => {
                let shape = [
                    1,
                    3,
                    preprocessing.height as usize,
                    preprocessing.width as usize,
                ];
                let network = model
                    .compile(&shape, exact_onnx::KernelPath::detect())
                    .map_err(|e| {
                        model_error(path, format!("the exact engine cannot run it: {e}"))
                    })?;
                let at = |name: &Option<String>| {
                    name.as_ref()
                        .and_then(|n| network.outputs().iter().position(|(m, _)| m == n))
                };
                let (angle_at, distance_at) = (at(&angle_output), at(&distance_output));
                Backend::Exact {
                    network: Box::new(network),
                    angle_at,
                    distance_at,
                }
            }
        };
        let info = ModelInfo {
            path: path.to_path_buf(),
            sha256,
            role,
            input: input.name.clone(),
            input_shape,
            outputs,
            preprocessing,
            version: metadata.get("model_version").cloned().unwrap_or_default(),
            metadata,
        };
        Ok(Model {
            backend,
            info,
            angle_output,
            distance_output,
            fixed_batch,
        })
    }

    /// What is known about the model.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// [`Self::run`], and with `mirror_average` the same images mirrored left-right in a second
    /// call (`scratch` holds their tensors): each prediction the mean of the image's and the
    /// mirror's mapped back (θ → π − θ, d → 1 − d), in f64 and rounded once. The first call is
    /// exactly `run`'s, so an image's own outputs keep their bits.
    pub fn estimate(
        &mut self,
        batch: &[f32],
        frames: usize,
        mirror_average: bool,
        scratch: &mut Vec<f32>,
    ) -> Result<Vec<Prediction>> {
        let plain = self.run(batch, frames)?;
        if !mirror_average {
            return Ok(plain);
        }
        self.mirror_averaged(batch, &plain, scratch)
    }

    /// The mirror-averaged predictions of the `plain.len()` images in `batch`, given their
    /// plain ones ([`Self::run`] of `batch`): the mirrored images run in one call.
    pub fn mirror_averaged(
        &mut self,
        batch: &[f32],
        plain: &[Prediction],
        scratch: &mut Vec<f32>,
    ) -> Result<Vec<Prediction>> {
        scratch.clear();
        self.info.preprocessing.append_mirrored(batch, scratch);
        let mirrored = self.run(scratch, plain.len())?;
        let mean = |a: Option<f32>, b: Option<f32>, flip: f64| {
            a.zip(b)
                .map(|(a, b)| ((f64::from(a) + (flip - f64::from(b))) * 0.5) as f32)
        };
        Ok(plain
            .iter()
            .zip(mirrored)
            .map(|(p, m)| Prediction {
                angle_rad: mean(p.angle_rad, m.angle_rad, std::f64::consts::PI),
                distance: mean(p.distance, m.distance, 1.0),
            })
            .collect())
    }

    /// Runs `frames` images whose tensors are concatenated in `batch` (CHW each). A model with
    /// a fixed batch of 1 is run once per frame.
    pub fn run(&mut self, batch: &[f32], frames: usize) -> Result<Vec<Prediction>> {
        let per_frame = self.info.preprocessing.tensor_len();
        if batch.len() != per_frame * frames {
            return Err(Error::Inference {
                model: self.info.file_name(),
                reason: format!("{} floats for {frames} frames of {per_frame}", batch.len()),
            });
        }
        if self.fixed_batch == Some(1) && frames > 1 {
            let mut out = Vec::with_capacity(frames);
            for chunk in batch.chunks_exact(per_frame) {
                out.extend(self.run(chunk, 1)?);
            }
            return Ok(out);
        }
        let file = self.info.file_name();
        let session = match &mut self.backend {
            Backend::OnnxRuntime(session) => session,
            Backend::Exact {
                network,
                angle_at,
                distance_at,
            } => {
                // One image at a time: a frame's bits never depend on the batch around it.
                let (angle_at, distance_at) = (*angle_at, *distance_at);
                let mut predictions = Vec::with_capacity(frames);
                for frame in batch.chunks_exact(per_frame.max(1)) {
                    let outputs = network.run(frame).map_err(|e| Error::Inference {
                        model: file.clone(),
                        reason: e.to_string(),
                    })?;
                    let value = |at: Option<usize>| {
                        at.and_then(|i| outputs.get(i))
                            .and_then(|v| v.first().copied())
                    };
                    predictions.push(Prediction {
                        angle_rad: value(angle_at),
                        distance: value(distance_at),
                    });
                }
                return Ok(predictions);
            }
        };
        let p = &self.info.preprocessing;
        let shape = [frames as i64, 3, i64::from(p.height), i64::from(p.width)];
        let fail = |e: ort::Error| Error::Inference {
            model: file.clone(),
            reason: e.to_string(),
        };
        // Borrowed: ONNX Runtime reads the caller's buffer, no copy per run.
        let tensor = TensorRef::from_array_view((shape, batch)).map_err(fail)?;
        let input = self.info.input.clone();
        let outputs = session
            .run(ort::inputs![input => tensor])
            .map_err(|e| Error::Inference {
                model: file.clone(),
                reason: e.to_string(),
            })?;
        let column = |name: &Option<String>| -> Result<Option<Vec<f32>>> {
            let Some(name) = name else { return Ok(None) };
            let value = outputs.get(name).ok_or_else(|| Error::Inference {
                model: file.clone(),
                reason: format!("output {name:?} missing from the results"),
            })?;
            let (_, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| Error::Inference {
                    model: file.clone(),
                    reason: e.to_string(),
                })?;
            if data.len() != frames {
                return Err(Error::Inference {
                    model: file.clone(),
                    reason: format!(
                        "output {name:?} gave {} values for {frames} frames",
                        data.len()
                    ),
                });
            }
            Ok(Some(data.to_vec()))
        };
        let angles = column(&self.angle_output)?;
        let distances = column(&self.distance_output)?;
        Ok((0..frames)
            .map(|i| Prediction {
                angle_rad: angles.as_ref().and_then(|a| a.get(i).copied()),
                distance: distances.as_ref().and_then(|d| d.get(i).copied()),
            })
            .collect())
    }
}
