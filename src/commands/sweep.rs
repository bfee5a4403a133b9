//! `cbl sweep`: every combination of a settings grid over every flight, scored by analysis.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use analysis::{FlightMetrics, Thresholds};
use anyhow::{Context, Result, bail};
use replay::{FrameSelection, RecordedFlight, ReplayOptions};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::inputs::{Take, flight_files};
use crate::shared::output::{one_line, print_json, progress, table};
use crate::shared::parallel;
use crate::shared::piloting::{OverrideArgs, toolkit};
use crate::shared::terminal::{errln, outln};

/// Every combination of a settings grid over every flight, scored by analysis.
#[derive(clap::Args)]
#[command(after_help = "\
Runs every combination of the --grid axes over every flight and scores each run with the \
analysis metrics (cbl analyze --help defines them). Without models the runs are \
controller-only (Algorithm 1 on the recorded θ and d: no models, no images); with \
--angle-model/--distance-model each run is a full replay through the pilot (the frames the \
original processed). Each run is exactly what `cbl replay` with those --set values writes.

A grid axis is KEY=START:STOP:STEP (inclusive) or KEY=A,B,C; KEY is any --set key of cbl \
replay (controller keys, compute.*_ms). The table shows each combination's mean over the \
flights, sorted by --sort; -o writes one row per (flight, combination). Every run is scored with the source flight's own thresholds (δθ, δd, θ bounds), so the swept values do not move the yardstick.

Exit codes: 0 success, 1 error, 2 bad usage, 3 some runs failed or a source was damaged.")]
pub struct Args {
    /// Flight logs, or directories of them.
    #[arg(required = true, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    /// A grid axis (repeatable): KEY=START:STOP:STEP or KEY=A,B,C.
    #[arg(long = "grid", value_name = "AXIS", required = true)]
    grid: Vec<String>,
    #[command(flatten)]
    overrides: OverrideArgs,
    /// The metric to sort by (a key of `cbl analyze --json` "scalars").
    #[arg(long, default_value = "time_near_cbl_share")]
    sort: String,
    /// Sort ascending (default: descending).
    #[arg(long)]
    ascending: bool,
    /// Rows shown in the table.
    #[arg(long, default_value_t = 20)]
    top: usize,
    /// One row per (flight, combination): sweep.csv or sweep.parquet.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Runs at once.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=64))]
    jobs: u32,
    /// Print the combinations' means as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl sweep`.
pub fn run(args: Args) -> Result<Outcome> {
    let axes: Vec<replay::sweep::Axis> = args
        .grid
        .iter()
        .map(|g| replay::sweep::parse_axis(g))
        .collect::<replay::Result<_>>()?;
    let combinations = replay::sweep::combinations(&axes);
    let inputs = flight_files(&args.flights, Take::AllFlights)?;
    let overrides = args.overrides.overrides()?;
    let with_models = overrides.angle_model.is_some() || overrides.distance_model.is_some();
    let flights: Vec<RecordedFlight> = inputs
        .iter()
        .map(|p| RecordedFlight::open(p).with_context(|| format!("{}: cannot sweep", p.display())))
        .collect::<Result<_>>()?;
    // A damaged source is swept as far as it goes, and said so (exit 3), as replay does.
    let damage_warnings: Vec<String> = flights
        .iter()
        .filter_map(|flight| {
            let problem = flight.problems.first()?;
            let more = flight.problems.len() - 1;
            Some(format!(
                "cbl: warning: {}: damaged ({problem}{}); swept as far as it goes",
                flight.path.display(),
                if more > 0 {
                    format!(", and {more} more problems")
                } else {
                    String::new()
                }
            ))
        })
        .collect();
    let source_damaged = !damage_warnings.is_empty();
    let scratch = tempfile::tempdir().context("cannot create a scratch directory")?;
    let runs: Vec<(usize, usize)> = (0..flights.len())
        .flat_map(|f| (0..combinations.len()).map(move |c| (f, c)))
        .collect();
    let bar = progress(runs.len() as u64, "sweep", "runs");
    let results: Vec<Result<(FlightMetrics, String)>> =
        parallel::map(&runs, args.jobs as usize, |&(f, c)| {
            let flight = &flights[f];
            let mut run_overrides = overrides.clone();
            run_overrides.sets.extend(combinations[c].iter().cloned());
            let options = ReplayOptions {
                overrides: run_overrides,
                selection: FrameSelection::Recorded,
                reuse_estimates: !with_models,
                include_frames: false,
                recorder: toolkit(),
                pipeline: replay::pipeline_pays((args.jobs as usize).min(runs.len())),
                ..ReplayOptions::default()
            };
            let out = scratch.path().join(format!("run-{f}-{c}.mcap"));
            let r = (|| -> Result<(FlightMetrics, String)> {
                replay::replay_flight(flight, &out, &options, &mut |_| {})?;
                let replayed = analysis::read_flight(&out)?;
                // Every run is scored with the source flight's thresholds, so the swept
                // values do not move the yardstick.
                let source_toml = flight
                    .metadata
                    .pilot
                    .as_ref()
                    .map(|p| p.controller_toml.as_str())
                    .unwrap_or_default();
                let mut metrics =
                    analysis::analyze(&replayed, &Thresholds::for_controller(source_toml))?;
                metrics.file = flight.path.display().to_string();
                let toml = replayed
                    .metadata
                    .pilot
                    .as_ref()
                    .map(|p| p.controller_toml.clone())
                    .unwrap_or_default();
                let _ = std::fs::remove_file(&out);
                Ok((metrics, toml))
            })()
            .with_context(|| format!("{}: run {:?}", flight.path.display(), combinations[c]));
            bar.inc(1);
            r
        });
    bar.finish_and_clear();

    let mut outcome = Outcome::lost_if(source_damaged);
    let mut failed = Vec::new();
    let mut rows = Vec::new();
    let mut labels: Vec<(String, Vec<String>)> =
        axes.iter().map(|a| (a.key.clone(), Vec::new())).collect();
    let mut by_combination: BTreeMap<usize, Vec<BTreeMap<String, f64>>> = BTreeMap::new();
    for (&(_, c), r) in runs.iter().zip(results) {
        match r {
            Ok((m, toml)) => {
                for ((_, values), (_, v)) in labels.iter_mut().zip(&combinations[c]) {
                    values.push(v.clone());
                }
                by_combination.entry(c).or_default().push(m.scalars());
                if !m.damage.is_empty() {
                    outcome = Outcome::DataLost;
                }
                rows.push((m, toml));
            }
            Err(e) => {
                failed.push(e);
                outcome = Outcome::DataLost;
            }
        }
    }
    // Every run failing for one reason (a flight with nothing to re-run) is said once.
    let causes: BTreeSet<String> = failed.iter().map(|e| e.root_cause().to_string()).collect();
    if rows.is_empty()
        && let [cause] = Vec::from_iter(causes).as_slice()
    {
        bail!("{cause} (all {} runs)", failed.len());
    }
    for warning in &damage_warnings {
        errln!("{warning}");
    }
    for e in &failed {
        errln!("cbl: {}", one_line(e));
    }
    if rows.is_empty() {
        bail!("no run succeeded");
    }
    if let Some(out) = &args.output {
        let mut df = analysis::fleet::flights_table_with(&rows, &labels)?;
        analysis::write_table(&mut df, out)?;
    }
    // Mean of every scalar per combination.
    let mut summary: Vec<(usize, BTreeMap<String, f64>)> = by_combination
        .iter()
        .map(|(c, runs)| {
            let mut mean: BTreeMap<String, f64> = BTreeMap::new();
            for r in runs {
                for (k, v) in r {
                    *mean.entry(k.clone()).or_default() += v / runs.len() as f64;
                }
            }
            (*c, mean)
        })
        .collect();
    if !summary.iter().any(|(_, m)| m.contains_key(&args.sort)) {
        let known: Vec<String> = summary
            .first()
            .map(|(_, m)| m.keys().cloned().collect())
            .unwrap_or_default();
        bail!(
            "--sort {:?}: no such metric (known: {})",
            args.sort,
            known.join(", ")
        );
    }
    let key = |m: &BTreeMap<String, f64>| m.get(&args.sort).copied().unwrap_or(f64::NAN);
    summary.sort_by(|a, b| {
        let o = key(&a.1).total_cmp(&key(&b.1));
        if args.ascending { o } else { o.reverse() }
    });
    let shown = [
        "time_near_cbl_share",
        "truth_time_near_cbl_share",
        "corrections_per_min",
        "roll_reversals_per_min",
        "yaw_reversals_per_min",
        "action_changes_per_s",
        "landed",
        "crashed",
    ];
    if args.json {
        let rows: Vec<serde_json::Value> = summary
            .iter()
            .map(|(c, m)| json!({"settings": combinations[*c].iter().map(|(k, v)| (k.clone(), v.clone())).collect::<BTreeMap<_, _>>(), "mean": m}))
            .collect();
        print_json(
            &json!({"flights": flights.len(), "combinations": combinations.len(), "sorted_by": args.sort, "runs": rows}),
        )?;
    } else {
        let mut header: Vec<String> = axes.iter().map(|a| a.key.clone()).collect();
        let mut metrics: Vec<&str> = vec![args.sort.as_str()];
        metrics.extend(shown.iter().copied().filter(|m| *m != args.sort));
        header.extend(metrics.iter().map(|m| m.to_string()));
        let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
        let mut t = table(&header_refs);
        for (c, m) in summary.iter().take(args.top) {
            let mut cells: Vec<String> = combinations[*c].iter().map(|(_, v)| v.clone()).collect();
            cells.extend(metrics.iter().map(|k| {
                m.get(*k)
                    .map(|v| format!("{v:.3}"))
                    .unwrap_or_else(|| "-".into())
            }));
            t.add_row(cells);
        }
        outln!(
            "{} combinations × {} flights ({}), mean over flights, by {} ({})",
            combinations.len(),
            flights.len(),
            if with_models {
                "full replays"
            } else {
                "controller-only"
            },
            args.sort,
            if args.ascending {
                "ascending"
            } else {
                "descending"
            }
        );
        outln!("{t}");
    }
    Ok(outcome)
}
