//! A pilot that reads the simulator's exact θ and d instead of running networks: the
//! controller alone, with perfect estimates, for separating what the controller does from
//! what the estimates' noise does (`cbl fly --estimates truth`).

use std::collections::BTreeMap;

use flightlog::metadata::{InferenceInfo, PilotInfo};
use pilot::{Controller, ControllerConfig, Step};

use crate::flight::FrameProcessor;
use crate::sources::SourceFrame;

/// `inference.engine` of a flight flown on the ground truth.
pub const TRUTH_ENGINE: &str = "ground-truth";

/// Algorithm 1 (or any controller configuration) on each frame's exact labels.
#[derive(Debug, Clone)]
pub struct TruthPilot {
    controller: Controller,
}

impl TruthPilot {
    /// A pilot with `config`.
    pub fn new(config: ControllerConfig) -> Self {
        Self {
            controller: Controller::new(config),
        }
    }

    /// The `cbl.pilot` record: no models, the engine `ground-truth`.
    pub fn metadata(&self) -> PilotInfo {
        PilotInfo {
            models: Vec::new(),
            onnxruntime_version: String::new(),
            inference: Some(InferenceInfo {
                engine: TRUTH_ENGINE.into(),
                version: "1".into(),
                kernels: "none".into(),
                threads: 0,
                cpu: String::new(),
                bits: format!("{TRUTH_ENGINE}/1"),
            }),
            preprocessing: "none: the estimates are the simulator's exact labels".into(),
            controller_toml: self.controller.config().to_toml(),
            extra: BTreeMap::new(),
        }
    }
}

impl FrameProcessor for TruthPilot {
    fn process(&mut self, frame: &SourceFrame) -> Result<Step, String> {
        let truth = frame.truth.as_ref().ok_or_else(|| {
            format!(
                "frame {}: no ground truth (--estimates truth needs the simulator)",
                frame.seq
            )
        })?;
        // The modelled compute time applies as to the networks (virtual time): only the
        // estimates differ from a flight of models.
        Ok(Step::on_estimates(
            &mut self.controller,
            frame.capture_ns,
            truth.angle_rad,
            Some(truth.distance),
        ))
    }

    fn needs_image(&self) -> bool {
        false
    }
}
