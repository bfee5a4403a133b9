//! `cbl report`: one self-contained HTML page for a flight, or for an A/B pair — the summary
//! and metric tables of `cbl analyze`, the plots, the failure windows with their times, the
//! models with their sha256, the controller configuration and the command that opens the Rerun
//! recording. No network: styles inline, plots embedded as PNG data, no scripts.
//!
//! The page is a maud template (`page`, `comparison`, `flight` below): every value is escaped
//! unless marked `PreEscaped` (only the stylesheet and the `<!DOCTYPE>`). Everything the page
//! needs from files (the plots) is read before it is rendered, so rendering cannot fail.

use std::path::{Path, PathBuf};

use analysis::tables::{
    ACTION_HEADER, LATENCY_HEADER, SMOOTHNESS_HEADER, action_rows, latency_rows, smoothness_rows,
};
use analysis::{Comparison, Flight, FlightMetrics, Severity};
use anyhow::{Context, Result, bail};
use base64::Engine as _;
use maud::{DOCTYPE, Markup, PreEscaped, html};

use crate::shared::Outcome;
use crate::shared::analysed::ThresholdArgs;
use crate::shared::piloting::VERSION;
use crate::shared::terminal::outln;

/// A self-contained HTML report of a flight, or of an A/B pair.
#[derive(clap::Args)]
#[command(after_help = "\
One flight: its outcome, the figures of `cbl analyze` (time near the CBL from the estimates \
and the truth, corrections, latency per stage, model accuracy), the failure windows with their \
times, the plots, the models with their sha256, the controller configuration and the command \
that opens the flight in Rerun. Two flights (A B): the same for each, preceded by every metric \
side by side with B − A, the command agreement and the divergence segments (`cbl compare`). \
The page needs nothing but the file: no network, no scripts, plots embedded.

A batch run (`cbl batch`) with --a NAME --b NAME: the paired A/B of the two variants over every \
flight both ran (`cbl ab`: mean and median of B − A, bootstrap 95 % intervals, B above / below \
/ level, sign tests), where the run stands, the failed flights with their reasons and the \
variants with their models' sha256.

Exit codes: 0 success, 1 error, 2 bad usage, 3 a flight was damaged (the report says where).")]
pub struct Args {
    /// A flight log, or two (A, then B) for an A/B report; or a batch run with --a and --b.
    #[arg(required = true, num_args = 1..=2, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    /// A batch run's variant A.
    #[arg(long, value_name = "NAME", requires = "b")]
    a: Option<String>,
    /// A batch run's variant B.
    #[arg(long, value_name = "NAME", requires = "a")]
    b: Option<String>,
    #[command(flatten)]
    thresholds: ThresholdArgs,
    /// The HTML file to write (as NAME.part until complete).
    #[arg(short, long)]
    output: PathBuf,
}

/// A plot ready for the page: its alt text and its PNG as base64.
struct Plot {
    alt: String,
    base64: String,
}

impl Plot {
    fn read(png: &Path, alt: &str) -> Result<Self> {
        let bytes =
            std::fs::read(png).with_context(|| format!("{}: cannot read", png.display()))?;
        Ok(Self {
            alt: alt.to_string(),
            base64: base64::engine::general_purpose::STANDARD.encode(bytes),
        })
    }

    /// The plots of a flight, each named by its file stem.
    fn read_all(pngs: &[PathBuf]) -> Result<Vec<Self>> {
        pngs.iter()
            .map(|png| {
                let alt = png
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                Self::read(png, &alt)
            })
            .collect()
    }
}

/// Runs `cbl report`.
pub fn run(args: Args) -> Result<Outcome> {
    if args.output.extension().is_none_or(|e| e != "html") {
        bail!(
            "{}: the report is HTML; name it *.html",
            args.output.display()
        );
    }
    if let (Some(a), Some(b), [run]) = (&args.a, &args.b, args.flights.as_slice()) {
        return run_report(run, a, b, &args.output);
    }
    if args.a.is_some() {
        bail!("--a and --b name the variants of a batch run: give the run's directory alone");
    }
    let mut runs = Vec::new();
    for path in &args.flights {
        runs.push(args.thresholds.analyse(path)?);
    }
    let scratch = tempfile::tempdir().context("cannot create a scratch directory")?;
    let (title, ab) = match runs.as_slice() {
        [(a, _)] => (format!("Flight report — {}", a.name()), None),
        [(a, ma), (b, mb)] => {
            let comparison = analysis::compare(a, ma, b, mb);
            let png = analysis::plot::plot_comparison(a, ma, b, mb, scratch.path())?;
            (
                format!("A/B report — {} vs {}", a.name(), b.name()),
                Some((comparison, Plot::read(&png, "θ and d of both runs")?)),
            )
        }
        _ => bail!("cbl report takes one flight or two"),
    };
    let mut sections = Vec::new();
    for (i, (flight, metrics)) in runs.iter().enumerate() {
        let label = match (runs.len(), i) {
            (1, _) => "",
            (_, 0) => "A · ",
            _ => "B · ",
        };
        let pngs =
            analysis::plot::plot_flight(flight, metrics, &scratch.path().join(format!("run{i}")))?;
        sections.push(flight_section(label, flight, metrics, &Plot::read_all(&pngs)?));
    }
    let html = page(&title, ab.as_ref().map(|(c, plot)| comparison(c, plot)), &sections);
    let (part, mut file) = flightlog::PartFile::create(&args.output)
        .with_context(|| format!("{}: cannot create", args.output.display()))?;
    std::io::Write::write_all(&mut file, html.into_string().as_bytes())
        .with_context(|| format!("{}: cannot write", part.part_path().display()))?;
    let written = part.commit(file)?;
    outln!("{}", written.display());
    let damaged = runs.iter().any(|(_, m)| !m.damage.is_empty());
    Ok(Outcome::lost_if(damaged))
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
    "action_changes_per_s",
    "roll_variation_per_s",
    "saturated_share",
    "lateral_swing_amplitude_m",
    "lateral_swing_period_s",
    "theta_mae_deg",
    "theta_wrong_side_share",
    "latency_end_to_end_p50_ms",
    "failure_windows",
];

/// The whole page: title, the A/B comparison when there is one, then each flight.
fn page(title: &str, ab: Option<Markup>, flights: &[Markup]) -> Markup {
    html! {
        (DOCTYPE) "\n"
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                title { (title) }
                style { (PreEscaped(STYLE)) }
            }
            body {
                main {
                    h1 { (title) }
                    div.sub { "cbl " (VERSION) " — " code { "cbl report" } }
                    @if let Some(ab) = ab { (ab) }
                    @for flight in flights { (flight) }
                }
            }
        }
        "\n"
    }
}

/// `cbl report RUN --a A --b B`: the batch run's A/B page.
fn run_report(run: &Path, a: &str, b: &str, output: &Path) -> Result<Outcome> {
    let manifest = batch::Manifest::read(run)?;
    let status = batch::status(run)?;
    let Some(rows) = batch::read_rows(run)? else {
        bail!("{}: no rows yet (run its shards with `cbl batch run`)", run.display());
    };
    let report = batch::ab(&rows, a, b, &batch::AbOptions::default())?;
    let title = format!("Batch A/B report — {b} against {a}");
    let html = page(&title, Some(run_section(run, &manifest, &status, &report)), &[]);
    let (part, mut file) = flightlog::PartFile::create(output)
        .with_context(|| format!("{}: cannot create", output.display()))?;
    std::io::Write::write_all(&mut file, html.into_string().as_bytes())
        .with_context(|| format!("{}: cannot write", part.part_path().display()))?;
    let written = part.commit(file)?;
    outln!("{}", written.display());
    Ok(Outcome::Clean)
}

/// The run's section: the paired answer, where the run stands, what failed, the variants.
fn run_section(
    run: &Path,
    manifest: &batch::Manifest,
    status: &batch::StatusReport,
    report: &batch::AbReport,
) -> Markup {
    let head = [
        "metric", "group", "n", "mean A", "mean B", "mean Δ", "95 % CI of the mean Δ",
        "median Δ", "B>/B</=", "sign p",
    ];
    let headline = batch::ab_table(report, &batch::ab::HEADLINE_METRICS);
    let every = batch::ab_table(report, &[]);
    let states: Vec<Vec<String>> = status
        .by_variant
        .iter()
        .map(|(v, (d, f, p))| vec![v.clone(), d.to_string(), f.to_string(), p.to_string()])
        .collect();
    let failed: Vec<Vec<String>> = status
        .failed
        .iter()
        .take(100)
        .map(|(f, v, why)| vec![f.clone(), v.clone(), why.clone()])
        .collect();
    let file = |r: &Option<batch::FileRef>| match r {
        Some(r) => format!(
            "{} ({})",
            r.path.file_name().unwrap_or_default().to_string_lossy(),
            r.sha256.get(..12).unwrap_or_default()
        ),
        None => "the flight's own".into(),
    };
    let variants: Vec<Vec<String>> = manifest
        .variants
        .iter()
        .map(|v| {
            vec![
                v.name.clone(),
                v.mode.name().to_string(),
                file(&v.angle_model),
                file(&v.distance_model),
                file(&v.config),
                v.set.join(" "),
            ]
        })
        .collect();
    let pending: usize = status.by_variant.values().map(|t| t.2).sum();
    html! {
        section.ab {
            h2 { "Run " (run.display()) }
            p {
                (manifest.flights.len()) " flights × " (manifest.variants.len()) " variants in "
                (manifest.shards) " shards. B = " b { (report.b) } ", A = " b { (report.a) }
                "; Δ = B − A per flight, paired by flight."
            }
            div.cards {
                (card("paired flights", &report.paired_flights.to_string(), ""))
                (card("left out (failed or missing)", &report.unpaired_flights.to_string(),
                      if report.unpaired_flights > 0 { "warn" } else { "" }))
                (card("pending items", &pending.to_string(), if pending > 0 { "warn" } else { "ok" }))
                (card("failed items", &status.failed.len().to_string(),
                      if status.failed.is_empty() { "ok" } else { "bad" }))
            }
            h3 { "Paired differences" }
            (table(&head, &headline, 2))
            p.sub {
                "Bootstrap " (report.resamples) " resamples (percentile method, seed "
                (report.seed) "); sign test exact and two-sided, ties left out."
            }
            details {
                summary { "every metric of " code { "cbl analyze --json" } }
                (table(&head, &every, 2))
            }
            h3 { "Where the run stands" }
            (table(&["variant", "done", "failed", "pending"], &states, 1))
            @if !failed.is_empty() {
                h3 { "Failed flights" }
                (table(&["flight", "variant", "reason"], &failed, 3))
            }
            h3 { "Variants" }
            (table(&["name", "mode", "angle model", "distance model", "config", "set"], &variants, 6))
            h3 { "Reproduce" }
            pre { "cbl ab " (run.display()) " --a " (report.a) " --b " (report.b) }
        }
    }
}

/// A figure card: a small label over a big value (`class` colours it: ok, bad, warn).
fn card(key: &str, value: &str, class: &str) -> Markup {
    html! {
        div.card { div.k { (key) } div class={ "v " (class) } { (value) } }
    }
}

/// A table with a header row; columns from `numeric_from` on are right-aligned figures.
fn table(head: &[&str], rows: &[Vec<String>], numeric_from: usize) -> Markup {
    html! {
        table {
            tr { @for h in head { th { (h) } } }
            @for row in rows {
                tr {
                    @for (i, cell) in row.iter().enumerate() {
                        @if i >= numeric_from { td.n { (cell) } } @else { td { (cell) } }
                    }
                }
            }
        }
    }
}

fn image(plot: &Plot) -> Markup {
    html! { img alt=(plot.alt) src={ "data:image/png;base64," (plot.base64) }; }
}

/// Every metric of both runs with B − A, the command agreement and where the commands diverge.
fn comparison(c: &Comparison, plot: &Plot) -> Markup {
    let row = |name: &String, side: &analysis::compare::Side| {
        let f = |v: Option<f64>| v.map(|v| number(v, 3)).unwrap_or_else(|| "–".into());
        vec![name.clone(), f(side.a), f(side.b), f(side.delta)]
    };
    let key: Vec<Vec<String>> = KEY_METRICS
        .iter()
        .filter_map(|k| c.metrics.get_key_value(*k))
        .map(|(name, side)| row(name, side))
        .collect();
    let all: Vec<Vec<String>> = c.metrics.iter().map(|(n, side)| row(n, side)).collect();
    let divergences: Vec<Vec<String>> = c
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
    html! {
        h2 { "A against B" }
        p {
            "A " code { (c.a) } br; "B " code { (c.b) } br;
            @if c.same_flight { "The same source flight: frame-for-frame differences below." }
            @else { "Different flights: only the metrics compare." }
        }
        div.cards {
            @if let Some(agreement) = c.command_agreement {
                (card("commands agree", &format!("{} of {}", percent(agreement), c.decisions_both), ""))
            }
            @if let Some(d) = c.theta_diff_mae_deg {
                (card("mean |θ_B − θ_A|", &format!("{}°", number(d, 2)), ""))
            }
            @if let Some(first) = &c.first_divergence {
                (card(
                    "first divergence",
                    &format!("{} s: {} / {}", number(first.start_s, 2), first.actions.0, first.actions.1),
                    "",
                ))
            }
        }
        h3 { "Key figures" }
        (table(&["metric", "A", "B", "B − A"], &key, 1))
        details {
            summary { "every metric side by side" }
            (table(&["metric", "A", "B", "B − A"], &all, 1))
        }
        @if !c.divergences.is_empty() {
            h3 { "Where the commands diverge" }
            (table(&["frames", "from s", "to s", "A", "B"], &divergences, 1))
            @if c.divergences.len() > 30 {
                p { (c.divergences.len() - 30) " more segments: " code { "cbl compare --json" } "." }
            }
        }
        (image(plot))
    }
}

/// One flight: outcome cards, damage, failure windows, plots, corrections, latency, accuracy,
/// models, configuration, every metric and the command that opens it in Rerun.
fn flight_section(label: &str, flight: &Flight, m: &FlightMetrics, plots: &[Plot]) -> Markup {
    let meta = &flight.metadata;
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
    let mut accuracy = Vec::new();
    for (name, unit, acc) in [("θ", "°", &m.accuracy_theta), ("d", "", &m.accuracy_d)] {
        if let Some(a) = acc {
            accuracy.push(vec![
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
    let models: Vec<Vec<String>> = m
        .models
        .iter()
        .map(|(role, file, sha)| vec![role.clone(), file.clone(), sha.clone()])
        .collect();
    let all: Vec<Vec<String>> = s.iter().map(|(k, v)| vec![k.clone(), number(*v, 4)]).collect();
    let path = flight.path.display().to_string();
    let rrd = flight.path.with_extension("rrd").display().to_string();
    html! {
        section.flight {
            h2 { (label) (flight.name()) }
            p {
                code { (path) } br; (meta.flight.id)
                @if !meta.flight.corridor.is_empty() { " · " (meta.flight.corridor) }
            }
            div.cards {
                (card("ending", &ending, class))
                (card("flight", &format!("{} s", number(m.duration_s, 1)), ""))
                @if let Some(d) = m.outcome.distance_m { (card("flown", &format!("{} m", number(d, 1)), "")) }
                @if let Some(truth) = &m.near_cbl_truth {
                    (card("near the CBL (truth)", &percent(truth.both_share), ""))
                }
                (card("near the CBL (estimates)", &percent(m.near_cbl.both_share), ""))
                (card("corrections", &format!("{} / min", number(m.corrections.per_min, 1)), ""))
                (card("end to end p50", &format!("{} ms", number(get("latency_end_to_end_p50_ms"), 0)), ""))
                (card(
                    "failure windows",
                    &m.failures.len().to_string(),
                    if m.failures.iter().any(|f| f.severity == Severity::Error) { "bad" } else { "" },
                ))
            }
            @for d in &m.damage { p.bad { "Damage: " (d) } }

            h3 { "Failure windows" }
            @if m.failures.is_empty() {
                p { "None." }
            } @else {
                table {
                    tr { th { "from s" } th { "to s" } th { "severity" } th { "kind" } th { "what" } }
                    @for f in &m.failures {
                        @let severity = match f.severity { Severity::Error => "ERROR", Severity::Warn => "WARN" };
                        tr class=(severity) {
                            td.n { (number(f.start_s, 2)) }
                            td.n { (number(f.end_s, 2)) }
                            td { (severity) }
                            td { (f.kind) }
                            td { (f.reason) }
                        }
                    }
                }
            }

            h3 { "Plots" }
            @for plot in plots { (image(plot)) }

            h3 { "Corrections and time per action" }
            (table(&ACTION_HEADER, &action_rows(m), 1))
            p {
                "Reversals: roll " (number(m.corrections.roll_reversals_per_min, 1))
                " / min, yaw " (number(m.corrections.yaw_reversals_per_min, 1))
                " / min. Frames: " (m.frames.received) " received, " (m.frames.processed)
                " processed, " (m.frames.skipped) " skipped (pilot busy), " (m.frames.dropped)
                " dropped, " (m.frames.undecodable) " undecodable; "
                (number(m.frames.decision_rate_hz, 1)) " decisions/s."
            }
            h3 { "Smoothness of the commands and the motion" }
            // Values with words in them (the swings): read left to right, not as numbers.
            (table(&SMOOTHNESS_HEADER, &smoothness_rows(m), 2))

            h3 { "Latency per stage (ms)" }
            (table(&LATENCY_HEADER, &latency_rows(m), 1))
            p { "The paper: 0.21 s transmission + 0.08 s inference for both networks." }

            h3 { "Model accuracy against the truth" }
            @if accuracy.is_empty() {
                p { "No ground truth in this flight." }
            } @else {
                (table(&["", "frames", "MSE", "MAE", "MRE", "p95 error", "wrong side"], &accuracy, 1))
            }

            h3 { "Models" }
            (table(&["role", "file", "sha256"], &models, 3))
            @if let Some(pilot) = &meta.pilot {
                h3 { "Controller configuration" }
                pre { (pilot.controller_toml) }
            }
            @if let Some(sim) = &meta.sim {
                p {
                    "Simulated: corridor family " (sim.corridor_family) ", corridor "
                    (sim.corridor_index) ", seed " (sim.seed) ", wind σ " (sim.wind_mps) " m/s."
                }
            }

            @if meta.flight.source == "ros2" {
                @let extra = |k: &str| meta.flight.extra.get(k).cloned().unwrap_or_default();
                p {
                    @if extra("ros2_shadow") == "true" {
                        "Shadow flight over ROS 2 (nothing sent; what flew is on /cbl/flown_command): camera "
                    } @else {
                        "Live flight over ROS 2: camera "
                    }
                    code { (extra("ros2_topic")) } " (" (extra("ros2_type")) "), domain "
                    (extra("ros2_domain")) ", QoS " (extra("ros2_qos")) "; commands "
                    code { (extra("ros2_cmd_topic")) } ", land " code { (extra("ros2_land_topic")) } "."
                }
            }

            h3 { "All metrics" }
            details {
                summary { "every figure of " code { "cbl analyze --json" } }
                (table(&["metric", "value"], &all, 1))
            }

            h3 { "Open it in Rerun" }
            pre { "cbl rerun " (path) " --save " (rrd) "\nrerun " (rrd) }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn values_are_escaped_and_the_page_is_whole() {
        let evil = "<script>alert('x') & \"y\"</script>";
        let cell = super::table(&[evil], &[vec![evil.to_string(), "1".into()]], 1).into_string();
        assert!(!cell.contains("<script>"), "{cell}");
        assert!(cell.contains("&lt;script&gt;alert('x') &amp; &quot;y&quot;&lt;/script&gt;"));
        assert!(cell.contains("<td class=\"n\">1</td>"), "{cell}");
        let page = super::page(evil, None, &[]).into_string();
        assert!(page.starts_with("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"));
        assert!(page.ends_with("</main></body></html>\n"), "{page}");
        assert!(!page.contains("<script>"));
    }
}
