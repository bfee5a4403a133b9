//! `cbl rerun`: the Rerun timeline of one or more runs of a flight.

use std::path::PathBuf;

use anyhow::{Result, bail};

use crate::shared::Outcome;
use crate::shared::analysed::ThresholdArgs;
use crate::shared::terminal::{errln, escape};

/// The Rerun timeline of a flight (and other runs of it): frames with the CBL, plots, failures.
#[derive(clap::Args)]
#[command(after_help = "\
Writes a Rerun recording of the flight: the camera frames as recorded (JPEG, not re-encoded) \
with the estimated CBL of every run drawn over them (the truth in white, the δθ guides in \
yellow), θ and d with their thresholds and the truth, the lateral offset against the walls, \
stage latencies, the command, and a text log of command changes, events (WARN / ERROR) and the \
failure windows from `cbl analyze` at their start. Several runs of one flight (original and \
replay, v1 and v2) are overlaid, each under its own name (the file stem). Timelines: frame, \
flight_time, capture. A blueprint lays the views out. Open it with `rerun OUT.rrd`.

Exit codes: 0 success, 1 error, 2 bad usage, 3 written but a flight was damaged (exported as \
far as it goes).")]
pub struct Args {
    /// The flight, then other runs of it to overlay.
    #[arg(required = true, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    /// Write to this .rrd file (default: FLIGHT.rrd beside the first flight).
    #[arg(long, value_name = "OUT.rrd", conflicts_with_all = ["connect", "stdout"])]
    save: Option<PathBuf>,
    /// Send to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.
    #[arg(long, value_name = "URL", conflicts_with = "stdout")]
    connect: Option<String>,
    /// Write the recording to standard output (`| rerun -`).
    #[arg(long)]
    stdout: bool,
    /// Keep only the failure windows (± --context).
    #[arg(long)]
    failures_only: bool,
    /// Context around each failure window with --failures-only, s.
    #[arg(long, default_value_t = 2.0, requires = "failures_only")]
    context: f64,
    #[command(flatten)]
    thresholds: ThresholdArgs,
}

/// Runs `cbl rerun`.
pub fn run(args: Args) -> Result<Outcome> {
    if !(args.context.is_finite() && args.context >= 0.0) {
        bail!("--context must be a non-negative number of seconds");
    }
    let mut loaded = Vec::new();
    let mut damaged = false;
    for path in &args.flights {
        let (flight, metrics) = args.thresholds.analyse(path)?;
        if let Some(first) = flight.damage.first() {
            errln!(
                "cbl: warning: {}: damaged ({first}); exported as far as it goes",
                path.display()
            );
            damaged = true;
        }
        loaded.push((timeline::run_label(path), flight, metrics));
    }
    let runs: Vec<timeline::Run<'_>> = loaded
        .iter()
        .map(|(label, flight, metrics)| timeline::Run {
            label: label.clone(),
            flight,
            metrics,
        })
        .collect();
    let target = if args.stdout {
        timeline::Target::Stdout
    } else if let Some(url) = &args.connect {
        timeline::Target::Connect(url.clone())
    } else {
        let path = args
            .save
            .clone()
            .unwrap_or_else(|| timeline::rrd_beside(&args.flights[0]));
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
            && !dir.is_dir()
        {
            bail!(
                "{}: cannot write: {} is not a directory",
                path.display(),
                dir.display()
            );
        }
        timeline::Target::Save(path)
    };
    let options = timeline::Options {
        failures_only: args.failures_only,
        context_s: args.context,
    };
    let summary = timeline::export(&runs, &target, &options)?;
    if let timeline::Target::Save(path) = &target {
        errln!(
            "cbl: wrote {} ({} frames, {} CBL overlays, {} log entries, {} failure windows); open it with: rerun {}",
            path.display(),
            summary.images,
            summary.overlays,
            summary.log_entries,
            summary.failures,
            path.display()
        );
    }
    if let Some(first) = summary.image_damage.first() {
        let more = summary.image_damage.len() - 1;
        let more = if more > 0 {
            format!(" and {more} more")
        } else {
            String::new()
        };
        errln!(
            "cbl: warning: camera frames left out: {}{more}",
            escape(first)
        );
        damaged = true;
    }
    Ok(Outcome::lost_if(damaged))
}
