//! `cbl ab`: the paired answer of a batch run — B against A, flight by flight, with confidence.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::inputs::{Take, flight_files};
use crate::shared::output::{print_json, table};
use crate::shared::terminal::{errln, escape, outln};

/// Variant B against A over a batch run (or two directories of flights): paired differences,
/// confidence intervals, sign tests.
#[derive(clap::Args)]
#[command(after_help = "\
For every metric (the names of `cbl analyze --json`), the flights both variants ran without \
failing are paired: mean A, mean B, the mean of B − A with a seeded bootstrap confidence \
interval (percentile method), the median of B − A, how many flights B is above / below / \
level with A, and the exact two-sided sign test p-value (ties left out). --by breaks the \
pairs down by the flights' conditions (wind, vehicle model) or corridor width band.

`cbl ab DIR_A DIR_B` compares two plain sets of flights (directories or files; earlier \
replays included) instead of a run: each flight is analysed and paired by its source flight \
(a replay's or re-fly's cbl.replay source sha256, else the file's own sha256), so the \
originals pair with their replays, or the replays of one source through A with those through B.

--fail-if \"METRIC.STAT OP VALUE\" (repeatable), STAT one of delta (the mean of B − A), \
ci_low, ci_high, median, p: e.g. \"truth_time_near_cbl_share.ci_high < 0\" (B is surely \
worse), \"crashed.delta > 0\". Exit codes: 0 success, 1 error, 2 bad usage, 4 a --fail-if \
condition held.")]
pub struct Args {
    /// The batch run (its rows; `cbl batch merge` is not needed), or DIR_A DIR_B.
    #[arg(required = true, num_args = 1..=2, value_name = "RUN | DIR_A DIR_B")]
    inputs: Vec<PathBuf>,
    /// Variant A of a run (the baseline).
    #[arg(long)]
    a: Option<String>,
    /// Variant B of a run (the candidate).
    #[arg(long)]
    b: Option<String>,
    /// Break the pairs down by `conditions` or `width_band`.
    #[arg(long, value_name = "COLUMN")]
    by: Option<String>,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u32).range(100..=10_000_000))]
    resamples: u32,
    /// Confidence level of the intervals.
    #[arg(long, default_value_t = 0.95)]
    confidence: f64,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Show every metric (default: the ones a reviewer reads first).
    #[arg(long)]
    all: bool,
    /// Exit 4 when this condition holds (repeatable).
    #[arg(long = "fail-if", value_name = "CONDITION")]
    fail_if: Vec<String>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// A `--fail-if` gate: `METRIC.STAT OP VALUE`, parsed as `cbl compare`'s conditions.
struct Gate {
    condition: analysis::Condition,
    metric: String,
    stat: String,
}

fn parse_gate(text: &str) -> Result<Gate> {
    let condition = analysis::Condition::parse(text)?;
    let Some((metric, stat)) = condition.metric.rsplit_once('.') else {
        bail!("--fail-if {text:?}: expected METRIC.STAT (delta, ci_low, ci_high, median, p)");
    };
    if !["delta", "ci_low", "ci_high", "median", "p"].contains(&stat) {
        bail!("--fail-if {text:?}: STAT is delta, ci_low, ci_high, median or p");
    }
    if !analysis::scalar_names().iter().any(|m| m == metric) {
        bail!("--fail-if {text:?}: no metric {metric:?}");
    }
    Ok(Gate {
        metric: metric.to_string(),
        stat: stat.to_string(),
        condition,
    })
}

fn holds(g: &Gate, r: &batch::AbReport) -> Result<bool> {
    let Some(m) = r.get(&g.metric) else {
        bail!(
            "--fail-if {:?}: no flight has {} in both variants",
            g.condition.text,
            g.metric
        );
    };
    let x = match g.stat.as_str() {
        "delta" => m.mean_delta,
        "ci_low" => m.ci_low,
        "ci_high" => m.ci_high,
        "median" => m.median_delta,
        _ => m.sign_test_p,
    };
    Ok(g.condition.test(x))
}

/// Runs `cbl ab`.
pub fn run(args: Args) -> Result<Outcome> {
    if !(args.confidence > 0.0 && args.confidence < 1.0) {
        bail!("--confidence must be between 0 and 1");
    }
    let gates = args
        .fail_if
        .iter()
        .map(|g| parse_gate(g))
        .collect::<Result<Vec<_>>>()?;
    let options = batch::AbOptions {
        resamples: args.resamples as usize,
        confidence: args.confidence,
        seed: args.seed,
        by: args.by.clone(),
    };
    let report = match args.inputs.as_slice() {
        [run] => {
            let (Some(a), Some(b)) = (&args.a, &args.b) else {
                bail!("a run's A/B names its variants: --a NAME --b NAME");
            };
            let Some(rows) = batch::read_rows(run)? else {
                bail!(
                    "{}: no rows yet (run its shards with `cbl batch run`)",
                    run.display()
                );
            };
            batch::ab(&rows, a, b, &options)?
        }
        [dir_a, dir_b] => {
            if args.a.is_some() || args.b.is_some() {
                bail!("--a and --b name a run's variants; two directories are A and B");
            }
            let a = flight_files(std::slice::from_ref(dir_a), Take::AllFlights)?;
            let b = flight_files(std::slice::from_ref(dir_b), Take::AllFlights)?;
            let rows = batch::rows_of_flights(&a, &b)?;
            let mut r = batch::ab(&rows, "a", "b", &options)?;
            r.a = dir_a.display().to_string();
            r.b = dir_b.display().to_string();
            r
        }
        _ => bail!("give a batch run, or two directories of flights"),
    };
    let mut failed = Vec::new();
    for g in &gates {
        if holds(g, &report)? {
            failed.push(g.condition.text.clone());
        }
    }
    let notes = report.platform_notes();
    if args.json {
        let mut v = serde_json::to_value(&report)?;
        v["failed_conditions"] = json!(failed);
        v["platform_notes"] = json!(notes);
        print_json(&v)?;
    } else {
        outln!(
            "B {} against A {}: {} flights paired, {} left out (failed or missing in one)",
            escape(&report.b),
            escape(&report.a),
            report.paired_flights,
            report.unpaired_flights
        );
        let ci = format!("{:.0} % CI of the mean Δ", 100.0 * report.confidence);
        let mut t = table(&[
            "metric", "group", "n", "mean A", "mean B", "mean Δ", &ci, "median Δ", "B>/B</=",
            "sign p",
        ]);
        let shown: &[&str] = if args.all {
            &[]
        } else {
            &batch::ab::HEADLINE_METRICS
        };
        for row in batch::ab_table(&report, shown) {
            t.add_row(row.iter().map(|c| escape(c).into_owned()).collect::<Vec<_>>());
        }
        outln!("{t}");
        outln!(
            "  Δ = B − A per flight; bootstrap {} resamples, seed {}; sign test exact, two-sided",
            report.resamples,
            report.seed
        );
        if let (Some((pa, _)), Some((pb, _))) = (
            report.platforms_a.first_key_value(),
            report.platforms_b.first_key_value(),
        ) && notes.is_empty()
        {
            outln!(
                "  platform   A {}, B {}",
                escape(pa),
                escape(pb)
            );
        }
    }
    for note in &notes {
        errln!("cbl: note: {}", escape(note));
    }
    if !failed.is_empty() {
        for f in &failed {
            errln!("cbl: condition held: {}", escape(f));
        }
        return Ok(Outcome::ConditionFailed);
    }
    Ok(Outcome::Clean)
}
