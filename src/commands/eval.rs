//! `cbl eval`: the paper's Tables 2 and 3 (MSE, MAE, MRE) for angle and distance models on the
//! test splits of a dataset, with RMSE, median and p95 error, the share within tolerances, and
//! a constant baseline so the numbers mean something.

use std::path::PathBuf;

use anyhow::{Result, bail};
use pilot::evaluation::{Metrics, metrics, predict, read_split};
use pilot::{Model, Role};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::output::{print_json, progress, table};
use crate::shared::piloting::EngineArgs;
use crate::shared::terminal::{escape, outln};

/// Model accuracy on a dataset's test split: the paper's MSE/MAE/MRE and more.
#[derive(clap::Args)]
#[command(
    after_help = "The dataset: one written by `cbl sim dataset` or `cbl mine` (the layout is \
the same; --split train evaluates a mined set's frames). With two or more models of a role, \
every model after the first is also paired with the first image by image: the mean of \
|its error| − |the first's error| with a 95 % bootstrap interval (10 000 resamples, seed 1), \
on how many images it is better, worse or level, and the exact sign test."
)]
pub struct Args {
    #[command(flatten)]
    engine: EngineArgs,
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
    /// Also evaluate every model mirror-averaged (`[estimates] mirror_average` of the
    /// controller configuration): each image and its left-right mirror, the mirror's output
    /// mapped back (θ → π − θ, d → 1 − d), averaged. A row "MODEL + mirror" after the model's,
    /// paired with the first model like every other.
    #[arg(long)]
    mirror_average: bool,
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

/// A model against the first model of its role on the same images.
struct Paired {
    model: String,
    against: String,
    /// Mean over images of |error of model| − |error of the first|, in the label's unit.
    mean_delta: f64,
    ci: (f64, f64),
    better: usize,
    worse: usize,
    level: usize,
    sign_p: f64,
}

const RESAMPLES: usize = 10_000;
const SEED: u64 = 1;

impl Paired {
    fn json(&self) -> serde_json::Value {
        json!({
            "model": self.model, "against": self.against,
            "mean_delta_abs_error": self.mean_delta, "ci95": [self.ci.0, self.ci.1],
            "better": self.better, "worse": self.worse, "level": self.level,
            "sign_test_p": self.sign_p, "resamples": RESAMPLES, "seed": SEED,
        })
    }
}

/// Every model after the first, paired image by image with the first (rows: the baseline,
/// then the models in order).
fn paired_against_first(
    rows: &[(String, String, Metrics)],
    predictions: &[Vec<f64>],
    truth: &[f64],
) -> Vec<Paired> {
    let (Some(first), Some((name, _, _))) = (predictions.first(), rows.get(1)) else {
        return Vec::new();
    };
    predictions
        .iter()
        .zip(rows.iter().skip(1))
        .skip(1)
        .map(|(other, (model, _, _))| {
            let delta: Vec<f64> = other
                .iter()
                .zip(first)
                .zip(truth)
                .filter(|((b, a), t)| b.is_finite() && a.is_finite() && t.is_finite())
                .map(|((b, a), t)| (b - t).abs() - (a - t).abs())
                .collect();
            let better = delta.iter().filter(|d| **d < 0.0).count();
            let worse = delta.iter().filter(|d| **d > 0.0).count();
            Paired {
                model: model.clone(),
                against: name.clone(),
                mean_delta: delta.iter().sum::<f64>() / delta.len().max(1) as f64,
                ci: batch::ab::bootstrap_mean_ci(&delta, RESAMPLES, 0.95, SEED),
                better,
                worse,
                level: delta.len() - better - worse,
                sign_p: batch::ab::sign_test(better, worse),
            }
        })
        .collect()
}

fn print_paired(paired: &[Paired], scale: f64, unit: &str, decimals: usize) {
    for p in paired {
        outln!(
            "{} against {}, image by image: mean Δ|error| {:+.decimals$}{unit} (95 % CI [{:+.decimals$}, {:+.decimals$}]{unit}), better on {}, worse on {}, level on {} images, sign test p {:.3}",
            escape(&p.model),
            escape(&p.against),
            p.mean_delta * scale,
            p.ci.0 * scale,
            p.ci.1 * scale,
            p.better,
            p.worse,
            p.level,
            p.sign_p
        );
    }
    outln!("");
}

/// Runs `cbl eval`.
pub fn run(args: Args) -> Result<Outcome> {
    if args.angle_models.is_empty() && args.distance_models.is_empty() {
        bail!("name at least one --angle-model or --distance-model");
    }
    let engine = args.engine.open()?;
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
        let mut predictions: Vec<Vec<f64>> = Vec::new();
        rows.push((
            "constant baseline".to_string(),
            String::new(),
            metrics(&vec![baseline; truth.len()], &truth, &tolerances),
        ));
        for path in models {
            let mut model = Model::load(engine, path, role)?;
            let bar = progress(
                samples.len() as u64,
                &escape(&model.info().file_name()),
                "images",
            );
            let (plain, averaged) =
                predict(&mut model, &samples, args.batch, args.mirror_average, &mut |done| {
                    bar.set_position(done as u64)
                })?;
            let name = model.info().file_name();
            for (name, predicted) in std::iter::once((name.clone(), plain))
                .chain(averaged.map(|a| (format!("{name} + mirror"), a)))
            {
                rows.push((
                    name,
                    model.info().sha256.clone(),
                    metrics(&predicted, &truth, &tolerances),
                ));
                predictions.push(predicted);
            }
            bar.finish_and_clear();
        }
        let paired = paired_against_first(&rows, &predictions, &truth);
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
                    "paired": paired.iter().map(Paired::json).collect::<Vec<_>>(),
                }),
            );
            continue;
        }
        let deg = |r: f64| r.to_degrees();
        match role {
            Role::Angle => {
                outln!(
                    "Angle θ ({} split, {} images of {} corridor{}). MSE in rad², MAE/RMSE in rad; errors also in degrees. Baseline: always 90°.",
                    args.split,
                    samples.len(),
                    corridors.len(),
                    if corridors.len() == 1 { "" } else { "s" }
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
                outln!("{t}");
                print_paired(&paired, 180.0 / std::f64::consts::PI, "°", 3);
            }
            _ => {
                outln!(
                    "Distance d ({} split, {} images of {} corridor{}), in image widths. Baseline: always 0.5.",
                    args.split,
                    samples.len(),
                    corridors.len(),
                    if corridors.len() == 1 { "" } else { "s" }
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
                outln!("{t}");
                print_paired(&paired, 1.0, "", 5);
            }
        }
    }
    if args.json {
        print_json(&serde_json::Value::Object(report))?;
    }
    Ok(Outcome::Clean)
}
