//! `cbl replay`: re-run recorded flights through new models or thresholds, deterministically.

use std::path::PathBuf;

use anyhow::{Context, Result};
use replay::{FrameSelection, ReplayOptions};

use crate::shared::Outcome;
use crate::shared::live::{ConnectArgs, check_timeline, write_timeline_overlay};
use crate::shared::piloting::{OverrideArgs, toolkit};
use crate::shared::replays::{advance, output_for, run_all, sources_and_outputs};
use crate::shared::terminal::lines;

/// Re-run recorded flights through new models or thresholds, deterministically.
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
    #[command(flatten)]
    live_view: ConnectArgs,
}

/// Runs `cbl replay`.
pub fn run(args: Args) -> Result<Outcome> {
    check_timeline(args.rerun)?;
    let inputs = sources_and_outputs(&args.flights, args.output.as_ref(), args.out_dir.as_ref())?;
    let overrides = args.overrides.overrides()?;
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
        pipeline: replay::pipeline_pays((args.jobs as usize).min(inputs.len())),
        watch: replay::Watch::default(),
    };
    let live = args.live_view.live_run()?;
    let suffix = if args.reuse_estimates {
        "controller"
    } else {
        "replay"
    };
    run_all(&inputs, args.jobs, args.json, "replay", &|input, bar| {
        let output = output_for(input, args.output.as_ref(), args.out_dir.as_ref(), suffix);
        let live = live.for_run();
        let options = replay::ReplayOptions {
            watch: live.watch(),
            ..options.clone()
        };
        let done = replay::replay(input, &output, &options, &mut advance(bar));
        live.finish();
        let done = done.with_context(|| format!("{}: replay failed", input.display()))?;
        if args.rerun {
            let rrd = write_timeline_overlay(&done.output, input)?;
            bar.println(lines(&format!("cbl: wrote {}", rrd.display())));
        }
        Ok(done)
    })
}
