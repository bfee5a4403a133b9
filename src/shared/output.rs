//! Output helpers every command shares: one-line errors, tables, human units, JSON, files
//! written whole, progress bars.

use std::io::Write as _;

use comfy_table::{Table, presets::NOTHING};
use serde::Serialize;

use super::terminal::is_unsafe;

/// An error and its causes on one line, `outer: inner: innermost`.
pub fn one_line(error: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if !parts.iter().any(|p| p.contains(&text)) {
            parts.push(text);
        }
    }
    parts.join(": ").replace('\n', " ")
}

/// A borderless table with a header row.
pub fn table(header: &[&str]) -> Table {
    let mut table = Table::new();
    table
        .load_preset(NOTHING)
        .set_header(header.iter().copied());
    table
}

/// Bytes as `12.3 KiB`.
pub fn bytes(n: f64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = n;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    match UNITS.get(unit) {
        Some(name) if unit > 0 => format!("{value:.1} {name}"),
        _ => format!("{n:.0} B"),
    }
}

/// A figure for a table: `decimals` places, scientific notation when huge, `inf`/`NaN` as such
/// (estimates from a broken model can be anything).
pub fn figure(x: f64, decimals: usize) -> String {
    if !x.is_finite() || x == 0.0 || x.abs() < 1e6 {
        format!("{x:.decimals$}")
    } else {
        format!("{x:.3e}")
    }
}

/// A JSON formatter that also writes DEL, the C1 controls and the bidirectional overrides as
/// `\uXXXX` escapes (serde_json escapes only what JSON requires, the C0 controls): the same
/// JSON value, and bytes that cannot drive a terminal when printed.
struct TerminalSafe<F>(F);

impl<F: serde_json::ser::Formatter> serde_json::ser::Formatter for TerminalSafe<F> {
    fn write_string_fragment<W: ?Sized + std::io::Write>(
        &mut self,
        writer: &mut W,
        fragment: &str,
    ) -> std::io::Result<()> {
        let mut rest = fragment;
        while let Some((at, c)) = rest.char_indices().find(|&(_, c)| is_unsafe(c)) {
            let (plain, tail) = rest.split_at(at);
            writer.write_all(plain.as_bytes())?;
            // Every unsafe character that reaches a fragment is in the BMP.
            write!(writer, "\\u{:04x}", u32::from(c))?;
            rest = tail.get(c.len_utf8()..).unwrap_or_default();
        }
        writer.write_all(rest.as_bytes())
    }
    fn begin_array<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.begin_array(w)
    }
    fn end_array<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.end_array(w)
    }
    fn begin_array_value<W: ?Sized + std::io::Write>(
        &mut self,
        w: &mut W,
        first: bool,
    ) -> std::io::Result<()> {
        self.0.begin_array_value(w, first)
    }
    fn end_array_value<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.end_array_value(w)
    }
    fn begin_object<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.begin_object(w)
    }
    fn end_object<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.end_object(w)
    }
    fn begin_object_key<W: ?Sized + std::io::Write>(
        &mut self,
        w: &mut W,
        first: bool,
    ) -> std::io::Result<()> {
        self.0.begin_object_key(w, first)
    }
    fn begin_object_value<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.begin_object_value(w)
    }
    fn end_object_value<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.end_object_value(w)
    }
}

fn to_json<F: serde_json::ser::Formatter>(
    value: &impl Serialize,
    formatter: F,
) -> anyhow::Result<String> {
    let mut out = Vec::new();
    let mut serializer = serde_json::Serializer::with_formatter(&mut out, TerminalSafe(formatter));
    value.serialize(&mut serializer)?;
    // serde_json writes UTF-8 only.
    Ok(String::from_utf8(out)?)
}

/// A value as pretty JSON, terminal-safe ([`TerminalSafe`]).
pub fn json_pretty(value: &impl Serialize) -> anyhow::Result<String> {
    to_json(value, serde_json::ser::PrettyFormatter::new())
}

/// A value as JSON on one line (JSON Lines), terminal-safe.
pub fn json_line(value: &impl Serialize) -> anyhow::Result<String> {
    to_json(value, serde_json::ser::CompactFormatter)
}

/// Prints a value as pretty JSON on stdout.
pub fn print_json(value: &impl Serialize) -> anyhow::Result<()> {
    let text = json_pretty(value)?;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.write_all(b"\n")?;
    Ok(())
}

/// Writes `bytes` to `path` through `path.part` and a rename, so a failed run leaves no half
/// file under the final name.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    use anyhow::Context;
    let part = flightlog::PartFile::part_path_for(path);
    std::fs::write(&part, bytes).with_context(|| format!("{}: cannot write", part.display()))?;
    std::fs::rename(&part, path)
        .with_context(|| format!("{}: cannot rename into place", path.display()))?;
    Ok(())
}

/// A progress bar on stderr (hidden when stderr is not a terminal): `what`, the bar, done of
/// `total` `unit`, the rate and the time left.
pub fn progress(total: u64, what: &str, unit: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total);
    let template =
        format!("{{spinner}} {what} {{bar:30}} {{pos}}/{{len}} {unit}  {{per_sec}}  eta {{eta}}");
    if let Ok(style) = indicatif::ProgressStyle::with_template(&template) {
        bar.set_style(style);
    }
    bar
}

/// A spinner with a message on stderr, for work of unknown length (a live flight).
pub fn spinner() -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new_spinner();
    if let Ok(style) = indicatif::ProgressStyle::with_template("{spinner} {msg}") {
        bar.set_style(style);
    }
    bar
}

#[cfg(test)]
mod tests {
    #[test]
    fn json_is_exact_and_terminal_safe() {
        let value = serde_json::json!({
            "corridor": "a\u{1b}]0;t\u{7}\u{9b}2J\u{202e}\u{7f} θ",
            "n": [1, 2.5],
        });
        for text in [
            super::json_pretty(&value).unwrap(),
            super::json_line(&value).unwrap(),
        ] {
            assert!(
                !text.chars().any(|c| c != '\n' && super::is_unsafe(c)),
                "{text:?}"
            );
            assert!(
                text.contains(r"\u001b]0;t\u0007\u009b2J\u202e\u007f θ"),
                "{text}"
            );
            let back: serde_json::Value = serde_json::from_str(&text).unwrap();
            assert_eq!(back, value);
        }
        // Plain values come out as serde_json writes them.
        let plain = serde_json::json!({"a": [1, {"b": "c"}], "d": null});
        assert_eq!(
            super::json_pretty(&plain).unwrap(),
            serde_json::to_string_pretty(&plain).unwrap()
        );
        assert_eq!(
            super::json_line(&plain).unwrap(),
            serde_json::to_string(&plain).unwrap()
        );
    }

    #[test]
    fn units_and_figures() {
        assert_eq!(super::bytes(512.0), "512 B");
        assert_eq!(super::bytes(1536.0), "1.5 KiB");
        assert_eq!(super::figure(2.345, 2), "2.35");
        assert_eq!(super::figure(1.5e9, 2), "1.500e9");
        assert_eq!(super::figure(f64::NAN, 2), "NaN");
    }
}
