//! Failure windows: the time ranges a person should look at first, each with a reason.

use std::collections::BTreeMap;

use flightlog::messages::EventKind;
use serde::Serialize;

use crate::Result;
use crate::metrics::{Quantiles, Thresholds};
use crate::read::Flight;

/// How bad a window is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Severity {
    /// Worth a look.
    Warn,
    /// The flight failed here.
    Error,
}

/// A time range with a reason.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailureWindow {
    /// Start, s since takeoff.
    pub start_s: f64,
    /// End, s since takeoff.
    pub end_s: f64,
    /// Kind: `land_timer`, `crash`, `off_centre`, `oscillation`, `latency_spike`,
    /// `out_of_bounds`, `wrong_side`, `frames_lost`.
    pub kind: String,
    /// WARN or ERROR.
    pub severity: Severity,
    /// What happened, for people.
    pub reason: String,
}

/// Groups flagged times into windows (start, end, count): times closer than `gap_s` belong to
/// one window.
fn runs(times: &[f64], gap_s: f64) -> Vec<(f64, f64, usize)> {
    let mut out: Vec<(f64, f64, usize)> = Vec::new();
    for &t in times {
        match out.last_mut() {
            Some((_, end, n)) if t - *end <= gap_s => {
                *end = t;
                *n += 1;
            }
            _ => out.push((t, t, 1)),
        }
    }
    out
}

/// Every failure window of a flight, sorted by start.
pub fn failure_windows(
    flight: &Flight,
    t: &Thresholds,
    roll_reversals: &[f64],
    yaw_reversals: &[f64],
    latency: &BTreeMap<String, Quantiles>,
) -> Result<Vec<FailureWindow>> {
    let start = flight.start_ns;
    let s = |ns: u64| ns.saturating_sub(start) as f64 * 1e-9;
    let mut out = Vec::new();
    let window = |start_s: f64, end_s: f64, kind: &str, severity, reason: String| FailureWindow {
        start_s,
        end_s,
        kind: kind.into(),
        severity,
        reason,
    };

    for e in &flight.events {
        match e.kind {
            EventKind::Crash => out.push(window(
                (s(e.t_ns) - 2.0).max(0.0),
                s(e.t_ns),
                "crash",
                Severity::Error,
                format!(
                    "crash: {}",
                    if e.detail.is_empty() {
                        "wall contact"
                    } else {
                        &e.detail
                    }
                ),
            )),
            EventKind::Land if e.detail.contains("Algorithm 1") => {
                let oob = e
                    .frame_seq
                    .and_then(|seq| flight.frames.iter().find(|f| f.frame_seq == seq))
                    .and_then(|f| f.command.as_ref())
                    .map(|c| c.out_of_bounds_s)
                    .unwrap_or(0.0);
                out.push(window(
                    (s(e.t_ns) - oob).max(0.0),
                    s(e.t_ns),
                    "land_timer",
                    Severity::Error,
                    format!("land timer fired: θ out of bounds (or not finite) for {oob:.2} s"),
                ));
            }
            _ => {}
        }
    }

    // Off-centre (truth): |y| beyond a share of the half width for long enough.
    let mut run_start: Option<(f64, f64)> = None; // (start, worst |y|)
    let mut last_t = 0.0;
    let flush_run = |run: Option<(f64, f64)>, end: f64, out: &mut Vec<FailureWindow>| {
        if let Some((from, worst)) = run
            && end - from >= t.off_centre_s
        {
            out.push(window(
                from,
                end,
                "off_centre",
                Severity::Warn,
                format!(
                    "off-centre for {:.1} s (|y| up to {worst:.2} m, beyond {:.0} % of the half width)",
                    end - from,
                    t.off_centre_share * 100.0
                ),
            ));
        }
    };
    for f in &flight.frames {
        let (Some(truth), Some(cap)) = (&f.truth, f.capture_ns) else {
            continue;
        };
        let ts = s(cap);
        let off = truth.y_m.abs() > t.off_centre_share * truth.corridor_width_m / 2.0;
        match (&mut run_start, off) {
            (None, true) => run_start = Some((ts, truth.y_m.abs())),
            (Some((_, worst)), true) => *worst = worst.max(truth.y_m.abs()),
            (Some(_), false) => flush_run(run_start.take(), ts, &mut out),
            (None, false) => {}
        }
        last_t = ts;
    }
    flush_run(run_start.take(), last_t, &mut out);

    // Oscillation bursts.
    for (axis, times) in [("roll", roll_reversals), ("yaw", yaw_reversals)] {
        let mut i = 0;
        while let Some(&first) = times.get(i) {
            let mut j = i;
            while times
                .get(j + 1)
                .is_some_and(|&next| next - first <= t.burst_window_s)
            {
                j += 1;
            }
            let last = times.get(j).copied().unwrap_or(first);
            let n = j - i + 1;
            if n as u32 >= t.burst_reversals.max(1) {
                out.push(window(
                    first,
                    last,
                    "oscillation",
                    Severity::Warn,
                    format!("oscillation: {n} {axis} reversals in {:.1} s", last - first),
                ));
                i = j + 1;
            } else {
                i += 1;
            }
        }
    }

    // Latency spikes, estimates out of bounds, wrong-side estimates, frames lost.
    let median = latency.get("end_to_end").map(|q| q.p50_ms);
    let mut spikes = Vec::new();
    let mut worst_spike: f64 = 0.0;
    let mut oob = Vec::new();
    let mut wrong = Vec::new();
    let mut lost = Vec::new();
    for f in &flight.frames {
        let Some(cap) = f.capture_ns else { continue };
        let ts = s(cap);
        if f.dropped || f.undecodable {
            lost.push(ts);
        }
        if let (Some(median), Some(timing)) = (median, &f.timing)
            && timing.sent_ns >= 0
            && timing.capture_ns >= 0
        {
            let e2e = (timing.sent_ns - timing.capture_ns) as f64 * 1e-6;
            if e2e > (2.0 * median).max(median + t.spike_margin_ms) {
                spikes.push(ts);
                worst_spike = worst_spike.max(e2e);
            }
        }
        let Some(e) = &f.estimate else { continue };
        let theta = e.angle_rad.to_degrees();
        if !theta.is_finite() || theta < t.theta_min_deg || theta > t.theta_max_deg {
            oob.push(ts);
        }
        if let Some(truth) = &f.truth {
            let true_theta = truth.angle_rad.to_degrees();
            if (true_theta - 90.0).abs() > t.delta_theta_deg
                && (theta - 90.0) * (true_theta - 90.0) < 0.0
            {
                wrong.push(ts);
            }
        }
    }
    for (from, to, n) in runs(&spikes, 0.5) {
        out.push(window(
            from,
            to,
            "latency_spike",
            Severity::Warn,
            format!("latency spike: {n} frames with end to end above {:.0} ms (worst {worst_spike:.0} ms)", median.map(|m| (2.0 * m).max(m + t.spike_margin_ms)).unwrap_or(0.0)),
        ));
    }
    for (from, to, n) in runs(&oob, 0.5) {
        out.push(window(
            from,
            to,
            "out_of_bounds",
            Severity::Warn,
            format!(
                "{n} estimates with θ outside [{:.0}°, {:.0}°] or not finite",
                t.theta_min_deg, t.theta_max_deg
            ),
        ));
    }
    for (from, to, n) in runs(&wrong, 0.5).into_iter().filter(|r| r.2 >= 2) {
        out.push(window(
            from,
            to,
            "wrong_side",
            Severity::Warn,
            format!(
                "{n} estimates on the wrong side of the CBL (truth off-centre by more than {:.0}°)",
                t.delta_theta_deg
            ),
        ));
    }
    for (from, to, n) in runs(&lost, 0.5) {
        out.push(window(
            from,
            to,
            "frames_lost",
            Severity::Warn,
            format!("{n} frames dropped or undecodable"),
        ));
    }
    out.sort_by(|a, b| {
        a.start_s
            .total_cmp(&b.start_s)
            .then(b.severity.cmp(&a.severity))
    });
    Ok(out)
}
