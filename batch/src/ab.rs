//! The answer of an A/B run: for each metric, the flights both variants ran, paired; the mean
//! and median of B − A with a seeded bootstrap confidence interval of the mean, how often B is
//! above, below or level with A, and the exact two-sided sign test.

use std::collections::BTreeMap;

use polars::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::{Error, Result};

/// How the statistics are computed.
#[derive(Debug, Clone, PartialEq)]
pub struct AbOptions {
    /// Bootstrap resamples.
    pub resamples: usize,
    /// Confidence level of the interval (0.95).
    pub confidence: f64,
    /// Seed of the resampling (the same seed gives the same interval).
    pub seed: u64,
    /// Break the pairs down by this row column too (`conditions`, `width_band`).
    pub by: Option<String>,
}

impl Default for AbOptions {
    fn default() -> Self {
        Self {
            resamples: 10_000,
            confidence: 0.95,
            seed: 1,
            by: None,
        }
    }
}

/// One metric, paired.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricAb {
    /// The metric (a name of `cbl analyze --json`).
    pub metric: String,
    /// The group (`all`, or a value of the `by` column).
    pub group: String,
    /// Flights with a value for both.
    pub n: usize,
    /// Mean of A.
    pub mean_a: f64,
    /// Mean of B.
    pub mean_b: f64,
    /// Mean of B − A.
    pub mean_delta: f64,
    /// Median of B − A.
    pub median_delta: f64,
    /// Bootstrap interval of the mean of B − A (percentile method).
    pub ci_low: f64,
    /// Its upper end.
    pub ci_high: f64,
    /// Pairs with B > A.
    pub b_higher: usize,
    /// Pairs with B < A.
    pub b_lower: usize,
    /// Pairs with B = A.
    pub ties: usize,
    /// Exact two-sided sign test of B > A against B < A (ties left out); 1 when all tie.
    pub sign_test_p: f64,
}

/// The A/B report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AbReport {
    /// Variant A.
    pub a: String,
    /// Variant B.
    pub b: String,
    /// Flights whose rows are `ok` for both.
    pub paired_flights: usize,
    /// Flights left out: failed or missing in A or B.
    pub unpaired_flights: usize,
    /// Resamples, confidence and seed used.
    pub resamples: usize,
    /// Confidence level.
    pub confidence: f64,
    /// Seed.
    pub seed: u64,
    /// Every metric, over all pairs and then per group.
    pub metrics: Vec<MetricAb>,
    /// The inference platforms (`inference.bits`) of A's ok rows, with how many rows each.
    pub platforms_a: std::collections::BTreeMap<String, usize>,
    /// The same for B.
    pub platforms_b: std::collections::BTreeMap<String, usize>,
}

impl AbReport {
    /// What a reader must know about the platforms, if anything: a variant whose rows were
    /// computed on several platforms (its numbers depend on which node ran which shard), or A
    /// and B computed on different ones (their difference includes the platform's, a few ULP
    /// of each estimate).
    pub fn platform_notes(&self) -> Vec<String> {
        let mut notes = Vec::new();
        let list = |p: &std::collections::BTreeMap<String, usize>| {
            p.iter()
                .map(|(k, n)| format!("{k} ({n})"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        for (name, p) in [(&self.a, &self.platforms_a), (&self.b, &self.platforms_b)] {
            if p.len() > 1 {
                notes.push(format!(
                    "variant {name} was computed on {} inference platforms: {}; its rows depend \
                     on which node ran which shard (plan with --engine exact, or \
                     --require-platform)",
                    p.len(),
                    list(p)
                ));
            }
        }
        if self.platforms_a.len() == 1
            && self.platforms_b.len() == 1
            && self.platforms_a.keys().next() != self.platforms_b.keys().next()
        {
            notes.push(format!(
                "A was computed on {} and B on {}: B − A includes the platforms' difference",
                list(&self.platforms_a),
                list(&self.platforms_b)
            ));
        }
        notes
    }
}

impl AbReport {
    /// The result of `metric` over all pairs.
    pub fn get(&self, metric: &str) -> Option<&MetricAb> {
        self.metrics
            .iter()
            .find(|m| m.metric == metric && m.group == "all")
    }
}

/// Exact two-sided sign test: P(|X − n/2| ≥ |k − n/2|) for X ~ Binomial(n = higher + lower,
/// ½), as 2 · P(X ≤ min) capped at 1.
pub fn sign_test(higher: usize, lower: usize) -> f64 {
    let n = higher + lower;
    if n == 0 {
        return 1.0;
    }
    let k = higher.min(lower);
    // Σ_{i ≤ k} C(n, i) / 2^n, with the binomial coefficients in logs.
    let ln_choose = |n: usize, i: usize| -> f64 {
        (1..=i)
            .map(|j| ((n - i + j) as f64).ln() - (j as f64).ln())
            .sum()
    };
    let tail: f64 = (0..=k)
        .map(|i| (ln_choose(n, i) - n as f64 * std::f64::consts::LN_2).exp())
        .sum();
    (2.0 * tail).min(1.0)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let at = |i: usize| s.get(i).copied().unwrap_or(f64::NAN);
    if n % 2 == 1 {
        at(n / 2)
    } else {
        0.5 * (at(n / 2 - 1) + at(n / 2))
    }
}

/// The `q` quantile of sorted `s` (linear between order statistics).
fn quantile(s: &[f64], q: f64) -> f64 {
    if s.is_empty() {
        return f64::NAN;
    }
    let pos = q * (s.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    let (a, b) = (
        s.get(lo).copied().unwrap_or(f64::NAN),
        s.get(hi).copied().unwrap_or(f64::NAN),
    );
    a + (b - a) * (pos - lo as f64)
}

/// Bootstrap interval of the mean of `d`: `resamples` means of `d` resampled with
/// replacement by a ChaCha8 stream seeded with `seed`, their (1 ± confidence)/2 quantiles.
pub fn bootstrap_mean_ci(d: &[f64], resamples: usize, confidence: f64, seed: u64) -> (f64, f64) {
    if d.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = d.len();
    let mut means: Vec<f64> = (0..resamples.max(1))
        .map(|_| {
            let sum: f64 = (0..n)
                .map(|_| d.get(rng.random_range(0..n)).copied().unwrap_or(0.0))
                .sum();
            sum / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let tail = (1.0 - confidence) / 2.0;
    (quantile(&means, tail), quantile(&means, 1.0 - tail))
}

/// The statistics of paired values (a, b).
fn paired(metric: &str, group: &str, pairs: &[(f64, f64)], o: &AbOptions) -> MetricAb {
    let a: Vec<f64> = pairs.iter().map(|p| p.0).collect();
    let b: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let d: Vec<f64> = pairs.iter().map(|(a, b)| b - a).collect();
    let higher = d.iter().filter(|x| **x > 0.0).count();
    let lower = d.iter().filter(|x| **x < 0.0).count();
    let (ci_low, ci_high) = bootstrap_mean_ci(&d, o.resamples, o.confidence, o.seed);
    MetricAb {
        metric: metric.to_string(),
        group: group.to_string(),
        n: d.len(),
        mean_a: mean(&a),
        mean_b: mean(&b),
        mean_delta: mean(&d),
        median_delta: median(&d),
        ci_low,
        ci_high,
        b_higher: higher,
        b_lower: lower,
        ties: d.len() - higher - lower,
        sign_test_p: sign_test(higher, lower),
    }
}

/// One variant's `ok` rows: flight → (group, metric values).
type Side = BTreeMap<String, (String, BTreeMap<String, f64>)>;

/// A column as text (`-` for nulls).
pub(crate) fn strings(rows: &DataFrame, name: &str) -> Result<Vec<String>> {
    let col = rows.column(name)?.cast(&DataType::String)?;
    let s = col.str()?;
    Ok((0..s.len())
        .map(|i| s.get(i).unwrap_or("-").to_string())
        .collect())
}

/// A column as numbers.
fn floats(rows: &DataFrame, name: &str) -> Result<Vec<Option<f64>>> {
    let col = rows.column(name)?.cast(&DataType::Float64)?;
    let f = col.f64()?;
    Ok((0..f.len()).map(|i| f.get(i)).collect())
}

/// The corridor width in 0.5 m bands, `2.0–2.5 m`; `-` when unknown.
fn width_band(width_m: Option<f64>) -> String {
    match width_m.filter(|w| w.is_finite()) {
        Some(w) => {
            let lo = (w / 0.5).floor() * 0.5;
            format!("{lo:.1}–{:.1} m", lo + 0.5)
        }
        None => "-".into(),
    }
}

/// The groups pairs can be broken down by.
pub const GROUPS: [&str; 2] = ["conditions", "width_band"];

fn side(rows: &DataFrame, variant: &str, metrics: &[String], by: Option<&str>) -> Result<Side> {
    let (variants, flights, statuses) = (
        strings(rows, "variant")?,
        strings(rows, "flight")?,
        strings(rows, "status")?,
    );
    let groups: Vec<String> = match by {
        Some("width_band") => floats(rows, "corridor_width_m")?
            .into_iter()
            .map(width_band)
            .collect(),
        Some(col) => strings(rows, col)?,
        None => vec!["all".into(); rows.height()],
    };
    let mut values: BTreeMap<&str, Vec<Option<f64>>> = BTreeMap::new();
    for m in metrics {
        values.insert(m, floats(rows, m)?);
    }
    let mut out = Side::new();
    for i in 0..rows.height() {
        let (Some(v), Some(s)) = (variants.get(i), statuses.get(i)) else {
            continue;
        };
        if v != variant || s != "ok" {
            continue;
        }
        let mut m = BTreeMap::new();
        for (name, col) in &values {
            if let Some(Some(x)) = col.get(i)
                && x.is_finite()
            {
                m.insert((*name).to_string(), *x);
            }
        }
        let flight = flights.get(i).cloned().unwrap_or_default();
        let group = groups.get(i).cloned().unwrap_or_default();
        out.insert(flight, (group, m));
    }
    Ok(out)
}

/// The platforms of `variant`'s ok rows (none for rows written before platforms were).
fn platforms_of(
    rows: &DataFrame,
    variant: &str,
) -> Result<std::collections::BTreeMap<String, usize>> {
    let mut out = std::collections::BTreeMap::new();
    if rows.column("platform").is_err() {
        return Ok(out);
    }
    let (variants, statuses, platforms) = (
        strings(rows, "variant")?,
        strings(rows, "status")?,
        strings(rows, "platform")?,
    );
    for ((v, s), p) in variants.iter().zip(&statuses).zip(platforms) {
        if v == variant && s == "ok" && !p.is_empty() {
            *out.entry(p).or_default() += 1;
        }
    }
    Ok(out)
}

/// The A/B of variants `a` and `b` over a run's rows (every metric of [`analysis::scalar_names`]),
/// pairs by flight.
pub fn ab(rows: &DataFrame, a: &str, b: &str, options: &AbOptions) -> Result<AbReport> {
    let variants = strings(rows, "variant")?;
    for v in [a, b] {
        if !variants.iter().any(|x| x == v) {
            let mut known: Vec<&String> = variants.iter().collect();
            known.sort();
            known.dedup();
            return Err(Error::Input(format!(
                "no rows of variant {v:?} (the run has {})",
                known
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    if let Some(by) = &options.by
        && !GROUPS.contains(&by.as_str())
    {
        return Err(Error::Input(format!(
            "--by {by:?}: pairs break down by {}",
            GROUPS.join(" or ")
        )));
    }
    let metrics = analysis::scalar_names();
    let by = options.by.as_deref();
    let (sa, sb) = (side(rows, a, &metrics, by)?, side(rows, b, &metrics, by)?);
    // Every flight either variant has a row for, failed or not.
    let flights = strings(rows, "flight")?;
    let all_flights: std::collections::BTreeSet<&String> = variants
        .iter()
        .zip(&flights)
        .filter(|(v, _)| *v == a || *v == b)
        .map(|(_, f)| f)
        .collect();
    let both: Vec<&String> = sa.keys().filter(|f| sb.contains_key(*f)).collect();
    let mut report = AbReport {
        a: a.to_string(),
        b: b.to_string(),
        paired_flights: both.len(),
        unpaired_flights: all_flights.len() - both.len(),
        resamples: options.resamples,
        confidence: options.confidence,
        seed: options.seed,
        metrics: Vec::new(),
        platforms_a: platforms_of(rows, a)?,
        platforms_b: platforms_of(rows, b)?,
    };
    let mut groups: Vec<String> = both
        .iter()
        .filter_map(|f| sa.get(*f).map(|(g, _)| g.clone()))
        .collect();
    groups.sort();
    groups.dedup();
    for metric in &metrics {
        let pairs_in = |group: Option<&str>| -> Vec<(f64, f64)> {
            both.iter()
                .filter_map(|f| {
                    let (ga, ma) = sa.get(*f)?;
                    let (_, mb) = sb.get(*f)?;
                    if group.is_some_and(|g| g != ga) {
                        return None;
                    }
                    Some((*ma.get(metric)?, *mb.get(metric)?))
                })
                .collect()
        };
        let all = pairs_in(None);
        if all.is_empty() {
            continue;
        }
        report.metrics.push(paired(metric, "all", &all, options));
        if by.is_some() {
            for g in &groups {
                let pairs = pairs_in(Some(g));
                if !pairs.is_empty() {
                    report.metrics.push(paired(metric, g, &pairs, options));
                }
            }
        }
    }
    Ok(report)
}

/// The metrics a reviewer reads first (`cbl ab` and the run report show these by default).
pub const HEADLINE_METRICS: [&str; 10] = [
    "success",
    "crashed",
    "truth_time_near_cbl_share",
    "time_near_cbl_share",
    "corrections_per_min",
    "roll_reversals_per_min",
    "theta_mae_deg",
    "theta_wrong_side_share",
    "latency_end_to_end_p50_ms",
    "failure_windows",
];

/// The report's rows of the metrics a reviewer reads first, as text cells: metric, group, n,
/// mean A, mean B, mean Δ, [CI], median Δ, B>A/B<A/=, p.
pub fn ab_table(report: &AbReport, metrics: &[&str]) -> Vec<Vec<String>> {
    let f = |v: f64| {
        if v.is_finite() {
            format!("{v:.4}")
        } else {
            "-".into()
        }
    };
    report
        .metrics
        .iter()
        .filter(|m| metrics.is_empty() || metrics.contains(&m.metric.as_str()))
        .map(|m| {
            vec![
                m.metric.clone(),
                m.group.clone(),
                m.n.to_string(),
                f(m.mean_a),
                f(m.mean_b),
                f(m.mean_delta),
                format!("[{}, {}]", f(m.ci_low), f(m.ci_high)),
                f(m.median_delta),
                format!("{}/{}/{}", m.b_higher, m.b_lower, m.ties),
                format!("{:.4}", m.sign_test_p),
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sign_test_by_hand() {
        // 5 of 5 higher: 2 · (1/32).
        assert!((sign_test(5, 0) - 0.0625).abs() < 1e-12);
        // 8 vs 2: 2 · (1 + 10 + 45) / 1024 = 0.109375.
        assert!((sign_test(8, 2) - 0.109375).abs() < 1e-12);
        assert!((sign_test(2, 8) - 0.109375).abs() < 1e-12);
        // Balanced, or nothing but ties: no evidence.
        assert_eq!(sign_test(3, 3), 1.0);
        assert_eq!(sign_test(0, 0), 1.0);
        // 20 vs 0: 2 / 2^20.
        assert!((sign_test(20, 0) - 2.0 / 1_048_576.0).abs() < 1e-15);
    }

    #[test]
    fn the_bootstrap_interval_matches_the_exact_bootstrap_distribution() {
        // For d = [1, 2, 6] the bootstrap distribution of the mean is exact over the 27
        // equally likely resamples: its 2.5 % and 97.5 % points are 1.0 and 6.0 (more than
        // 2.5 % of resamples are all-1 or all-6: 1/27 each), and 2.5 lies in the middle.
        let (lo, hi) = bootstrap_mean_ci(&[1.0, 2.0, 6.0], 20_000, 0.95, 7);
        assert!(
            (lo - 1.0).abs() < 1e-9 && (hi - 6.0).abs() < 1e-9,
            "{lo} {hi}"
        );
        // 80 % interval: the 10 % and 90 % points of the 27 resample means, by enumeration.
        let d = [1.0, 2.0, 6.0];
        let mut exact: Vec<f64> = Vec::new();
        for i in 0..3 {
            for j in 0..3 {
                for k in 0..3 {
                    exact.push((d[i] + d[j] + d[k]) / 3.0);
                }
            }
        }
        exact.sort_by(f64::total_cmp);
        let cdf = |x: f64| exact.iter().filter(|m| **m <= x + 1e-12).count() as f64 / 27.0;
        let (lo, hi) = bootstrap_mean_ci(&d, 50_000, 0.80, 3);
        assert!(cdf(lo) >= 0.09 && cdf(lo - 1e-6) <= 0.11, "{lo}");
        assert!(cdf(hi) >= 0.89 && cdf(hi - 1e-6) <= 0.91, "{hi}");
        // The same seed, the same interval; constant differences, a point.
        assert_eq!(
            bootstrap_mean_ci(&d, 1000, 0.95, 9),
            bootstrap_mean_ci(&d, 1000, 0.95, 9)
        );
        assert_eq!(bootstrap_mean_ci(&[0.5; 10], 500, 0.95, 1), (0.5, 0.5));
    }

    fn rows() -> DataFrame {
        // Three flights × two variants, plus a failed B row and an A-only flight.
        let n = |v: &[Option<f64>]| v.to_vec();
        let mut columns = vec![
            Column::new("variant".into(), ["a", "a", "a", "a", "b", "b", "b", "b"]),
            Column::new(
                "flight".into(),
                ["f1", "f2", "f3", "f4", "f1", "f2", "f3", "f4"],
            ),
            Column::new(
                "status".into(),
                ["ok", "ok", "ok", "ok", "ok", "ok", "ok", "failed"],
            ),
            Column::new(
                "conditions".into(),
                ["w0", "w0", "w1", "w1", "w0", "w0", "w1", "w1"],
            ),
            Column::new(
                "corridor_width_m".into(),
                n(&[
                    Some(2.2),
                    Some(2.3),
                    Some(2.7),
                    None,
                    Some(2.2),
                    Some(2.3),
                    Some(2.7),
                    None,
                ]),
            ),
        ];
        for name in analysis::scalar_names() {
            let values: Vec<Option<f64>> = if name == "truth_time_near_cbl_share" {
                n(&[
                    Some(0.5),
                    Some(0.6),
                    Some(0.7),
                    Some(0.1),
                    Some(0.6),
                    Some(0.9),
                    Some(0.6),
                    None,
                ])
            } else if name == "corrections_per_min" {
                n(&[
                    Some(10.0),
                    Some(20.0),
                    Some(30.0),
                    Some(1.0),
                    Some(10.0),
                    Some(20.0),
                    Some(30.0),
                    None,
                ])
            } else {
                vec![None; 8]
            };
            columns.push(Column::new(name.as_str().into(), values));
        }
        DataFrame::new(8, columns).unwrap()
    }

    #[test]
    fn pairs_by_flight_with_statistics_by_hand() {
        let r = ab(&rows(), "a", "b", &AbOptions::default()).unwrap();
        // f4 failed in B: three pairs.
        assert_eq!((r.paired_flights, r.unpaired_flights), (3, 1));
        let t = r.get("truth_time_near_cbl_share").unwrap();
        // Δ = 0.1, 0.3, −0.1: mean 0.1, median 0.1, 2 higher, 1 lower, p = 2·(1+3)/8 = 1.
        assert_eq!(t.n, 3);
        assert!((t.mean_delta - 0.1).abs() < 1e-12 && (t.median_delta - 0.1).abs() < 1e-12);
        assert!((t.mean_a - 0.6).abs() < 1e-12 && (t.mean_b - 0.7).abs() < 1e-12);
        assert_eq!((t.b_higher, t.b_lower, t.ties), (2, 1, 0));
        assert!((t.sign_test_p - 1.0).abs() < 1e-12);
        assert!(t.ci_low <= t.mean_delta && t.mean_delta <= t.ci_high);
        assert!(t.ci_low >= -0.1 - 1e-12 && t.ci_high <= 0.3 + 1e-12);
        let c = r.get("corrections_per_min").unwrap();
        assert_eq!(
            (c.ties, c.mean_delta, c.ci_low, c.ci_high),
            (3, 0.0, 0.0, 0.0)
        );
        // Metrics no flight has are left out.
        assert!(r.get("theta_mae_deg").is_none());
        // By conditions: w0 has f1, f2; w1 has f3.
        let by = ab(
            &rows(),
            "a",
            "b",
            &AbOptions {
                by: Some("conditions".into()),
                ..AbOptions::default()
            },
        )
        .unwrap();
        let groups: Vec<(&str, usize)> = by
            .metrics
            .iter()
            .filter(|m| m.metric == "truth_time_near_cbl_share")
            .map(|m| (m.group.as_str(), m.n))
            .collect();
        assert_eq!(groups, [("all", 3), ("w0", 2), ("w1", 1)]);
        let width = ab(
            &rows(),
            "a",
            "b",
            &AbOptions {
                by: Some("width_band".into()),
                ..AbOptions::default()
            },
        )
        .unwrap();
        let bands: Vec<&str> = width
            .metrics
            .iter()
            .filter(|m| m.metric == "corrections_per_min" && m.group != "all")
            .map(|m| m.group.as_str())
            .collect();
        assert_eq!(bands, ["2.0–2.5 m", "2.5–3.0 m"]);
        assert!(ab(&rows(), "a", "c", &AbOptions::default()).is_err());
    }
}
