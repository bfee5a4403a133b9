//! Choosing frames by an expression over the frame table (`cbl mine --where`).
//!
//! [`mining_table`] is the frame table plus columns that say how wrong each estimate was
//! ([`MINING_COLUMNS`]); [`FrameFilter`] parses an expression such as
//! `abs(theta_err_deg) > 3 or theta_wrong_side` into a polars expression and evaluates it on
//! that table. A comparison with a missing value (a frame without truth, a frame the pilot did
//! not process) is not true: such a frame is not chosen.
//!
//! The grammar is small on purpose and written here rather than taken from `polars-sql`: that
//! crate turns on some twenty-five further polars features (time zones, decimals, structs,
//! regular expressions, …), which the cold build would pay for one `WHERE` clause.
//!
//! ```text
//! expr    := and ( ("or" | "||") and )*
//! and     := not ( ("and" | "&&") not )*
//! not     := ("not" | "!") not | compare
//! compare := sum [ ("<" | "<=" | ">" | ">=" | "==" | "=" | "!=" | "<>") sum ]
//!          | sum "is" ["not"] "null"
//! sum     := product ( ("+" | "-") product )*
//! product := unary ( ("*" | "/") unary )*
//! unary   := "-" unary | atom
//! atom    := number | 'text' | "text" | true | false | column
//!          | ("abs" | "min" | "max") "(" expr ("," expr)* ")" | "(" expr ")"
//! ```
//!
//! `min(a, b)` and `max(a, b)` take the values present (one missing: the other).
//!
//! Keywords are case-insensitive; column names are the table's, as written.

use polars::prelude::*;

use crate::read::Flight;
use crate::table::frame_table;
use crate::windows::{FailureWindow, Severity};
use crate::{Error, Result, Thresholds};

/// The columns [`mining_table`] adds to the frame table, and what each means.
pub const MINING_COLUMNS: &[(&str, &str)] = &[
    (
        "theta_err_deg",
        "estimated minus true θ, degrees (null: no estimate or no truth)",
    ),
    (
        "d_err",
        "estimated minus true d (null: the distance model did not run, or no truth)",
    ),
    (
        "theta_wrong_side",
        "θ estimated on the other side of 90° than the truth, which is more than δθ from it",
    ),
    (
        "d_wrong_side",
        "d estimated on the other side of 0.5 than the truth, which is more than δd from it",
    ),
    (
        "failure",
        "the failure window the frame's time falls in (ERROR before WARN, then the earliest); null: none",
    ),
];

/// The frame table of `flight` with the [`MINING_COLUMNS`]; `thresholds` give δθ and δd,
/// `failures` the flight's failure windows.
pub fn mining_table(
    flight: &Flight,
    thresholds: &Thresholds,
    failures: &[FailureWindow],
) -> Result<DataFrame> {
    let mut df = frame_table(flight)?;
    let start = flight.start_ns as f64;
    let delta_theta = thresholds.delta_theta_deg;
    let mut theta_err = Vec::with_capacity(flight.frames.len());
    let mut d_err = Vec::with_capacity(flight.frames.len());
    let mut theta_wrong = Vec::with_capacity(flight.frames.len());
    let mut d_wrong = Vec::with_capacity(flight.frames.len());
    let mut failure = Vec::with_capacity(flight.frames.len());
    let wrong_side = |estimate: f64, truth: f64, centre: f64, band: f64| {
        (truth - centre).abs() > band && (estimate - centre) * (truth - centre) < 0.0
    };
    for frame in &flight.frames {
        let pair = frame.estimate.as_ref().zip(frame.truth.as_ref());
        let theta = pair
            .map(|(e, t)| (e.angle_rad.to_degrees(), t.angle_rad.to_degrees()))
            .filter(|(e, t)| e.is_finite() && t.is_finite());
        theta_err.push(theta.map(|(e, t)| e - t));
        theta_wrong.push(theta.map(|(e, t)| wrong_side(e, t, 90.0, delta_theta)));
        let d = pair
            .filter(|(e, _)| e.distance_evaluated)
            .map(|(e, t)| (e.distance, t.distance))
            .filter(|(e, t)| e.is_finite() && t.is_finite());
        d_err.push(d.map(|(e, t)| e - t));
        d_wrong.push(d.map(|(e, t)| wrong_side(e, t, 0.5, thresholds.delta_d)));
        let t_s = frame.capture_ns.map(|t| (t as f64 - start) * 1e-9);
        failure.push(t_s.and_then(|t| window_at(failures, t)));
    }
    let columns = [
        Column::new("theta_err_deg".into(), theta_err),
        Column::new("d_err".into(), d_err),
        Column::new("theta_wrong_side".into(), theta_wrong),
        Column::new("d_wrong_side".into(), d_wrong),
        Column::new("failure".into(), failure),
    ];
    df.hstack_mut(&columns)?;
    Ok(df)
}

/// The kind of the window `t_s` falls in: an ERROR window before a WARN one, then the earliest.
fn window_at(failures: &[FailureWindow], t_s: f64) -> Option<String> {
    failures
        .iter()
        .filter(|w| w.start_s <= t_s && t_s <= w.end_s)
        .min_by(|a, b| {
            let rank = |w: &FailureWindow| u8::from(w.severity != Severity::Error);
            rank(a).cmp(&rank(b)).then(a.start_s.total_cmp(&b.start_s))
        })
        .map(|w| w.kind.clone())
}

/// A parsed `--where` expression.
#[derive(Debug, Clone)]
pub struct FrameFilter {
    text: String,
    expr: Expr,
    columns: Vec<String>,
}

impl FrameFilter {
    /// Parses `text` (the grammar in the module documentation).
    pub fn parse(text: &str) -> Result<Self> {
        let tokens = tokenize(text).map_err(|e| bad(text, &e))?;
        let mut parser = Parser {
            tokens,
            at: 0,
            columns: Vec::new(),
        };
        let expr = parser.or().map_err(|e| bad(text, &e))?;
        if let Some(token) = parser.peek() {
            return Err(bad(text, &format!("unexpected {}", token.describe())));
        }
        if parser.columns.is_empty() {
            return Err(bad(text, "it names no column of the frame table"));
        }
        let mut columns = parser.columns;
        columns.sort();
        columns.dedup();
        Ok(Self {
            text: text.to_string(),
            expr,
            columns,
        })
    }

    /// The expression as given.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The columns it names.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// An error naming the first column it names that is not among `known` (and listing
    /// them), so a misspelt column is said once, before any flight is read.
    pub fn check_columns<'a>(&self, known: impl IntoIterator<Item = &'a str>) -> Result<()> {
        let known: Vec<&str> = known.into_iter().collect();
        match self.columns.iter().find(|c| !known.contains(&c.as_str())) {
            Some(missing) => Err(bad(
                &self.text,
                &format!(
                    "no column {missing:?} in the frame table (columns: {})",
                    known.join(", ")
                ),
            )),
            None => Ok(()),
        }
    }

    /// Which rows of `table` it chooses (a missing value is not chosen). A column the table
    /// does not have, or an expression that is not true/false, is an error naming it.
    pub fn evaluate(&self, table: &DataFrame) -> Result<Vec<bool>> {
        self.check_columns(table.get_column_names().iter().map(|n| n.as_str()))?;
        let out = table
            .clone()
            .lazy()
            .select([self.expr.clone().alias("chosen")])
            .collect()
            .map_err(|e| bad(&self.text, &e.to_string()))?;
        let column = out
            .column("chosen")
            .map_err(|e| bad(&self.text, &e.to_string()))?;
        let mask = column.bool().map_err(|_| {
            bad(
                &self.text,
                &format!(
                    "it gives {} values, not true or false (compare it with something)",
                    column.dtype()
                ),
            )
        })?;
        // A literal alone (`true`) gives one row: it holds for every frame.
        if mask.len() == 1 && table.height() != 1 {
            return Ok(vec![mask.get(0).unwrap_or(false); table.height()]);
        }
        Ok((0..mask.len())
            .map(|i| mask.get(i).unwrap_or(false))
            .collect())
    }
}

fn bad(text: &str, why: &str) -> Error {
    Error::Input(format!("--where {text:?}: {why}"))
}

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Number(f64),
    Text(String),
    Word(String),
    Op(&'static str),
}

impl Token {
    fn describe(&self) -> String {
        match self {
            Token::Number(n) => format!("number {n}"),
            Token::Text(t) => format!("text {t:?}"),
            Token::Word(w) => format!("{w:?}"),
            Token::Op(op) => format!("{op:?}"),
        }
    }

    fn keyword(&self, word: &str) -> bool {
        matches!(self, Token::Word(w) if w.eq_ignore_ascii_case(word))
    }
}

const OPERATORS: [&str; 17] = [
    "<=", ">=", "==", "!=", "<>", "&&", "||", "<", ">", "=", "!", "(", ")", ",", "+", "-", "*",
];

fn tokenize(text: &str) -> std::result::Result<Vec<Token>, String> {
    let chars: Vec<char> = text.chars().collect();
    let mut tokens = Vec::new();
    let mut i = 0;
    while let Some(&c) = chars.get(i) {
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(char::is_ascii_digit))
        {
            let start = i;
            while chars
                .get(i)
                .is_some_and(|c| c.is_ascii_digit() || *c == '.')
            {
                i += 1;
            }
            if chars.get(i).is_some_and(|c| *c == 'e' || *c == 'E') {
                let mut j = i + 1;
                if chars.get(j).is_some_and(|c| *c == '+' || *c == '-') {
                    j += 1;
                }
                if chars.get(j).is_some_and(char::is_ascii_digit) {
                    i = j;
                    while chars.get(i).is_some_and(char::is_ascii_digit) {
                        i += 1;
                    }
                }
            }
            let literal: String = chars.get(start..i).unwrap_or_default().iter().collect();
            let value = literal
                .parse::<f64>()
                .map_err(|_| format!("{literal:?} is not a number"))?;
            tokens.push(Token::Number(value));
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while chars
                .get(i)
                .is_some_and(|c| c.is_alphanumeric() || *c == '_')
            {
                i += 1;
            }
            tokens.push(Token::Word(
                chars.get(start..i).unwrap_or_default().iter().collect(),
            ));
        } else if c == '\'' || c == '"' {
            let start = i + 1;
            i = start;
            while chars.get(i).is_some_and(|d| *d != c) {
                i += 1;
            }
            if i >= chars.len() {
                return Err(format!(
                    "text starting at character {start} is not closed with {c}"
                ));
            }
            tokens.push(Token::Text(
                chars.get(start..i).unwrap_or_default().iter().collect(),
            ));
            i += 1;
        } else if c == '/' {
            tokens.push(Token::Op("/"));
            i += 1;
        } else {
            let rest: String = chars
                .get(i..(i + 2).min(chars.len()))
                .unwrap_or_default()
                .iter()
                .collect();
            let Some(op) = OPERATORS.iter().find(|op| rest.starts_with(**op)) else {
                return Err(format!("unexpected character {c:?} at {}", i + 1));
            };
            tokens.push(Token::Op(op));
            i += op.len();
        }
    }
    Ok(tokens)
}

struct Parser {
    tokens: Vec<Token>,
    at: usize,
    columns: Vec<String>,
}

type Parsed = std::result::Result<Expr, String>;

impl Parser {
    fn peek(&self) -> Option<&Token> {
        self.tokens.get(self.at)
    }

    fn next(&mut self) -> Option<Token> {
        let token = self.tokens.get(self.at).cloned();
        self.at += 1;
        token
    }

    fn eat_op(&mut self, ops: &[&str]) -> Option<&'static str> {
        match self.peek() {
            Some(Token::Op(op)) if ops.contains(op) => {
                let op = *op;
                self.at += 1;
                Some(op)
            }
            _ => None,
        }
    }

    fn eat_keyword(&mut self, word: &str) -> bool {
        let found = self.peek().is_some_and(|t| t.keyword(word));
        if found {
            self.at += 1;
        }
        found
    }

    fn or(&mut self) -> Parsed {
        let mut left = self.and()?;
        while self.eat_keyword("or") || self.eat_op(&["||"]).is_some() {
            left = left.or(self.and()?);
        }
        Ok(left)
    }

    fn and(&mut self) -> Parsed {
        let mut left = self.not()?;
        while self.eat_keyword("and") || self.eat_op(&["&&"]).is_some() {
            left = left.and(self.not()?);
        }
        Ok(left)
    }

    fn not(&mut self) -> Parsed {
        if self.eat_keyword("not") || self.eat_op(&["!"]).is_some() {
            return Ok(self.not()?.not());
        }
        self.compare()
    }

    fn compare(&mut self) -> Parsed {
        let left = self.sum()?;
        if self.eat_keyword("is") {
            let negated = self.eat_keyword("not");
            if !self.eat_keyword("null") {
                return Err("expected null after is".into());
            }
            return Ok(if negated {
                left.is_not_null()
            } else {
                left.is_null()
            });
        }
        let Some(op) = self.eat_op(&["<=", ">=", "==", "!=", "<>", "<", ">", "="]) else {
            return Ok(left);
        };
        let right = self.sum()?;
        Ok(match op {
            "<" => left.lt(right),
            "<=" => left.lt_eq(right),
            ">" => left.gt(right),
            ">=" => left.gt_eq(right),
            "==" | "=" => left.eq(right),
            _ => left.neq(right),
        })
    }

    fn sum(&mut self) -> Parsed {
        let mut left = self.product()?;
        while let Some(op) = self.eat_op(&["+", "-"]) {
            let right = self.product()?;
            left = if op == "+" {
                left + right
            } else {
                left - right
            };
        }
        Ok(left)
    }

    fn product(&mut self) -> Parsed {
        let mut left = self.unary()?;
        while let Some(op) = self.eat_op(&["*", "/"]) {
            let right = self.unary()?;
            left = if op == "*" {
                left * right
            } else {
                left / right
            };
        }
        Ok(left)
    }

    fn unary(&mut self) -> Parsed {
        if self.eat_op(&["-"]).is_some() {
            return Ok(lit(0.0) - self.unary()?);
        }
        self.atom()
    }

    fn atom(&mut self) -> Parsed {
        match self.next() {
            None => Err("the expression ends too early".into()),
            Some(Token::Number(n)) => Ok(lit(n)),
            Some(Token::Text(t)) => Ok(lit(t)),
            Some(Token::Op("(")) => {
                let inner = self.or()?;
                if self.eat_op(&[")"]).is_none() {
                    return Err("a ( is not closed".into());
                }
                Ok(inner)
            }
            Some(Token::Word(w)) if w.eq_ignore_ascii_case("true") => Ok(lit(true)),
            Some(Token::Word(w)) if w.eq_ignore_ascii_case("false") => Ok(lit(false)),
            Some(Token::Word(w))
                if ["and", "or", "not", "is", "null"]
                    .iter()
                    .any(|k| w.eq_ignore_ascii_case(k)) =>
            {
                Err(format!("unexpected {w:?}"))
            }
            Some(Token::Word(w)) if self.peek() == Some(&Token::Op("(")) => self.call(&w),
            Some(Token::Word(w)) => {
                self.columns.push(w.clone());
                Ok(col(w.as_str()))
            }
            Some(token) => Err(format!("unexpected {}", token.describe())),
        }
    }

    fn call(&mut self, name: &str) -> Parsed {
        self.at += 1; // "("
        let mut args = vec![self.or()?];
        while self.eat_op(&[","]).is_some() {
            args.push(self.or()?);
        }
        if self.eat_op(&[")"]).is_none() {
            return Err(format!("{name}( is not closed"));
        }
        let arity = |n: usize| {
            if args.len() == n {
                Ok(())
            } else {
                Err(format!("{name} takes {n} argument(s), not {}", args.len()))
            }
        };
        match name.to_ascii_lowercase().as_str() {
            "abs" => {
                arity(1)?;
                Ok(args.remove(0).abs())
            }
            "min" | "max" => {
                arity(2)?;
                let both = [args.remove(0), args.remove(0)];
                let horizontal = if name.eq_ignore_ascii_case("min") {
                    polars::lazy::dsl::min_horizontal(both)
                } else {
                    polars::lazy::dsl::max_horizontal(both)
                };
                horizontal.map_err(|e| e.to_string())
            }
            _ => Err(format!("unknown function {name:?} (known: abs, min, max)")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> DataFrame {
        df!(
            "theta_err_deg" => [Some(0.5), Some(-4.0), None, Some(2.0)],
            "theta_wrong_side" => [Some(false), Some(false), None, Some(true)],
            "action" => [Some("pitch"), Some("roll"), None, Some("land")],
            "d" => [Some(0.4), None, Some(0.5), Some(0.6)],
        )
        .unwrap()
    }

    fn chosen(text: &str) -> Vec<bool> {
        FrameFilter::parse(text)
            .unwrap()
            .evaluate(&table())
            .unwrap()
    }

    #[test]
    fn the_issue_example_and_its_spellings() {
        let want = vec![false, true, false, true];
        assert_eq!(chosen("abs(theta_err_deg) > 3 or theta_wrong_side"), want);
        assert_eq!(chosen("ABS(theta_err_deg) > 3 OR theta_wrong_side"), want);
        assert_eq!(chosen("abs(theta_err_deg)>3||theta_wrong_side==true"), want);
    }

    #[test]
    fn precedence_arithmetic_and_nulls() {
        // `and` binds tighter than `or`; a missing value is never chosen, even under `not`.
        assert_eq!(
            chosen("theta_err_deg > 1 or theta_err_deg < -3 and d > 0.45"),
            vec![false, false, false, true]
        );
        assert_eq!(
            chosen("(theta_err_deg > 1 or theta_err_deg < -3) and d > 0.45"),
            vec![false, false, false, true]
        );
        assert_eq!(
            chosen("not theta_wrong_side"),
            vec![true, true, false, false]
        );
        assert_eq!(
            chosen("-theta_err_deg * 2 >= 8"),
            vec![false, true, false, false]
        );
        assert_eq!(
            chosen("theta_err_deg / 2 + 1 = 2"),
            vec![false, false, false, true]
        );
        assert_eq!(chosen("d is null"), vec![false, true, false, false]);
        assert_eq!(
            chosen("d IS NOT NULL and action != 'land'"),
            vec![true, false, false, false]
        );
        assert_eq!(chosen("action = \"roll\""), vec![false, true, false, false]);
        assert_eq!(
            chosen("max(theta_err_deg, d) > 0.55"),
            vec![false, false, false, true]
        );
        assert_eq!(
            chosen("max(theta_err_deg, d) < 0"),
            vec![false, true, false, false]
        );
        // min and max take the values present: row 3 has no error, so min(…, 1) is 1.
        assert_eq!(
            chosen("min(abs(theta_err_deg), 1) = 1"),
            vec![false, true, true, true]
        );
        assert_eq!(
            chosen("1e1 > theta_err_deg * 1E+1"),
            vec![true, true, false, false]
        );
        assert_eq!(chosen("d < .45"), vec![true, false, false, false]);
    }

    #[test]
    fn mistakes_are_named() {
        let err = |text: &str| match FrameFilter::parse(text) {
            Err(e) => e.to_string(),
            Ok(f) => f.evaluate(&table()).unwrap_err().to_string(),
        };
        assert!(
            err("thta_err_deg > 3").contains("no column \"thta_err_deg\""),
            "{}",
            err("thta_err_deg > 3")
        );
        assert!(err("abs(theta_err_deg) > ").contains("ends too early"));
        assert!(err("abs(theta_err_deg > 3").contains("not closed"));
        assert!(err("theta_err_deg > 3 3").contains("unexpected number 3"));
        assert!(err("sqrt(d) > 1").contains("unknown function \"sqrt\""));
        assert!(err("abs(d, d) > 1").contains("takes 1 argument"));
        assert!(err("d is 3").contains("expected null"));
        assert!(err("action = 'land").contains("not closed"));
        assert!(err("theta_err_deg # 3").contains("unexpected character '#'"));
        assert!(err("3 > 2").contains("names no column"));
        assert!(
            err("theta_err_deg + 1").contains("not true or false"),
            "{}",
            err("theta_err_deg + 1")
        );
        assert!(err("and d").contains("unexpected \"and\""));
        assert!(err("").contains("ends too early"));
    }

    #[test]
    fn the_mining_table_has_the_columns_an_expression_is_checked_against() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../samples/flights/windy.mcap");
        let flight = crate::read_flight(&path).unwrap();
        let thresholds = Thresholds::for_flight(&flight);
        let failures = crate::analyze(&flight, &thresholds).unwrap().failures;
        let table = mining_table(&flight, &thresholds, &failures).unwrap();
        let names: Vec<String> = table
            .get_column_names()
            .iter()
            .map(|n| n.to_string())
            .collect();
        let known: Vec<&str> = crate::COLUMNS
            .iter()
            .chain(MINING_COLUMNS)
            .map(|(c, _)| *c)
            .collect();
        assert_eq!(names, known);
        // Some frame of the windy sample is estimated more than 2° off, and the error is the
        // estimate minus the truth.
        let chosen = FrameFilter::parse("abs(theta_err_deg) > 2")
            .unwrap()
            .evaluate(&table)
            .unwrap();
        assert!(chosen.iter().any(|c| *c));
        let err = table
            .column("theta_err_deg")
            .unwrap()
            .f64()
            .unwrap()
            .clone();
        let est = table.column("theta_deg").unwrap().f64().unwrap().clone();
        let truth = table
            .column("theta_true_deg")
            .unwrap()
            .f64()
            .unwrap()
            .clone();
        for i in 0..table.height() {
            if let (Some(e), Some(t), Some(x)) = (est.get(i), truth.get(i), err.get(i)) {
                assert!((e - t - x).abs() < 1e-12);
            }
        }
        let check = FrameFilter::parse("thta > 1")
            .unwrap()
            .check_columns(known.iter().copied());
        assert!(
            check
                .unwrap_err()
                .to_string()
                .contains("no column \"thta\"")
        );
    }

    #[test]
    fn a_constant_holds_for_every_frame() {
        assert_eq!(chosen("true or d > 1"), vec![true; 4]);
        assert_eq!(chosen("false and d > 1"), vec![false; 4]);
    }
}
