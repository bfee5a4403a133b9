//! How a command ended, and the exit code that says it (a contract: README, `cbl --help`).

/// How a command that did not fail ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Outcome {
    /// Everything was read and written (exit code 0).
    Clean,
    /// It finished, but data was lost or found damaged (exit code 3).
    DataLost,
    /// It failed and has already said why on stderr (exit code 1).
    Failed,
    /// A `--fail-if` condition held (exit code 4).
    ConditionFailed,
}

impl Outcome {
    /// The process exit code.
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Clean => 0,
            Outcome::Failed => 1,
            Outcome::DataLost => 3,
            Outcome::ConditionFailed => 4,
        }
    }

    /// `Clean`, or `DataLost` when `lost`.
    pub fn lost_if(lost: bool) -> Self {
        if lost {
            Outcome::DataLost
        } else {
            Outcome::Clean
        }
    }
}

/// The exit code of a command that failed with an error (said on stderr).
pub const ERROR_EXIT: u8 = 1;

/// The help text's line on exit codes.
pub const EXIT_CODES_HELP: &str = "Exit codes: 0 success, 1 error, 2 bad usage, 3 finished but data was lost or found damaged, 4 a --fail-if condition held (compare).";
