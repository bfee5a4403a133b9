//! Metrics on crafted flights whose answers are computed by hand.

use std::path::Path;

use analysis::{Thresholds, analyze, compare, read_flight};
use flightlog::FlightWriter;
use flightlog::messages::*;
use flightlog::metadata::{FlightInfo, FlightMetadata};

const T0: u64 = 1_577_836_800_000_000_000;
const MS: u64 = 1_000_000;

/// One processed frame: capture (ms after takeoff), θ in degrees, d, action, end to end (ms).
struct Row {
    seq: u64,
    capture_ms: u64,
    theta_deg: f64,
    d: Option<f64>,
    action: Action,
    e2e_ms: u64,
    truth_y: Option<f64>,
}

fn row(seq: u64, capture_ms: u64, theta_deg: f64, d: Option<f64>, action: Action) -> Row {
    Row {
        seq,
        capture_ms,
        theta_deg,
        d,
        action,
        e2e_ms: 100,
        truth_y: None,
    }
}

/// Writes a flight: TAKEOFF at T0, each row's estimate, command (decided at capture + 1 ms, so
/// decision times are the capture times to the millisecond) and timing, then `end` at `end_ms`.
fn write(path: &Path, rows: &[Row], end: EventKind, end_ms: u64) {
    let metadata = FlightMetadata {
        flight: FlightInfo {
            id: "crafted".into(),
            ..FlightInfo::default()
        },
        ..FlightMetadata::default()
    };
    let mut w = FlightWriter::create(path, &metadata).unwrap();
    let event = |t: u64, kind, detail: &str| FlightEvent {
        header: Header::new(t, ""),
        kind,
        has_frame_seq: false,
        frame_seq: 0,
        detail: detail.into(),
    };
    w.write(T0, &event(T0, EventKind::Takeoff, "test")).unwrap();
    for r in rows {
        if r.seq % 30 == 29 {
            w.flush().unwrap(); // as the recorder does once a second
        }
        let capture = T0 + r.capture_ms * MS;
        if let Some(y) = r.truth_y {
            w.write(
                capture,
                &TruthState {
                    header: Header::new(capture, "corridor"),
                    frame_seq: r.seq,
                    y_m: y,
                    corridor_width_m: 2.0,
                    angle_rad: 1.0f64.atan2(y),
                    distance: 0.5,
                    ..TruthState::default()
                },
            )
            .unwrap();
        }
        w.write(
            capture + MS,
            &CblEstimate {
                header: Header::new(capture, "camera"),
                frame_seq: r.seq,
                angle_rad: r.theta_deg.to_radians(),
                distance_evaluated: r.d.is_some(),
                distance: r.d.unwrap_or(f64::NAN),
            },
        )
        .unwrap();
        w.write(
            capture + MS,
            &ControlCommand {
                header: Header::new(capture + MS, "base_link"),
                frame_seq: r.seq,
                action: r.action,
                ..ControlCommand::default()
            },
        )
        .unwrap();
        let c = capture as i64;
        let sent = c + (r.e2e_ms * MS) as i64;
        w.write(
            capture + MS,
            &StageTiming {
                header: Header::new(sent as u64, ""),
                frame_seq: r.seq,
                capture_ns: c,
                receive_ns: c,
                decode_done_ns: c + 4_000_000,
                preprocess_done_ns: c + 8_000_000,
                angle_done_ns: c + 43_000_000,
                distance_done_ns: -1,
                decided_ns: sent,
                sent_ns: sent,
                measured_decode_ns: -1,
                measured_preprocess_ns: -1,
                measured_angle_ns: -1,
                measured_distance_ns: -1,
                measured_control_ns: -1,
            },
        )
        .unwrap();
    }
    let end_t = T0 + end_ms * MS;
    w.write(end_t, &event(end_t, end, "")).unwrap();
    w.finish().unwrap();
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn time_near_the_cbl_is_weighted_by_time_not_frames() {
    use Action::*;
    // Captures at 0, 0.1, 0.4, 1.0 s; the flight ends at 2.0 s. Each estimate holds until the
    // next capture: 0.1, 0.3, 0.6 and 1.0 s.
    let rows = [
        row(0, 0, 90.0, Some(0.50), Forward),     // centred, aligned
        row(3, 100, 100.0, None, RollLeft),       // neither
        row(12, 400, 92.0, Some(0.60), YawRight), // centred, not aligned
        row(30, 1000, 70.0, None, RollRight),     // neither
    ];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.mcap");
    write(&path, &rows, EventKind::Timeout, 2000);
    let flight = read_flight(&path).unwrap();
    let m = analyze(&flight, &Thresholds::default()).unwrap();
    assert!(close(m.duration_s, 2.0));
    assert!(close(m.near_cbl.centred_s, 0.1 + 0.6), "{:?}", m.near_cbl);
    assert!(close(m.near_cbl.centred_share, 0.35));
    assert!(close(m.near_cbl.aligned_s, 0.1));
    assert!(close(m.near_cbl.both_s, 0.1));
    assert!(m.near_cbl_truth.is_none(), "no truth: no truth figures");
    assert!(m.accuracy_theta.is_none());
    assert_eq!(m.outcome.ending, "TIMEOUT");
    assert_eq!(m.frames.processed, 4);
}

#[test]
fn episodes_reversals_and_quantiles_by_hand() {
    use Action::*;
    let actions = [
        RollLeft, RollLeft, RollRight, RollRight, Forward, RollLeft, Forward, Forward, Forward,
        YawLeft, YawRight,
    ];
    let e2e = [100, 200, 300, 400, 100, 100, 100, 100, 100, 100, 100];
    let rows: Vec<Row> = actions
        .iter()
        .enumerate()
        .map(|(i, a)| Row {
            e2e_ms: e2e[i],
            ..row(i as u64, i as u64 * 100, 90.0, Some(0.5), *a)
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.mcap");
    write(&path, &rows, EventKind::Timeout, 2000);
    let flight = read_flight(&path).unwrap();
    let m = analyze(&flight, &Thresholds::default()).unwrap();
    let c = &m.corrections;
    // RL [0, 0.2) RR [0.2, 0.4) F [0.4, 0.5) RL [0.5, 0.6) F [0.6, 0.9) YL [0.9, 1.0) YR [1.0, 2.0)
    // (decisions are 1 ms after capture, so every boundary moves by 1 ms; durations do not).
    let rl = &c.by_action["ROLL_LEFT"];
    assert_eq!((rl.count, rl.decisions), (2, 3));
    assert!(close(rl.longest_s, 0.2) && close(rl.mean_s, 0.15), "{rl:?}");
    assert_eq!(c.by_action["ROLL_RIGHT"].count, 1);
    assert_eq!(c.by_action["FORWARD"].count, 2);
    assert!(close(c.by_action["FORWARD"].total_s, 0.4));
    assert!(
        close(c.by_action["YAW_RIGHT"].longest_s, 0.999),
        "{:?}",
        c.by_action["YAW_RIGHT"]
    );
    assert_eq!(c.count, 5);
    assert!(close(c.per_min, 5.0 / (2.0 / 60.0)));
    // RL→RR at 0.2 s and RR→RL at 0.5 s (0.1 s of FORWARD between); YL→YR at 1.0 s.
    assert_eq!((c.roll_reversals, c.yaw_reversals), (2, 1));
    // End to end: 100 (×8), 200, 300, 400 ms. Linear quantiles of 11 values.
    let q = &m.latency["end_to_end"];
    assert_eq!(q.n, 11);
    assert!(close(q.p50_ms, 100.0) && close(q.max_ms, 400.0), "{q:?}");
    // p95: position 0.95 × 10 = 9.5 between the 10th (300) and 11th (400) sorted values.
    assert!(close(q.p95_ms, 350.0), "{q:?}");
    assert!(close(q.mean_ms, (8.0 * 100.0 + 900.0) / 11.0));
}

#[test]
fn failure_windows_and_accuracy_with_truth() {
    use Action::*;
    // The vehicle drifts left (y > 0 means left: truth θ acute) while the estimate says right
    // (obtuse θ): wrong-side estimates; then it crashes.
    let mut rows = Vec::new();
    for i in 0..20u64 {
        let y = 0.1 * i as f64; // up to 1.9 m: beyond half the 1 m half-width from 0.6 m on
        rows.push(Row {
            truth_y: Some(y.min(0.95)),
            ..row(i, i * 100, 100.0, None, RollLeft)
        });
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.mcap");
    write(&path, &rows, EventKind::Crash, 2000);
    let flight = read_flight(&path).unwrap();
    let m = analyze(&flight, &Thresholds::default()).unwrap();
    let kinds: Vec<&str> = m.failures.iter().map(|w| w.kind.as_str()).collect();
    assert!(kinds.contains(&"crash"), "{kinds:?}");
    assert!(kinds.contains(&"wrong_side"), "{kinds:?}");
    assert!(kinds.contains(&"off_centre"), "{kinds:?}");
    let off = m.failures.iter().find(|w| w.kind == "off_centre").unwrap();
    assert!(close(off.start_s, 0.6), "{off:?}"); // |y| > 0.5 m from frame 6
    let a = m.accuracy_theta.as_ref().unwrap();
    assert_eq!(a.n, 20);
    // The truth is centred (|θ* − 90°| ≤ 5°) only at frame 0 (y = 0): 19 of 20 are wrong side.
    assert!(close(a.wrong_side_share, 19.0 / 20.0), "{a:?}");
    let truth = m.near_cbl_truth.as_ref().unwrap();
    // |y| ≤ 0.15 m at frames 0 and 1: 0.2 s of 2 s.
    assert!(close(truth.centred_s, 0.2), "{truth:?}");
    // The fixed column list of many-flight tables covers every scalar a flight gives.
    let names = analysis::scalar_names();
    let given: Vec<String> = m.scalars().into_keys().collect();
    assert!(
        given.iter().all(|k| names.contains(k)),
        "{given:?} ⊄ {names:?}"
    );
    assert!(given.contains(&"truth_time_near_cbl_share".to_string()));
}

#[test]
fn compare_finds_the_divergence_segments() {
    use Action::*;
    let a_actions = [
        Forward, Forward, RollLeft, RollLeft, Forward, Forward, YawLeft, Forward,
    ];
    let b_actions = [
        Forward, Forward, Forward, RollLeft, Forward, RollRight, RollRight, Forward,
    ];
    let dir = tempfile::tempdir().unwrap();
    let build = |name: &str, actions: &[Action]| {
        let rows: Vec<Row> = actions
            .iter()
            .enumerate()
            .map(|(i, a)| row(i as u64, i as u64 * 100, 90.0, Some(0.5), *a))
            .collect();
        let path = dir.path().join(name);
        write(&path, &rows, EventKind::Timeout, 1000);
        let flight = read_flight(&path).unwrap();
        let m = analyze(&flight, &Thresholds::default()).unwrap();
        (flight, m)
    };
    let (fa, ma) = build("a.mcap", &a_actions);
    let (fb, mb) = build("b.mcap", &b_actions);
    let c = compare(&fa, &ma, &fb, &mb);
    assert_eq!(c.decisions_both, 8);
    assert!(close(c.command_agreement.unwrap(), 5.0 / 8.0));
    let segments: Vec<(u64, u64)> = c
        .divergences
        .iter()
        .map(|d| (d.first_frame, d.last_frame))
        .collect();
    assert_eq!(segments, [(2, 2), (5, 6)]);
    assert_eq!(
        c.first_divergence.as_ref().unwrap().actions,
        ("ROLL_LEFT".into(), "FORWARD".into())
    );
    assert!(close(c.theta_diff_max_deg.unwrap(), 0.0));
    let cond = analysis::Condition::parse("command_agreement < 0.9").unwrap();
    assert!(cond.holds(&c).unwrap());
    let cond = analysis::Condition::parse("delta.corrections > 0").unwrap();
    assert!(!cond.holds(&c).unwrap(), "A has 2 correction episodes, B 2");
    assert!(
        analysis::Condition::parse("nonsense < 1")
            .unwrap()
            .holds(&c)
            .is_err()
    );
}

#[test]
fn a_truncated_flight_is_analysed_as_far_as_it_goes() {
    use Action::*;
    let rows: Vec<Row> = (0..3000u64)
        .map(|i| {
            row(
                i,
                i * 33,
                90.0,
                Some(0.5),
                if i % 7 == 0 { RollLeft } else { Forward },
            )
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.mcap");
    write(&path, &rows, EventKind::Timeout, 100_000);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let flight = read_flight(&cut).unwrap();
    assert!(!flight.damage.is_empty());
    let m = analyze(&flight, &Thresholds::default()).unwrap();
    assert!(
        m.frames.processed > 100 && m.frames.processed < 3000,
        "{:?}",
        m.frames
    );
    assert!(m.outcome.ending.is_empty(), "the end was cut off");
}

#[test]
fn without_truth_the_truth_columns_are_absent_and_duplicates_are_reported() {
    use Action::*;
    let mut rows: Vec<Row> = (0..5u64)
        .map(|i| row(i, i * 100, 90.0, Some(0.5), Forward))
        .collect();
    // Frame 2 logged twice: the second copy (θ 120°) must not replace the first.
    rows.push(row(2, 250, 120.0, None, RollLeft));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.mcap");
    write(&path, &rows, EventKind::Timeout, 1000);
    let flight = read_flight(&path).unwrap();
    assert!(
        flight
            .anomalies
            .iter()
            .any(|a| a.contains("duplicate /cbl/estimate") && a.contains("frame 2")),
        "{:?}",
        flight.anomalies
    );
    let frame2 = flight.frames.iter().find(|f| f.frame_seq == 2).unwrap();
    assert!(close(frame2.estimate.unwrap().angle_rad.to_degrees(), 90.0));
    let table = analysis::export_table(&flight).unwrap();
    let names: Vec<String> = table
        .get_column_names()
        .iter()
        .map(|n| n.to_string())
        .collect();
    assert!(names.contains(&"theta_deg".to_string()));
    for truth in ["x_m", "y_m", "theta_true_deg", "d_true"] {
        assert!(
            !names.contains(&truth.to_string()),
            "{truth} present without truth"
        );
    }
}
