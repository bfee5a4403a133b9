//! The plumbing every command shares, in one place: no command module holds its own copy, and
//! no command module imports another (`scripts/check-layers.sh` checks both).
//!
//! * [`outcome`]: how a command ended, and its exit code;
//! * [`inputs`]: flight files named on the command line (directories expanded, one rule),
//!   `samples/`, file names made safe from untrusted strings;
//! * [`analysed`]: the `--set` thresholds of the analysis commands, damage warnings;
//! * [`piloting`]: models, controller configuration and `--set` overrides of the commands that
//!   run the pilot; the `cbl.recorder` record of this build;
//! * [`live`]: the live Rerun view (`--rerun-connect`, `--rerun-serve`) of the commands
//!   that fly or re-run a flight;
//! * [`replays`]: inputs, output names, progress and results of `replay` and `refly`;
//! * [`simulated`]: the simulated flight of `fly` and `sim serve` (corridor, wind, start);
//! * [`ros2`]: the ROS 2 domain and network of `fly --source ros2:…` and `sim serve`;
//! * [`output`]: one-line errors, tables, units, terminal-safe JSON, files written whole,
//!   progress bars;
//! * [`terminal`]: untrusted text escaped for a terminal (`outln!`, `errln!`);
//! * [`parallel`]: independent jobs on plain threads.

#[cfg(feature = "analysis")]
pub mod analysed;
pub mod inputs;
pub mod live;
pub mod outcome;
pub mod output;
pub mod parallel;
pub mod piloting;
pub mod replays;
pub mod ros2;
pub mod simulated;
pub mod terminal;

pub use outcome::Outcome;
