//! `cbl predict`: the pilot on still images: θ, d and the command for each.

use std::path::PathBuf;

use anyhow::{Context, Result};
use pilot::{FrameData, Pilot};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::output::{one_line, print_json, table};
use crate::shared::piloting::{EngineArgs, controller_config};
use crate::shared::terminal::{errln, escape, outln};

/// Run the pilot (models + Algorithm 1) on images: θ, d and the command for each.
#[derive(clap::Args)]
pub struct Args {
    /// The angle model (ONNX). Alone, it must have two outputs named `angle` and `distance`.
    #[arg(long, value_name = "ONNX")]
    angle_model: PathBuf,
    /// The distance model (ONNX).
    #[arg(long, value_name = "ONNX")]
    distance_model: Option<PathBuf>,
    /// Controller configuration (TOML, see samples/configs/paper.toml); default: the paper's.
    #[arg(long, value_name = "TOML")]
    config: Option<PathBuf>,
    /// Run the distance model on every image, not only when θ ≈ 90°.
    #[arg(long)]
    always_distance: bool,
    /// Images (JPEG or PNG). Each is decided on its own, as the first frame of a flight.
    #[arg(required = true, value_name = "IMAGE")]
    images: Vec<PathBuf>,
    #[command(flatten)]
    engine: EngineArgs,
    /// Print a JSON array instead of the table.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl predict`.
pub fn run(args: Args) -> Result<Outcome> {
    let mut config = controller_config(args.config.as_deref())?;
    config.always_run_distance |= args.always_distance;
    let mut pilot = Pilot::load(
        args.engine.open()?,
        &args.angle_model,
        args.distance_model.as_deref(),
        config,
    )?;
    let mut rows = Vec::new();
    let mut failed = 0;
    let mut human = table(&[
        "image", "θ deg", "θ rad", "d", "action", "pitch", "roll", "yaw",
    ]);
    for path in &args.images {
        let name = path.display().to_string();
        let result = std::fs::read(path)
            .with_context(|| format!("{name}: cannot read"))
            .and_then(|bytes| {
                pilot.reset();
                Ok(pilot.step(FrameData::Encoded(&bytes, &name), 0)?)
            });
        match result {
            Ok(step) => {
                let d = step.decision;
                human.add_row(vec![
                    escape(&name).into_owned(),
                    format!("{:.2}", step.angle_rad.to_degrees()),
                    format!("{:.4}", step.angle_rad),
                    step.distance
                        .map(|d| format!("{d:.4}"))
                        .unwrap_or_else(|| "-".into()),
                    d.action.name().to_string(),
                    format!("{:+.2}", d.pitch),
                    format!("{:+.2}", d.roll),
                    format!("{:+.2}", d.yaw),
                ]);
                rows.push(json!({
                    "image": name,
                    "angle_rad": step.angle_rad,
                    "angle_deg": step.angle_rad.to_degrees(),
                    "distance": step.distance,
                    "distance_evaluated": step.distance.is_some(),
                    "action": d.action.name(),
                    "pitch": d.pitch, "roll": d.roll, "yaw": d.yaw,
                    "measured_ns": {
                        "decode": step.measured.decode_ns,
                        "preprocess": step.measured.preprocess_ns,
                        "angle": step.measured.angle_ns,
                        "distance": step.measured.distance_ns,
                    },
                }));
            }
            Err(e) => {
                failed += 1;
                errln!("cbl: {}", one_line(&e));
                rows.push(json!({ "image": name, "error": one_line(&e) }));
            }
        }
    }
    if args.json {
        print_json(&rows)?;
    } else if rows.len() > failed {
        outln!("{human}");
        for m in pilot.models() {
            outln!(
                "{} model {} sha256 {}",
                m.role.name(),
                escape(&m.file_name()),
                m.sha256
            );
        }
    }
    Ok(if failed == 0 {
        Outcome::Clean
    } else if failed == args.images.len() {
        Outcome::Failed
    } else {
        Outcome::DataLost
    })
}
