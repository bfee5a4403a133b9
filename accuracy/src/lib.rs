//! The paper's accuracy metrics (Tables 2 and 3: MSE, MAE, MRE) and more that say what they
//! mean, as one pure function: `cbl eval` (models on a dataset) and flight analysis (estimates
//! against ground truth) share it, so their figures mean the same.
//!
//! ```
//! let m = accuracy::metrics(&[1.0, 2.0], &[1.0, 1.5], &[0.25, 1.0]);
//! assert_eq!(m.mae, 0.25);
//! assert_eq!(m.within, vec![(0.25, 0.5), (1.0, 1.0)]);
//! ```
#![deny(missing_docs)]
// Metrics over whatever estimates a flight holds: no hidden panics (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

/// Accuracy figures of predictions against labels.
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics {
    /// Samples.
    pub n: usize,
    /// Mean squared error.
    pub mse: f64,
    /// Mean absolute error.
    pub mae: f64,
    /// Mean relative error, |ŷ − y| / |y|.
    pub mre: f64,
    /// Root mean squared error.
    pub rmse: f64,
    /// Median absolute error.
    pub median_ae: f64,
    /// 95th percentile of the absolute error.
    pub p95_ae: f64,
    /// Share of samples with |ŷ − y| ≤ each threshold.
    pub within: Vec<(f64, f64)>,
    /// Non-finite predictions (counted as errors of infinite size in the shares).
    pub non_finite: usize,
}

/// The metrics of `predicted` against `truth`, with the shares within `thresholds`.
pub fn metrics(predicted: &[f64], truth: &[f64], thresholds: &[f64]) -> Metrics {
    let n = predicted.len().min(truth.len());
    let mut abs: Vec<f64> = Vec::with_capacity(n);
    let (mut se, mut re, mut non_finite) = (0.0, 0.0, 0);
    for (p, t) in predicted.iter().zip(truth) {
        if !p.is_finite() {
            non_finite += 1;
            abs.push(f64::INFINITY);
            continue;
        }
        let e = (p - t).abs();
        abs.push(e);
        se += e * e;
        re += e / t.abs().max(1e-12);
    }
    let finite = (n - non_finite).max(1) as f64;
    let mut sorted = abs.clone();
    sorted.sort_by(f64::total_cmp);
    let quantile = |q: f64| {
        sorted
            .get(((sorted.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    let mse = se / finite;
    Metrics {
        n,
        mse,
        mae: abs.iter().filter(|e| e.is_finite()).sum::<f64>() / finite,
        mre: re / finite,
        rmse: mse.sqrt(),
        median_ae: quantile(0.5),
        p95_ae: quantile(0.95),
        within: thresholds
            .iter()
            .map(|&t| {
                (
                    t,
                    abs.iter().filter(|e| **e <= t).count() as f64 / n.max(1) as f64,
                )
            })
            .collect(),
        non_finite,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_by_hand() {
        let m = metrics(
            &[1.0, 2.0, 4.0, f64::NAN],
            &[1.0, 1.0, 2.0, 1.0],
            &[0.5, 1.0],
        );
        assert_eq!(m.n, 4);
        assert_eq!(m.non_finite, 1);
        assert!((m.mae - 1.0).abs() < 1e-12); // (0 + 1 + 2) / 3
        assert!((m.mse - 5.0 / 3.0).abs() < 1e-12);
        assert!((m.mre - (0.0 + 1.0 + 1.0) / 3.0).abs() < 1e-12);
        assert_eq!(m.within, vec![(0.5, 0.25), (1.0, 0.5)]);
        assert_eq!(m.median_ae, 2.0);
    }
}
