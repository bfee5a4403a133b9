//! The variants of a run, from a TOML file a reviewer can read (`samples/variants.toml`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// How a variant runs each flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Open loop through the models (`cbl replay`).
    Replay,
    /// Algorithm 1 alone on the recorded estimates (`cbl replay --reuse-estimates`).
    Controller,
    /// Closed loop in the simulator (`cbl refly`).
    Refly,
}

impl Mode {
    /// Its name in the variants file.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Replay => "replay",
            Mode::Controller => "controller",
            Mode::Refly => "refly",
        }
    }
}

/// One `[[variant]]` as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantSpec {
    /// Its name: letters, digits, `-`, `_`, `.` (it names a directory).
    pub name: String,
    /// The angle (or combined) model; absent: the flight's own.
    pub angle_model: Option<PathBuf>,
    /// The distance model; absent: the flight's own.
    pub distance_model: Option<PathBuf>,
    /// A directory holding one `angle*.onnx` and one `distance*.onnx` (instead of the two keys).
    pub models: Option<PathBuf>,
    /// A controller configuration replacing the flight's.
    pub config: Option<PathBuf>,
    /// `key=value` settings, as `cbl replay --set`.
    #[serde(default)]
    pub set: Vec<String>,
    /// How it runs; `replay` when absent.
    #[serde(default = "replay_mode")]
    pub mode: Mode,
}

fn replay_mode() -> Mode {
    Mode::Replay
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct VariantsFile {
    variant: Vec<VariantSpec>,
}

/// Whether `name` can name a directory as it stands.
pub(crate) fn is_plain_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
}

/// Reads the variants of `path`: at least one, names plain and unique, `models` not given with
/// `angle_model`/`distance_model`, controller mode without models.
pub fn parse_variants(path: &Path) -> Result<Vec<VariantSpec>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::Input(format!("{}: cannot read: {e}", path.display())))?;
    let file: VariantsFile = toml::from_str(&text)
        .map_err(|e| Error::Input(format!("{}: {}", path.display(), e.message())))?;
    if file.variant.is_empty() {
        return Err(Error::Input(format!("{}: no [[variant]]", path.display())));
    }
    let mut seen = std::collections::BTreeSet::new();
    for v in &file.variant {
        let bad =
            |why: String| Error::Input(format!("{}: variant {:?}: {why}", path.display(), v.name));
        if !is_plain_name(&v.name) {
            return Err(bad(
                "a name is letters, digits, '-', '_' and '.' (it names a directory)".into(),
            ));
        }
        if !seen.insert(v.name.clone()) {
            return Err(bad("named twice".into()));
        }
        if v.models.is_some() && (v.angle_model.is_some() || v.distance_model.is_some()) {
            return Err(bad(
                "models = DIR or angle_model/distance_model, not both".into()
            ));
        }
        let has_models =
            v.models.is_some() || v.angle_model.is_some() || v.distance_model.is_some();
        if v.mode == Mode::Controller && has_models {
            return Err(bad(
                "mode = \"controller\" reuses the recorded estimates: it runs no model".into(),
            ));
        }
        for set in &v.set {
            let Some((key, value)) = set.split_once('=') else {
                return Err(bad(format!("set {set:?}: expected KEY=VALUE")));
            };
            replay::settings::check_set(key.trim(), value.trim())
                .map_err(|e| bad(format!("set {set:?}: {e}")))?;
        }
    }
    Ok(file.variant)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<VariantSpec>> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.toml");
        std::fs::write(&path, text).unwrap();
        parse_variants(&path)
    }

    #[test]
    fn variants_are_read_and_checked() {
        let v = parse(
            r#"
[[variant]]
name = "v1"

[[variant]]
name = "v2"
angle_model = "a.onnx"
distance_model = "d.onnx"
config = "tuned.toml"
set = ["delta_theta_deg=3"]
mode = "refly"
"#,
        )
        .unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(v[0].mode, Mode::Replay);
        assert_eq!(v[1].mode, Mode::Refly);
        assert_eq!(v[1].set, ["delta_theta_deg=3"]);
        for (text, why) in [
            ("[[variant]]\nname = \"../x\"", "a name is"),
            (
                "[[variant]]\nname = \"a\"\n[[variant]]\nname = \"a\"",
                "named twice",
            ),
            (
                "[[variant]]\nname = \"a\"\nmodels = \"m\"\nangle_model = \"x\"",
                "not both",
            ),
            (
                "[[variant]]\nname = \"a\"\nmode = \"controller\"\nangle_model = \"x\"",
                "runs no model",
            ),
            (
                "[[variant]]\nname = \"a\"\nset = [\"nope=1\"]",
                "set \"nope=1\"",
            ),
            (
                "[[variant]]\nname = \"a\"\nmode = \"fly\"",
                "unknown variant",
            ),
            ("[[variant]]\nname = \"a\"\ncolour = 1", "unknown field"),
            ("variant = []", "no [[variant]]"),
        ] {
            let err = parse(text).unwrap_err().to_string();
            assert!(err.contains(why), "{text:?}: {err}");
        }
    }
}
