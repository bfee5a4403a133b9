//! What the analysis commands share: the `--set` thresholds, reading and analysing a flight
//! with them, and the warning a damaged flight gets.

use std::path::Path;

use analysis::{Flight, FlightMetrics, Thresholds};
use anyhow::{Result, bail};

use super::terminal::errln;

/// Threshold overrides shared by the analysis commands.
#[derive(clap::Args, Clone, Default)]
pub struct ThresholdArgs {
    /// Change one threshold of the definitions (see below). Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

impl ThresholdArgs {
    /// The `--set` values as `(key, value)` pairs, each checked (an unknown key or a bad value
    /// is an error before anything is read).
    pub fn pairs(&self) -> Result<Vec<(String, String)>> {
        let mut pairs = Vec::new();
        for set in &self.sets {
            let Some((key, value)) = set.split_once('=') else {
                bail!("--set {set:?}: expected KEY=VALUE");
            };
            pairs.push((key.trim().to_string(), value.to_string()));
        }
        Thresholds::default().with_sets(&pairs)?;
        Ok(pairs)
    }

    /// Reads and analyses one flight with these thresholds ([`analysis::analyze_file`]).
    pub fn analyse(&self, path: &Path) -> Result<(Flight, FlightMetrics)> {
        Ok(analysis::analyze_file(path, &self.pairs()?)?)
    }
}

/// Warns on stderr about a flight's damage and anomalies; whether it was damaged.
pub fn warn_damage(m: &FlightMetrics) -> bool {
    if let Some(first) = m.damage.first() {
        errln!(
            "cbl: warning: {}: damaged ({first}{}); analysed as far as it goes",
            m.file,
            if m.damage.len() > 1 {
                format!(", and {} more problems", m.damage.len() - 1)
            } else {
                String::new()
            }
        );
    }
    for a in &m.anomalies {
        errln!("cbl: warning: {}: {a}", m.file);
    }
    !m.damage.is_empty()
}
