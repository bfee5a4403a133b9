//! `cbl analyze`, `cbl table`, `cbl compare`, `cbl fleet`: flight analysis for people and for
//! machines.

use std::path::{Path, PathBuf};

use analysis::{Comparison, Condition, Flight, FlightMetrics, Thresholds};
use anyhow::{Context, Result, bail};
use serde_json::json;

use crate::Outcome;
use crate::output::{print_json, table};
use crate::replay_cmd::expand_flights;

const DEFINITIONS_HELP: &str = "\
Definitions (also in the JSON output, under \"definitions\"):
  flight time     takeoff to the last event (or the last message of a cut-short file)
  time near CBL   time-weighted on the log's clock: each estimate holds from its frame's
                  capture until the next processed frame's capture (the last until the end);
                  centred |θ − 90°| ≤ δθ, aligned d evaluated and |d − 0.5| ≤ δd, both;
                  from the truth: |y| ≤ y_tol_m, |yaw| ≤ yaw_tol_deg
  episode         a maximal run of consecutive decisions with the same action, from its first
                  decision to the next different one; corrections are the ROLL_* and YAW_* ones
  reversal        a correction followed by the opposite one (left ↔ right) within
                  reversal_gap_s of other actions
  latency         per stage from the stage stamps: transmission (capture → received), queue
                  (received → started), decode, preprocess, angle, distance, control, send;
                  end to end = capture → command sent; linear-interpolated quantiles
  accuracy        estimates against the same frame's truth, as cbl eval computes them (MSE,
                  MAE, MRE, RMSE, median, p95, shares within ±2°/±5° and ±0.05/±0.1); wrong
                  side = estimate and truth on opposite sides of centre, truth beyond δ
  failure windows land timer, crash (ERROR); off-centre, oscillation burst, latency spike,
                  θ out of bounds, wrong-side estimates, frames lost (WARN)
Thresholds default to the flight's own controller configuration (δθ, δd, θ bounds) and to
y_tol_m 0.15, yaw_tol_deg 5, off_centre_share 0.5, off_centre_s 1, reversal_gap_s 1,
burst_reversals 3, burst_window_s 3, spike_margin_ms 100; --set KEY=VALUE changes one.

Exit codes: 0 success, 1 error, 2 bad usage, 3 analysed but the file was damaged (analysed as
far as it goes).";

/// Threshold overrides shared by the analysis commands.
#[derive(clap::Args, Clone, Default)]
pub struct ThresholdArgs {
    /// Change one threshold of the definitions (see below). Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

impl ThresholdArgs {
    /// Applies the `--set` values to `t`.
    fn apply(&self, t: &mut Thresholds) -> Result<()> {
        for set in &self.sets {
            let Some((k, v)) = set.split_once('=') else {
                bail!("--set {set:?}: expected KEY=VALUE");
            };
            t.set(k.trim(), v)?;
        }
        Ok(())
    }

    fn for_flight(&self, flight: &Flight) -> Result<Thresholds> {
        let mut t = Thresholds::for_flight(flight);
        self.apply(&mut t)?;
        Ok(t)
    }

    /// Checks the `--set` values before anything is read.
    fn check(&self) -> Result<()> {
        self.apply(&mut Thresholds::default())
    }
}

/// Reads and analyses one flight; an empty flight or one without estimates is an error.
pub fn analyse(path: &Path, thresholds: &ThresholdArgs) -> Result<(Flight, FlightMetrics)> {
    let flight = analysis::read_flight(path)?;
    if flight.frames.is_empty() && flight.events.is_empty() {
        bail!("{}: the flight has no messages to analyse", path.display());
    }
    if flight.frames.iter().all(|f| f.estimate.is_none()) {
        bail!(
            "{}: the flight has no estimates (/cbl/estimate): nothing was decided to analyse",
            path.display()
        );
    }
    let t = thresholds.for_flight(&flight)?;
    let metrics = analysis::analyze(&flight, &t)
        .with_context(|| format!("{}: analysis failed", path.display()))?;
    Ok((flight, metrics))
}

fn pct(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

fn warn_damage(m: &FlightMetrics) -> bool {
    if let Some(first) = m.damage.first() {
        eprintln!(
            "cbl: warning: {}: damaged ({first}{}); analysed as far as it goes",
            m.file,
            if m.damage.len() > 1 {
                format!(", and {} more problems", m.damage.len() - 1)
            } else {
                String::new()
            }
        );
    }
    for a in &m.anomalies {
        eprintln!("cbl: warning: {}: {a}", m.file);
    }
    !m.damage.is_empty()
}

/// Columns of [`action_rows`].
pub const ACTION_HEADER: [&str; 7] = [
    "action",
    "episodes",
    "per min",
    "mean s",
    "longest s",
    "time s",
    "share",
];

/// One row per action: episodes, per minute, mean and longest episode, time, share of the flight.
pub fn action_rows(m: &FlightMetrics) -> Vec<Vec<String>> {
    m.corrections
        .by_action
        .iter()
        .map(|(name, e)| {
            vec![
                name.clone(),
                e.count.to_string(),
                format!("{:.1}", e.per_min),
                format!("{:.2}", e.mean_s),
                format!("{:.2}", e.longest_s),
                format!("{:.1}", e.total_s),
                pct(e.share),
            ]
        })
        .collect()
}

/// Columns of [`latency_rows`].
pub const LATENCY_HEADER: [&str; 8] =
    ["stage", "n", "mean ms", "p50", "p95", "p99", "max", "paper"];

/// One row per stage with a latency: n, mean, p50, p95, p99, max (ms) and the paper's figure.
pub fn latency_rows(m: &FlightMetrics) -> Vec<Vec<String>> {
    analysis::STAGES
        .iter()
        .filter_map(|stage| {
            let name = stage.trim_end_matches("_ms");
            let q = m.latency.get(name)?;
            let paper = match name {
                "transmission" => "210",
                "end_to_end" => "290",
                _ => "",
            };
            Some(vec![
                name.to_string(),
                q.n.to_string(),
                format!("{:.1}", q.mean_ms),
                format!("{:.1}", q.p50_ms),
                format!("{:.1}", q.p95_ms),
                format!("{:.1}", q.p99_ms),
                format!("{:.1}", q.max_ms),
                paper.to_string(),
            ])
        })
        .collect()
}

/// The human report of one flight.
pub fn print_report(m: &FlightMetrics) {
    let o = &m.outcome;
    println!(
        "{}  ({}, {:.1} s, ending {}{})",
        m.file,
        m.flight_id,
        m.duration_s,
        if o.ending.is_empty() { "-" } else { &o.ending },
        o.distance_m
            .map(|d| format!(", {d:.1} m flown"))
            .unwrap_or_default()
    );
    if let Some(c) = &o.crash {
        println!("  CRASH       {c}");
    }
    for l in &o.lands {
        println!("  LAND        {l}");
    }
    let f = &m.frames;
    println!(
        "  frames      {} received, {} processed, {} skipped (pilot busy), {} dropped, {} undecodable; {:.1} decisions/s",
        f.received, f.processed, f.skipped, f.dropped, f.undecodable, f.decision_rate_hz
    );
    let near = |label: &str, n: &analysis::Near| {
        println!(
            "  near CBL    {label:<10} centred {} ({:.1} s), aligned {} ({:.1} s), both {} ({:.1} s)",
            pct(n.centred_share),
            n.centred_s,
            pct(n.aligned_share),
            n.aligned_s,
            pct(n.both_share),
            n.both_s
        )
    };
    near("estimates", &m.near_cbl);
    if let Some(n) = &m.near_cbl_truth {
        near("truth", n);
    }
    let c = &m.corrections;
    println!(
        "  corrections {} episodes, {:.1}/min; reversals: roll {:.1}/min, yaw {:.1}/min",
        c.count, c.per_min, c.roll_reversals_per_min, c.yaw_reversals_per_min
    );
    let mut actions = table(&ACTION_HEADER);
    for row in action_rows(m) {
        actions.add_row(row);
    }
    println!("{actions}");
    let mut lat = table(&LATENCY_HEADER);
    for row in latency_rows(m) {
        lat.add_row(row);
    }
    println!("{lat}");
    println!("  (paper: 0.21 s transmission + 0.08 s inference for both networks)");
    if let Some(a) = &m.accuracy_theta {
        println!(
            "  accuracy θ  n {}  MSE {} deg²  MAE {}°  MRE {}  p95 {}°  within ±2° {}  ±5° {}  wrong side {}",
            a.n,
            figure(a.mse, 2),
            figure(a.mae, 2),
            figure(a.mre, 4),
            figure(a.p95_ae, 2),
            pct(a.within.first().map(|w| w.1).unwrap_or(0.0)),
            pct(a.within.get(1).map(|w| w.1).unwrap_or(0.0)),
            pct(a.wrong_side_share)
        );
    }
    if let Some(a) = &m.accuracy_d {
        println!(
            "  accuracy d  n {}  MSE {}  MAE {}  MRE {}  p95 {}  within ±0.05 {}  ±0.1 {}  wrong side {}",
            a.n,
            figure(a.mse, 5),
            figure(a.mae, 4),
            figure(a.mre, 4),
            figure(a.p95_ae, 4),
            pct(a.within.first().map(|w| w.1).unwrap_or(0.0)),
            pct(a.within.get(1).map(|w| w.1).unwrap_or(0.0)),
            pct(a.wrong_side_share)
        );
    }
    if m.failures.is_empty() {
        println!("  failures    none");
    } else {
        println!("  failures    {}", m.failures.len());
        for w in &m.failures {
            println!(
                "    {:>5}  {:7.2}–{:7.2} s  {}",
                format!("{:?}", w.severity).to_uppercase(),
                w.start_s,
                w.end_s,
                w.reason
            );
        }
    }
}

fn metrics_json(m: &FlightMetrics) -> serde_json::Value {
    let mut v = serde_json::to_value(m).unwrap_or_default();
    v["scalars"] = serde_json::to_value(m.scalars()).unwrap_or_default();
    v
}

fn definitions_json() -> serde_json::Value {
    analysis::DEFINITIONS
        .iter()
        .map(|(k, v)| (k.to_string(), json!(v)))
        .collect::<serde_json::Map<_, _>>()
        .into()
}

/// Arguments of `cbl analyze`.
#[derive(clap::Args)]
#[command(after_help = DEFINITIONS_HELP)]
pub struct Args {
    /// Flight logs, or directories of them.
    #[arg(required = true, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    #[command(flatten)]
    thresholds: ThresholdArgs,
    /// Write PNG plots into DIR: θ and d with the δ bands, the truth and the commands; stage
    /// latencies; the lateral offset against the walls (truth).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Print the metrics as JSON (with the definitions).
    #[arg(long)]
    json: bool,
}

/// Runs `cbl analyze`.
pub fn run(args: Args) -> Result<Outcome> {
    args.thresholds.check()?;
    let inputs = expand_flights(&args.flights)?;
    let results: Vec<Result<FlightMetrics>> =
        crate::parallel::map(&inputs, crate::parallel::default_jobs(), |p| {
            let (flight, m) = analyse(p, &args.thresholds)?;
            if let Some(dir) = &args.plot {
                for png in analysis::plot::plot_flight(&flight, &m, dir)? {
                    eprintln!("cbl: wrote {}", png.display());
                }
            }
            Ok(m)
        });
    let mut outcome = Outcome::Clean;
    let mut rows = Vec::new();
    let mut summary = table(&[
        "flight",
        "ending",
        "s",
        "m",
        "near CBL",
        "near CBL (truth)",
        "corrections/min",
        "roll rev/min",
        "e2e p50 ms",
        "θ MAE °",
        "failures",
    ]);
    let mut analysed = 0;
    for result in results {
        match result {
            Ok(m) => {
                if warn_damage(&m) {
                    outcome = outcome.max(Outcome::DataLost);
                }
                if args.json {
                    rows.push(metrics_json(&m));
                } else {
                    print_report(&m);
                    println!();
                }
                let f2 =
                    |v: Option<f64>| v.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
                summary.add_row(vec![
                    std::path::Path::new(&m.file)
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                    m.outcome.ending.clone(),
                    format!("{:.1}", m.duration_s),
                    f2(m.outcome.distance_m),
                    pct(m.near_cbl.both_share),
                    m.near_cbl_truth
                        .as_ref()
                        .map(|n| pct(n.both_share))
                        .unwrap_or_else(|| "-".into()),
                    format!("{:.1}", m.corrections.per_min),
                    format!("{:.1}", m.corrections.roll_reversals_per_min),
                    f2(m.latency.get("end_to_end").map(|q| q.p50_ms)),
                    f2(m.accuracy_theta.as_ref().map(|a| a.mae)),
                    m.failures.len().to_string(),
                ]);
                analysed += 1;
            }
            Err(e) => {
                eprintln!("cbl: {}", crate::output::one_line(&e));
                outcome = Outcome::Failed;
            }
        }
    }
    if args.json {
        print_json(&json!({"flights": rows, "definitions": definitions_json()}))?;
    } else if analysed > 1 {
        println!("{analysed} flights side by side");
        println!("{summary}");
    }
    Ok(outcome)
}

/// Arguments of `cbl table`.
#[derive(clap::Args)]
#[command(
    after_help = "One row per frame: capture time, processed or not, θ and d, the action \
and its setpoints, every stage stamp and stage duration, and the truth (x, y, yaw, θ*, d*) \
when the flight has it (columns absent otherwise). Parquet for .parquet, CSV otherwise; \
`cbl table --columns` lists the columns and their units.

Exit codes: 0 success, 1 error, 2 bad usage, 3 written but the flight was damaged."
)]
pub struct TableArgs {
    /// The flight log.
    #[arg(required_unless_present = "columns")]
    flight: Option<PathBuf>,
    /// Output: frames.parquet or frames.csv.
    #[arg(short, long, required_unless_present = "columns")]
    output: Option<PathBuf>,
    /// List the columns and what they mean.
    #[arg(long)]
    columns: bool,
    /// Also read the images (their sizes; simulated flights are otherwise read without them).
    #[arg(long)]
    images: bool,
}

/// Runs `cbl table`.
pub fn run_table(args: TableArgs) -> Result<Outcome> {
    if args.columns {
        let mut t = table(&["column", "meaning"]);
        for (c, m) in analysis::COLUMNS {
            t.add_row(vec![c.to_string(), m.to_string()]);
        }
        println!("{t}");
        return Ok(Outcome::Clean);
    }
    let (Some(path), Some(output)) = (args.flight, args.output) else {
        bail!("cbl table needs FLIGHT and -o OUTPUT");
    };
    let flight = if args.images {
        analysis::read_flight_with_images(&path)?
    } else {
        analysis::read_flight(&path)?
    };
    if flight.frames.is_empty() {
        bail!("{}: the flight has no frames", path.display());
    }
    let mut df = analysis::export_table(&flight)?;
    analysis::write_table(&mut df, &output)?;
    println!(
        "{}: {} frames × {} columns",
        output.display(),
        df.height(),
        df.width()
    );
    if let Some(first) = flight.damage.first() {
        eprintln!(
            "cbl: warning: {}: damaged ({first}); written as far as it goes",
            path.display()
        );
        return Ok(Outcome::DataLost);
    }
    Ok(Outcome::Clean)
}

/// Arguments of `cbl compare`.
#[derive(clap::Args)]
#[command(
    after_help = "Compares run B with run A frame by frame (on frame_seq): every metric \
side by side with its delta (B − A), the estimate differences, the share of decisions that \
agree, and every divergence segment (consecutive frames decided differently) with its times.

--fail-if \"METRIC OP VALUE\" (repeatable) tests run B's value, or B − A with a delta. prefix: \
e.g. \"time_near_cbl_share < 0.8\", \"delta.corrections_per_min > 5\", \"command_agreement < \
0.9\", \"crashed == 1\". Metric names are the keys of `--json` \"metrics\".

Exit codes: 0 success, 1 error, 2 bad usage, 3 compared but a file was damaged, 4 a --fail-if \
condition held."
)]
pub struct CompareArgs {
    /// Run A (e.g. the original).
    a: PathBuf,
    /// Run B (e.g. the replay or the candidate).
    b: PathBuf,
    #[command(flatten)]
    thresholds: ThresholdArgs,
    /// Exit 4 when this condition holds (repeatable).
    #[arg(long = "fail-if", value_name = "CONDITION")]
    fail_if: Vec<String>,
    /// Write the two runs overlaid (θ, d, command bands) as a PNG into DIR.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Print the comparison as JSON.
    #[arg(long)]
    json: bool,
}

fn print_comparison(c: &Comparison) {
    println!("A  {}\nB  {}", c.a, c.b);
    if !c.same_flight {
        println!("(the two runs are not of the same flight: frame alignment may mean little)");
    }
    // The figures a reviewer reads first; `--json` has every one.
    const SHOWN: [&str; 17] = [
        "success",
        "crashed",
        "landed",
        "duration_s",
        "distance_m",
        "time_near_cbl_share",
        "truth_time_near_cbl_share",
        "corrections_per_min",
        "roll_reversals_per_min",
        "yaw_reversals_per_min",
        "frames_processed",
        "decision_rate_hz",
        "latency_end_to_end_p50_ms",
        "latency_end_to_end_p95_ms",
        "theta_mae_deg",
        "theta_wrong_side_share",
        "failure_windows",
    ];
    let mut t = table(&["metric", "A", "B", "B − A"]);
    let f = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into());
    for k in SHOWN {
        if let Some(s) = c.metrics.get(k) {
            t.add_row(vec![k.to_string(), f(s.a), f(s.b), f(s.delta)]);
        }
    }
    println!("{t}");
    println!("  ({} metrics in all with --json)", c.metrics.len());
    println!(
        "  estimates   {} frames in both; |Δθ| mean {} max {} deg; |Δd| mean {} max {}",
        c.frames_both,
        f(c.theta_diff_mae_deg),
        f(c.theta_diff_max_deg),
        f(c.d_diff_mae),
        f(c.d_diff_max)
    );
    println!(
        "  commands    {} decided in both, {} agree",
        c.decisions_both,
        c.command_agreement.map(pct).unwrap_or_else(|| "-".into())
    );
    match &c.first_divergence {
        None => println!("  divergence  none"),
        Some(d) => {
            println!(
                "  divergence  first at frame {} ({:.2} s: A {} vs B {}); {} segments",
                d.first_frame,
                d.start_s,
                d.actions.0,
                d.actions.1,
                c.divergences.len()
            );
            for d in c.divergences.iter().take(20) {
                println!(
                    "    frames {:>6}–{:<6} {:7.2}–{:7.2} s  A {} / B {}",
                    d.first_frame, d.last_frame, d.start_s, d.end_s, d.actions.0, d.actions.1
                );
            }
            if c.divergences.len() > 20 {
                println!("    … and {} more (see --json)", c.divergences.len() - 20);
            }
        }
    }
}

/// Runs `cbl compare`.
pub fn run_compare(args: CompareArgs) -> Result<Outcome> {
    args.thresholds.check()?;
    let conditions: Vec<Condition> = args
        .fail_if
        .iter()
        .map(|c| Condition::parse(c))
        .collect::<analysis::Result<_>>()?;
    let (fa, ma) = analyse(&args.a, &args.thresholds)?;
    let (fb, mb) = analyse(&args.b, &args.thresholds)?;
    let damaged = warn_damage(&ma) | warn_damage(&mb);
    let c = analysis::compare(&fa, &ma, &fb, &mb);
    if let Some(dir) = &args.plot {
        let png = analysis::plot::plot_comparison(&fa, &ma, &fb, &mb, dir)?;
        eprintln!("cbl: wrote {}", png.display());
    }
    let mut failed = Vec::new();
    for cond in &conditions {
        if cond.holds(&c)? {
            failed.push(cond.text.clone());
        }
    }
    if args.json {
        let mut v = serde_json::to_value(&c)?;
        v["failed_conditions"] = json!(failed);
        print_json(&v)?;
    } else {
        print_comparison(&c);
    }
    if !failed.is_empty() {
        for f in &failed {
            eprintln!("cbl: condition held: {f}");
        }
        return Ok(Outcome::ConditionFailed);
    }
    Ok(if damaged {
        Outcome::DataLost
    } else {
        Outcome::Clean
    })
}

/// Arguments of `cbl fleet`.
#[derive(clap::Args)]
#[command(
    after_help = "Analyses every flight (directories: their *.mcap files) and prints one \
row per group of model versions (file and sha256) and controller configuration (a short hash \
of its TOML): flights, success rate (reached the end of the corridor without crash or \
commanded land), crashes, lands, and mean ± std of the main figures. -o writes one row per \
flight (.csv or .parquet), --groups the aggregates. Files that are not flight logs are \
reported and skipped.

Exit codes: 0 success, 1 error (no flight could be read), 2 bad usage, 3 some files were \
skipped or damaged."
)]
pub struct FleetArgs {
    /// Flight logs, or directories of them.
    #[arg(required = true, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    #[command(flatten)]
    thresholds: ThresholdArgs,
    /// One row per flight: flights.csv or flights.parquet.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// The aggregates: groups.csv or groups.parquet.
    #[arg(long)]
    groups: Option<PathBuf>,
    /// Print the aggregates as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl fleet`.
pub fn run_fleet(args: FleetArgs) -> Result<Outcome> {
    args.thresholds.check()?;
    let mut inputs = Vec::new();
    for p in &args.flights {
        if p.is_dir() {
            let mut all: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("{}: cannot list", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "mcap"))
                .collect();
            all.sort();
            inputs.extend(all);
        } else {
            inputs.push(p.clone());
        }
    }
    let bar = indicatif::ProgressBar::new(inputs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} fleet {bar:30} {pos}/{len} flights  eta {eta}",
        )
        .expect("static template"),
    );
    let results: Vec<Result<(FlightMetrics, String, String)>> =
        crate::parallel::map(&inputs, crate::parallel::default_jobs(), |p| {
            let r = analyse(p, &args.thresholds).map(|(f, m)| {
                let toml = f
                    .metadata
                    .pilot
                    .as_ref()
                    .map(|p| p.controller_toml.clone())
                    .unwrap_or_default();
                (m, toml, conditions(&f.metadata))
            });
            bar.inc(1);
            r
        });
    bar.finish_and_clear();
    // One flight that cannot be analysed is that flight's error, said once.
    let results = match <[_; 1]>::try_from(results) {
        Ok([Err(e)]) => return Err(e),
        Ok(one) => Vec::from(one),
        Err(many) => many,
    };
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    let mut outcome = Outcome::Clean;
    for (path, r) in inputs.iter().zip(results) {
        match r {
            Ok((m, toml, condition)) => {
                if warn_damage(&m) {
                    outcome = Outcome::DataLost;
                }
                rows.push((m, toml));
                labels.push(condition);
            }
            Err(e) => {
                let line = crate::output::one_line(&e);
                let name = path.display().to_string();
                if line.contains(&name) {
                    eprintln!("cbl: skipped: {line}");
                } else {
                    eprintln!("cbl: skipped {name}: {line}");
                }
                outcome = Outcome::DataLost;
            }
        }
    }
    if rows.is_empty() {
        bail!("no flight could be analysed among {} files", inputs.len());
    }
    let mut flights =
        analysis::fleet::flights_table_with(&rows, &[("conditions".to_string(), labels)])?;
    let mut groups = analysis::fleet::group_table(&flights)?;
    if let Some(out) = &args.output {
        analysis::write_table(&mut flights, out)?;
    }
    if let Some(out) = &args.groups {
        analysis::write_table(&mut groups, out)?;
    }
    let records = analysis::fleet::records(&groups);
    if args.json {
        print_json(&json!({"flights": rows.len(), "groups": records}))?;
    } else {
        println!("{} flights", rows.len());
        print_groups(&records, &known_configs());
    }
    Ok(outcome)
}

/// What a simulated flight flew in: the wind and the vehicle model (`-` for other sources).
fn conditions(metadata: &flightlog::metadata::FlightMetadata) -> String {
    let Some(sim) = &metadata.sim else {
        return "-".into();
    };
    // `model` of the [vehicle] table, read by line: the record's corridor seed is a u64 that a
    // generic TOML table (i64 integers) refuses.
    let model = sim
        .config_toml
        .lines()
        .skip_while(|l| l.trim() != "[vehicle]")
        .skip(1)
        .take_while(|l| !l.trim_start().starts_with('['))
        .find_map(|l| {
            let (key, value) = l.split_once('=')?;
            (key.trim() == "model").then(|| value.trim().trim_matches('"').to_string())
        })
        // The key came with the tilt model; before it, every flight used the velocity model.
        .unwrap_or_else(|| "velocity".into());
    format!("wind {} m/s, {model}", sim.wind_mps)
}

/// Names for the controller configurations people know: the defaults (the paper's) and every
/// file in samples/configs/, by the short hash `cbl fleet` groups on.
fn known_configs() -> std::collections::BTreeMap<String, String> {
    let mut names = std::collections::BTreeMap::new();
    if let Some(dir) = crate::fly::samples_dir().map(|d| d.join("configs"))
        && let Ok(entries) = std::fs::read_dir(&dir)
    {
        let mut files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        files.sort();
        for file in files {
            let config = std::fs::read_to_string(&file)
                .ok()
                .and_then(|text| pilot::ControllerConfig::from_toml(&text).ok());
            if let (Some(config), Some(name)) = (config, file.file_name()) {
                names
                    .entry(analysis::fleet::config_hash(&config.to_toml()))
                    .or_insert_with(|| name.to_string_lossy().into_owned());
            }
        }
    }
    names
        .entry(analysis::fleet::config_hash(
            &pilot::ControllerConfig::default().to_toml(),
        ))
        .or_insert_with(|| "defaults".into());
    names
}

fn print_groups(
    groups: &[std::collections::BTreeMap<String, analysis::fleet::Cell>],
    known_configs: &std::collections::BTreeMap<String, String>,
) {
    use analysis::fleet::Cell;
    let get = |row: &std::collections::BTreeMap<String, Cell>, name: &str, digits: usize| match row
        .get(name)
    {
        Some(Cell::Number(v)) => format!("{v:.digits$}"),
        Some(Cell::Text(t)) => t.clone(),
        _ => "-".into(),
    };
    // "angle=angle_v2.onnx@e774cb71 distance=…" → "angle_v2 distance_v2 (e774cb71 d7e31bb8)"
    let short_models = |models: String| {
        let (names, shas): (Vec<&str>, Vec<&str>) = models
            .split_whitespace()
            .filter_map(|m| m.split_once('=').map(|(_, v)| v))
            .filter_map(|v| v.split_once('@'))
            .map(|(file, sha)| (file.trim_end_matches(".onnx"), sha))
            .unzip();
        if names.is_empty() {
            models
        } else {
            format!("{} ({})", names.join(" "), shas.join(" "))
        }
    };
    let mut t = table(&[
        "models",
        "controller",
        "conditions",
        "flights",
        "reached end",
        "crashed",
        "landed",
        "timed out",
        "near CBL (truth)",
        "corrections/min",
        "roll rev/min",
        "speed m/s",
    ]);
    for row in groups {
        let pm = |base: &str, digits: usize| {
            format!(
                "{} ± {}",
                get(row, &format!("{base}_mean"), digits),
                get(row, &format!("{base}_std"), digits)
            )
        };
        let share = |base: &str| match (
            row.get(&format!("{base}_mean")),
            row.get(&format!("{base}_std")),
        ) {
            (Some(Cell::Number(m)), Some(Cell::Number(s))) => {
                format!("{:.1} ± {:.1} %", m * 100.0, s * 100.0)
            }
            (Some(Cell::Number(m)), _) => format!("{:.1} %", m * 100.0),
            _ => "-".into(),
        };
        t.add_row(vec![
            short_models(get(row, "models", 0)),
            {
                let hash = get(row, "controller", 0);
                match known_configs.get(&hash) {
                    Some(name) => format!("{name} ({hash})"),
                    None => hash,
                }
            },
            get(row, "conditions", 0),
            get(row, "flights", 0),
            get(row, "reached_end", 0),
            get(row, "crashes", 0),
            get(row, "lands", 0),
            get(row, "timeouts", 0),
            share("truth_time_near_cbl_share"),
            pm("corrections_per_min", 1),
            pm("roll_reversals_per_min", 1),
            pm("speed_mps", 2),
        ]);
    }
    println!("{t}");
}

/// A figure for a table: `decimals` places, scientific notation when huge, `inf`/`NaN` as such
/// (estimates from a broken model can be anything).
pub(crate) fn figure(x: f64, decimals: usize) -> String {
    if !x.is_finite() || x == 0.0 || x.abs() < 1e6 {
        format!("{x:.decimals$}")
    } else {
        format!("{x:.3e}")
    }
}
