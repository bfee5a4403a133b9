//! `cbl analyze`: flight metrics for people and for machines.

use std::path::PathBuf;

use analysis::FlightMetrics;
use analysis::tables::{ACTION_HEADER, LATENCY_HEADER, action_rows, latency_rows, percent as pct};
use anyhow::Result;
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::analysed::{ThresholdArgs, warn_damage};
use crate::shared::inputs::{Take, flight_files};
use crate::shared::output::{figure, one_line, print_json, table};
use crate::shared::parallel;
use crate::shared::terminal::{errln, escape, outln};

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
  smoothness      action changes/s (decisions whose action differs from the previous one);
                  command changes/s (action, or a setpoint by more than 0.01); roll
                  variation = Σ |Δroll| per second; saturated = share of time with the roll
                  or yaw setpoint at the configuration's limit
  swing           lateral offset y (truth, m) and θ − 90° (estimates, °): RMS and peak; the
                  period and amplitude of the spectrum's largest component (0.5–20 s,
                  resampled every 50 ms, Hann window); periodicity = its share of the variance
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
pub fn print_report(m: &FlightMetrics) {
    let o = &m.outcome;
    outln!(
        "{}  ({}, {:.1} s, ending {}{})",
        m.file,
        escape(&m.flight_id),
        m.duration_s,
        if o.ending.is_empty() {
            "-".into()
        } else {
            escape(&o.ending)
        },
        o.distance_m
            .map(|d| format!(", {d:.1} m flown"))
            .unwrap_or_default()
    );
    if let Some(c) = &o.crash {
        outln!("  CRASH       {}", escape(c));
    }
    for l in &o.lands {
        outln!("  LAND        {}", escape(l));
    }
    let f = &m.frames;
    outln!(
        "  frames      {} received, {} processed, {} skipped (pilot busy), {} dropped, {} undecodable; {:.1} decisions/s",
        f.received, f.processed, f.skipped, f.dropped, f.undecodable, f.decision_rate_hz
    );
    let near = |label: &str, n: &analysis::Near| {
        outln!(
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
    outln!(
        "  corrections {} episodes, {:.1}/min; reversals: roll {:.1}/min, yaw {:.1}/min",
        c.count, c.per_min, c.roll_reversals_per_min, c.yaw_reversals_per_min
    );
    let s = &m.smoothness;
    outln!(
        "  smoothness  action changes {:.2}/s, command changes {:.2}/s, roll variation {:.3}/s, saturated {}",
        s.action_changes_per_s,
        s.command_changes_per_s,
        s.roll_variation_per_s,
        pct(s.saturated_share)
    );
    let swing = |label: &str, w: &analysis::Swing, unit: &str, digits: usize| {
        outln!(
            "  swing       {label:<10} RMS {:.digits$}{unit}, peak {:.digits$}{unit}, {}",
            w.rms,
            w.peak,
            match w.period_s {
                Some(p) => format!(
                    "period {p:.1} s, amplitude {:.digits$}{unit} (periodicity {:.2})",
                    w.amplitude, w.periodicity
                ),
                None => "too short for a period".to_string(),
            }
        )
    };
    if let Some(w) = &s.lateral_m {
        swing("y (truth)", w, " m", 3);
    }
    if let Some(w) = &s.theta_deg {
        swing("θ − 90°", w, "°", 2);
    }
    let mut actions = table(&ACTION_HEADER);
    for row in action_rows(m) {
        actions.add_row(row);
    }
    outln!("{actions}");
    let mut lat = table(&LATENCY_HEADER);
    for row in latency_rows(m) {
        lat.add_row(row);
    }
    outln!("{lat}");
    outln!("  (paper: 0.21 s transmission + 0.08 s inference for both networks)");
    if let Some(a) = &m.accuracy_theta {
        outln!(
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
        outln!(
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
        outln!("  failures    none");
    } else {
        outln!("  failures    {}", m.failures.len());
        for w in &m.failures {
            outln!(
                "    {:>5}  {:7.2}–{:7.2} s  {}",
                format!("{:?}", w.severity).to_uppercase(),
                w.start_s,
                w.end_s,
                escape(&w.reason)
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

/// Flight metrics: time near the CBL, corrections, latency, accuracy, failure windows.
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
    args.thresholds.pairs()?;
    let inputs = flight_files(&args.flights, Take::AllFlights)?;
    let results: Vec<Result<FlightMetrics>> =
        parallel::map(&inputs, parallel::default_jobs(), |p| {
            let (flight, m) = args.thresholds.analyse(p)?;
            if let Some(dir) = &args.plot {
                for png in analysis::plot::plot_flight(&flight, &m, dir)? {
                    errln!("cbl: wrote {}", png.display());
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
                    outln!();
                }
                let f2 =
                    |v: Option<f64>| v.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
                summary.add_row(vec![
                    escape(
                        &std::path::Path::new(&m.file)
                            .file_name()
                            .map(|n| n.to_string_lossy().into_owned())
                            .unwrap_or_default(),
                    )
                    .into_owned(),
                    escape(&m.outcome.ending).into_owned(),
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
                errln!("cbl: {}", one_line(&e));
                outcome = Outcome::Failed;
            }
        }
    }
    if args.json {
        print_json(&json!({"flights": rows, "definitions": definitions_json()}))?;
    } else if analysed > 1 {
        outln!("{analysed} flights side by side");
        outln!("{summary}");
    }
    Ok(outcome)
}
