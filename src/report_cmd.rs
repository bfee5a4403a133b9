//! `cbl report`: one self-contained HTML page for a flight, or for an A/B pair — the summary
//! and metric tables of `cbl analyze`, the plots, the failure windows with their times, the
//! models with their sha256, the controller configuration and the command that opens the Rerun
//! recording. No network: styles inline, plots embedded as PNG data, no scripts.
//!
//! The page is written by hand (`Html` below) rather than with a template engine: it is one
//! page with no logic a template would express better, and every value goes through `escape`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use analysis::{Comparison, Flight, FlightMetrics, Severity};
use anyhow::{Context, Result, bail};
use base64::Engine as _;

use crate::Outcome;
use crate::analyze_cmd::{
    ACTION_HEADER, LATENCY_HEADER, ThresholdArgs, action_rows, analyse, latency_rows,
};

/// Arguments of `cbl report`.
#[derive(clap::Args)]
#[command(after_help = "\
One flight: its outcome, the figures of `cbl analyze` (time near the CBL from the estimates \
and the truth, corrections, latency per stage, model accuracy), the failure windows with their \
times, the plots, the models with their sha256, the controller configuration and the command \
that opens the flight in Rerun. Two flights (A B): the same for each, preceded by every metric \
side by side with B − A, the command agreement and the divergence segments (`cbl compare`). \
The page needs nothing but the file: no network, no scripts, plots embedded.

Exit codes: 0 success, 1 error, 2 bad usage, 3 a flight was damaged (the report says where).")]
pub struct Args {
    /// A flight log, or two (A, then B) for an A/B report.
    #[arg(required = true, num_args = 1..=2, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    #[command(flatten)]
    thresholds: ThresholdArgs,
    /// The HTML file to write (as NAME.part until complete).
    #[arg(short, long)]
    output: PathBuf,
}

/// Runs `cbl report`.
pub fn run(args: Args) -> Result<Outcome> {
    if args.output.extension().is_none_or(|e| e != "html") {
        bail!(
            "{}: the report is HTML; name it *.html",
            args.output.display()
        );
    }
    let mut runs = Vec::new();
    for path in &args.flights {
        runs.push(analyse(path, &args.thresholds)?);
    }
    let plots = tempfile::tempdir().context("cannot create a scratch directory")?;
    let mut page = Html::default();
    let title = match runs.as_slice() {
        [(a, _)] => format!("Flight report — {}", a.name()),
        [(a, _), (b, _)] => format!("A/B report — {} vs {}", a.name(), b.name()),
        _ => unreachable!("clap allows one or two flights"),
    };
    page.start(&title);
    if let [(a, ma), (b, mb)] = runs.as_slice() {
        let comparison = analysis::compare(a, ma, b, mb);
        let plot = analysis::plot::plot_comparison(a, ma, b, mb, plots.path())?;
        page.comparison(&comparison, &plot)?;
    }
    for (i, (flight, metrics)) in runs.iter().enumerate() {
        let label = match (runs.len(), i) {
            (1, _) => String::new(),
            (_, 0) => "A · ".to_string(),
            _ => "B · ".to_string(),
        };
        let dir = plots.path().join(format!("run{i}"));
        let pngs = analysis::plot::plot_flight(flight, metrics, &dir)?;
        page.flight(&label, flight, metrics, &pngs)?;
    }
    page.finish();
    let (part, mut file) = flightlog::PartFile::create(&args.output)
        .with_context(|| format!("{}: cannot create", args.output.display()))?;
    std::io::Write::write_all(&mut file, page.0.as_bytes())
        .with_context(|| format!("{}: cannot write", part.part_path().display()))?;
    let written = part.commit(file)?;
    println!("{}", written.display());
    let damaged = runs.iter().any(|(_, m)| !m.damage.is_empty());
    Ok(if damaged {
        Outcome::DataLost
    } else {
        Outcome::Clean
    })
}

/// Text safe inside HTML elements and attribute values.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

fn number(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

fn percent(share: f64) -> String {
    if share.is_finite() {
        format!("{:.1} %", share * 100.0)
    } else {
        "–".into()
    }
}

const STYLE: &str = "
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:0;color:#1d2330;background:#f4f6f9}
main{max-width:1180px;margin:0 auto;padding:24px}
h1{font-size:26px;margin:0 0 4px}h2{font-size:20px;margin:32px 0 8px;border-bottom:2px solid #d5dbe5;padding-bottom:4px}
h3{font-size:16px;margin:20px 0 6px}
.sub{color:#5b6475;margin-bottom:16px}
.cards{display:flex;flex-wrap:wrap;gap:12px;margin:12px 0}
.card{background:#fff;border:1px solid #d5dbe5;border-radius:8px;padding:10px 14px;min-width:150px}
.card .k{font-size:12px;color:#5b6475;text-transform:uppercase;letter-spacing:.04em}
.card .v{font-size:22px;font-weight:600}
.ok{color:#1a7f37}.bad{color:#c62828}.warn{color:#a15c00}
table{border-collapse:collapse;background:#fff;margin:6px 0 12px;font-size:14px}
th,td{border:1px solid #d5dbe5;padding:4px 10px;text-align:left;vertical-align:top}
th{background:#e9edf3}td.n{text-align:right;font-variant-numeric:tabular-nums}
tr.ERROR td{background:#fdecea}tr.WARN td{background:#fff6e0}
img{max-width:100%;border:1px solid #d5dbe5;background:#fff;margin:6px 0}
pre,code{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:13px}
pre{background:#fff;border:1px solid #d5dbe5;padding:8px;overflow-x:auto}
details{margin:8px 0}summary{cursor:pointer;color:#2a5bd7}
.flight{border-top:4px solid #2a5bd7;margin-top:28px}
";

/// The figures an A/B report shows first (`cbl analyze --help` defines them).
const KEY_METRICS: &[&str] = &[
    "success",
    "crashed",
    "landed",
    "duration_s",
    "distance_m",
    "speed_mps",
    "truth_time_near_cbl_share",
    "time_near_cbl_share",
    "corrections_per_min",
    "roll_reversals_per_min",
    "theta_mae_deg",
    "theta_wrong_side_share",
    "latency_end_to_end_p50_ms",
    "failure_windows",
];

#[derive(Default)]
struct Html(String);

impl Html {
    fn push(&mut self, s: &str) {
        self.0.push_str(s);
    }

    fn start(&mut self, title: &str) {
        let _ = write!(
            self.0,
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
             <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
             <title>{t}</title><style>{STYLE}</style></head><body><main>\
             <h1>{t}</h1><div class=\"sub\">cbl {} ({}) — <code>cbl report</code></div>",
            env!("CARGO_PKG_VERSION"),
            env!("CBL_GIT_REVISION"),
            t = escape(title),
        );
    }

    fn finish(&mut self) {
        self.push("</main></body></html>\n");
    }

    fn card(&mut self, key: &str, value: &str, class: &str) {
        let _ = write!(
            self.0,
            "<div class=\"card\"><div class=\"k\">{}</div><div class=\"v {class}\">{}</div></div>",
            escape(key),
            escape(value)
        );
    }

    fn table(&mut self, head: &[&str], rows: &[Vec<String>], numeric_from: usize) {
        self.push("<table><tr>");
        for h in head {
            let _ = write!(self.0, "<th>{}</th>", escape(h));
        }
        self.push("</tr>");
        for row in rows {
            self.push("<tr>");
            for (i, cell) in row.iter().enumerate() {
                let class = if i >= numeric_from {
                    " class=\"n\""
                } else {
                    ""
                };
                let _ = write!(self.0, "<td{class}>{}</td>", escape(cell));
            }
            self.push("</tr>");
        }
        self.push("</table>");
    }

    fn image(&mut self, png: &Path, alt: &str) -> Result<()> {
        let bytes =
            std::fs::read(png).with_context(|| format!("{}: cannot read", png.display()))?;
        let _ = write!(
            self.0,
            "<img alt=\"{}\" src=\"data:image/png;base64,{}\">",
            escape(alt),
            base64::engine::general_purpose::STANDARD.encode(bytes)
        );
        Ok(())
    }

    fn comparison(&mut self, c: &Comparison, plot: &Path) -> Result<()> {
        self.push("<h2>A against B</h2>");
        let _ = write!(
            self.0,
            "<p>A <code>{}</code><br>B <code>{}</code><br>{}</p>",
            escape(&c.a),
            escape(&c.b),
            if c.same_flight {
                "The same source flight: frame-for-frame differences below."
            } else {
                "Different flights: only the metrics compare."
            }
        );
        self.push("<div class=\"cards\">");
        if let Some(agreement) = c.command_agreement {
            self.card(
                "commands agree",
                &format!("{} of {}", percent(agreement), c.decisions_both),
                "",
            );
        }
        if let Some(d) = c.theta_diff_mae_deg {
            self.card("mean |θ_B − θ_A|", &format!("{}°", number(d, 2)), "");
        }
        if let Some(first) = &c.first_divergence {
            self.card(
                "first divergence",
                &format!(
                    "{} s: {} / {}",
                    number(first.start_s, 2),
                    first.actions.0,
                    first.actions.1
                ),
                "",
            );
        }
        self.push("</div>");
        let row = |name: &String, side: &analysis::compare::Side| {
            let f = |v: Option<f64>| v.map(|v| number(v, 3)).unwrap_or_else(|| "–".into());
            vec![name.clone(), f(side.a), f(side.b), f(side.delta)]
        };
        let key: Vec<Vec<String>> = KEY_METRICS
            .iter()
            .filter_map(|k| c.metrics.get_key_value(*k))
            .map(|(name, side)| row(name, side))
            .collect();
        self.push("<h3>Key figures</h3>");
        self.table(&["metric", "A", "B", "B − A"], &key, 1);
        let all: Vec<Vec<String>> = c.metrics.iter().map(|(n, side)| row(n, side)).collect();
        self.push("<details><summary>every metric side by side</summary>");
        self.table(&["metric", "A", "B", "B − A"], &all, 1);
        self.push("</details>");
        if !c.divergences.is_empty() {
            self.push("<h3>Where the commands diverge</h3>");
            let rows: Vec<Vec<String>> = c
                .divergences
                .iter()
                .take(30)
                .map(|d| {
                    vec![
                        format!("{}–{}", d.first_frame, d.last_frame),
                        number(d.start_s, 2),
                        number(d.end_s, 2),
                        d.actions.0.clone(),
                        d.actions.1.clone(),
                    ]
                })
                .collect();
            self.table(&["frames", "from s", "to s", "A", "B"], &rows, 1);
            if c.divergences.len() > 30 {
                let _ = write!(
                    self.0,
                    "<p>{} more segments: <code>cbl compare --json</code>.</p>",
                    c.divergences.len() - 30
                );
            }
        }
        self.image(plot, "θ and d of both runs")?;
        Ok(())
    }

    fn flight(
        &mut self,
        label: &str,
        flight: &Flight,
        m: &FlightMetrics,
        pngs: &[PathBuf],
    ) -> Result<()> {
        let meta = &flight.metadata;
        let _ = write!(
            self.0,
            "<section class=\"flight\"><h2>{}{}</h2><p><code>{}</code><br>{} · {}</p>",
            escape(label),
            escape(&flight.name()),
            escape(&flight.path.display().to_string()),
            escape(&meta.flight.id),
            escape(&meta.flight.corridor),
        );
        let s = m.scalars();
        let get = |k: &str| s.get(k).copied().unwrap_or(f64::NAN);
        let (ending, class) = if m.outcome.success {
            ("reached the end".to_string(), "ok")
        } else if let Some(crash) = &m.outcome.crash {
            (format!("crashed: {crash}"), "bad")
        } else if !m.outcome.lands.is_empty() {
            (format!("landed: {}", m.outcome.lands.join("; ")), "warn")
        } else {
            (m.outcome.ending.to_lowercase().replace('_', " "), "warn")
        };
        self.push("<div class=\"cards\">");
        self.card("ending", &ending, class);
        self.card("flight", &format!("{} s", number(m.duration_s, 1)), "");
        if let Some(d) = m.outcome.distance_m {
            self.card("flown", &format!("{} m", number(d, 1)), "");
        }
        if let Some(truth) = &m.near_cbl_truth {
            self.card("near the CBL (truth)", &percent(truth.both_share), "");
        }
        self.card(
            "near the CBL (estimates)",
            &percent(m.near_cbl.both_share),
            "",
        );
        self.card(
            "corrections",
            &format!("{} / min", number(m.corrections.per_min, 1)),
            "",
        );
        self.card(
            "end to end p50",
            &format!("{} ms", number(get("latency_end_to_end_p50_ms"), 0)),
            "",
        );
        self.card(
            "failure windows",
            &m.failures.len().to_string(),
            if m.failures.iter().any(|f| f.severity == Severity::Error) {
                "bad"
            } else {
                ""
            },
        );
        self.push("</div>");
        for d in &m.damage {
            let _ = write!(self.0, "<p class=\"bad\">Damage: {}</p>", escape(d));
        }

        self.push("<h3>Failure windows</h3>");
        if m.failures.is_empty() {
            self.push("<p>None.</p>");
        } else {
            self.push(
                "<table><tr><th>from s</th><th>to s</th><th>severity</th><th>kind</th><th>what</th></tr>",
            );
            for f in &m.failures {
                let sev = match f.severity {
                    Severity::Error => "ERROR",
                    Severity::Warn => "WARN",
                };
                let _ = write!(
                    self.0,
                    "<tr class=\"{sev}\"><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{sev}</td><td>{}</td><td>{}</td></tr>",
                    number(f.start_s, 2),
                    number(f.end_s, 2),
                    escape(&f.kind),
                    escape(&f.reason)
                );
            }
            self.push("</table>");
        }

        self.push("<h3>Plots</h3>");
        for png in pngs {
            let alt = png
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            self.image(png, &alt)?;
        }

        self.push("<h3>Corrections and time per action</h3>");
        self.table(&ACTION_HEADER, &action_rows(m), 1);
        let _ = write!(
            self.0,
            "<p>Reversals: roll {} / min, yaw {} / min. Frames: {} received, {} processed, {} \
             skipped (pilot busy), {} dropped, {} undecodable; {} decisions/s.</p>",
            number(m.corrections.roll_reversals_per_min, 1),
            number(m.corrections.yaw_reversals_per_min, 1),
            m.frames.received,
            m.frames.processed,
            m.frames.skipped,
            m.frames.dropped,
            m.frames.undecodable,
            number(m.frames.decision_rate_hz, 1)
        );

        self.push("<h3>Latency per stage (ms)</h3>");
        self.table(&LATENCY_HEADER, &latency_rows(m), 1);
        self.push("<p>The paper: 0.21 s transmission + 0.08 s inference for both networks.</p>");

        self.push("<h3>Model accuracy against the truth</h3>");
        let mut rows = Vec::new();
        for (name, unit, acc) in [("θ", "°", &m.accuracy_theta), ("d", "", &m.accuracy_d)] {
            if let Some(a) = acc {
                rows.push(vec![
                    name.to_string(),
                    a.n.to_string(),
                    number(a.mse, 5),
                    format!("{}{unit}", number(a.mae, 4)),
                    number(a.mre, 4),
                    format!("{}{unit}", number(a.p95_ae, 4)),
                    percent(a.wrong_side_share),
                ]);
            }
        }
        if rows.is_empty() {
            self.push("<p>No ground truth in this flight.</p>");
        } else {
            self.table(
                &["", "frames", "MSE", "MAE", "MRE", "p95 error", "wrong side"],
                &rows,
                1,
            );
        }

        self.push("<h3>Models</h3>");
        let rows: Vec<Vec<String>> = m
            .models
            .iter()
            .map(|(role, file, sha)| vec![role.clone(), file.clone(), sha.clone()])
            .collect();
        self.table(&["role", "file", "sha256"], &rows, 3);
        if let Some(pilot) = &meta.pilot {
            self.push("<h3>Controller configuration</h3>");
            let _ = write!(self.0, "<pre>{}</pre>", escape(&pilot.controller_toml));
        }
        if let Some(sim) = &meta.sim {
            let _ = write!(
                self.0,
                "<p>Simulated: corridor family {}, corridor {}, seed {}, wind σ {} m/s.</p>",
                escape(&sim.corridor_family),
                escape(&sim.corridor_index),
                escape(&sim.seed),
                escape(&sim.wind_mps)
            );
        }

        self.push("<h3>All metrics</h3><details><summary>every figure of <code>cbl analyze --json</code></summary>");
        let rows: Vec<Vec<String>> = s
            .iter()
            .map(|(k, v)| vec![k.clone(), number(*v, 4)])
            .collect();
        self.table(&["metric", "value"], &rows, 1);
        self.push("</details>");

        let path = flight.path.display().to_string();
        let rrd = flight.path.with_extension("rrd").display().to_string();
        let _ = write!(
            self.0,
            "<h3>Open it in Rerun</h3><pre>cbl rerun {} --save {}\nrerun {}</pre></section>",
            escape(&path),
            escape(&rrd),
            escape(&rrd)
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn escape_makes_text_inert() {
        assert_eq!(
            super::escape("<script>alert('x') & \"y\"</script>"),
            "&lt;script&gt;alert(&#39;x&#39;) &amp; &quot;y&quot;&lt;/script&gt;"
        );
    }
}
