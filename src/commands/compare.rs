//! `cbl compare`: two runs of a flight frame by frame, with CI gates.

use std::path::PathBuf;

use analysis::{Comparison, Condition};
use analysis::tables::percent as pct;
use anyhow::Result;
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::analysed::{ThresholdArgs, warn_damage};
use crate::shared::output::{print_json, table};
use crate::shared::terminal::{errln, escape, outln};

/// Compare two runs of a flight (or a shadow flight with what flew) frame by frame; gate on
/// conditions.
#[derive(clap::Args)]
#[command(
    after_help = "Compares run B with run A frame by frame (on frame_seq): every metric \
side by side with its delta (B − A), the estimate differences, the share of decisions that \
agree, and every divergence segment (consecutive frames decided differently) with its times.

With one file, a shadow flight (`cbl fly --source ros2:TOPIC --shadow`): A is what really \
flew (each processed frame paired with the last flown command that arrived before the next \
frame), B this pilot's decisions.

--fail-if \"METRIC OP VALUE\" (repeatable) tests run B's value, or B − A with a delta. prefix: \
e.g. \"time_near_cbl_share < 0.8\", \"delta.corrections_per_min > 5\", \"command_agreement < \
0.9\", \"crashed == 1\". Metric names are the keys of `--json` \"metrics\".

Exit codes: 0 success, 1 error, 2 bad usage, 3 compared but a file was damaged, 4 a --fail-if \
condition held."
)]
pub struct Args {
    /// Run A (e.g. the original), or a shadow flight alone.
    a: PathBuf,
    /// Run B (e.g. the replay or the candidate); absent for a shadow flight.
    b: Option<PathBuf>,
    #[command(flatten)]
    thresholds: ThresholdArgs,
    /// Exit 4 when this condition holds (repeatable).
    #[arg(long = "fail-if", value_name = "CONDITION")]
    fail_if: Vec<String>,
    /// Write the two runs overlaid (θ, d, command bands) as a PNG into DIR.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Print the comparison as JSON.
    #[arg(long)]
    json: bool,
}

fn print_comparison(c: &Comparison) {
    outln!("A  {}\nB  {}", escape(&c.a), escape(&c.b));
    if !c.same_flight {
        outln!("(the two runs are not of the same flight: frame alignment may mean little)");
    }
    // The figures a reviewer reads first; `--json` has every one.
    const SHOWN: [&str; 21] = [
        "success",
        "crashed",
        "landed",
        "duration_s",
        "distance_m",
        "time_near_cbl_share",
        "truth_time_near_cbl_share",
        "corrections_per_min",
        "roll_reversals_per_min",
        "yaw_reversals_per_min",
        "action_changes_per_s",
        "roll_variation_per_s",
        "saturated_share",
        "lateral_swing_amplitude_m",
        "frames_processed",
        "decision_rate_hz",
        "latency_end_to_end_p50_ms",
        "latency_end_to_end_p95_ms",
        "theta_mae_deg",
        "theta_wrong_side_share",
        "failure_windows",
    ];
    let mut t = table(&["metric", "A", "B", "B − A"]);
    let f = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into());
    for k in SHOWN {
        if let Some(s) = c.metrics.get(k) {
            t.add_row(vec![k.to_string(), f(s.a), f(s.b), f(s.delta)]);
        }
    }
    outln!("{t}");
    outln!("  ({} metrics in all with --json)", c.metrics.len());
    outln!(
        "  estimates   {} frames in both; |Δθ| mean {} max {} deg; |Δd| mean {} max {}",
        c.frames_both,
        f(c.theta_diff_mae_deg),
        f(c.theta_diff_max_deg),
        f(c.d_diff_mae),
        f(c.d_diff_max)
    );
    outln!(
        "  commands    {} decided in both, {} agree",
        c.decisions_both,
        c.command_agreement.map(pct).unwrap_or_else(|| "-".into())
    );
    match &c.first_divergence {
        None => outln!("  divergence  none"),
        Some(d) => {
            outln!(
                "  divergence  first at frame {} ({:.2} s: A {} vs B {}); {} segments",
                d.first_frame,
                d.start_s,
                d.actions.0,
                d.actions.1,
                c.divergences.len()
            );
            for d in c.divergences.iter().take(20) {
                outln!(
                    "    frames {:>6}–{:<6} {:7.2}–{:7.2} s  A {} / B {}",
                    d.first_frame, d.last_frame, d.start_s, d.end_s, d.actions.0, d.actions.1
                );
            }
            if c.divergences.len() > 20 {
                outln!("    … and {} more (see --json)", c.divergences.len() - 20);
            }
        }
    }
}

/// Runs `cbl compare`.
pub fn run(args: Args) -> Result<Outcome> {
    args.thresholds.pairs()?;
    let conditions: Vec<Condition> = args
        .fail_if
        .iter()
        .map(|c| Condition::parse(c))
        .collect::<analysis::Result<_>>()?;
    let (fa, ma, fb, mb, shadow) = match &args.b {
        Some(b) => {
            let (fa, ma) = args.thresholds.analyse(&args.a)?;
            let (fb, mb) = args.thresholds.analyse(b)?;
            (fa, ma, fb, mb, None)
        }
        None => {
            let (fb, mut mb) = args.thresholds.analyse(&args.a)?;
            let run = analysis::shadow::flown_run(&fb)?;
            let thresholds = analysis::Thresholds::for_flight(&fb)
                .with_sets(&args.thresholds.pairs()?)?;
            let mut ma = analysis::analyze(&run.flight, &thresholds).map_err(|source| {
                analysis::Error::Analysis {
                    path: args.a.clone(),
                    source: Box::new(source),
                }
            })?;
            ma.file = format!("{} (flown)", ma.file);
            mb.file = format!("{} (shadow)", mb.file);
            let counts = (run.paired, run.before_first, run.unmatched);
            (run.flight, ma, fb, mb, Some(counts))
        }
    };
    let damaged = warn_damage(&ma) | warn_damage(&mb);
    let c = analysis::compare(&fa, &ma, &fb, &mb);
    if let Some(dir) = &args.plot {
        let png = analysis::plot::plot_comparison(&fa, &ma, &fb, &mb, dir)?;
        errln!("cbl: wrote {}", png.display());
    }
    let mut failed = Vec::new();
    for cond in &conditions {
        if cond.holds(&c)? {
            failed.push(cond.text.clone());
        }
    }
    if args.json {
        let mut v = serde_json::to_value(&c)?;
        v["failed_conditions"] = json!(failed);
        if let Some((paired, before_first, unmatched)) = shadow {
            v["shadow"] = json!({
                "paired": paired,
                "before_first_flown": before_first,
                "flown_not_an_action": unmatched,
            });
        }
        print_json(&v)?;
    } else {
        print_comparison(&c);
        if let Some((paired, before_first, unmatched)) = shadow {
            outln!(
                "  shadow      {paired} decisions paired with a flown command; {before_first} \
                 before the first flown; {unmatched} with a flown command Algorithm 1 never \
                 gives (left out)"
            );
        }
    }
    if !failed.is_empty() {
        for f in &failed {
            errln!("cbl: condition held: {f}");
        }
        return Ok(Outcome::ConditionFailed);
    }
    Ok(Outcome::lost_if(damaged))
}
