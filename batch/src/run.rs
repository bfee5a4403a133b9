//! Running a shard, and what is done, failed and pending.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use flightlog::metadata::RecorderInfo;
use pilot::ControllerConfig;
use replay::{FrameSelection, Overrides, ReflyOptions, ReplayOptions};

use crate::manifest::{FileRef, Manifest, PlannedFlight, PlannedVariant};
use crate::rows::{Row, read_rows, write_row};
use crate::variants::Mode;
use crate::{Error, Result};

/// `RUN/out/variant=NAME/FLIGHT.mcap`.
pub fn output_path(run: &Path, variant: &str, flight: &str) -> PathBuf {
    run.join("out")
        .join(format!("variant={variant}"))
        .join(format!("{flight}.mcap"))
}

/// `RUN/rows/variant=NAME/FLIGHT.parquet`.
pub fn row_path(run: &Path, variant: &str, flight: &str) -> PathBuf {
    run.join("rows")
        .join(format!("variant={variant}"))
        .join(format!("{flight}.parquet"))
}

/// What became of one flight × variant.
#[derive(Debug, Clone, PartialEq)]
pub enum ItemOutcome {
    /// Replayed and analysed now.
    Done,
    /// Its row was already there.
    Skipped,
    /// Bad input: a row with status `failed` and this reason.
    Failed(String),
}

/// A shard's work.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ShardReport {
    /// The shard (`None`: every item).
    pub shard: Option<u32>,
    /// Items it holds.
    pub items: usize,
    /// Done now.
    pub done: usize,
    /// Already done before.
    pub skipped: usize,
    /// Failed now: (flight name, variant, reason).
    pub failed: Vec<(String, String, String)>,
}

fn check_unchanged(file: &FileRef, what: &str) -> Result<()> {
    let now = flightlog::sha256_file(&file.path)
        .map_err(|e| Error::Infrastructure(format!("{what} {}: {e}", file.path.display())))?;
    if now != file.sha256 {
        return Err(Error::Infrastructure(format!(
            "{what} {} changed since the plan (sha256 {} → {now}): plan a new run",
            file.path.display(),
            file.sha256
        )));
    }
    Ok(())
}

/// The overrides of a variant, its files checked against the plan.
fn overrides(v: &PlannedVariant, engine: Option<pilot::EngineKind>) -> Result<Overrides> {
    for (file, what) in [
        (&v.angle_model, "angle model"),
        (&v.distance_model, "distance model"),
        (&v.config, "controller configuration"),
    ] {
        if let Some(file) = file {
            check_unchanged(file, what)?;
        }
    }
    let config = match &v.config {
        Some(file) => Some((
            file.path.clone(),
            ControllerConfig::from_file(&file.path).map_err(Error::Infrastructure)?,
        )),
        None => None,
    };
    let sets = v
        .set
        .iter()
        .filter_map(|s| s.split_once('='))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect();
    Ok(Overrides {
        angle_model: v.angle_model.as_ref().map(|f| f.path.clone()),
        distance_model: v.distance_model.as_ref().map(|f| f.path.clone()),
        model_dirs: v.model_dirs.clone(),
        config,
        sets,
        engine,
    })
}

/// Whether the flight's bytes are still the plan's (the reason when not).
fn check_flight(flight: &PlannedFlight) -> std::result::Result<(), String> {
    match flightlog::sha256_file(&flight.path) {
        Ok(now) if now == flight.sha256 => Ok(()),
        Ok(now) => Err(format!(
            "the flight changed since the plan (sha256 now {now})"
        )),
        Err(e) => Err(format!("cannot read the flight: {e}")),
    }
}

/// Whether a replay error is the flight's (bad input, a failed row) or the machine's.
fn is_bad_input(e: &replay::Error) -> bool {
    matches!(
        e,
        replay::Error::Input(_)
            | replay::Error::Settings(_)
            | replay::Error::Flight(_)
            | replay::Error::Log(_)
    )
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// Replays and analyses one item, its row written (ok or failed); Err only for the machine.
fn run_item(
    run: &Path,
    flight: &PlannedFlight,
    variant: &PlannedVariant,
    overrides: &Overrides,
    unchanged: &std::result::Result<(), String>,
    recorder: &RecorderInfo,
) -> Result<ItemOutcome> {
    let row_file = row_path(run, &variant.name, &flight.name);
    let mut row = Row::failed(
        flight.name.clone(),
        flight.flight_id.clone(),
        flight.sha256.clone(),
    );
    let fail = |mut row: Row, reason: String| -> Result<ItemOutcome> {
        row.reason = reason.clone();
        write_row(&row_file, &row)?;
        Ok(ItemOutcome::Failed(reason))
    };
    if let Err(why) = unchanged {
        return fail(row, why.clone());
    }
    let out = output_path(run, &variant.name, &flight.name);
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| Error::Infrastructure(format!("{}: cannot create: {e}", dir.display())))?;
    }
    let mut quiet = |_: &flightloop::Progress| {};
    let done = match variant.mode {
        Mode::Replay | Mode::Controller => {
            let options = ReplayOptions {
                overrides: overrides.clone(),
                selection: FrameSelection::Recorded,
                reuse_estimates: variant.mode == Mode::Controller,
                include_frames: false,
                recorder: recorder.clone(),
                // A shard replays one item at a time: a second core, when the scheduler gave
                // it one, decodes ahead.
                pipeline: replay::pipeline_pays(1),
                ..ReplayOptions::default()
            };
            replay::replay(&flight.path, &out, &options, &mut quiet)
        }
        Mode::Refly => {
            let options = ReflyOptions {
                overrides: overrides.clone(),
                recorder: recorder.clone(),
                no_images: true,
                pipeline: replay::pipeline_pays(1),
                ..ReflyOptions::default()
            };
            replay::refly(&flight.path, &out, &options, &mut quiet)
        }
    };
    if let Err(e) = done {
        return if is_bad_input(&e) {
            fail(row, e.to_string())
        } else {
            Err(Error::Infrastructure(format!(
                "{} × {}: {e}",
                flight.name, variant.name
            )))
        };
    }
    if let Err(reason) = analyse_into(&mut row, &out) {
        return fail(row, reason);
    }
    write_row(&row_file, &row)?;
    Ok(ItemOutcome::Done)
}

/// Analyses the flight at `path` into `row` (status `ok`, conditions, metrics); the reason
/// when it cannot be analysed.
fn analyse_into(row: &mut Row, path: &Path) -> std::result::Result<(), String> {
    let (analysed, metrics) =
        analysis::analyze_file(path, &[]).map_err(|e| format!("analysis: {e}"))?;
    row.status = "ok";
    row.conditions = analysis::fleet::conditions(&analysed.metadata);
    let inference = analysed
        .metadata
        .pilot
        .as_ref()
        .and_then(|p| p.inference.as_ref());
    row.platform = inference.map_or_else(|| "unrecorded".into(), |i| i.bits.clone());
    row.wind_mps = analysed
        .metadata
        .sim
        .as_ref()
        .and_then(|s| s.wind_mps.parse().ok());
    row.corridor_width_m = median(
        analysed
            .frames
            .iter()
            .filter_map(|f| f.truth.map(|t| t.corridor_width_m))
            .collect(),
    );
    row.metrics = metrics.scalars();
    Ok(())
}

/// The rows of two plain sets of flights for [`crate::ab()`] (variants `a` and `b`): each flight
/// analysed and keyed by its source flight — the `cbl.replay` record's source sha256 for a
/// replay or re-fly, else its own sha256 — so originals pair with their replays and replays
/// of one source with each other. Two flights of one set with the same source are refused.
pub fn rows_of_flights(a: &[PathBuf], b: &[PathBuf]) -> Result<polars::prelude::DataFrame> {
    let mut rows = Vec::new();
    let mut variants = Vec::new();
    for (side, files) in [("a", a), ("b", b)] {
        let mut keys = BTreeMap::new();
        for path in files {
            let meta = flightlog::FlightLog::open(path)
                .map(|log| log.metadata())
                .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
            let key = match &meta.replay {
                Some(r) if !r.source_sha256.is_empty() => r.source_sha256.clone(),
                _ => flightlog::sha256_file(path)
                    .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?,
            };
            if let Some(other) = keys.insert(key.clone(), path.clone()) {
                return Err(Error::Input(format!(
                    "{} and {} come from the same source flight (sha256 {key}): pair one \
                     of them",
                    other.display(),
                    path.display()
                )));
            }
            let mut row = Row::failed(key.clone(), meta.flight.id.clone(), key);
            if let Err(reason) = analyse_into(&mut row, path) {
                row.reason = reason;
            }
            rows.push(row);
            variants.push(side.to_string());
        }
    }
    crate::rows::rows_frame(&rows, Some(&variants))
}

/// Runs shard `shard` of the run in `run` (every item with `None`): each flight × variant not
/// done yet is replayed into `RUN/out/…` and its row written to `RUN/rows/…`; a flight that
/// is bad input gets a `failed` row and the shard goes on. `progress(done, of)` after each
/// item. An error is the machine's (a model changed since the plan, a disk): the shard stops
/// and a rerun continues where it stopped.
pub fn run_shard(
    run: &Path,
    shard: Option<u32>,
    recorder: &RecorderInfo,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ShardReport> {
    let manifest = Manifest::read(run)?;
    check_platform(&manifest)?;
    if let Some(s) = shard
        && s >= manifest.shards
    {
        return Err(Error::Input(format!(
            "shard {s}: the run has shards 0..{} (from the manifest)",
            manifest.shards
        )));
    }
    let items: Vec<(usize, usize)> = manifest
        .items()
        .filter(|(f, v)| shard.is_none_or(|s| manifest.shard_of(*f, *v) == s))
        .collect();
    let mut report = ShardReport {
        shard,
        items: items.len(),
        ..ShardReport::default()
    };
    let mut resolved: BTreeMap<usize, Overrides> = BTreeMap::new();
    // Each flight hashed once per process, whatever number of its variants the shard holds.
    let mut checked: BTreeMap<usize, std::result::Result<(), String>> = BTreeMap::new();
    for (n, (fi, vi)) in items.into_iter().enumerate() {
        let (Some(flight), Some(variant)) = (manifest.flights.get(fi), manifest.variants.get(vi))
        else {
            continue;
        };
        if row_path(run, &variant.name, &flight.name).exists() {
            report.skipped += 1;
            progress(n + 1, report.items);
            continue;
        }
        let overrides = match resolved.get(&vi) {
            Some(o) => o.clone(),
            None => {
                let o = overrides(variant, manifest.engine()?)?;
                resolved.insert(vi, o.clone());
                o
            }
        };
        let unchanged = checked.entry(fi).or_insert_with(|| check_flight(flight));
        match run_item(run, flight, variant, &overrides, unchanged, recorder)? {
            ItemOutcome::Done => report.done += 1,
            ItemOutcome::Skipped => report.skipped += 1,
            ItemOutcome::Failed(why) => {
                report
                    .failed
                    .push((flight.name.clone(), variant.name.clone(), why))
            }
        }
        progress(n + 1, report.items);
    }
    Ok(report)
}

/// Done, failed or pending.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// A row with status `ok`.
    Done,
    /// A row with status `failed`.
    Failed,
    /// No row yet.
    Pending,
}

/// Where a run stands.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StatusReport {
    /// Shard count.
    pub shards: u32,
    /// Per variant: (done, failed, pending).
    pub by_variant: BTreeMap<String, (usize, usize, usize)>,
    /// Per shard: (done, failed, pending).
    pub by_shard: BTreeMap<u32, (usize, usize, usize)>,
    /// Shards with pending items: the ones to resubmit.
    pub resubmit: Vec<u32>,
    /// Failed items: (flight, variant, reason).
    pub failed: Vec<(String, String, String)>,
    /// Per variant: the inference platforms (`inference.bits`) its done rows computed on, with
    /// how many rows each.
    pub platforms: BTreeMap<String, BTreeMap<String, usize>>,
    /// The platform the run requires, if any.
    pub require_platform: Option<String>,
}

impl StatusReport {
    /// Variants whose rows were computed on more than one platform: their shards' estimates
    /// differ in the last bits (and a decision may flip), so their rows depend on which node
    /// ran which shard.
    pub fn mixed_platforms(&self) -> Vec<(&str, Vec<&str>)> {
        self.platforms
            .iter()
            .filter(|(_, p)| p.len() > 1)
            .map(|(v, p)| (v.as_str(), p.keys().map(String::as_str).collect()))
            .collect()
    }
}

/// Refuses a shard on a node whose platform is not the one the run requires.
fn check_platform(manifest: &Manifest) -> Result<()> {
    let Some(required) = &manifest.require_platform else {
        return Ok(());
    };
    if manifest.variants.iter().all(|v| v.mode == Mode::Controller) {
        return Ok(());
    }
    let kind = manifest.engine()?.unwrap_or_default();
    let engine = pilot::Engine::open(kind).map_err(|e| Error::Infrastructure(e.to_string()))?;
    let here = engine.platform_with_host();
    if &here.bits != required {
        return Err(Error::Infrastructure(format!(
            "this node computes on {} ({}), and the run requires {required}: run the shard on \
             a node of that platform (a Kubernetes nodeSelector, a Slurm constraint)",
            here.bits, here.cpu
        )));
    }
    Ok(())
}

/// Where the run in `run` stands: every item of the manifest done, failed or pending, and the
/// shards to resubmit.
pub fn status(run: &Path) -> Result<StatusReport> {
    let manifest = Manifest::read(run)?;
    // (variant, flight) → (status, reason) of the rows written.
    let mut written: BTreeMap<(String, String), (String, String)> = BTreeMap::new();
    let mut platforms: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    if let Some(df) = read_rows(run)? {
        let text = |name: &str| crate::ab::strings(&df, name);
        let (variants, flights) = (text("variant")?, text("flight")?);
        let (statuses, reasons) = (text("status")?, text("reason")?);
        // Rows written before the platform was recorded have no such column.
        let on = text("platform").unwrap_or_else(|_| vec![String::new(); variants.len()]);
        for ((((v, f), s), r), p) in variants
            .into_iter()
            .zip(flights)
            .zip(statuses)
            .zip(reasons)
            .zip(on)
        {
            if s == "ok" && !p.is_empty() {
                *platforms
                    .entry(v.clone())
                    .or_default()
                    .entry(p)
                    .or_default() += 1;
            }
            written.insert((v, f), (s, r));
        }
    }
    let mut report = StatusReport {
        shards: manifest.shards,
        by_variant: BTreeMap::new(),
        by_shard: (0..manifest.shards).map(|s| (s, (0, 0, 0))).collect(),
        resubmit: Vec::new(),
        failed: Vec::new(),
        platforms,
        require_platform: manifest.require_platform.clone(),
    };
    for (fi, vi) in manifest.items() {
        let (Some(flight), Some(variant)) = (manifest.flights.get(fi), manifest.variants.get(vi))
        else {
            continue;
        };
        let status = match written.get(&(variant.name.clone(), flight.name.clone())) {
            Some((s, _)) if s == "ok" => Status::Done,
            Some((_, reason)) => {
                report
                    .failed
                    .push((flight.name.clone(), variant.name.clone(), reason.clone()));
                Status::Failed
            }
            None => Status::Pending,
        };
        let bump = |t: &mut (usize, usize, usize)| match status {
            Status::Done => t.0 += 1,
            Status::Failed => t.1 += 1,
            Status::Pending => t.2 += 1,
        };
        bump(report.by_variant.entry(variant.name.clone()).or_default());
        bump(
            report
                .by_shard
                .entry(manifest.shard_of(fi, vi))
                .or_default(),
        );
    }
    report.resubmit = report
        .by_shard
        .iter()
        .filter(|(_, t)| t.2 > 0)
        .map(|(s, _)| *s)
        .collect();
    Ok(report)
}
