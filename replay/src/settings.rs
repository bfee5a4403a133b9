//! What a replay runs with: models found by sha256, the controller configuration and the
//! modelled compute time, each from the flight unless overridden.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use flightlog::metadata::{FlightMetadata, VirtualCompute};
use pilot::{ControllerConfig, EngineKind};

use crate::{Error, Result};

/// Keys of `--set` for the modelled compute time, in milliseconds.
pub const COMPUTE_KEYS: [&str; 5] = [
    "compute.decode_ms",
    "compute.preprocess_ms",
    "compute.angle_ms",
    "compute.distance_ms",
    "compute.control_ms",
];

/// The overrides a user gives: models, a configuration file, `key=value` settings.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// A new angle model (or combined angle+distance model).
    pub angle_model: Option<PathBuf>,
    /// A new distance model.
    pub distance_model: Option<PathBuf>,
    /// Where to look for the original models by sha256 (besides the flight's directory).
    pub model_dirs: Vec<PathBuf>,
    /// A controller configuration replacing the flight's (missing keys take the defaults).
    pub config: Option<(PathBuf, ControllerConfig)>,
    /// `key=value` settings applied last, in order: controller keys and `compute.*_ms`.
    pub sets: Vec<(String, String)>,
    /// The inference engine; `None`: the one that computed the flight's estimates.
    pub engine: Option<EngineKind>,
}

/// What a replay or re-fly runs with, and how each value was chosen.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The controller configuration.
    pub controller: ControllerConfig,
    /// The modelled compute time.
    pub compute: VirtualCompute,
    /// The angle (or combined) model.
    pub angle_model: Option<PathBuf>,
    /// The distance model.
    pub distance_model: Option<PathBuf>,
    /// The inference engine.
    pub engine: EngineKind,
    /// Everything overridden, `key=value`.
    pub overrides: Vec<String>,
    /// Defaults assumed because the flight did not record a value.
    pub assumed: Vec<String>,
}

impl Resolved {
    /// Whether the run uses the flight's own pilot: its models, configuration and compute time
    /// (the engine may differ), so its estimates and decisions should reproduce the flight's.
    pub fn reproduces_the_pilot(&self) -> bool {
        self.overrides.iter().all(|o| o.starts_with("engine="))
    }
}

/// Checks a `--set` pair against the known keys without applying it (for argument checking
/// before any work starts).
pub fn check_set(key: &str, value: &str) -> Result<()> {
    let mut compute = VirtualCompute::default();
    if key.starts_with("compute.") {
        return apply_compute(&mut compute, key, value);
    }
    ControllerConfig::default()
        .with_override(key, value)
        .map(|_| ())
        .map_err(Error::Settings)
}

fn apply_compute(compute: &mut VirtualCompute, key: &str, value: &str) -> Result<()> {
    let ms: f64 = value.trim().parse().map_err(|_| {
        Error::Settings(format!(
            "{key} = {value:?}: a number of milliseconds is expected"
        ))
    })?;
    if !(ms.is_finite() && (0.0..=10_000.0).contains(&ms)) {
        return Err(Error::Settings(format!(
            "{key} = {value}: must be between 0 and 10000 ms"
        )));
    }
    let ns = (ms * 1e6).round() as u64;
    match key {
        "compute.decode_ms" => compute.decode_ns = ns,
        "compute.preprocess_ms" => compute.preprocess_ns = ns,
        "compute.angle_ms" => compute.angle_ns = ns,
        "compute.distance_ms" => compute.distance_ns = ns,
        "compute.control_ms" => compute.control_ns = ns,
        _ => {
            return Err(Error::Settings(format!(
                "unknown key {key:?} (compute keys: {})",
                COMPUTE_KEYS.join(", ")
            )));
        }
    }
    Ok(())
}

/// The controller configuration a flight was flown with, or the defaults (noted in `assumed`).
pub fn flight_controller(
    metadata: &FlightMetadata,
    assumed: &mut Vec<String>,
) -> Result<ControllerConfig> {
    match metadata.pilot.as_ref().map(|p| p.controller_toml.as_str()) {
        Some(text) if !text.trim().is_empty() => ControllerConfig::from_toml(text)
            .map_err(|e| Error::Settings(format!("the flight's controller configuration: {e}"))),
        _ => {
            assumed.push(
                "controller: the defaults (the flight has no cbl.pilot configuration)".into(),
            );
            Ok(ControllerConfig::default())
        }
    }
}

/// The modelled compute time a flight was flown with, or the defaults (noted in `assumed`).
pub fn flight_compute(metadata: &FlightMetadata, assumed: &mut Vec<String>) -> VirtualCompute {
    match (&metadata.flight.compute, metadata.flight.time_mode.as_str()) {
        (Some(c), _) => *c,
        (None, "measured") => {
            assumed.push(
                "compute time: the virtual defaults (the flight was flown in measured time)".into(),
            );
            VirtualCompute::default()
        }
        (None, _) => {
            assumed.push("time mode: virtual with the default compute time (0.08 s; not recorded in this flight)".into());
            VirtualCompute::default()
        }
    }
}

/// Resolves everything a replay needs. `needs_models`: false for controller-only replays.
pub fn resolve(
    flight_path: &Path,
    metadata: &FlightMetadata,
    overrides: &Overrides,
    needs_models: bool,
) -> Result<Resolved> {
    let mut assumed = Vec::new();
    let mut recorded = Vec::new();
    let mut controller = flight_controller(metadata, &mut assumed)?;
    let mut compute = flight_compute(metadata, &mut assumed);
    if let Some((path, config)) = &overrides.config {
        controller = config.clone();
        recorded.push(format!("config={}", path.display()));
    }
    for (key, value) in &overrides.sets {
        if key.starts_with("compute.") {
            apply_compute(&mut compute, key, value)?;
        } else {
            controller = controller
                .with_override(key, value)
                .map_err(Error::Settings)?;
        }
        recorded.push(format!("{key}={value}"));
    }
    let (mut angle_model, mut distance_model) = (None, None);
    if needs_models {
        let mut dirs = overrides.model_dirs.clone();
        if let Some(parent) = flight_path.parent() {
            dirs.push(if parent.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                parent.to_path_buf()
            });
        }
        let originals = metadata
            .pilot
            .as_ref()
            .map(|p| p.models.clone())
            .unwrap_or_default();
        let original = |roles: &[&str]| originals.iter().find(|m| roles.contains(&m.role.as_str()));
        let find = |m: &flightlog::metadata::ModelInfo| -> Result<PathBuf> {
            find_model(&m.sha256, &dirs).ok_or_else(|| {
                Error::Settings(format!(
                    "{}: the {} model {} (sha256 {}) is in none of {}; pass --{}-model or --models DIR",
                    flight_path.display(),
                    m.role,
                    m.file,
                    m.sha256,
                    dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", "),
                    if m.role == "distance" { "distance" } else { "angle" },
                ))
            })
        };
        angle_model = Some(match &overrides.angle_model {
            Some(p) => {
                recorded.push(format!("angle_model={}", p.display()));
                p.clone()
            }
            None => match original(&["angle", "angle+distance"]) {
                Some(m) => find(m)?,
                None if flown_on_truth(metadata) => {
                    return Err(Error::Settings(format!(
                        "{}: the flight was flown on the simulator's ground truth (cbl fly --estimates truth): it has no models to run again; pass --angle-model and --distance-model, or --reuse-estimates to run the controller on its exact estimates",
                        flight_path.display()
                    )));
                }
                None => {
                    return Err(Error::Settings(format!(
                        "{}: the flight names no angle model (no cbl.pilot record); pass --angle-model",
                        flight_path.display()
                    )));
                }
            },
        });
        distance_model = match &overrides.distance_model {
            Some(p) => {
                recorded.push(format!("distance_model={}", p.display()));
                Some(p.clone())
            }
            None => match original(&["distance"]) {
                Some(m) => Some(find(m)?),
                None => None,
            },
        };
    }
    let engine = match overrides.engine {
        Some(engine) => {
            recorded.push(format!("engine={engine}"));
            engine
        }
        None => match recorded_engine(metadata) {
            Some(engine) => engine,
            None => {
                if needs_models {
                    assumed.push(
                        "inference engine: onnxruntime (the flight does not record its engine; \
                         every flight recorded before it was recorded ran ONNX Runtime)"
                            .into(),
                    );
                }
                EngineKind::OnnxRuntime
            }
        },
    };
    Ok(Resolved {
        controller,
        compute,
        angle_model,
        distance_model,
        engine,
        overrides: recorded,
        assumed,
    })
}

/// Whether the flight's estimates are the simulator's exact labels (`cbl fly --estimates
/// truth`), not a model's.
pub fn flown_on_truth(metadata: &FlightMetadata) -> bool {
    metadata
        .pilot
        .as_ref()
        .and_then(|p| p.inference.as_ref())
        .is_some_and(|i| i.engine == flightloop::TRUTH_ENGINE)
}

/// The engine that computed a flight's estimates, when it is recorded.
pub fn recorded_engine(metadata: &FlightMetadata) -> Option<EngineKind> {
    metadata
        .pilot
        .as_ref()
        .and_then(|p| p.inference.as_ref())
        .and_then(EngineKind::of_recorded)
}

/// sha256 of every `.onnx` file already hashed, by path (models are large; hash each once).
fn hash_cache() -> &'static Mutex<BTreeMap<PathBuf, (u64, String)>> {
    static CACHE: OnceLock<Mutex<BTreeMap<PathBuf, (u64, String)>>> = OnceLock::new();
    CACHE.get_or_init(Default::default)
}

/// The first `.onnx` file in `dirs` (each in name order) whose bytes have `sha256`.
pub fn find_model(sha256: &str, dirs: &[PathBuf]) -> Option<PathBuf> {
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "onnx") && p.is_file())
            .collect();
        files.sort();
        for file in files {
            let len = std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0);
            let cached = hash_cache().lock().ok().and_then(|c| {
                c.get(&file)
                    .filter(|(l, _)| *l == len)
                    .map(|(_, h)| h.clone())
            });
            let hash = match cached {
                Some(h) => h,
                None => {
                    let Ok(h) = flightlog::sha256_file(&file) else {
                        continue;
                    };
                    if let Ok(mut c) = hash_cache().lock() {
                        c.insert(file.clone(), (len, h.clone()));
                    }
                    h
                }
            };
            if hash == sha256 {
                return Some(file);
            }
        }
    }
    None
}
