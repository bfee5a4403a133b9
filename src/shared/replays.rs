//! What `replay` and `refly` share: their inputs and output names, a progress bar over every
//! frame, and one result per flight printed in input order.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use rayon::prelude::*;
use replay::ReplayOutcome;
use serde_json::json;

use super::Outcome;
use super::inputs::{Take, flight_files};
use super::output::{bytes, one_line, print_json, progress};
use super::terminal::{errln, escape, outln};

/// The source flights, with `-o` / `--out-dir` checked against them (the directory made).
pub fn sources_and_outputs(
    flights: &[PathBuf],
    output: Option<&PathBuf>,
    out_dir: Option<&PathBuf>,
) -> Result<Vec<PathBuf>> {
    let inputs = flight_files(flights, Take::Sources)?;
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

/// The output of `input`: `explicit`, or `NAME.SUFFIX.mcap` beside the input or in `out_dir`.
pub fn output_for(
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

/// A progress callback that advances `bar` by the frames a flight has received.
pub fn advance(bar: &indicatif::ProgressBar) -> impl FnMut(&flightloop::Progress) + '_ {
    let mut seen = 0;
    move |p: &flightloop::Progress| {
        if p.frames > seen {
            bar.inc(p.frames - seen);
            seen = p.frames;
        }
    }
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
        "engine": outcome.resolved.engine.name(),
        "reproduction": outcome.reproduction.as_ref().map(reproduction_json),
    })
}

fn platform_json(p: &flightlog::metadata::InferenceInfo) -> serde_json::Value {
    json!({
        "engine": p.engine,
        "version": p.version,
        "kernels": p.kernels,
        "threads": p.threads,
        "cpu": p.cpu,
        "bits": p.bits,
    })
}

fn reproduction_json(r: &replay::Reproduction) -> serde_json::Value {
    json!({
        "verdict": r.verdict.name(),
        "same_platform": r.same_platform.is_ok(),
        "platform_note": r.same_platform.as_ref().err(),
        "recorded_platform": r.recorded_platform.as_ref().map(platform_json),
        "platform": r.platform.as_ref().map(platform_json),
        "estimates_compared": r.estimates_compared,
        "estimates_identical": r.estimates_identical,
        "max_theta_diff_rad": r.max_theta_diff_rad,
        "max_distance_diff": r.max_distance_diff,
        "theta_tolerance_rad": replay::THETA_TOLERANCE_RAD,
        "distance_tolerance": replay::DISTANCE_TOLERANCE,
        "commands_compared": r.commands_compared,
        "actions_identical": r.actions_identical,
        "first_divergence": r.first_divergence.as_ref().map(|d| json!({
            "frame_seq": d.frame_seq,
            "time_s": d.time_ns as f64 * 1e-9,
            "what": d.what,
        })),
    })
}

fn print_outcome(input: &Path, outcome: &ReplayOutcome) {
    let r = &outcome.report;
    let actions: Vec<String> = r.actions.iter().map(|(a, n)| format!("{a} {n}")).collect();
    outln!("{} → {}", input.display(), outcome.output.display());
    outln!(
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
    outln!(
        "  ending     {} after {:.1} s",
        escape(&r.ending.describe()),
        r.duration_s
    );
    outln!("  commands   {}", actions.join(", "));
    if !outcome.resolved.overrides.is_empty() {
        outln!("  overrides  {}", outcome.resolved.overrides.join(", "));
    }
    for model in &outcome.models {
        outln!(
            "  model      {} {} ({})",
            model.role,
            escape(&model.file),
            escape(model.sha256.get(..12).unwrap_or(&model.sha256))
        );
    }
    if let Some(r) = &outcome.reproduction {
        outln!("  reproduces {}", escape(&r.summary()));
        if let Err(why) = &r.same_platform {
            outln!("  platform   {}", escape(why));
        }
    }
    outln!(
        "  file       {} messages, {}",
        outcome.messages,
        bytes(outcome.file_bytes as f64)
    );
}

fn warn_about(input: &Path, outcome: &ReplayOutcome) {
    for note in &outcome.resolved.assumed {
        errln!("cbl: {}: assumed {note}", input.display());
    }
    if outcome.distance_missing > 0 {
        errln!(
            "cbl: {}: {} decisions needed a distance the original never computed (it ran the distance model only when centred); they are HOVER. Fly with always_run_distance = true to record d on every frame.",
            input.display(),
            outcome.distance_missing
        );
    }
    if let Some(problem) = outcome.source_problems.first() {
        errln!(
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

/// Runs `job` on every input, `jobs` at a time, under one progress bar over every frame, and
/// prints one result per input in input order (`--json`: one array). Returns the exit outcome.
pub fn run_all(
    inputs: &[PathBuf],
    jobs: u32,
    json_out: bool,
    what: &str,
    job: &(dyn Fn(&Path, &indicatif::ProgressBar) -> Result<ReplayOutcome> + Sync),
) -> Result<Outcome> {
    let total: u64 = inputs.iter().map(|p| frame_count(p)).sum();
    let bar = progress(total, what, "frames");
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
                errln!("cbl: {}", one_line(&e));
                outcome = Outcome::Failed;
            }
        }
    }
    if json_out {
        print_json(&json_rows)?;
    }
    Ok(outcome)
}
