//! The metrics of one flight: time near the CBL, corrections, latency, model accuracy, and
//! the failure windows.

use std::collections::BTreeMap;

use flightlog::messages::{Action, EventKind};
use polars::prelude::*;
use serde::Serialize;

use crate::read::Flight;
use crate::smoothness::Smoothness;
use crate::table::{STAGES, frame_table};
use crate::windows::{FailureWindow, failure_windows};
use crate::{Error, Result};

/// Thresholds of the definitions; by default the flight's own controller configuration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Thresholds {
    /// δθ: "centred" when |θ − 90°| ≤ this, degrees.
    pub delta_theta_deg: f64,
    /// δd: "aligned" when |d − 0.5| ≤ this.
    pub delta_d: f64,
    /// θ below this is out of bounds, degrees.
    pub theta_min_deg: f64,
    /// θ above this is out of bounds, degrees.
    pub theta_max_deg: f64,
    /// Truth "centred": |y| ≤ this, m.
    pub y_tol_m: f64,
    /// Truth "aligned": |yaw| ≤ this, degrees.
    pub yaw_tol_deg: f64,
    /// Off-centre failure: |y| above this share of the half width…
    pub off_centre_share: f64,
    /// …for at least this long, s.
    pub off_centre_s: f64,
    /// Two opposite corrections at most this far apart count as a reversal, s.
    pub reversal_gap_s: f64,
    /// Oscillation burst: this many reversals…
    pub burst_reversals: u32,
    /// …within this window, s.
    pub burst_window_s: f64,
    /// Latency spike: end to end above max(2 × median, median + this), ms.
    pub spike_margin_ms: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            delta_theta_deg: 5.0,
            delta_d: 0.05,
            theta_min_deg: 20.0,
            theta_max_deg: 160.0,
            y_tol_m: 0.15,
            yaw_tol_deg: 5.0,
            off_centre_share: 0.5,
            off_centre_s: 1.0,
            reversal_gap_s: 1.0,
            burst_reversals: 3,
            burst_window_s: 3.0,
            spike_margin_ms: 100.0,
        }
    }
}

impl Thresholds {
    /// The defaults with δθ, δd and the angle bounds of the flight's `cbl.pilot`
    /// configuration.
    pub fn for_flight(flight: &Flight) -> Self {
        Self::for_controller(flight.controller_toml())
    }

    /// The defaults with δθ, δd and the angle bounds of a controller configuration (TOML, as
    /// in `cbl.pilot`); missing or unreadable values keep the defaults.
    pub fn for_controller(toml_text: &str) -> Self {
        let mut t = Self::default();
        // A document (a table), not a single value: `parse::<toml::Value>` would refuse it.
        if let Ok(table) = toml::from_str::<toml::Table>(toml_text) {
            let get = |k: &str| table.get(k).and_then(toml::Value::as_float);
            t.delta_theta_deg = get("delta_theta_deg").unwrap_or(t.delta_theta_deg);
            t.delta_d = get("delta_d").unwrap_or(t.delta_d);
            t.theta_min_deg = get("theta_min_deg").unwrap_or(t.theta_min_deg);
            t.theta_max_deg = get("theta_max_deg").unwrap_or(t.theta_max_deg);
        }
        t
    }

    /// These thresholds with every `(key, value)` of `sets` applied in order ([`Self::set`]).
    pub fn with_sets(mut self, sets: &[(String, String)]) -> Result<Self> {
        for (key, value) in sets {
            self.set(key, value)?;
        }
        Ok(self)
    }

    /// Sets one threshold by name (for `--set`).
    pub fn set(&mut self, key: &str, value: &str) -> Result<()> {
        let v: f64 = value
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| {
                Error::Input(format!(
                    "{key} = {value:?}: a non-negative number is expected"
                ))
            })?;
        let slot = match key {
            "delta_theta_deg" => &mut self.delta_theta_deg,
            "delta_d" => &mut self.delta_d,
            "theta_min_deg" => &mut self.theta_min_deg,
            "theta_max_deg" => &mut self.theta_max_deg,
            "y_tol_m" => &mut self.y_tol_m,
            "yaw_tol_deg" => &mut self.yaw_tol_deg,
            "off_centre_share" => &mut self.off_centre_share,
            "off_centre_s" => &mut self.off_centre_s,
            "reversal_gap_s" => &mut self.reversal_gap_s,
            "burst_window_s" => &mut self.burst_window_s,
            "spike_margin_ms" => &mut self.spike_margin_ms,
            "burst_reversals" => {
                self.burst_reversals = v as u32;
                return Ok(());
            }
            _ => {
                return Err(Error::Input(format!(
                    "unknown threshold {key:?} (known: delta_theta_deg, delta_d, theta_min_deg, theta_max_deg, y_tol_m, yaw_tol_deg, off_centre_share, off_centre_s, reversal_gap_s, burst_reversals, burst_window_s, spike_margin_ms)"
                )));
            }
        };
        *slot = v;
        Ok(())
    }
}

/// Every definition the metrics use, for `--help` and the JSON output.
pub const DEFINITIONS: &[(&str, &str)] = &[
    (
        "flight_time",
        "from takeoff to the last event (or the last message of a cut-short file), on the log's clock",
    ),
    (
        "time_near_cbl",
        "time-weighted on the log's clock: each estimate holds from its frame's capture until the next processed frame's capture (the last until the end of the flight); centred = |θ − 90°| ≤ δθ; aligned = d evaluated and |d − 0.5| ≤ δd; both = centred and aligned; shares are of the flight time",
    ),
    (
        "time_near_cbl_truth",
        "the same from the ground truth, each truth state holding until the next frame's: centred = |y| ≤ y_tol_m, aligned = |yaw| ≤ yaw_tol_deg",
    ),
    (
        "episode",
        "a maximal run of consecutive decisions with the same action; it lasts from its first decision to the next different decision (the last until the end of the flight)",
    ),
    (
        "corrections",
        "episodes of ROLL_LEFT, ROLL_RIGHT, YAW_LEFT and YAW_RIGHT",
    ),
    (
        "reversal",
        "a correction episode followed by the opposite one (left ↔ right, of roll or of yaw) with at most reversal_gap_s of other actions between them",
    ),
    (
        "command_changes",
        "action changes = decisions whose action differs from the previous decision's; command changes = decisions whose action differs or whose pitch, roll or yaw setpoint differs by more than 0.01; both per second of flight time",
    ),
    (
        "roll_variation",
        "total variation of the roll setpoint, the sum of |Δroll| between consecutive decisions, per second of flight time (setpoint units per second)",
    ),
    (
        "saturated",
        "share of flight time the roll or yaw setpoint is at the controller's limit (its configuration's roll and yaw), each decision holding until the next",
    ),
    (
        "swing",
        "the lateral offset y of the truth (m) and θ − 90° of the estimates (degrees): RMS and peak about the CBL; period and amplitude of the largest component of the spectrum (resampled every 50 ms, Hann window) with a period of 0.5–20 s and at most half the flight; periodicity = share of the variance in that component and its neighbours (near 1: a regular oscillation)",
    ),
    (
        "time_in_action",
        "the time each action was the current command (from its decision to the next decision)",
    ),
    (
        "latency",
        "per stage from the stage stamps of each processed frame: transmission = capture → received, queue = received → processing started, decode, preprocess, angle, distance, control, send = decided → sent; end to end = capture → command sent; p50/p95/p99 linear-interpolated quantiles, ms",
    ),
    ("decision_rate", "decisions per second of flight time"),
    (
        "accuracy",
        "estimates against the truth of the same frame, as cbl eval computes them (θ in radians, shown in degrees): MSE, MAE, MRE = mean |ŷ − y| / |y|, RMSE, median and p95 absolute error, shares within ±2°/±5° and ±0.05/±0.1",
    ),
    (
        "wrong_side",
        "θ estimate and truth on opposite sides of 90° while the truth is off-centre by more than δθ (the error that steers into a wall); for d, opposite sides of 0.5 while the truth is beyond δd",
    ),
    (
        "failure_windows",
        "time ranges with a reason: land timer fired (ERROR), crash (ERROR, the 2 s before it), off-centre = |y| > off_centre_share of the half width for ≥ off_centre_s (WARN), oscillation burst = ≥ burst_reversals reversals within burst_window_s (WARN), latency spike = end to end > max(2 × median, median + spike_margin_ms) (WARN), estimate out of bounds = θ outside [θ_min, θ_max] or not finite (WARN), wrong-side estimates (WARN), frames dropped or undecodable (WARN)",
    ),
];

/// Time spent near the CBL.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Near {
    /// Seconds centred.
    pub centred_s: f64,
    /// Share of flight time centred.
    pub centred_share: f64,
    /// Seconds aligned.
    pub aligned_s: f64,
    /// Share aligned.
    pub aligned_share: f64,
    /// Seconds both.
    pub both_s: f64,
    /// Share both.
    pub both_share: f64,
}

/// Episodes of one action.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Episodes {
    /// How many.
    pub count: u64,
    /// Per minute of flight.
    pub per_min: f64,
    /// Mean duration, s.
    pub mean_s: f64,
    /// Longest, s.
    pub longest_s: f64,
    /// Time in this action, s.
    pub total_s: f64,
    /// Share of flight time.
    pub share: f64,
    /// Decisions.
    pub decisions: u64,
}

/// Corrections and oscillation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Corrections {
    /// Episodes by action name (every action, corrections and the rest).
    pub by_action: BTreeMap<String, Episodes>,
    /// Correction episodes in all.
    pub count: u64,
    /// Correction episodes per minute.
    pub per_min: f64,
    /// Roll reversals.
    pub roll_reversals: u64,
    /// Roll reversals per minute.
    pub roll_reversals_per_min: f64,
    /// Yaw reversals.
    pub yaw_reversals: u64,
    /// Yaw reversals per minute.
    pub yaw_reversals_per_min: f64,
}

/// Quantiles of one stage, ms.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Quantiles {
    /// Frames with this stage.
    pub n: u64,
    /// Mean.
    pub mean_ms: f64,
    /// Median.
    pub p50_ms: f64,
    /// 95th percentile.
    pub p95_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Maximum.
    pub max_ms: f64,
}

/// Frame counts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Counts {
    /// Frames received.
    pub received: u64,
    /// Frames processed (an estimate).
    pub processed: u64,
    /// Frames received but not processed (the pilot was busy).
    pub skipped: u64,
    /// Images dropped by the recorder.
    pub dropped: u64,
    /// Frames the pilot could not process.
    pub undecodable: u64,
    /// Decisions (commands).
    pub decisions: u64,
    /// Decisions per second.
    pub decision_rate_hz: f64,
}

/// Accuracy of one quantity against truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Accuracy {
    /// Frames compared.
    pub n: u64,
    /// Mean squared error (degrees² for θ).
    pub mse: f64,
    /// Mean absolute error (degrees for θ).
    pub mae: f64,
    /// Mean relative error.
    pub mre: f64,
    /// Root mean squared error.
    pub rmse: f64,
    /// Median absolute error.
    pub median_ae: f64,
    /// 95th percentile absolute error.
    pub p95_ae: f64,
    /// Shares within the two tolerances (±2°/±5°, ±0.05/±0.1).
    pub within: Vec<(f64, f64)>,
    /// Share of compared frames on the wrong side of centre.
    pub wrong_side_share: f64,
}

/// How the flight ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    /// The last ending event (LAND, CRASH, TIMEOUT, SOURCE_ENDED, INTERRUPTED), or none.
    pub ending: String,
    /// Crashed, and how.
    pub crash: Option<String>,
    /// Every LAND with its cause.
    pub lands: Vec<String>,
    /// Reached the end of the corridor.
    pub end_of_corridor: bool,
    /// Reached the end without crash or commanded land.
    pub success: bool,
    /// Distance along the corridor, m (truth).
    pub distance_m: Option<f64>,
}

/// Everything `cbl analyze` reports for one flight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlightMetrics {
    /// The file.
    pub file: String,
    /// The flight id.
    pub flight_id: String,
    /// Models (role, file, sha256).
    pub models: Vec<(String, String, String)>,
    /// Flight time, s.
    pub duration_s: f64,
    /// How it ended.
    pub outcome: Outcome,
    /// Frame counts.
    pub frames: Counts,
    /// Near the CBL by the estimates.
    pub near_cbl: Near,
    /// Near the CBL by the truth, when the flight has it.
    pub near_cbl_truth: Option<Near>,
    /// Corrections.
    pub corrections: Corrections,
    /// Smoothness of the commands and the motion.
    pub smoothness: Smoothness,
    /// Latency by stage.
    pub latency: BTreeMap<String, Quantiles>,
    /// θ against truth.
    pub accuracy_theta: Option<Accuracy>,
    /// d against truth.
    pub accuracy_d: Option<Accuracy>,
    /// Failure windows.
    pub failures: Vec<FailureWindow>,
    /// The thresholds used.
    pub thresholds: Thresholds,
    /// Damage in the file (analysed as far as it goes).
    pub damage: Vec<String>,
    /// Duplicate and orphan records.
    pub anomalies: Vec<String>,
}

/// Seconds each row holds: from its capture to the next row's, the last to `end_ns`.
fn held(lf: LazyFrame, end_ns: u64) -> LazyFrame {
    lf.sort(["capture_ns"], SortMultipleOptions::default())
        .with_column(
            ((col("capture_ns")
                .shift(lit(-1))
                .fill_null(lit(end_ns as i64))
                - col("capture_ns"))
            .cast(DataType::Float64)
                * lit(1e-9))
            .alias("hold_s"),
        )
}

fn near(
    df: &DataFrame,
    filter: Expr,
    centred: Expr,
    aligned: Expr,
    end_ns: u64,
    duration_s: f64,
) -> Result<Near> {
    let out = held(df.clone().lazy().filter(filter), end_ns)
        .select([
            when(centred.clone())
                .then(col("hold_s"))
                .otherwise(lit(0.0))
                .sum()
                .alias("c"),
            when(aligned.clone())
                .then(col("hold_s"))
                .otherwise(lit(0.0))
                .sum()
                .alias("a"),
            when(centred.and(aligned))
                .then(col("hold_s"))
                .otherwise(lit(0.0))
                .sum()
                .alias("b"),
        ])
        .collect()?;
    let get = |name: &str| -> f64 {
        out.column(name)
            .ok()
            .and_then(|c| c.f64().ok().and_then(|c| c.get(0)))
            .unwrap_or(0.0)
    };
    let share = |s: f64| {
        if duration_s > 0.0 {
            s / duration_s
        } else {
            0.0
        }
    };
    let (c, a, b) = (get("c"), get("a"), get("b"));
    Ok(Near {
        centred_s: c,
        centred_share: share(c),
        aligned_s: a,
        aligned_share: share(a),
        both_s: b,
        both_share: share(b),
    })
}

/// The quantiles of every stage column, in one polars query.
fn stage_quantiles(df: &DataFrame) -> Result<BTreeMap<String, Quantiles>> {
    let mut exprs = Vec::new();
    for stage in STAGES {
        let q = |p: f64, name: &str| {
            col(stage)
                .quantile(lit(p), QuantileMethod::Linear)
                .alias(format!("{stage}:{name}"))
        };
        exprs.extend([
            col(stage)
                .count()
                .cast(DataType::Float64)
                .alias(format!("{stage}:n")),
            col(stage).mean().alias(format!("{stage}:mean")),
            q(0.5, "p50"),
            q(0.95, "p95"),
            q(0.99, "p99"),
            col(stage).max().alias(format!("{stage}:max")),
        ]);
    }
    let out = df.clone().lazy().select(exprs).collect()?;
    let get = |name: String| -> Option<f64> {
        out.column(&name)
            .ok()
            .and_then(|c| c.f64().ok().and_then(|c| c.get(0)))
    };
    let mut result = BTreeMap::new();
    for stage in STAGES {
        let n = get(format!("{stage}:n")).unwrap_or(0.0) as u64;
        if n == 0 {
            continue;
        }
        let v = |k: &str| get(format!("{stage}:{k}")).unwrap_or(f64::NAN);
        result.insert(
            stage.trim_end_matches("_ms").to_string(),
            Quantiles {
                n,
                mean_ms: v("mean"),
                p50_ms: v("p50"),
                p95_ms: v("p95"),
                p99_ms: v("p99"),
                max_ms: v("max"),
            },
        );
    }
    Ok(result)
}

/// One run of decisions with the same action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// The action.
    pub action: Action,
    /// First decision, s since takeoff.
    pub start_s: f64,
    /// Next different decision (or the end), s since takeoff.
    pub end_s: f64,
    /// Decisions in it.
    pub decisions: u64,
}

/// The episodes of a flight's decisions (the frame table's action column in decision order),
/// with the commands the ground station sent on its own (`extra`, at seconds since takeoff:
/// a live link's hover and land) in their place among them.
pub fn episodes(df: &DataFrame, duration_s: f64, extra: &[(f64, Action)]) -> Result<Vec<Episode>> {
    let decided = df
        .clone()
        .lazy()
        .filter(col("action").is_not_null())
        .select([col("decided_t_s"), col("action")])
        .sort(["decided_t_s"], SortMultipleOptions::default())
        .collect()?;
    let times = decided.column("decided_t_s")?.f64()?.clone();
    let names = decided.column("action")?.str()?.clone();
    let mut decisions: Vec<(f64, Action)> = (0..decided.height())
        .filter_map(|i| {
            let name = names.get(i)?;
            let action = Action::ALL.iter().copied().find(|a| a.name() == name)?;
            Some((times.get(i)?, action))
        })
        .collect();
    decisions.extend_from_slice(extra);
    // Stable: a station command at the same instant as a decision comes after it.
    decisions.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<Episode> = Vec::new();
    for (t, action) in decisions {
        match out.last_mut() {
            Some(e) if e.action == action => e.decisions += 1,
            last => {
                if let Some(e) = last {
                    e.end_s = t;
                }
                out.push(Episode {
                    action,
                    start_s: t,
                    end_s: duration_s,
                    decisions: 1,
                });
            }
        }
    }
    if let Some(e) = out.last_mut() {
        e.end_s = e.end_s.max(e.start_s);
    }
    Ok(out)
}

const CORRECTIONS: [Action; 4] = [
    Action::RollLeft,
    Action::RollRight,
    Action::YawLeft,
    Action::YawRight,
];

fn opposite(a: Action) -> Option<Action> {
    match a {
        Action::RollLeft => Some(Action::RollRight),
        Action::RollRight => Some(Action::RollLeft),
        Action::YawLeft => Some(Action::YawRight),
        Action::YawRight => Some(Action::YawLeft),
        _ => None,
    }
}

/// Reversal times (s since takeoff) of roll and of yaw: a correction episode followed by the
/// opposite one with at most `gap_s` of other actions between.
pub fn reversals(episodes: &[Episode], gap_s: f64) -> (Vec<f64>, Vec<f64>) {
    let (mut roll, mut yaw) = (Vec::new(), Vec::new());
    for (i, e) in episodes.iter().enumerate() {
        let Some(other) = opposite(e.action) else {
            continue;
        };
        let is_roll = matches!(e.action, Action::RollLeft | Action::RollRight);
        let same_axis = |a: Action| {
            if is_roll {
                matches!(a, Action::RollLeft | Action::RollRight)
            } else {
                matches!(a, Action::YawLeft | Action::YawRight)
            }
        };
        // The next episode on the same axis, if no more than gap_s after this one ends.
        let later = episodes.get(i + 1..).unwrap_or_default();
        if let Some(next) = later.iter().find(|n| same_axis(n.action))
            && next.action == other
            && next.start_s - e.end_s <= gap_s + 1e-9
        {
            if is_roll {
                roll.push(next.start_s);
            } else {
                yaw.push(next.start_s);
            }
        }
    }
    (roll, yaw)
}

fn accuracy(
    pred: &[f64],
    truth: &[f64],
    tolerances: &[f64],
    scale: f64,
    centre: f64,
    band: f64,
) -> Option<Accuracy> {
    if pred.is_empty() {
        return None;
    }
    let m = accuracy::metrics(pred, truth, tolerances);
    let wrong = pred
        .iter()
        .zip(truth)
        .filter(|(p, t)| (**t - centre).abs() > band && (**p - centre) * (**t - centre) < 0.0)
        .count();
    Some(Accuracy {
        n: m.n as u64,
        mse: m.mse * scale * scale,
        mae: m.mae * scale,
        mre: m.mre,
        rmse: m.rmse * scale,
        median_ae: m.median_ae * scale,
        p95_ae: m.p95_ae * scale,
        within: m.within.iter().map(|(t, s)| (t * scale, *s)).collect(),
        wrong_side_share: wrong as f64 / pred.len() as f64,
    })
}

fn outcome(flight: &Flight) -> Outcome {
    let mut crash = None;
    let mut lands = Vec::new();
    let mut end_of_corridor = false;
    let mut ending = String::new();
    for e in &flight.events {
        match e.kind {
            EventKind::Crash => crash = Some(e.detail.clone()),
            EventKind::Land => lands.push(e.detail.clone()),
            EventKind::EndOfCorridor => end_of_corridor = true,
            _ => {}
        }
        if matches!(
            e.kind,
            EventKind::Land
                | EventKind::Crash
                | EventKind::Timeout
                | EventKind::SourceEnded
                | EventKind::Interrupted
        ) {
            ending = e.kind.name().to_string();
        }
    }
    if end_of_corridor {
        ending = EventKind::EndOfCorridor.name().to_string();
    }
    let commanded_land = lands.iter().any(|l| l.contains("Algorithm 1"));
    let xs: Vec<f64> = flight
        .frames
        .iter()
        .filter_map(|f| f.truth.as_ref().map(|t| t.x_m))
        .collect();
    Outcome {
        ending,
        success: end_of_corridor && crash.is_none() && !commanded_land,
        crash,
        lands,
        end_of_corridor,
        distance_m: xs.first().zip(xs.last()).map(|(a, b)| b - a),
    }
}

/// Reads the flight log at `path` and analyses it with the flight's own thresholds
/// ([`Thresholds::for_flight`]) changed by `sets` (pairs as [`Thresholds::set`] takes them). A
/// flight with no messages, or with no estimates (nothing was decided), is an
/// [`Error::Input`] naming the file; a damaged one is analysed as far as it goes
/// ([`FlightMetrics::damage`] says what was lost).
pub fn analyze_file(
    path: &std::path::Path,
    sets: &[(String, String)],
) -> Result<(Flight, FlightMetrics)> {
    let flight = crate::read_flight(path)?;
    if flight.frames.is_empty() && flight.events.is_empty() {
        return Err(Error::Input(format!(
            "{}: the flight has no messages to analyse",
            path.display()
        )));
    }
    if flight.frames.iter().all(|f| f.estimate.is_none()) {
        return Err(Error::Input(format!(
            "{}: the flight has no estimates (/cbl/estimate): nothing was decided to analyse",
            path.display()
        )));
    }
    let thresholds = Thresholds::for_flight(&flight).with_sets(sets)?;
    let metrics = analyze(&flight, &thresholds).map_err(|source| Error::Analysis {
        path: path.to_path_buf(),
        source: Box::new(source),
    })?;
    Ok((flight, metrics))
}

/// The metrics of `flight` with `thresholds`.
pub fn analyze(flight: &Flight, thresholds: &Thresholds) -> Result<FlightMetrics> {
    let df = frame_table(flight)?;
    analyze_table(flight, &df, thresholds)
}

/// [`analyze`] with the frame table already built.
pub fn analyze_table(flight: &Flight, df: &DataFrame, t: &Thresholds) -> Result<FlightMetrics> {
    let duration_s = flight.duration_s();
    let minutes = (duration_s / 60.0).max(1e-9);
    let end_ns = flight.end_ns;

    let near_cbl = near(
        df,
        col("processed").and(col("capture_ns").is_not_null()),
        (col("theta_deg") - lit(90.0))
            .abs()
            .lt_eq(lit(t.delta_theta_deg)),
        (col("d") - lit(0.5))
            .abs()
            .lt_eq(lit(t.delta_d))
            .fill_null(lit(false)),
        end_ns,
        duration_s,
    )?;
    let near_cbl_truth = if flight.has_truth() {
        Some(near(
            df,
            col("y_m")
                .is_not_null()
                .and(col("capture_ns").is_not_null()),
            col("y_m").abs().lt_eq(lit(t.y_tol_m)),
            col("yaw_deg").abs().lt_eq(lit(t.yaw_tol_deg)),
            end_ns,
            duration_s,
        )?)
    } else {
        None
    };

    let station: Vec<(f64, Action)> = flight
        .station_commands
        .iter()
        .map(|c| {
            (
                c.decided_ns.saturating_sub(flight.start_ns) as f64 * 1e-9,
                c.action,
            )
        })
        .collect();
    let eps = episodes(df, duration_s, &station)?;
    let mut by_action: BTreeMap<String, Episodes> = BTreeMap::new();
    for e in &eps {
        let entry = by_action.entry(e.action.name().to_string()).or_default();
        let d = (e.end_s - e.start_s).max(0.0);
        entry.count += 1;
        entry.total_s += d;
        entry.longest_s = entry.longest_s.max(d);
        entry.decisions += e.decisions;
    }
    for entry in by_action.values_mut() {
        entry.per_min = entry.count as f64 / minutes;
        entry.mean_s = entry.total_s / entry.count.max(1) as f64;
        entry.share = if duration_s > 0.0 {
            entry.total_s / duration_s
        } else {
            0.0
        };
    }
    let count: u64 = CORRECTIONS
        .iter()
        .filter_map(|a| by_action.get(a.name()))
        .map(|e| e.count)
        .sum();
    let (roll_rev, yaw_rev) = reversals(&eps, t.reversal_gap_s);
    let corrections = Corrections {
        by_action,
        count,
        per_min: count as f64 / minutes,
        roll_reversals: roll_rev.len() as u64,
        roll_reversals_per_min: roll_rev.len() as f64 / minutes,
        yaw_reversals: yaw_rev.len() as u64,
        yaw_reversals_per_min: yaw_rev.len() as f64 / minutes,
    };

    let latency = stage_quantiles(df)?;

    let frames = &flight.frames;
    let received = frames
        .iter()
        .filter(|f| f.image_bytes.is_some() || f.truth.is_some() || f.dropped)
        .count() as u64;
    let processed = frames.iter().filter(|f| f.estimate.is_some()).count() as u64;
    let decisions = frames.iter().filter(|f| f.command.is_some()).count() as u64;
    let counts = Counts {
        received,
        processed,
        skipped: received.saturating_sub(processed),
        dropped: frames.iter().filter(|f| f.dropped).count() as u64,
        undecodable: frames.iter().filter(|f| f.undecodable).count() as u64,
        decisions,
        decision_rate_hz: if duration_s > 0.0 {
            decisions as f64 / duration_s
        } else {
            0.0
        },
    };

    // Accuracy, as cbl eval: θ in radians (shown in degrees), d as is.
    let (mut theta_p, mut theta_t, mut d_p, mut d_t) = (vec![], vec![], vec![], vec![]);
    for f in frames {
        let (Some(e), Some(truth)) = (&f.estimate, &f.truth) else {
            continue;
        };
        if truth.angle_rad.is_finite() {
            theta_p.push(e.angle_rad);
            theta_t.push(truth.angle_rad);
        }
        if e.distance_evaluated && truth.distance.is_finite() {
            d_p.push(e.distance);
            d_t.push(truth.distance);
        }
    }
    let deg = 180.0 / std::f64::consts::PI;
    let accuracy_theta = accuracy(
        &theta_p,
        &theta_t,
        &[2f64.to_radians(), 5f64.to_radians()],
        deg,
        std::f64::consts::FRAC_PI_2,
        t.delta_theta_deg.to_radians(),
    );
    let accuracy_d = accuracy(&d_p, &d_t, &[0.05, 0.1], 1.0, 0.5, t.delta_d);

    let failures = failure_windows(flight, t, &roll_rev, &yaw_rev, &latency)?;
    Ok(FlightMetrics {
        file: flight.path.display().to_string(),
        flight_id: flight.metadata.flight.id.clone(),
        models: flight
            .metadata
            .pilot
            .as_ref()
            .map(|p| {
                p.models
                    .iter()
                    .map(|m| (m.role.clone(), m.file.clone(), m.sha256.clone()))
                    .collect()
            })
            .unwrap_or_default(),
        duration_s,
        outcome: outcome(flight),
        frames: counts,
        near_cbl,
        near_cbl_truth,
        corrections,
        smoothness: crate::smoothness::smoothness(flight),
        latency,
        accuracy_theta,
        accuracy_d,
        failures,
        thresholds: t.clone(),
        damage: flight.damage.clone(),
        anomalies: flight.anomalies.clone(),
    })
}

impl FlightMetrics {
    /// The scalar figures by name (for `compare`, `fleet`, `sweep` and `--fail-if`).
    pub fn scalars(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: f64| {
            m.insert(k.to_string(), v);
        };
        put("duration_s", self.duration_s);
        put("success", f64::from(u8::from(self.outcome.success)));
        put("crashed", f64::from(u8::from(self.outcome.crash.is_some())));
        put(
            "landed",
            f64::from(u8::from(
                self.outcome.lands.iter().any(|l| l.contains("Algorithm 1")),
            )),
        );
        put(
            "end_of_corridor",
            f64::from(u8::from(self.outcome.end_of_corridor)),
        );
        put(
            "timed_out",
            f64::from(u8::from(self.outcome.ending == EventKind::Timeout.name())),
        );
        if let Some(d) = self.outcome.distance_m {
            put("distance_m", d);
            if self.duration_s > 0.0 {
                put("speed_mps", d / self.duration_s);
            }
        }
        put("frames_received", self.frames.received as f64);
        put("frames_processed", self.frames.processed as f64);
        put("frames_dropped", self.frames.dropped as f64);
        put("decision_rate_hz", self.frames.decision_rate_hz);
        put("time_near_cbl_s", self.near_cbl.both_s);
        put("time_near_cbl_share", self.near_cbl.both_share);
        put("centred_share", self.near_cbl.centred_share);
        put("aligned_share", self.near_cbl.aligned_share);
        if let Some(n) = &self.near_cbl_truth {
            put("truth_time_near_cbl_share", n.both_share);
            put("truth_centred_share", n.centred_share);
            put("truth_aligned_share", n.aligned_share);
        }
        put("corrections", self.corrections.count as f64);
        put("corrections_per_min", self.corrections.per_min);
        put(
            "roll_reversals_per_min",
            self.corrections.roll_reversals_per_min,
        );
        put(
            "yaw_reversals_per_min",
            self.corrections.yaw_reversals_per_min,
        );
        let s = &self.smoothness;
        put("action_changes_per_s", s.action_changes_per_s);
        put("command_changes_per_s", s.command_changes_per_s);
        put("roll_variation_per_s", s.roll_variation_per_s);
        put("saturated_share", s.saturated_share);
        if let Some(w) = &s.lateral_m {
            put("lateral_rms_m", w.rms);
            if let Some(p) = w.period_s {
                put("lateral_swing_period_s", p);
                put("lateral_swing_amplitude_m", w.amplitude);
            }
        }
        if let Some(w) = &s.theta_deg
            && let Some(p) = w.period_s
        {
            put("theta_swing_period_s", p);
            put("theta_swing_amplitude_deg", w.amplitude);
        }
        for (stage, q) in &self.latency {
            put(&format!("latency_{stage}_p50_ms"), q.p50_ms);
            put(&format!("latency_{stage}_p95_ms"), q.p95_ms);
        }
        if let Some(a) = &self.accuracy_theta {
            put("theta_mae_deg", a.mae);
            put("theta_wrong_side_share", a.wrong_side_share);
        }
        if let Some(a) = &self.accuracy_d {
            put("d_mae", a.mae);
        }
        put("failure_windows", self.failures.len() as f64);
        m
    }
}

/// Every name [`FlightMetrics::scalars`] can give, in a fixed order: the columns of a table
/// of many flights whose files must share one schema (a batch run's rows). A flight gives a
/// subset (no truth: no `truth_*`, `theta_*`, `d_mae`).
pub fn scalar_names() -> Vec<String> {
    let mut names: Vec<String> = [
        "duration_s",
        "success",
        "crashed",
        "landed",
        "end_of_corridor",
        "timed_out",
        "distance_m",
        "speed_mps",
        "frames_received",
        "frames_processed",
        "frames_dropped",
        "decision_rate_hz",
        "time_near_cbl_s",
        "time_near_cbl_share",
        "centred_share",
        "aligned_share",
        "truth_time_near_cbl_share",
        "truth_centred_share",
        "truth_aligned_share",
        "corrections",
        "corrections_per_min",
        "roll_reversals_per_min",
        "yaw_reversals_per_min",
        "action_changes_per_s",
        "command_changes_per_s",
        "roll_variation_per_s",
        "saturated_share",
        "lateral_rms_m",
        "lateral_swing_period_s",
        "lateral_swing_amplitude_m",
        "theta_swing_period_s",
        "theta_swing_amplitude_deg",
    ]
    .map(String::from)
    .to_vec();
    for stage in crate::table::STAGES {
        let stage = stage.trim_end_matches("_ms");
        names.push(format!("latency_{stage}_p50_ms"));
        names.push(format!("latency_{stage}_p95_ms"));
    }
    names.extend(
        [
            "theta_mae_deg",
            "theta_wrong_side_share",
            "d_mae",
            "failure_windows",
        ]
        .map(String::from),
    );
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_follow_the_flight_controller() {
        let t = Thresholds::for_controller(
            "delta_theta_deg = 3.5\ndelta_d = 0.04\n[shaping]\nenabled = true\n",
        );
        assert_eq!((t.delta_theta_deg, t.delta_d), (3.5, 0.04));
        assert_eq!(t.theta_min_deg, Thresholds::default().theta_min_deg);
        assert_eq!(
            Thresholds::for_controller("not toml ["),
            Thresholds::default()
        );
    }
}
