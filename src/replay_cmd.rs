//! `cbl replay` and `cbl refly`: re-run recorded flights through new models or thresholds, or
//! fly them again closed loop.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use pilot::Runtime;
use rayon::prelude::*;
use replay::{FrameSelection, Overrides, ReflyOptions, ReplayOptions, ReplayOutcome};
use serde_json::json;

use crate::Outcome;
use crate::fly::{samples_dir, toolkit};
use crate::output::{bytes, print_json};
use crate::predict::controller_config;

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
        })
    }
}

/// Arguments of `cbl replay`.
#[derive(clap::Args)]
#[command(after_help = "\
Frame selection: by default exactly the frames the original processed, each started when the \
original started it, so the two runs compare frame for frame; --schedule re-derives them from \
the new pilot's modelled compute time (busy pilot, newest frame), as a live flight with it \
would have; --every-frame processes all. Replays run in virtual time: the same inputs give the \
same output bytes, whatever --jobs. The output has a cbl.replay record: the source's sha256, \
every override, and the sha256 of each model that ran.

Exit codes: 0 success, 1 error, 2 bad usage, 3 replayed but the source was damaged or frames \
were missing (replayed as far as it goes).")]
pub struct Args {
    /// Flight logs, or directories of them (*.mcap).
    #[arg(required = true, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    #[command(flatten)]
    overrides: OverrideArgs,
    /// Re-derive which frames are processed from the new pilot's compute time.
    #[arg(long, conflicts_with = "every_frame")]
    schedule: bool,
    /// Process every frame.
    #[arg(long)]
    every_frame: bool,
    /// Controller-only: re-run Algorithm 1 on the recorded θ and d (no models, microseconds
    /// per flight).
    #[arg(long, conflicts_with_all = ["schedule", "every_frame", "angle_model", "distance_model"])]
    reuse_estimates: bool,
    /// Leave the camera images out of the output (it refers to the source file instead).
    #[arg(long)]
    no_frames: bool,
    /// Output file (one input only). Default: NAME.replay.mcap beside the input, or in --out-dir.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Directory for the outputs of several inputs.
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// Flights replayed at once.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    jobs: u32,
    /// Also write each output's Rerun timeline beside it (NAME.rrd), the source overlaid.
    #[arg(long)]
    rerun: bool,
    /// Print the results as JSON.
    #[arg(long)]
    json: bool,
}

/// Outputs of earlier replays and re-flies beside their sources, by their default names.
const OUTPUT_SUFFIXES: [&str; 3] = [".replay.mcap", ".controller.mcap", ".refly.mcap"];

/// The source flights of a directory for `replay` and `refly`: its `*.mcap` files but the
/// outputs earlier runs left beside them (`NAME.replay.mcap`, …), so running twice does not
/// replay the replays.
fn expand_sources(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for path in paths {
        let files = expand_flights(std::slice::from_ref(path))?;
        if path.is_dir() {
            out.extend(files.into_iter().filter(|f| {
                let name = f
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                !OUTPUT_SUFFIXES.iter().any(|s| name.ends_with(s))
            }));
        } else {
            out.extend(files);
        }
    }
    if out.is_empty() {
        bail!(
            "no source flights among {}",
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(out)
}

/// Every flight file named: files as given, directories' `*.mcap` in name order.
pub fn expand_flights(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for path in paths {
        if path.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(path)
                .with_context(|| format!("{}: cannot list", path.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "mcap") && p.is_file())
                .collect();
            files.sort();
            if files.is_empty() {
                bail!("{}: no .mcap files in this directory", path.display());
            }
            out.extend(files);
        } else {
            out.push(path.clone());
        }
    }
    Ok(out)
}

fn output_for(
    input: &Path,
    explicit: Option<&PathBuf>,
    out_dir: Option<&PathBuf>,
    suffix: &str,
) -> PathBuf {
    if let Some(out) = explicit {
        return out.clone();
    }
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "flight".into());
    let name = format!("{stem}.{suffix}.mcap");
    match out_dir {
        Some(dir) => dir.join(name),
        None => input.with_file_name(name),
    }
}

fn progress_bar(total: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{spinner}} {what} {{bar:30}} {{pos}}/{{len}} frames  {{per_sec}}  eta {{eta}}"
        ))
        .expect("static template"),
    );
    bar
}

/// Frames in a flight file (for the progress bar); 0 when it cannot be read (the replay then
/// reports why).
fn frame_count(path: &Path) -> u64 {
    flightlog::FlightLog::open(path)
        .ok()
        .map(|log| {
            let ids: Vec<u16> = log
                .channels()
                .values()
                .filter(|c| {
                    c.topic == flightlog::messages::TOPIC_IMAGE
                        || c.topic == flightlog::messages::TOPIC_TRUTH
                })
                .map(|c| c.id)
                .collect();
            ids.iter()
                .filter_map(|id| log.message_counts().get(id))
                .max()
                .copied()
                .unwrap_or(0)
        })
        .unwrap_or(0)
}

fn outcome_json(input: &Path, outcome: &ReplayOutcome) -> serde_json::Value {
    let r = &outcome.report;
    json!({
        "input": input,
        "output": outcome.output,
        "frames": r.frames,
        "processed": r.processed,
        "bad_frames": r.bad_frames,
        "frames_missing": outcome.frames_missing,
        "distance_missing": outcome.distance_missing,
        "ending": r.ending.describe(),
        "duration_s": r.duration_s,
        "distance_flown_m": r.distance_flown_m,
        "actions": r.actions,
        "messages": outcome.messages,
        "file_bytes": outcome.file_bytes,
        "overrides": outcome.resolved.overrides,
        "assumed": outcome.resolved.assumed,
        "models": outcome.models.iter().map(|m| json!({"role": m.role, "file": m.file, "sha256": m.sha256})).collect::<Vec<_>>(),
        "source_problems": outcome.source_problems,
    })
}

fn print_outcome(input: &Path, outcome: &ReplayOutcome) {
    let r = &outcome.report;
    let actions: Vec<String> = r.actions.iter().map(|(a, n)| format!("{a} {n}")).collect();
    println!("{} → {}", input.display(), outcome.output.display());
    println!(
        "  frames     {} received, {} processed, {} undecodable{}",
        r.frames,
        r.processed,
        r.bad_frames,
        if outcome.frames_missing > 0 {
            format!(
                ", {} processed by the original have no image here",
                outcome.frames_missing
            )
        } else {
            String::new()
        }
    );
    println!(
        "  ending     {} after {:.1} s",
        r.ending.describe(),
        r.duration_s
    );
    println!("  commands   {}", actions.join(", "));
    if !outcome.resolved.overrides.is_empty() {
        println!("  overrides  {}", outcome.resolved.overrides.join(", "));
    }
    for model in &outcome.models {
        println!(
            "  model      {} {} ({})",
            model.role,
            model.file,
            &model.sha256[..model.sha256.len().min(12)]
        );
    }
    println!(
        "  file       {} messages, {}",
        outcome.messages,
        bytes(outcome.file_bytes as f64)
    );
}

fn warn_about(input: &Path, outcome: &ReplayOutcome) {
    for note in &outcome.resolved.assumed {
        eprintln!("cbl: {}: assumed {note}", input.display());
    }
    if outcome.distance_missing > 0 {
        eprintln!(
            "cbl: {}: {} decisions needed a distance the original never computed (it ran the distance model only when centred); they are HOVER. Fly with always_run_distance = true to record d on every frame.",
            input.display(),
            outcome.distance_missing
        );
    }
    if let Some(problem) = outcome.source_problems.first() {
        eprintln!(
            "cbl: warning: {}: damaged ({problem}{}); replayed as far as it goes",
            input.display(),
            if outcome.source_problems.len() > 1 {
                format!(", and {} more problems", outcome.source_problems.len() - 1)
            } else {
                String::new()
            }
        );
    }
}

/// Runs `job` on every input, `jobs` at a time, and prints one result per input in input
/// order. Returns the exit outcome.
fn run_all(
    inputs: &[PathBuf],
    jobs: u32,
    json_out: bool,
    what: &str,
    job: &(dyn Fn(&Path, &indicatif::ProgressBar) -> Result<ReplayOutcome> + Sync),
) -> Result<Outcome> {
    let total: u64 = inputs.iter().map(|p| frame_count(p)).sum();
    let bar = progress_bar(total, what);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs as usize)
        .build()
        .context("cannot start the worker threads")?;
    let results: Vec<Result<ReplayOutcome>> =
        pool.install(|| inputs.par_iter().map(|input| job(input, &bar)).collect());
    bar.finish_and_clear();
    let mut outcome = Outcome::Clean;
    let mut json_rows = Vec::new();
    for (input, result) in inputs.iter().zip(results) {
        match result {
            Ok(done) => {
                warn_about(input, &done);
                if done.data_lost() {
                    outcome = outcome.max(Outcome::DataLost);
                }
                if json_out {
                    json_rows.push(outcome_json(input, &done));
                } else {
                    print_outcome(input, &done);
                }
            }
            Err(e) => {
                eprintln!("cbl: {}", crate::output::one_line(&e));
                outcome = Outcome::Failed;
            }
        }
    }
    if json_out {
        print_json(&json_rows)?;
    }
    Ok(outcome)
}

/// The source flights, with `-o` / `--out-dir` checked against them (the directory made).
fn sources_and_outputs(
    flights: &[PathBuf],
    output: Option<&PathBuf>,
    out_dir: Option<&PathBuf>,
) -> Result<Vec<PathBuf>> {
    let inputs = expand_sources(flights)?;
    if output.is_some() && inputs.len() > 1 {
        bail!(
            "-o names one output; with {} inputs use --out-dir",
            inputs.len()
        );
    }
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    Ok(inputs)
}

/// A progress callback that advances `bar` by the frames a flight has received.
fn advance(bar: &indicatif::ProgressBar) -> impl FnMut(&flightloop::Progress) + '_ {
    let mut seen = 0;
    move |p: &flightloop::Progress| {
        if p.frames > seen {
            bar.inc(p.frames - seen);
            seen = p.frames;
        }
    }
}

/// Runs `cbl replay`.
pub fn run(args: Args) -> Result<Outcome> {
    let inputs = sources_and_outputs(&args.flights, args.output.as_ref(), args.out_dir.as_ref())?;
    let overrides = args.overrides.overrides()?;
    let runtime = if args.reuse_estimates {
        None
    } else {
        Some(Runtime::get()?)
    };
    let options = ReplayOptions {
        overrides,
        selection: if args.schedule {
            FrameSelection::Schedule
        } else if args.every_frame {
            FrameSelection::EveryFrame
        } else {
            FrameSelection::Recorded
        },
        reuse_estimates: args.reuse_estimates,
        include_frames: !args.no_frames,
        recorder: toolkit(),
    };
    let suffix = if args.reuse_estimates {
        "controller"
    } else {
        "replay"
    };
    run_all(&inputs, args.jobs, args.json, "replay", &|input, bar| {
        let output = output_for(input, args.output.as_ref(), args.out_dir.as_ref(), suffix);
        let done = replay::replay(input, &output, &options, runtime, &mut advance(bar))
            .with_context(|| format!("{}: replay failed", input.display()))?;
        if args.rerun {
            let rrd = crate::rerun_cmd::write_overlay(&done.output, input)?;
            bar.println(format!("cbl: wrote {}", rrd.display()));
        }
        Ok(done)
    })
}

/// Arguments of `cbl refly`.
#[derive(clap::Args)]
#[command(after_help = "\
Flies a simulated flight again, closed loop: the same corridor, start pose, wind and \
disturbance sequence (from its cbl.sim record), with the pilot given here (the original's \
when nothing is overridden). With the original's models and configuration every message comes \
out bit for bit as recorded; the file differs only by its cbl.replay record.

Exit codes: 0 success, 1 error, 2 bad usage.")]
pub struct ReflyArgs {
    /// Simulated flight logs, or directories of them.
    #[arg(required = true, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    #[command(flatten)]
    overrides: OverrideArgs,
    /// Output file (one input only). Default: NAME.refly.mcap beside the input, or in --out-dir.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Directory for the outputs of several inputs.
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// Flights re-flown at once.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    jobs: u32,
    /// Leave the camera frames out (telemetry, truth and events only; the pilot still sees
    /// the frames it would see).
    #[arg(long)]
    no_images: bool,
    /// Print the results as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl refly`.
pub fn run_refly(args: ReflyArgs) -> Result<Outcome> {
    let inputs = sources_and_outputs(&args.flights, args.output.as_ref(), args.out_dir.as_ref())?;
    let options = ReflyOptions {
        overrides: args.overrides.overrides()?,
        recorder: toolkit(),
        no_images: args.no_images,
    };
    let runtime = Runtime::get()?;
    run_all(&inputs, args.jobs, args.json, "refly", &|input, bar| {
        let output = output_for(input, args.output.as_ref(), args.out_dir.as_ref(), "refly");
        replay::refly(input, &output, &options, runtime, &mut advance(bar))
            .with_context(|| format!("{}: re-fly failed", input.display()))
    })
}
