//! How smooth a flight is: the command signal (how often it changes, by how much, how long it
//! sits at its limit) and the motion it causes (the dominant period and amplitude of the
//! lateral swing), beside the correction and reversal counts of [`crate::Corrections`].

use serde::Serialize;

use crate::read::Flight;

/// A setpoint step smaller than this is not a command change (the setpoints are `f32` in
/// the log; proportional controllers change them by small amounts every frame).
pub const COMMAND_STEP: f64 = 0.01;

/// Resampling step of the swing's spectrum, s.
const SWING_STEP_S: f64 = 0.05;

/// Longest period searched for the swing, s (and at least two periods in the flight).
const SWING_MAX_PERIOD_S: f64 = 20.0;

/// Shortest period searched for the swing, s.
const SWING_MIN_PERIOD_S: f64 = 0.5;

/// The dominant oscillation of a signal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Swing {
    /// Samples it was computed from.
    pub n: u64,
    /// Root mean square about zero (the CBL), in the signal's unit.
    pub rms: f64,
    /// Largest magnitude.
    pub peak: f64,
    /// Period of the largest component of the spectrum between 0.5 s and 20 s (and at most
    /// half the flight), s; `None` for a flight too short to hold two periods.
    pub period_s: Option<f64>,
    /// Amplitude of that component (the half swing of the sinusoid), in the signal's unit.
    pub amplitude: f64,
    /// Share of the signal's variance (about its mean) in that component and its two
    /// neighbours: near 1 a regular oscillation, near 0 no dominant period.
    pub periodicity: f64,
}

/// Smoothness of the command signal and of the motion.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Smoothness {
    /// Decisions whose action differs from the previous decision's, per second of flight.
    pub action_changes_per_s: f64,
    /// Decisions whose pitch, roll or yaw setpoint differs from the previous decision's by
    /// more than [`COMMAND_STEP`] (or whose action differs), per second of flight.
    pub command_changes_per_s: f64,
    /// Total variation of the roll setpoint, Σ |Δroll| over the decisions, per second of
    /// flight (setpoint units per second: 0.3 ↔ −0.3 once a second is 0.6).
    pub roll_variation_per_s: f64,
    /// Share of flight time with the roll or yaw setpoint at the controller's limit (`roll`,
    /// `yaw` of its configuration), each decision holding until the next.
    pub saturated_share: f64,
    /// The lateral offset y from the ground truth, m (`None` without truth).
    pub lateral_m: Option<Swing>,
    /// θ − 90° of the estimates, degrees (`None` without estimates).
    pub theta_deg: Option<Swing>,
}

/// The roll and yaw limits of a controller configuration (TOML as in `cbl.pilot`; missing
/// keys take Algorithm 1's 0.3).
pub fn setpoint_limits(controller_toml: &str) -> (f64, f64) {
    let table = toml::from_str::<toml::Table>(controller_toml).ok();
    let get = |k: &str| {
        table
            .as_ref()
            .and_then(|t| t.get(k))
            .and_then(toml::Value::as_float)
            .unwrap_or(0.3)
    };
    (get("roll"), get("yaw"))
}

/// The smoothness of `flight`.
pub fn smoothness(flight: &Flight) -> Smoothness {
    let duration_s = flight.duration_s();
    let per_s = |n: f64| {
        if duration_s > 0.0 {
            n / duration_s
        } else {
            0.0
        }
    };
    let (roll_limit, yaw_limit) = setpoint_limits(flight.controller_toml());
    // Every command the vehicle was sent: the decisions and the ground station's own.
    let mut commands: Vec<_> = flight.frames.iter().filter_map(|f| f.command).collect();
    commands.extend_from_slice(&flight.station_commands);
    commands.sort_by_key(|c| c.decided_ns);
    let (mut action_changes, mut command_changes, mut roll_variation) = (0u64, 0u64, 0.0);
    for pair in commands.windows(2) {
        let [a, b] = pair else { continue };
        let step = |x: f32, y: f32| (f64::from(x) - f64::from(y)).abs();
        if a.action != b.action {
            action_changes += 1;
        }
        if a.action != b.action
            || step(a.pitch, b.pitch) > COMMAND_STEP
            || step(a.roll, b.roll) > COMMAND_STEP
            || step(a.yaw, b.yaw) > COMMAND_STEP
        {
            command_changes += 1;
        }
        roll_variation += step(a.roll, b.roll);
    }
    let at_limit = |value: f32, limit: f64| {
        limit > 0.0 && f64::from(value).abs() >= limit * (1.0 - 1e-4) - 1e-6
    };
    let mut saturated_ns = 0u64;
    for (i, c) in commands.iter().enumerate() {
        let until = commands
            .get(i + 1)
            .map_or(flight.end_ns, |next| next.decided_ns)
            .max(c.decided_ns);
        if at_limit(c.roll, roll_limit) || at_limit(c.yaw, yaw_limit) {
            saturated_ns += until - c.decided_ns;
        }
    }
    let lateral: Vec<(f64, f64)> = flight
        .frames
        .iter()
        .filter_map(|f| Some((f.capture_ns?, f.truth?.y_m)))
        .filter(|(_, y)| y.is_finite())
        .map(|(t, y)| (t.saturating_sub(flight.start_ns) as f64 * 1e-9, y))
        .collect();
    let theta: Vec<(f64, f64)> = flight
        .frames
        .iter()
        .filter_map(|f| Some((f.capture_ns?, f.estimate?.angle_rad)))
        .filter(|(_, a)| a.is_finite())
        .map(|(t, a)| {
            (
                t.saturating_sub(flight.start_ns) as f64 * 1e-9,
                a.to_degrees() - 90.0,
            )
        })
        .collect();
    Smoothness {
        action_changes_per_s: per_s(action_changes as f64),
        command_changes_per_s: per_s(command_changes as f64),
        roll_variation_per_s: per_s(roll_variation),
        saturated_share: if duration_s > 0.0 {
            (saturated_ns as f64 * 1e-9 / duration_s).min(1.0)
        } else {
            0.0
        },
        lateral_m: swing(&lateral),
        theta_deg: swing(&theta),
    }
}

/// The dominant oscillation of samples `(t_s, value)` (any order, uneven spacing): resampled
/// every 50 ms by linear interpolation, Hann-windowed, the largest component of the discrete
/// Fourier transform between 0.5 s and 20 s periods.
pub fn swing(samples: &[(f64, f64)]) -> Option<Swing> {
    let mut s: Vec<(f64, f64)> = samples
        .iter()
        .copied()
        .filter(|(t, v)| t.is_finite() && v.is_finite())
        .collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = s.len();
    let rms = (s.iter().map(|(_, v)| v * v).sum::<f64>() / n as f64).sqrt();
    let peak = s.iter().map(|(_, v)| v.abs()).fold(0.0, f64::max);
    let (Some(first), Some(last)) = (s.first(), s.last()) else {
        return None;
    };
    let (t0, t1) = (first.0, last.0);
    let mut out = Swing {
        n: n as u64,
        rms,
        peak,
        period_s: None,
        amplitude: 0.0,
        periodicity: 0.0,
    };
    // Uniform samples; a long flight is resampled coarser so the transform stays small.
    let span = t1 - t0;
    let step = SWING_STEP_S.max(span / 4096.0);
    let m = (span / step).floor() as usize + 1;
    if m < 8 {
        return Some(out);
    }
    let mut uniform = Vec::with_capacity(m);
    let mut j = 0;
    for k in 0..m {
        let t = t0 + k as f64 * step;
        while j + 2 < n && s.get(j + 1).is_some_and(|p| p.0 < t) {
            j += 1;
        }
        let a = s.get(j).copied().unwrap_or(*first);
        let b = s.get(j + 1).copied().unwrap_or(a);
        let v = if b.0 > a.0 {
            a.1 + (b.1 - a.1) * ((t - a.0) / (b.0 - a.0)).clamp(0.0, 1.0)
        } else {
            a.1
        };
        uniform.push(v);
    }
    let mean = uniform.iter().sum::<f64>() / m as f64;
    let window: Vec<f64> = (0..m)
        .map(|k| 0.5 - 0.5 * (std::f64::consts::TAU * k as f64 / (m - 1) as f64).cos())
        .collect();
    let gain: f64 = window.iter().sum();
    let x: Vec<f64> = uniform
        .iter()
        .zip(&window)
        .map(|(v, w)| (v - mean) * w)
        .collect();
    let length_s = m as f64 * step;
    let power = |bin: usize| {
        let (mut re, mut im) = (0.0, 0.0);
        let w = std::f64::consts::TAU * bin as f64 / m as f64;
        for (k, v) in x.iter().enumerate() {
            let (sin, cos) = (w * k as f64).sin_cos();
            re += v * cos;
            im -= v * sin;
        }
        re * re + im * im
    };
    // Bins with a period in [0.5 s, min(20 s, half the flight)].
    let first = ((length_s / SWING_MAX_PERIOD_S.min(length_s / 2.0)).ceil() as usize).max(1);
    let last = ((length_s / SWING_MIN_PERIOD_S).floor() as usize).min(m / 2);
    if first > last {
        return Some(out);
    }
    // Only the searched bins and their neighbours are transformed (a tenth of the spectrum).
    let lo = first.saturating_sub(1).max(1);
    let spectrum: Vec<(usize, f64)> = (lo..=last + 1).map(|b| (b, power(b))).collect();
    let Some(&(best, best_power)) = spectrum
        .iter()
        .filter(|(b, _)| (first..=last).contains(b))
        .max_by(|a, b| a.1.total_cmp(&b.1))
    else {
        return Some(out);
    };
    // Parseval: Σ over all bins of |X_k|² = m Σ x², less the mean bin 0; a bin k and its
    // mirror m − k carry the same power, so a one-sided bin counts twice.
    let total = m as f64 * x.iter().map(|v| v * v).sum::<f64>() - power(0);
    let near: f64 = spectrum
        .iter()
        .filter(|(b, _)| b.abs_diff(best) <= 1)
        .map(|(_, p)| 2.0 * p)
        .sum();
    out.period_s = Some(length_s / best as f64);
    out.amplitude = 2.0 * best_power.sqrt() / gain;
    out.periodicity = if total > 0.0 {
        (near / total).min(1.0)
    } else {
        0.0
    };
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn swing_finds_a_sinusoid_at_any_sampling() {
        // 0.2 m at a 3 s period over 40 s, sampled at 10, 19 and 30 Hz with jitter.
        for hz in [10.0, 19.0, 30.0] {
            let samples: Vec<(f64, f64)> = (0..(40.0 * hz) as usize)
                .map(|k| {
                    let t = k as f64 / hz + 0.003 * ((k * 7919) % 13) as f64 / 13.0;
                    (t, 0.2 * (std::f64::consts::TAU * t / 3.0).sin())
                })
                .collect();
            let s = swing(&samples).unwrap();
            let period = s.period_s.unwrap();
            assert!((period - 3.0).abs() < 0.1, "{hz} Hz: {period}");
            assert!((s.amplitude - 0.2).abs() < 0.02, "{hz} Hz: {}", s.amplitude);
            assert!(s.periodicity > 0.8, "{hz} Hz: {}", s.periodicity);
            assert!((s.rms - 0.2 / 2f64.sqrt()).abs() < 0.01);
            assert!((s.peak - 0.2).abs() < 1e-3);
        }
    }

    #[test]
    fn swing_of_noise_has_no_dominant_period() {
        // A deterministic pseudo-random walk-free noise: periodicity stays low.
        let mut x = 12345u64;
        let samples: Vec<(f64, f64)> = (0..1200)
            .map(|k| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (
                    k as f64 / 30.0,
                    (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5,
                )
            })
            .collect();
        let s = swing(&samples).unwrap();
        assert!(s.periodicity < 0.1, "{}", s.periodicity);
    }

    #[test]
    fn short_or_empty_signals() {
        assert!(swing(&[]).is_none());
        let s = swing(&[(0.0, 0.1), (0.1, -0.3)]).unwrap();
        assert_eq!((s.n, s.period_s), (2, None));
        assert!((s.peak - 0.3).abs() < 1e-12);
    }

    #[test]
    fn limits_come_from_the_configuration() {
        assert_eq!(setpoint_limits(""), (0.3, 0.3));
        assert_eq!(setpoint_limits("roll = 0.2\nyaw = 0.4"), (0.2, 0.4));
    }
}
