//! End-to-end tests of the `cbl` binary: one test binary, a module per theme.

mod analyze;
mod bad_input;
mod batch;
mod eval;
mod fly;
mod hostile;
mod info;
mod mine;
mod predict;
mod recover;
mod replay;
mod report;
mod rerun;
mod ros2;
mod samples;
mod security;
mod sim;
mod untrusted;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The committed sample flight.
pub fn sample_flight() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/synthetic.mcap")
}

/// Runs `cbl` with `args`.
pub fn cbl<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    Command::new(env!("CARGO_BIN_EXE_cbl"))
        .args(args)
        .env_remove("RUST_BACKTRACE")
        .output()
        .expect("the cbl binary runs")
}

/// A pilot test fixture (tiny ONNX models and images), as a path string.
pub fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("pilot/tests/fixtures")
        .join(name)
        .to_str()
        .expect("fixture paths are UTF-8")
        .to_string()
}

/// stderr as text.
pub fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// stdout as text.
pub fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// A copy of the first `len` bytes of `source` in `dir`.
pub fn cut_copy(source: &Path, len: usize, dir: &Path) -> PathBuf {
    let bytes = std::fs::read(source).unwrap();
    let path = dir.join(format!("cut-{len}.mcap"));
    std::fs::write(&path, &bytes[..len]).unwrap();
    path
}
