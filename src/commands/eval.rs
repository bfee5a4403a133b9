//! `cbl eval`: the paper's Tables 2 and 3 (MSE, MAE, MRE) for angle and distance models on the
//! test splits of a dataset, with RMSE, median and p95 error, the share within tolerances, and
//! a constant baseline so the numbers mean something.

use std::path::PathBuf;

use anyhow::{Result, bail};
use pilot::evaluation::{Metrics, metrics, predict, read_split};
use pilot::{Model, Role, Runtime};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::output::{print_json, progress, table};
use crate::shared::terminal::{escape, outln};

/// Model accuracy on a dataset's test split: the paper's MSE/MAE/MRE and more.
#[derive(clap::Args)]
pub struct Args {
    /// Angle models to evaluate (repeatable).
    #[arg(long = "angle-model", value_name = "ONNX")]
    angle_models: Vec<PathBuf>,
    /// Distance models to evaluate (repeatable).
    #[arg(long = "distance-model", value_name = "ONNX")]
    distance_models: Vec<PathBuf>,
    /// A dataset written by `cbl sim dataset`.
    #[arg(long)]
    dataset: PathBuf,
    /// Which split.
    #[arg(long, default_value = "test")]
    split: String,
    /// Images per model call.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
}

fn metrics_json(m: &Metrics) -> serde_json::Value {
    json!({
        "n": m.n, "mse": m.mse, "mae": m.mae, "mre": m.mre, "rmse": m.rmse,
        "median_abs_error": m.median_ae, "p95_abs_error": m.p95_ae, "non_finite": m.non_finite,
        "within": m.within.iter().map(|(t, share)| json!({"tolerance": t, "share": share})).collect::<Vec<_>>(),
    })
}

/// Runs `cbl eval`.
pub fn run(args: Args) -> Result<Outcome> {
    if args.angle_models.is_empty() && args.distance_models.is_empty() {
        bail!("name at least one --angle-model or --distance-model");
    }
    let runtime = Runtime::get()?;
    let mut report = serde_json::Map::new();
    for (role, models, baseline, tolerances, key) in [
        (
            Role::Angle,
            &args.angle_models,
            std::f64::consts::FRAC_PI_2,
            [2f64.to_radians(), 5f64.to_radians()],
            "angle",
        ),
        (
            Role::Distance,
            &args.distance_models,
            0.5,
            [0.05, 0.1],
            "distance",
        ),
    ] {
        if models.is_empty() {
            continue;
        }
        let samples = read_split(&args.dataset, role, &args.split)?;
        let truth: Vec<f64> = samples.iter().map(|s| s.label).collect();
        let mut rows = Vec::new();
        rows.push((
            "constant baseline".to_string(),
            String::new(),
            metrics(&vec![baseline; truth.len()], &truth, &tolerances),
        ));
        for path in models {
            let mut model = Model::load(runtime, path, role)?;
            let bar = progress(
                samples.len() as u64,
                &escape(&model.info().file_name()),
                "images",
            );
            let predicted = predict(&mut model, &samples, args.batch, &mut |done| {
                bar.set_position(done as u64)
            })?;
            bar.finish_and_clear();
            rows.push((
                model.info().file_name(),
                model.info().sha256.clone(),
                metrics(&predicted, &truth, &tolerances),
            ));
        }
        let corridors: std::collections::BTreeSet<u32> =
            samples.iter().map(|s| s.corridor).collect();
        if args.json {
            report.insert(
                key.to_string(),
                json!({
                    "split": args.split,
                    "images": samples.len(),
                    "corridors": corridors,
                    "baseline": baseline,
                    "models": rows.iter().map(|(name, sha, m)| json!({"model": name, "sha256": sha, "metrics": metrics_json(m)})).collect::<Vec<_>>(),
                }),
            );
            continue;
        }
        let deg = |r: f64| r.to_degrees();
        match role {
            Role::Angle => {
                outln!(
                    "Angle θ ({} split, {} images of {} corridors). MSE in rad², MAE/RMSE in rad; errors also in degrees. Baseline: always 90°.",
                    args.split,
                    samples.len(),
                    corridors.len()
                );
                let mut t = table(&[
                    "model",
                    "MSE",
                    "MAE",
                    "MRE",
                    "RMSE",
                    "MAE °",
                    "median °",
                    "p95 °",
                    "≤ 2°",
                    "≤ 5°",
                ]);
                for (name, _, m) in &rows {
                    t.add_row(vec![
                        escape(name).into_owned(),
                        format!("{:.5}", m.mse),
                        format!("{:.5}", m.mae),
                        format!("{:.5}", m.mre),
                        format!("{:.5}", m.rmse),
                        format!("{:.2}", deg(m.mae)),
                        format!("{:.2}", deg(m.median_ae)),
                        format!("{:.2}", deg(m.p95_ae)),
                        format!("{:.1} %", m.within[0].1 * 100.0),
                        format!("{:.1} %", m.within[1].1 * 100.0),
                    ]);
                }
                outln!("{t}\n");
            }
            _ => {
                outln!(
                    "Distance d ({} split, {} images of {} corridors), in image widths. Baseline: always 0.5.",
                    args.split,
                    samples.len(),
                    corridors.len()
                );
                let mut t = table(&[
                    "model", "MSE", "MAE", "MRE", "RMSE", "median", "p95", "≤ 0.05", "≤ 0.1",
                ]);
                for (name, _, m) in &rows {
                    t.add_row(vec![
                        escape(name).into_owned(),
                        format!("{:.6}", m.mse),
                        format!("{:.5}", m.mae),
                        format!("{:.5}", m.mre),
                        format!("{:.5}", m.rmse),
                        format!("{:.4}", m.median_ae),
                        format!("{:.4}", m.p95_ae),
                        format!("{:.1} %", m.within[0].1 * 100.0),
                        format!("{:.1} %", m.within[1].1 * 100.0),
                    ]);
                }
                outln!("{t}\n");
            }
        }
    }
    if args.json {
        print_json(&serde_json::Value::Object(report))?;
    }
    Ok(Outcome::Clean)
}
