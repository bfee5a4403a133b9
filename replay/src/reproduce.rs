//! How a run of a flight's own pilot reproduces the flight: bit for bit where the inference
//! platforms promise it, otherwise estimates within a stated tolerance and decisions exactly,
//! with the first divergence named (docs/DETERMINISM.md).

use std::collections::BTreeMap;

use flightlog::messages::{CblEstimate, ControlCommand};
use flightlog::metadata::InferenceInfo;

use crate::recorded::RecordedFlight;

/// Largest |Δθ| (rad) between estimates of two inference platforms that still counts as the
/// same estimate: 1e-4 rad (0.0057°), about 800 float32 ULP at 90°, a hundredth of the best
/// sample model's error; the largest difference measured between ONNX Runtime's kernel paths
/// and the exact engine on the sample flights is far below it (BENCHMARKS.md).
pub const THETA_TOLERANCE_RAD: f64 = 1e-4;
/// Largest |Δd| between estimates of two inference platforms that still counts as the same.
pub const DISTANCE_TOLERANCE: f64 = 1e-4;

/// The outcome of a reproduction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Every estimate and command the same bits.
    Identical,
    /// Estimates within the tolerance and every action the same (the platforms differ, so bits
    /// were not promised).
    WithinTolerance,
    /// An action, an estimate beyond the tolerance, or (where the platforms promise the same
    /// bits) any bit differs; see [`Reproduction::first_divergence`].
    Differs,
}

impl Verdict {
    /// Its name in JSON (`identical`, `within-tolerance`, `differs`).
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Identical => "identical",
            Verdict::WithinTolerance => "within-tolerance",
            Verdict::Differs => "differs",
        }
    }
}

/// Where two runs first part.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    /// The frame.
    pub frame_seq: u64,
    /// Its capture time on the flight clock, ns.
    pub time_ns: u64,
    /// What differs, for people.
    pub what: String,
}

/// How a run's estimates and decisions compare with the flight's.
#[derive(Debug, Clone, PartialEq)]
pub struct Reproduction {
    /// `Ok` when the recorded and this run's inference platforms promise the same bits;
    /// otherwise why they do not.
    pub same_platform: Result<(), String>,
    /// The platform the flight recorded (None: recorded before platforms were).
    pub recorded_platform: Option<InferenceInfo>,
    /// This run's.
    pub platform: Option<InferenceInfo>,
    /// Estimates of frames both runs processed, compared.
    pub estimates_compared: u64,
    /// Of those, the same bits (θ and d).
    pub estimates_identical: u64,
    /// Largest |Δθ|, rad, and |Δd| over the compared estimates.
    pub max_theta_diff_rad: f64,
    /// Largest |Δd|.
    pub max_distance_diff: f64,
    /// Commands compared (in order, by frame).
    pub commands_compared: u64,
    /// Of those, the same action.
    pub actions_identical: u64,
    /// The first frame where the runs part, if they do.
    pub first_divergence: Option<Divergence>,
    /// The outcome.
    pub verdict: Verdict,
}

impl Reproduction {
    /// One line for people.
    pub fn summary(&self) -> String {
        let diff = format!(
            "max |Δθ| {:.1e} rad, |Δd| {:.1e}",
            self.max_theta_diff_rad, self.max_distance_diff
        );
        match self.verdict {
            Verdict::Identical => format!(
                "bit for bit: {} estimates and {} commands identical",
                self.estimates_compared, self.commands_compared
            ),
            Verdict::WithinTolerance => format!(
                "within tolerance: {} of {} estimates bit-identical, the rest within {THETA_TOLERANCE_RAD:.0e} ({diff}); all {} actions identical",
                self.estimates_identical, self.estimates_compared, self.commands_compared
            ),
            Verdict::Differs => {
                let at = self.first_divergence.as_ref().map_or(String::new(), |d| {
                    format!(
                        "; first at frame {} ({:.3} s): {}",
                        d.frame_seq,
                        d.time_ns as f64 * 1e-9,
                        d.what
                    )
                });
                format!(
                    "differs: {} of {} estimates and {} of {} actions identical ({diff}){at}",
                    self.estimates_identical,
                    self.estimates_compared,
                    self.actions_identical,
                    self.commands_compared
                )
            }
        }
    }
}

fn estimate_text(e: &CblEstimate) -> String {
    if e.distance_evaluated {
        format!("θ {:.9} rad, d {:.9}", e.angle_rad, e.distance)
    } else {
        format!("θ {:.9} rad", e.angle_rad)
    }
}

fn same_bits(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn diff(a: f64, b: f64) -> f64 {
    if a.is_nan() && b.is_nan() {
        0.0
    } else if a.is_nan() || b.is_nan() {
        f64::INFINITY
    } else {
        (a - b).abs()
    }
}

/// Compares `run` (a replay or re-fly of `original` with its own pilot, on `platform`) with
/// `original`. `closed_loop`: a re-fly, whose frames are the same only until the first decision
/// that differs (the comparison stops there).
pub fn compare(
    original: &RecordedFlight,
    run: &RecordedFlight,
    platform: Option<InferenceInfo>,
    closed_loop: bool,
) -> Reproduction {
    let messages = |f: &RecordedFlight| Messages {
        estimates: f.estimates.iter().map(|e| e.message.clone()).collect(),
        commands: f.commands.iter().map(|c| c.message.clone()).collect(),
    };
    compare_messages(
        original.metadata.pilot.as_ref(),
        &messages(original),
        &messages(run),
        platform,
        closed_loop,
    )
}

/// The estimates and commands of one run, in file order.
pub(crate) struct Messages {
    pub estimates: Vec<CblEstimate>,
    pub commands: Vec<ControlCommand>,
}

/// [`compare`] of the messages themselves; `recorded_pilot` is the original's `cbl.pilot`.
pub(crate) fn compare_messages(
    recorded_pilot: Option<&flightlog::metadata::PilotInfo>,
    original: &Messages,
    run: &Messages,
    platform: Option<InferenceInfo>,
    closed_loop: bool,
) -> Reproduction {
    let recorded_platform = recorded_pilot.and_then(|p| p.inference.clone());
    let same_platform = match &platform {
        Some(now) => flightlog::metadata::same_bits(
            recorded_platform.as_ref(),
            recorded_pilot.map_or("", |p| p.onnxruntime_version.as_str()),
            now,
        ),
        // Controller-only: no inference ran; the estimates are the recorded ones.
        None => Ok(()),
    };
    let bits_promised = same_platform.is_ok();
    let recorded: BTreeMap<u64, &CblEstimate> = original
        .estimates
        .iter()
        .map(|e| (e.frame_seq, e))
        .collect();
    let mut out = Reproduction {
        same_platform,
        recorded_platform,
        platform,
        estimates_compared: 0,
        estimates_identical: 0,
        max_theta_diff_rad: 0.0,
        max_distance_diff: 0.0,
        commands_compared: 0,
        actions_identical: 0,
        first_divergence: None,
        verdict: Verdict::Identical,
    };
    let mut beyond = false;
    let mut bits_differ = false;
    // Keeps the earliest divergence (commands and estimates are compared one after the other).
    let diverge = |out: &mut Reproduction, frame_seq: u64, time_ns: u64, what: String| {
        if out
            .first_divergence
            .as_ref()
            .is_none_or(|d| frame_seq < d.frame_seq)
        {
            out.first_divergence = Some(Divergence {
                frame_seq,
                time_ns,
                what,
            });
        }
    };
    let (a_cmds, b_cmds) = (&original.commands, &run.commands);
    // The last frame compared: in a re-fly, up to the first differing action.
    let mut stop_after: Option<u64> = None;
    for (a, b) in a_cmds.iter().zip(b_cmds) {
        out.commands_compared += 1;
        if a.frame_seq != b.frame_seq || a.action != b.action {
            diverge(
                &mut out,
                b.frame_seq.min(a.frame_seq),
                b.header.stamp.as_ns().min(a.header.stamp.as_ns()),
                if a.frame_seq == b.frame_seq {
                    format!("recorded {:?}, this run {:?}", a.action, b.action)
                } else {
                    format!(
                        "the recorded command was for frame {}, this run's for frame {}",
                        a.frame_seq, b.frame_seq
                    )
                },
            );
            if closed_loop {
                stop_after = Some(a.frame_seq.min(b.frame_seq));
                break;
            }
            continue;
        }
        out.actions_identical += 1;
        let setpoints = [(a.pitch, b.pitch), (a.roll, b.roll), (a.yaw, b.yaw)];
        if setpoints.iter().any(|(x, y)| x.to_bits() != y.to_bits()) {
            bits_differ = true;
        }
    }
    if a_cmds.len() != b_cmds.len() && stop_after.is_none() {
        let (seq, time) = b_cmds
            .get(a_cmds.len().min(b_cmds.len()))
            .or_else(|| a_cmds.get(a_cmds.len().min(b_cmds.len())))
            .map_or((0, 0), |c| (c.frame_seq, c.header.stamp.as_ns()));
        diverge(
            &mut out,
            seq,
            time,
            format!(
                "the recorded flight has {} commands, this run {}",
                a_cmds.len(),
                b_cmds.len()
            ),
        );
    }
    for b in &run.estimates {
        if stop_after.is_some_and(|last| b.frame_seq > last) {
            break;
        }
        let Some(a) = recorded.get(&b.frame_seq) else {
            continue;
        };
        out.estimates_compared += 1;
        let dt = diff(a.angle_rad, b.angle_rad);
        let both_d = a.distance_evaluated && b.distance_evaluated;
        let dd = if both_d {
            diff(a.distance, b.distance)
        } else {
            0.0
        };
        out.max_theta_diff_rad = out.max_theta_diff_rad.max(dt);
        out.max_distance_diff = out.max_distance_diff.max(dd);
        let identical = same_bits(a.angle_rad, b.angle_rad)
            && a.distance_evaluated == b.distance_evaluated
            && (!both_d || same_bits(a.distance, b.distance));
        if identical {
            out.estimates_identical += 1;
            continue;
        }
        bits_differ = true;
        let over = dt > THETA_TOLERANCE_RAD
            || dd > DISTANCE_TOLERANCE
            || a.distance_evaluated != b.distance_evaluated;
        if over {
            beyond = true;
        }
        if over || bits_promised {
            diverge(
                &mut out,
                b.frame_seq,
                b.header.stamp.as_ns(),
                format!(
                    "estimate recorded {}, this run {}{}",
                    estimate_text(a),
                    estimate_text(b),
                    if over {
                        ""
                    } else {
                        " (the platforms promise the same bits)"
                    }
                ),
            );
        }
    }
    out.verdict = if out.first_divergence.is_some() || beyond {
        Verdict::Differs
    } else if bits_differ {
        Verdict::WithinTolerance
    } else {
        Verdict::Identical
    };
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use flightlog::messages::{Action, Header, Time};
    use flightlog::metadata::PilotInfo;

    fn platform(bits: &str) -> InferenceInfo {
        InferenceInfo {
            bits: bits.into(),
            ..InferenceInfo::default()
        }
    }

    fn run(thetas: &[f64], actions: &[Action]) -> Messages {
        let header = |i: usize| Header {
            stamp: Time::from_ns(i as u64 * 50_000_000),
            ..Header::default()
        };
        Messages {
            estimates: thetas
                .iter()
                .enumerate()
                .map(|(i, t)| CblEstimate {
                    header: header(i),
                    frame_seq: i as u64,
                    angle_rad: *t,
                    distance_evaluated: true,
                    distance: 0.5,
                })
                .collect(),
            commands: actions
                .iter()
                .enumerate()
                .map(|(i, a)| ControlCommand {
                    header: header(i),
                    frame_seq: i as u64,
                    action: *a,
                    ..ControlCommand::default()
                })
                .collect(),
        }
    }

    fn pilot(bits: &str) -> PilotInfo {
        PilotInfo {
            inference: Some(platform(bits)),
            ..PilotInfo::default()
        }
    }

    const F: Action = Action::Forward;
    const L: Action = Action::RollLeft;

    #[test]
    fn the_same_bits_on_the_same_platform_are_identical() {
        let a = run(&[1.5, 1.6, 1.4], &[F, F, L]);
        let r = compare_messages(Some(&pilot("x/1")), &a, &a, Some(platform("x/1")), false);
        assert_eq!(r.verdict, Verdict::Identical);
        assert!(r.same_platform.is_ok());
        assert_eq!((r.estimates_compared, r.commands_compared), (3, 3));
    }

    #[test]
    fn a_last_bit_is_within_tolerance_across_platforms_and_differs_on_one() {
        let a = run(&[1.5, 1.6, 1.4], &[F, F, L]);
        let nudged = 1.6f64.next_up();
        let b = run(&[1.5, nudged, 1.4], &[F, F, L]);
        let across = compare_messages(Some(&pilot("x/1")), &a, &b, Some(platform("y/1")), false);
        assert_eq!(across.verdict, Verdict::WithinTolerance);
        assert_eq!(across.estimates_identical, 2);
        assert!(across.first_divergence.is_none());
        // Where the platforms promise the same bits, one bit is a difference, named.
        let same = compare_messages(Some(&pilot("x/1")), &a, &b, Some(platform("x/1")), false);
        assert_eq!(same.verdict, Verdict::Differs);
        let d = same.first_divergence.unwrap();
        assert_eq!(d.frame_seq, 1);
        assert!(d.what.contains("promise the same bits"), "{}", d.what);
        // A flight that does not record its platform never promises bits.
        let unknown = compare_messages(None, &a, &b, Some(platform("x/1")), false);
        assert!(
            unknown
                .same_platform
                .unwrap_err()
                .contains("does not record")
        );
        assert_eq!(unknown.verdict, Verdict::WithinTolerance);
    }

    #[test]
    fn an_estimate_beyond_the_tolerance_or_a_flipped_action_differs_at_its_frame() {
        let a = run(&[1.5, 1.6, 1.4, 1.5], &[F, F, L, F]);
        let far = run(
            &[1.5, 1.6, 1.4 + 2.0 * THETA_TOLERANCE_RAD, 1.5],
            &[F, F, L, F],
        );
        let r = compare_messages(None, &a, &far, Some(platform("y/1")), false);
        assert_eq!(r.verdict, Verdict::Differs);
        assert_eq!(r.first_divergence.unwrap().frame_seq, 2);
        let flipped = run(&[1.5, 1.6, 1.4, 1.5], &[F, L, L, F]);
        let r = compare_messages(None, &a, &flipped, Some(platform("y/1")), false);
        assert_eq!(r.verdict, Verdict::Differs);
        let d = r.first_divergence.unwrap();
        assert_eq!((d.frame_seq, d.time_ns), (1, 50_000_000));
        assert!(d.what.contains("RollLeft"), "{}", d.what);
        assert_eq!(r.actions_identical, 3);
        // A re-fly stops comparing at the first action that differs: its frames part there.
        let r = compare_messages(None, &a, &flipped, Some(platform("y/1")), true);
        assert_eq!(r.commands_compared, 2);
        assert_eq!(r.estimates_compared, 2);
    }
}
