//! Text for people on a terminal. Strings read from files (metadata, topic and schema names,
//! event texts, model file names, file names found in a directory) are untrusted: an ESC or a
//! C1 control could colour the terminal, retitle its window, or on some terminals write the
//! clipboard or disguise a link; a bidirectional override reorders what is shown. Every line
//! `cbl` prints for people goes through [`escape`] (by [`outln!`], [`errln!`] and
//! [`TextOut`]), which shows such characters as visible escapes. `--json` output stays exact:
//! JSON escapes them (see [`super::output::print_json`]).

use std::borrow::Cow;
use std::fmt::Write as _;

/// Whether `c` must not reach a terminal as it is: a control character (C0, DEL or C1) or a
/// bidirectional embedding, override or isolate.
pub fn is_unsafe(c: char) -> bool {
    c.is_control() || matches!(c, '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}')
}

/// `text` safe for a terminal: newline, tab and carriage return as `\n`, `\t`, `\r`, every
/// other unsafe character ([`is_unsafe`]) as `\u{1b}`; everything else as it is. Borrows when
/// there is nothing to escape.
pub fn escape(text: &str) -> Cow<'_, str> {
    if !text.chars().any(is_unsafe) {
        return Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 16);
    for c in text.chars() {
        match c {
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            c if is_unsafe(c) => {
                let _ = write!(out, "\\u{{{:x}}}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    Cow::Owned(out)
}

/// Lines of output for people: each line escaped ([`escape`]), the line breaks kept. A
/// newline inside a value from a file still starts a new line here; values that must stay on
/// their line are escaped by the caller first.
pub fn lines(text: &str) -> Cow<'_, str> {
    if !text.chars().any(|c| c != '\n' && is_unsafe(c)) {
        return Cow::Borrowed(text);
    }
    Cow::Owned(text.split('\n').map(escape).collect::<Vec<_>>().join("\n"))
}

/// `println!` for people: the formatted text through [`lines`].
macro_rules! outln {
    () => { println!() };
    ($($arg:tt)*) => {
        println!("{}", $crate::shared::terminal::lines(&format!($($arg)*)))
    };
}

/// `eprintln!` for people: the formatted text through [`lines`].
macro_rules! errln {
    ($($arg:tt)*) => {
        eprintln!("{}", $crate::shared::terminal::lines(&format!($($arg)*)))
    };
}

pub(crate) use {errln, outln};

/// Buffered standard output for many lines (`cbl cat`), each through [`lines`].
pub struct TextOut {
    out: std::io::BufWriter<std::io::StdoutLock<'static>>,
}

impl TextOut {
    /// Locks standard output.
    pub fn stdout() -> Self {
        Self {
            out: std::io::BufWriter::new(std::io::stdout().lock()),
        }
    }

    /// Writes one line (escaped) and its newline.
    pub fn line(&mut self, text: &str) -> std::io::Result<()> {
        use std::io::Write;
        self.out.write_all(lines(text).as_bytes())?;
        self.out.write_all(b"\n")
    }

    /// Writes what is buffered.
    pub fn flush(&mut self) -> std::io::Result<()> {
        use std::io::Write;
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_make_terminal_controls_visible_and_keep_the_rest() {
        // OSC 0 (window title), SGR colour, OSC 52 (clipboard), an 8-bit CSI, RTL override.
        let hostile =
            "a\u{1b}]0;pwned\u{7}b\u{1b}[31mred\u{1b}]52;c;eA==\u{7}\u{9b}2J\u{202e}fdp.exe";
        let shown = escape(hostile);
        assert_eq!(
            shown,
            "a\\u{1b}]0;pwned\\u{7}b\\u{1b}[31mred\\u{1b}]52;c;eA==\\u{7}\\u{9b}2J\\u{202e}fdp.exe"
        );
        assert!(!shown.chars().any(is_unsafe));
        assert_eq!(escape("two\nlines\tand\r"), "two\\nlines\\tand\\r");
        assert!(matches!(escape("θ = 90°, ü, 日本"), Cow::Borrowed(_)));
        assert_eq!(escape("\u{7f}\u{85}"), "\\u{7f}\\u{85}");
    }

    #[test]
    fn lines_keep_line_breaks_and_escape_inside_them() {
        assert_eq!(lines("a\u{1b}[2J\nb\tc"), "a\\u{1b}[2J\nb\\tc");
        assert!(matches!(lines("plain\ntable\n"), Cow::Borrowed(_)));
    }
}
