//! What the commands that run the pilot share: the controller configuration, the models and
//! `--set` overrides of a replay, and the `cbl.recorder` record of this build.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use flightlog::metadata::RecorderInfo;
use pilot::{ControllerConfig, Engine, EngineKind};
use replay::Overrides;

use super::inputs::samples_dir;

/// The toolkit version with the git revision it was built from.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (",
    env!("CBL_GIT_REVISION"),
    ")"
);

/// The `cbl.recorder` record of this build.
pub fn toolkit() -> RecorderInfo {
    RecorderInfo {
        toolkit_version: env!("CARGO_PKG_VERSION").into(),
        git_revision: env!("CBL_GIT_REVISION").into(),
        ..RecorderInfo::default()
    }
}

/// A controller configuration file, or the paper's defaults.
pub fn controller_config(path: Option<&Path>) -> Result<ControllerConfig> {
    match path {
        None => Ok(ControllerConfig::default()),
        Some(path) => ControllerConfig::from_file(path).map_err(anyhow::Error::msg),
    }
}

/// `--engine` of the commands that run models on new frames (`fly`, `predict`, `eval`).
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct EngineArgs {
    /// Inference engine: `exact` (the toolkit's fixed-order engine: the same estimates, bit for
    /// bit, on every CPU) or `onnxruntime` (ONNX Runtime: faster where the CPU has FMA, but its
    /// bits depend on the CPU's kernel path). Flights record which one computed their estimates.
    #[arg(long, value_name = "ENGINE", default_value = "exact")]
    pub engine: EngineKind,
}

impl EngineArgs {
    /// The engine, loaded (ONNX Runtime is found and opened here).
    pub fn open(&self) -> Result<Engine> {
        Ok(Engine::open(self.engine)?)
    }
}

/// Models, configuration and settings shared by `replay`, `refly` and `sweep`.
#[derive(clap::Args, Clone)]
pub struct OverrideArgs {
    /// New angle model (or combined angle+distance model). Default: the flight's own, found by
    /// sha256 in --models, beside the flight, or in samples/models/.
    #[arg(long, value_name = "ONNX")]
    pub angle_model: Option<PathBuf>,
    /// New distance model. Default: the flight's own, found by sha256.
    #[arg(long, value_name = "ONNX")]
    pub distance_model: Option<PathBuf>,
    /// Extra directory to search for the flight's original models by sha256 (repeatable).
    #[arg(long = "models", value_name = "DIR")]
    pub model_dirs: Vec<PathBuf>,
    /// Controller configuration (TOML) replacing the flight's; missing keys take the defaults.
    #[arg(long, value_name = "TOML")]
    pub config: Option<PathBuf>,
    /// Override one value, applied last: a controller key (delta_theta_deg, delta_d,
    /// theta_min_deg, theta_max_deg, land_after_s, pitch_forward, roll, yaw,
    /// always_run_distance, hysteresis.enabled, hysteresis.enter_delta_theta_deg,
    /// hysteresis.enter_delta_d, hysteresis.min_dwell_s, shaping.enabled, shaping.lead_s,
    /// shaping.rate_smoothing_s, shaping.roll_per_deg, shaping.roll_min,
    /// shaping.pitch_while_correcting) or a modelled compute time in ms
    /// (compute.decode_ms, compute.preprocess_ms, compute.angle_ms, compute.distance_ms,
    /// compute.control_ms). Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Inference engine: `exact` (the same bits on every CPU) or `onnxruntime`. Default: the
    /// engine that computed the flight's estimates (ONNX Runtime for flights that do not record
    /// one). Where the platforms differ, a run of the flight's own models is compared with it
    /// within a stated tolerance (docs/DETERMINISM.md).
    #[arg(long, value_name = "ENGINE")]
    pub engine: Option<EngineKind>,
}

impl OverrideArgs {
    /// The checked overrides (every `--set` key and value is validated before work starts).
    pub fn overrides(&self) -> Result<Overrides> {
        let mut sets = Vec::new();
        for set in &self.sets {
            let Some((key, value)) = set.split_once('=') else {
                bail!("--set {set:?}: expected KEY=VALUE");
            };
            let (key, value) = (key.trim().to_string(), value.trim().to_string());
            replay::settings::check_set(&key, &value).map_err(|e| anyhow::anyhow!("--set {e}"))?;
            sets.push((key, value));
        }
        for model in [&self.angle_model, &self.distance_model]
            .into_iter()
            .flatten()
        {
            if !model.is_file() {
                bail!("{}: no such model file", model.display());
            }
        }
        let config = match &self.config {
            Some(path) => Some((path.clone(), controller_config(Some(path))?)),
            None => None,
        };
        let mut model_dirs = self.model_dirs.clone();
        if let Some(samples) = samples_dir() {
            model_dirs.push(samples.join("models"));
        }
        Ok(Overrides {
            angle_model: self.angle_model.clone(),
            distance_model: self.distance_model.clone(),
            model_dirs,
            config,
            sets,
            engine: self.engine,
        })
    }
}
