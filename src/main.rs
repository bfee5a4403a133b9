//! `cbl`: record, replay and analyse UAV corridor flights flown by a CBL navigator.
//!
//! The binary is thin. Each command is one file in `src/commands/`, owning its clap `Args`
//! (whose doc comment is the command's one-line help) and a `run(Args) -> Result<Outcome>`;
//! the plumbing they share is `src/shared/`. A command module never imports another. A new
//! command is a new file and one line in the list below.

mod shared;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use shared::Outcome;
use shared::outcome::{ERROR_EXIT, EXIT_CODES_HELP};
use shared::piloting::VERSION;
use shared::terminal::errln;

/// Declares the commands: `Variant => module` makes `src/commands/module.rs` the subcommand
/// `variant` (lower case), with `module::Args` and `module::run`.
macro_rules! commands {
    ($($variant:ident => $module:ident,)*) => {
        /// One module per command (see the crate documentation).
        mod commands {
            $(pub mod $module;)*
        }

        #[derive(Subcommand)]
        enum Command {
            $($variant(commands::$module::Args),)*
        }

        impl Command {
            fn run(self) -> anyhow::Result<Outcome> {
                match self {
                    $(Command::$variant(args) => commands::$module::run(args),)*
                }
            }
        }
    };
}

commands! {
    Info => info,
    Cat => cat,
    Recover => recover,
    Annotate => annotate,
    Sim => sim,
    Predict => predict,
    Fly => fly,
    Eval => eval,
    Replay => replay,
    Refly => refly,
    Sweep => sweep,
    Analyze => analyze,
    Rerun => rerun,
    Table => table,
    Compare => compare,
    Fleet => fleet,
    Report => report,
    Batch => batch,
    Ab => ab,
    Mine => mine,
}

#[derive(Parser)]
#[command(
    name = "cbl",
    version = VERSION,
    about = "Record, replay and analyse UAV corridor flights flown by a deep-learning CBL navigator",
    after_help = EXIT_CODES_HELP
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
