//! A flight's metrics as rows of text, the way `cbl analyze` prints them and `cbl report` lays
//! them out: one row per action, one row per latency stage beside the paper's figures.

use crate::metrics::FlightMetrics;
use crate::table::STAGES;

/// The paper's measured latencies, ms: transmission 0.21 s, and end to end with 0.08 s of
/// inference for both networks.
pub const PAPER_LATENCY_MS: [(&str, f64); 2] = [("transmission", 210.0), ("end_to_end", 290.0)];

/// Columns of [`action_rows`].
pub const ACTION_HEADER: [&str; 7] = [
    "action",
    "episodes",
    "per min",
    "mean s",
    "longest s",
    "time s",
    "share",
];

/// A share as a percentage with one decimal, `12.3 %`.
pub fn percent(share: f64) -> String {
    format!("{:.1} %", 100.0 * share)
}

/// One row per action: episodes, per minute, mean and longest episode, time, share of the flight.
pub fn action_rows(m: &FlightMetrics) -> Vec<Vec<String>> {
    m.corrections
        .by_action
        .iter()
        .map(|(name, e)| {
            vec![
                name.clone(),
                e.count.to_string(),
                format!("{:.1}", e.per_min),
                format!("{:.2}", e.mean_s),
                format!("{:.2}", e.longest_s),
                format!("{:.1}", e.total_s),
                percent(e.share),
            ]
        })
        .collect()
}

/// Columns of [`latency_rows`].
pub const LATENCY_HEADER: [&str; 8] =
    ["stage", "n", "mean ms", "p50", "p95", "p99", "max", "paper"];

/// One row per stage with a latency, in pipeline order: n, mean, p50, p95, p99, max (ms) and
/// the paper's figure where it gives one.
pub fn latency_rows(m: &FlightMetrics) -> Vec<Vec<String>> {
    STAGES
        .iter()
        .filter_map(|stage| {
            let name = stage.trim_end_matches("_ms");
            let q = m.latency.get(name)?;
            let paper = PAPER_LATENCY_MS
                .iter()
                .find(|(stage, _)| *stage == name)
                .map(|(_, ms)| format!("{ms:.0}"))
                .unwrap_or_default();
            Some(vec![
                name.to_string(),
                q.n.to_string(),
                format!("{:.1}", q.mean_ms),
                format!("{:.1}", q.p50_ms),
                format!("{:.1}", q.p95_ms),
                format!("{:.1}", q.p99_ms),
                format!("{:.1}", q.max_ms),
                paper,
            ])
        })
        .collect()
}

/// Columns of [`smoothness_rows`].
pub const SMOOTHNESS_HEADER: [&str; 2] = ["measure", "value"];

/// The smoothness of the commands and the motion, one measure per row (`cbl analyze --help`
/// defines them).
pub fn smoothness_rows(m: &FlightMetrics) -> Vec<Vec<String>> {
    let s = &m.smoothness;
    let mut rows = vec![
        vec![
            "action changes".into(),
            format!("{:.2} / s", s.action_changes_per_s),
        ],
        vec![
            "command changes".into(),
            format!("{:.2} / s", s.command_changes_per_s),
        ],
        vec![
            "roll variation (Σ |Δroll|)".into(),
            format!("{:.3} / s", s.roll_variation_per_s),
        ],
        vec![
            "at the roll or yaw limit".into(),
            percent(s.saturated_share),
        ],
    ];
    let swing = |w: &crate::Swing, unit: &str, digits: usize| {
        let mut text = format!(
            "RMS {:.digits$}{unit}, peak {:.digits$}{unit}",
            w.rms, w.peak
        );
        if let Some(p) = w.period_s {
            text.push_str(&format!(
                ", period {p:.1} s, amplitude {:.digits$}{unit}, periodicity {:.2}",
                w.amplitude, w.periodicity
            ));
        }
        text
    };
    if let Some(w) = &s.lateral_m {
        rows.push(vec!["lateral swing y (truth)".into(), swing(w, " m", 3)]);
    }
    if let Some(w) = &s.theta_deg {
        rows.push(vec!["θ − 90° swing (estimates)".into(), swing(w, "°", 2)]);
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_follow_the_pipeline_and_carry_the_papers_figures() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../samples/flights/synthetic.mcap");
        let (_, m) = crate::analyze_file(&path, &[]).unwrap();
        let rows = latency_rows(&m);
        assert!(rows.iter().all(|r| r.len() == LATENCY_HEADER.len()));
        let stages: Vec<&str> = rows.iter().map(|r| r[0].as_str()).collect();
        let order: Vec<&str> = STAGES
            .iter()
            .map(|s| s.trim_end_matches("_ms"))
            .filter(|s| stages.contains(s))
            .collect();
        assert_eq!(stages, order);
        let e2e = rows.iter().find(|r| r[0] == "end_to_end").unwrap();
        assert_eq!(e2e[7], "290");
        for row in rows
            .iter()
            .filter(|r| r[0] != "end_to_end" && r[0] != "transmission")
        {
            assert_eq!(row[7], "", "{row:?}");
        }
        let actions = action_rows(&m);
        assert!(!actions.is_empty());
        assert!(
            actions
                .iter()
                .all(|r| r.len() == ACTION_HEADER.len() && r[6].ends_with(" %"))
        );
        assert_eq!(percent(0.1234), "12.3 %");
    }
}
