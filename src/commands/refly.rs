//! `cbl refly`: fly simulated flights again closed loop, with a new pilot.

use std::path::PathBuf;

use anyhow::{Context, Result};
use replay::ReflyOptions;

use crate::shared::Outcome;
use crate::shared::live::ConnectArgs;
use crate::shared::piloting::{OverrideArgs, toolkit};
use crate::shared::replays::{advance, output_for, run_all, sources_and_outputs};

/// Fly simulated flights again closed loop (same corridor, seed, start), with a new pilot.
#[derive(clap::Args)]
#[command(after_help = "\
Flies a simulated flight again, closed loop: the same corridor, start pose, wind and \
disturbance sequence (from its cbl.sim record), with the pilot given here (the original's \
when nothing is overridden). With the original's models and configuration every message comes \
out bit for bit as recorded; the file differs only by its cbl.replay record.

Exit codes: 0 success, 1 error, 2 bad usage.")]
pub struct Args {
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
    #[command(flatten)]
    live_view: ConnectArgs,
}

/// Runs `cbl refly`.
pub fn run(args: Args) -> Result<Outcome> {
    let inputs = sources_and_outputs(&args.flights, args.output.as_ref(), args.out_dir.as_ref())?;
    let options = ReflyOptions {
        overrides: args.overrides.overrides()?,
        recorder: toolkit(),
        no_images: args.no_images,
        pipeline: replay::pipeline_pays((args.jobs as usize).min(inputs.len())),
        watch: replay::Watch::default(),
    };
    let live = args.live_view.live_run()?;
    run_all(&inputs, args.jobs, args.json, "refly", &|input, bar| {
        let output = output_for(input, args.output.as_ref(), args.out_dir.as_ref(), "refly");
        let live = live.for_run();
        let options = ReflyOptions {
            watch: live.watch(),
            ..options.clone()
        };
        let done = replay::refly(input, &output, &options, &mut advance(bar));
        live.finish();
        done.with_context(|| format!("{}: re-fly failed", input.display()))
    })
}
