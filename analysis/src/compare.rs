//! Frame-aligned comparison of two runs of the same flight (original vs replay, v1 vs v2, two
//! thresholds), and `--fail-if` conditions for CI gates.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::metrics::FlightMetrics;
use crate::read::Flight;
use crate::{Error, Result};

/// One metric of both runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Side {
    /// Run A.
    pub a: Option<f64>,
    /// Run B.
    pub b: Option<f64>,
    /// B − A.
    pub delta: Option<f64>,
}

/// A run of consecutive frames where the two runs decided differently.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Divergence {
    /// First frame.
    pub first_frame: u64,
    /// Last frame.
    pub last_frame: u64,
    /// Start, s since takeoff (A's clock).
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Frames in it.
    pub frames: u64,
    /// A's and B's action at its first frame.
    pub actions: (String, String),
}

/// The comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Run A's file.
    pub a: String,
    /// Run B's file.
    pub b: String,
    /// Whether both come from the same source flight (same flight id, or B replays A).
    pub same_flight: bool,
    /// Every scalar metric side by side.
    pub metrics: BTreeMap<String, Side>,
    /// Frames processed by both.
    pub frames_both: u64,
    /// Mean |θ_B − θ_A| over them, degrees.
    pub theta_diff_mae_deg: Option<f64>,
    /// Largest |θ_B − θ_A|, degrees.
    pub theta_diff_max_deg: Option<f64>,
    /// Mean |d_B − d_A| where both evaluated d.
    pub d_diff_mae: Option<f64>,
    /// Largest |d_B − d_A|.
    pub d_diff_max: Option<f64>,
    /// Frames decided by both.
    pub decisions_both: u64,
    /// Share of them with the same action.
    pub command_agreement: Option<f64>,
    /// The first divergence.
    pub first_divergence: Option<Divergence>,
    /// Every divergence segment.
    pub divergences: Vec<Divergence>,
}

/// Compares run `b` with run `a`, frame by frame on `frame_seq`.
pub fn compare(a: &Flight, ma: &FlightMetrics, b: &Flight, mb: &FlightMetrics) -> Comparison {
    let (sa, sb) = (ma.scalars(), mb.scalars());
    let mut metrics = BTreeMap::new();
    for key in sa.keys().chain(sb.keys()) {
        let (x, y) = (sa.get(key).copied(), sb.get(key).copied());
        metrics.insert(
            key.clone(),
            Side {
                a: x,
                b: y,
                delta: x.zip(y).map(|(x, y)| y - x),
            },
        );
    }
    let frames_b: BTreeMap<u64, &crate::read::Frame> =
        b.frames.iter().map(|f| (f.frame_seq, f)).collect();
    let (mut theta, mut d) = (Vec::new(), Vec::new());
    let (mut decided, mut agree) = (0u64, 0u64);
    let mut divergences: Vec<Divergence> = Vec::new();
    let mut open: Option<Divergence> = None;
    let s = |ns: u64| ns.saturating_sub(a.start_ns) as f64 * 1e-9;
    for fa in &a.frames {
        let Some(fb) = frames_b.get(&fa.frame_seq) else {
            continue;
        };
        if let (Some(ea), Some(eb)) = (&fa.estimate, &fb.estimate) {
            theta.push((eb.angle_rad - ea.angle_rad).abs().to_degrees());
            if ea.distance_evaluated && eb.distance_evaluated {
                d.push((eb.distance - ea.distance).abs());
            }
        }
        let (Some(ca), Some(cb)) = (&fa.command, &fb.command) else {
            continue;
        };
        decided += 1;
        let t = s(ca.decided_ns);
        if ca.action == cb.action {
            agree += 1;
            if let Some(done) = open.take() {
                divergences.push(done);
            }
        } else {
            match &mut open {
                Some(seg) => {
                    seg.last_frame = fa.frame_seq;
                    seg.end_s = t;
                    seg.frames += 1;
                }
                None => {
                    open = Some(Divergence {
                        first_frame: fa.frame_seq,
                        last_frame: fa.frame_seq,
                        start_s: t,
                        end_s: t,
                        frames: 1,
                        actions: (ca.action.name().into(), cb.action.name().into()),
                    })
                }
            }
        }
    }
    if let Some(done) = open.take() {
        divergences.push(done);
    }
    let mean = |v: &[f64]| {
        (!v.is_empty()).then(|| v.iter().filter(|x| x.is_finite()).sum::<f64>() / v.len() as f64)
    };
    let max = |v: &[f64]| v.iter().copied().filter(|x| x.is_finite()).reduce(f64::max);
    let same_flight = a.metadata.flight.id == b.metadata.flight.id
        || b.metadata
            .replay
            .as_ref()
            .is_some_and(|r| r.source_flight_id == a.metadata.flight.id);
    Comparison {
        a: ma.file.clone(),
        b: mb.file.clone(),
        same_flight,
        metrics,
        frames_both: theta.len() as u64,
        theta_diff_mae_deg: mean(&theta),
        theta_diff_max_deg: max(&theta),
        d_diff_mae: mean(&d),
        d_diff_max: max(&d),
        decisions_both: decided,
        command_agreement: (decided > 0).then(|| agree as f64 / decided as f64),
        first_divergence: divergences.first().cloned(),
        divergences,
    }
}

/// A `--fail-if` condition: `METRIC OP VALUE`, e.g. `time_near_cbl_share < 0.8` (run B's
/// value) or `delta.corrections_per_min > 2` (B − A).
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    /// The metric, optionally `delta.`-prefixed.
    pub metric: String,
    /// `<`, `<=`, `>`, `>=`, `==`, `!=`.
    pub op: String,
    /// The value.
    pub value: f64,
    /// The text as given.
    pub text: String,
}

impl Condition {
    /// Parses `METRIC OP VALUE`.
    pub fn parse(text: &str) -> Result<Self> {
        for op in ["<=", ">=", "==", "!=", "<", ">"] {
            if let Some((metric, value)) = text.split_once(op) {
                let value: f64 = value.trim().parse().map_err(|_| {
                    Error::Input(format!(
                        "--fail-if {text:?}: {:?} is not a number",
                        value.trim()
                    ))
                })?;
                return Ok(Self {
                    metric: metric.trim().to_string(),
                    op: op.to_string(),
                    value,
                    text: text.to_string(),
                });
            }
        }
        Err(Error::Input(format!(
            "--fail-if {text:?}: expected METRIC OP VALUE with OP one of < <= > >= == !="
        )))
    }

    /// Whether the condition holds for the comparison (an unknown metric is an error).
    pub fn holds(&self, c: &Comparison) -> Result<bool> {
        let (name, delta) = match self.metric.strip_prefix("delta.") {
            Some(name) => (name, true),
            None => (self.metric.as_str(), false),
        };
        let extra = match name {
            "command_agreement" => Some(c.command_agreement),
            "theta_diff_mae_deg" => Some(c.theta_diff_mae_deg),
            "theta_diff_max_deg" => Some(c.theta_diff_max_deg),
            "divergences" => Some(Some(c.divergences.len() as f64)),
            _ => None,
        };
        let value = match (extra, c.metrics.get(name)) {
            (Some(v), _) if !delta => v,
            (_, Some(side)) => {
                if delta {
                    side.delta
                } else {
                    side.b
                }
            }
            _ => {
                let mut known: Vec<&str> = c.metrics.keys().map(String::as_str).collect();
                known.extend([
                    "command_agreement",
                    "theta_diff_mae_deg",
                    "theta_diff_max_deg",
                    "divergences",
                ]);
                return Err(Error::Input(format!(
                    "--fail-if {:?}: unknown metric {name:?} (known: {})",
                    self.text,
                    known.join(", ")
                )));
            }
        };
        Ok(value.is_some_and(|v| self.test(v)))
    }

    /// Whether `v OP VALUE` holds.
    pub fn test(&self, v: f64) -> bool {
        match self.op.as_str() {
            "<" => v < self.value,
            "<=" => v <= self.value,
            ">" => v > self.value,
            ">=" => v >= self.value,
            "==" => v == self.value,
            _ => v != self.value,
        }
    }
}
