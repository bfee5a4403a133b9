//! `cbl`: record, replay and analyse UAV corridor flights flown by a CBL navigator.
//!
//! The binary is thin. Each command is one file in `src/commands/`, owning its clap `Args`
//! (whose doc comment is the command's one-line help) and a `run(Args) -> Result<Outcome>`;
//! the plumbing they share is `src/shared/`. A command module never imports another. A new
//! command is a new file and one line in the list below.

// Without default features the analysis commands are left out and some of the plumbing they
// share with the rest goes unused.
#![cfg_attr(not(all(feature = "analysis", feature = "rerun")), allow(dead_code))]

mod shared;

#[cfg(not(all(feature = "analysis", feature = "rerun")))]
use std::ffi::OsString;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use shared::Outcome;
use shared::outcome::{ERROR_EXIT, EXIT_CODES_HELP};
use shared::piloting::VERSION;
use shared::terminal::errln;

/// Declares the commands: `Variant => module` makes `src/commands/module.rs` the subcommand
/// `variant` (lower case), with `module::Args` and `module::run`; `[feature]` before it builds
/// the command only with that cargo feature (without it, `cbl variant` says so).
macro_rules! commands {
    ($($([$feature:literal])? $variant:ident => $module:ident,)*) => {
        /// One module per command (see the crate documentation).
        mod commands {
            $($(#[cfg(feature = $feature)])? pub mod $module;)*
        }

        #[derive(Subcommand)]
        enum Command {
            $($(#[cfg(feature = $feature)])? $variant(commands::$module::Args),)*
            /// A command this build leaves out (built without default features).
            #[cfg(not(all(feature = "analysis", feature = "rerun")))]
            #[command(external_subcommand)]
            Missing(Vec<OsString>),
        }

        /// Every command's name with the feature it needs (`None`: always built).
        #[cfg_attr(all(feature = "analysis", feature = "rerun"), allow(dead_code))]
        const COMMAND_FEATURES: &[(&str, Option<&str>)] = &[
            $((stringify!($module), commands!(@feature $($feature)?)),)*
        ];

        impl Command {
            fn run(self) -> anyhow::Result<Outcome> {
                match self {
                    $($(#[cfg(feature = $feature)])? Command::$variant(args) => commands::$module::run(args),)*
                    #[cfg(not(all(feature = "analysis", feature = "rerun")))]
                    Command::Missing(words) => missing_command(&words),
                }
            }
        }
    };
    (@feature $feature:literal) => { Some($feature) };
    (@feature) => { None };
}

commands! {
    Info => info,
    Cat => cat,
    Recover => recover,
    Annotate => annotate,
    Sim => sim,
    Predict => predict,
    Fly => fly,
    ["analysis"] Eval => eval,
    Replay => replay,
    Refly => refly,
    Security => security,
    ["analysis"] Sweep => sweep,
    ["analysis"] Analyze => analyze,
    ["rerun"] Rerun => rerun,
    ["analysis"] Table => table,
    ["analysis"] Compare => compare,
    ["analysis"] Fleet => fleet,
    ["analysis"] Report => report,
    ["analysis"] Batch => batch,
    ["analysis"] Ab => ab,
    ["analysis"] Mine => mine,
}

/// `cbl NAME` for a command this build leaves out: which feature it needs, or that there is
/// no such command.
#[cfg(not(all(feature = "analysis", feature = "rerun")))]
fn missing_command(words: &[OsString]) -> anyhow::Result<Outcome> {
    let name = words
        .first()
        .map(|w| w.to_string_lossy())
        .unwrap_or_default();
    match COMMAND_FEATURES
        .iter()
        .find(|(command, _)| *command == name)
    {
        Some((_, Some(feature))) => anyhow::bail!(
            "{name}: this cbl is built without the `{feature}` feature (cargo build --release \
             --no-default-features); `cargo build --release` builds every command"
        ),
        _ => {
            use clap::CommandFactory;
            Cli::command()
                .error(
                    clap::error::ErrorKind::InvalidSubcommand,
                    format!(
                        "unrecognized subcommand '{}'",
                        shared::terminal::escape(&name)
                    ),
                )
                .exit()
        }
    }
}

/// What `cbl --help` says under the commands of a build without default features.
#[cfg(all(feature = "analysis", feature = "rerun"))]
const BUILD_NOTE: &str = "";
#[cfg(not(all(feature = "analysis", feature = "rerun")))]
const BUILD_NOTE: &str = "This build leaves commands out (built without its default features: \
                          `cbl NAME` says which feature NAME needs); `cargo build --release` \
                          builds every command.\n\n";

#[derive(Parser)]
#[command(
    name = "cbl",
    version = VERSION,
    about = "Record, replay and analyse UAV corridor flights flown by a deep-learning CBL navigator",
    after_help = format!("{BUILD_NOTE}{EXIT_CODES_HELP}")
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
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
        errln!("cbl: internal error{place}: {message} (this is a bug; please report it)");
    }));
}

fn main() -> ExitCode {
    install_process_behaviour();
    match Cli::parse().command.run() {
        Ok(outcome) => ExitCode::from(outcome.exit_code()),
        Err(error) => {
            errln!("cbl: {}", shared::output::one_line(&error));
            ExitCode::from(ERROR_EXIT)
        }
    }
}
