//! `cbl`: record, replay and analyse UAV corridor flights flown by a CBL navigator.
//!
//! The binary is thin: each subcommand is a module that turns validated arguments into calls of
//! the workspace crates and prints their results. Exit codes (documented in `--help`):
//! 0 success, 1 error, 2 bad usage, 3 finished but data was lost or found damaged.

mod analyze_cmd;
mod cat;
mod eval;
mod fly;
mod info;
mod output;
mod parallel;
mod predict;
mod recover;
mod replay_cmd;
mod report_cmd;
mod rerun_cmd;
mod sim_cmd;
mod sweep_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// The toolkit version with the git revision it was built from.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (",
    env!("CBL_GIT_REVISION"),
    ")"
);

#[derive(Parser)]
#[command(
    name = "cbl",
    version = VERSION,
    about = "Record, replay and analyse UAV corridor flights flown by a deep-learning CBL navigator",
    after_help = "Exit codes: 0 success, 1 error, 2 bad usage, 3 finished but data was lost or found damaged, 4 a --fail-if condition held (compare)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Summarise flight logs: duration, topics, rates, frames, metadata, models, integrity.
    Info(info::Args),
    /// Print the messages of a flight log, one per line.
    Cat(cat::Args),
    /// Rewrite the readable part of a truncated or damaged flight log into a complete one.
    Recover(recover::Args),
    /// The corridor simulator: render a frame for a pose, export a labelled dataset.
    Sim(sim_cmd::Args),
    /// Run the pilot (models + Algorithm 1) on images: θ, d and the command for each.
    Predict(predict::Args),
    /// Fly and record: the simulator closed loop (default) or a bag / image folder open loop.
    Fly(fly::Args),
    /// Model accuracy on a dataset's test split: the paper's MSE/MAE/MRE and more.
    Eval(eval::Args),
    /// Re-run recorded flights through new models or thresholds, deterministically.
    Replay(replay_cmd::Args),
    /// Fly simulated flights again closed loop (same corridor, seed, start), with a new pilot.
    Refly(replay_cmd::ReflyArgs),
    /// Every combination of a settings grid over every flight, scored by analysis.
    Sweep(sweep_cmd::Args),
    /// Flight metrics: time near the CBL, corrections, latency, accuracy, failure windows.
    Analyze(analyze_cmd::Args),
    /// The Rerun timeline of a flight (and other runs of it): frames with the CBL, plots, failures.
    Rerun(rerun_cmd::Args),
    /// Export the frame table (one row per frame) as Parquet or CSV.
    Table(analyze_cmd::TableArgs),
    /// Compare two runs of a flight frame by frame; gate on conditions.
    Compare(analyze_cmd::CompareArgs),
    /// Many flights: one row each, aggregates by models and configuration.
    Fleet(analyze_cmd::FleetArgs),
    /// A self-contained HTML report of a flight, or of an A/B pair.
    Report(report_cmd::Args),
}

/// How a command that did not fail ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Outcome {
    /// Everything was read and written.
    Clean,
    /// It finished, but data was lost or found damaged (exit code 3).
    DataLost,
    /// It failed and has already said why on stderr (exit code 1).
    Failed,
    /// A `--fail-if` condition held (exit code 4).
    ConditionFailed,
}

/// Dies quietly on a closed pipe (`cbl cat f | head`), as command-line tools do, and turns a
/// panic (a bug) into one line on stderr instead of a backtrace.
fn install_process_behaviour() {
    // SAFETY: setting signal dispositions (SIGPIPE default, SIGXFSZ ignored) before any thread
    // starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        // Past a file size limit (`ulimit -f`) a write fails with EFBIG, reported like a full
        // disk, instead of the signal killing the process mid-record.
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    std::panic::set_hook(Box::new(|info| {
        let message = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        let place = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        eprintln!("cbl: internal error{place}: {message} (this is a bug; please report it)");
    }));
}

fn main() -> ExitCode {
    install_process_behaviour();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info(args) => info::run(args),
        Command::Cat(args) => cat::run(args),
        Command::Recover(args) => recover::run(args),
        Command::Sim(args) => sim_cmd::run(args),
        Command::Predict(args) => predict::run(args),
        Command::Fly(args) => fly::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Replay(args) => replay_cmd::run(args),
        Command::Refly(args) => replay_cmd::run_refly(args),
        Command::Sweep(args) => sweep_cmd::run(args),
        Command::Analyze(args) => analyze_cmd::run(args),
        Command::Table(args) => analyze_cmd::run_table(args),
        Command::Rerun(args) => rerun_cmd::run(args),
        Command::Compare(args) => analyze_cmd::run_compare(args),
        Command::Fleet(args) => analyze_cmd::run_fleet(args),
        Command::Report(args) => report_cmd::run(args),
    };
    match result {
        Ok(Outcome::Clean) => ExitCode::SUCCESS,
        Ok(Outcome::DataLost) => ExitCode::from(3),
        Ok(Outcome::Failed) => ExitCode::from(1),
        Ok(Outcome::ConditionFailed) => ExitCode::from(4),
        Err(error) => {
            eprintln!("cbl: {}", output::one_line(&error));
            ExitCode::from(1)
        }
    }
}
