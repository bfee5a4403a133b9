//! Replay, controller-only replay and re-fly: faithful to the original, deterministic, and
//! right on crafted flights whose answers are counted by hand.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use flightlog::messages::*;
use flightlog::metadata::{FlightInfo, FlightMetadata, PilotInfo, VirtualCompute};
use flightlog::{FlightLog, FlightWriter, sha256_file};
use flightloop::sim_record::SimSetup;
use flightloop::{FlyOptions, SimSource, TimeMode, fly};
use pilot::{ControllerConfig, Engine, Pilot};
use recorder::{DirectRecorder, RecorderOptions};
use replay::{FrameSelection, Overrides, ReflyOptions, ReplayOptions};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../pilot/tests/fixtures")
}

fn tiny_pilot(config: ControllerConfig) -> Pilot {
    Pilot::load(
        Engine::Exact,
        &fixtures().join("angle_tiny.onnx"),
        Some(&fixtures().join("distance_tiny.onnx")),
        config,
    )
    .unwrap()
}

/// A virtual-time simulated flight with the tiny models, written as `cbl fly` writes one.
fn fly_sim(path: &Path, seed: u64, seconds: u64, wind: f64) {
    let mut setup = SimSetup::new(0, 15, 80);
    setup.config.seed = seed;
    setup.config.vehicle.gust_sigma_mps = wind;
    let mut pilot = tiny_pilot(ControllerConfig::default());
    let options = FlyOptions {
        max_duration_ns: seconds * 1_000_000_000,
        ..FlyOptions::default()
    };
    let TimeMode::Virtual(compute) = options.time_mode else {
        unreachable!()
    };
    let metadata = FlightMetadata {
        flight: FlightInfo {
            id: format!("test-{seed}"),
            source: "sim".into(),
            seed: seed.to_string(),
            corridor: setup.corridor_name(),
            start_time_ns: setup.config.start_ns,
            time_mode: "virtual".into(),
            compute: Some(compute),
            duration_limit_ns: Some(options.max_duration_ns),
            ..FlightInfo::default()
        },
        pilot: Some(pilot.metadata()),
        sim: Some(setup.to_record()),
        ..FlightMetadata::default()
    };
    let mut sink = DirectRecorder::create(path, &metadata, &writer_options()).unwrap();
    fly(
        &mut SimSource::from_setup(&setup),
        &mut pilot,
        &mut sink,
        &options,
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .unwrap();
    sink.finish().unwrap();
}

fn writer_options() -> RecorderOptions {
    RecorderOptions {
        wall_clock_flush: false,
        ..RecorderOptions::default()
    }
}

fn options_with_fixture_models() -> Overrides {
    Overrides {
        model_dirs: vec![fixtures()],
        ..Overrides::default()
    }
}

/// Every message of `topic`, as (log time, CDR bytes).
fn raw(path: &Path, topic: &str) -> Vec<(u64, Vec<u8>)> {
    let log = FlightLog::open(path).unwrap();
    log.messages(Some(&[topic]))
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.log_time_ns, m.data)
        })
        .collect()
}

fn replay_with(input: &Path, output: &Path, options: &ReplayOptions) -> replay::ReplayOutcome {
    replay::replay(input, output, options, &mut |_| {}).unwrap()
}

#[test]
fn replaying_with_the_same_pilot_reproduces_every_estimate_and_command_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("flight.mcap");
    fly_sim(&original, 1, 5, 0.2);
    let out = dir.path().join("replay.mcap");
    let options = ReplayOptions {
        overrides: options_with_fixture_models(),
        include_frames: true,
        ..ReplayOptions::default()
    };
    let outcome = replay_with(&original, &out, &options);
    assert!(outcome.report.processed > 30, "{:?}", outcome.report);
    for topic in [
        TOPIC_ESTIMATE,
        TOPIC_COMMAND,
        TOPIC_TIMING,
        TOPIC_TRUTH,
        TOPIC_IMAGE,
    ] {
        assert_eq!(raw(&original, topic), raw(&out, topic), "{topic}");
    }
    let meta = FlightLog::open(&out).unwrap().metadata();
    let replay = meta.replay.unwrap();
    assert_eq!(replay.mode, "replay");
    assert_eq!(replay.source_sha256, sha256_file(&original).unwrap());
    assert_eq!(replay.models.len(), 2);
    assert_eq!(
        replay.models[0].sha256,
        sha256_file(&fixtures().join("angle_tiny.onnx")).unwrap()
    );
    // Controller-only gives the same commands too.
    let controller_only = dir.path().join("controller.mcap");
    let reuse = ReplayOptions {
        reuse_estimates: true,
        ..ReplayOptions::default()
    };
    let outcome = replay::replay(&original, &controller_only, &reuse, &mut |_| {}).unwrap();
    assert_eq!(outcome.distance_missing, 0);
    assert_eq!(
        raw(&original, TOPIC_COMMAND),
        raw(&controller_only, TOPIC_COMMAND)
    );
    assert_eq!(
        raw(&original, TOPIC_TIMING),
        raw(&controller_only, TOPIC_TIMING)
    );
    assert!(raw(&controller_only, TOPIC_IMAGE).is_empty());
}

#[test]
fn refly_with_the_same_pilot_reproduces_every_message_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("flight.mcap");
    fly_sim(&original, 2, 4, 0.3);
    let out = dir.path().join("refly.mcap");
    let options = ReflyOptions {
        overrides: options_with_fixture_models(),
        ..ReflyOptions::default()
    };
    let outcome = replay::refly(&original, &out, &options, &mut |_| {}).unwrap();
    assert!(
        outcome.resolved.assumed.is_empty(),
        "{:?}",
        outcome.resolved.assumed
    );
    for topic in [
        TOPIC_IMAGE,
        TOPIC_ESTIMATE,
        TOPIC_COMMAND,
        TOPIC_TIMING,
        TOPIC_EVENT,
        TOPIC_TRUTH,
    ] {
        let (a, b) = (raw(&original, topic), raw(&out, topic));
        assert!(!a.is_empty(), "{topic}");
        assert_eq!(a, b, "{topic}");
    }
    let (a, b) = (
        FlightLog::open(&original).unwrap(),
        FlightLog::open(&out).unwrap(),
    );
    let mut meta_a = a.metadata();
    let meta_b = b.metadata();
    assert!(meta_a.replay.is_none());
    meta_a.replay = meta_b.replay.clone();
    assert_eq!(meta_a, meta_b, "only cbl.replay differs");
    assert_eq!(meta_b.replay.unwrap().mode, "refly");

    // A different controller re-flown changes the flight.
    let changed = dir.path().join("refly-roll.mcap");
    let mut options = options;
    options.overrides.sets = vec![("roll".into(), "0.6".into())];
    replay::refly(&original, &changed, &options, &mut |_| {}).unwrap();
    assert_ne!(raw(&original, TOPIC_TRUTH), raw(&changed, TOPIC_TRUTH));
}

#[test]
fn the_same_inputs_give_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("flight.mcap");
    fly_sim(&original, 3, 3, 0.1);
    let options = ReplayOptions {
        overrides: Overrides {
            sets: vec![("delta_theta_deg".into(), "3".into())],
            ..options_with_fixture_models()
        },
        selection: FrameSelection::Schedule,
        include_frames: false,
        ..ReplayOptions::default()
    };
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    replay_with(&original, &a, &options);
    replay_with(&original, &b, &options);
    assert_eq!(sha256_file(&a).unwrap(), sha256_file(&b).unwrap());
}

#[test]
fn the_pipeline_changes_no_byte_in_any_selection() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("flight.mcap");
    fly_sim(&original, 4, 4, 0.2);
    for selection in [
        FrameSelection::Recorded,
        FrameSelection::Schedule,
        FrameSelection::EveryFrame,
    ] {
        for include_frames in [false, true] {
            let options = ReplayOptions {
                overrides: Overrides {
                    sets: vec![("delta_theta_deg".into(), "3".into())],
                    ..options_with_fixture_models()
                },
                selection,
                include_frames,
                ..ReplayOptions::default()
            };
            let plain = dir.path().join("plain.mcap");
            let piped = dir.path().join("piped.mcap");
            let a = replay_with(&original, &plain, &options);
            let pipelined = ReplayOptions {
                pipeline: true,
                ..options
            };
            let b = replay_with(&original, &piped, &pipelined);
            assert!(a.report.processed > 20, "{:?}", a.report);
            assert_eq!(a.report.processed, b.report.processed);
            assert_eq!(
                sha256_file(&plain).unwrap(),
                sha256_file(&piped).unwrap(),
                "{selection:?}, frames {include_frames}"
            );
        }
    }
}

/// A JPEG frame of the simulated corridor (for flights crafted by hand).
fn jpeg(seq: u64) -> Vec<u8> {
    let corridor = sim::CorridorFamily { seed: 0 }.corridor(1);
    let pose = sim::Pose {
        x_m: 1.0 + seq as f64 * 0.02,
        y_m: 0.0,
        yaw_rad: 0.0,
    };
    let image = sim::Renderer::new(&corridor).render(&sim::Camera::default(), &pose, seq);
    sim::encode_jpeg(&image, 80).unwrap()
}

const T0: u64 = 1_577_836_800_000_000_000;
const PERIOD: u64 = 33_333_333;

/// A hand-made flight: `frames` images at 30 fps arriving as captured, and for each frame in
/// `estimates` a recorded estimate (θ in degrees, d) with its timing, as a virtual pilot with
/// `compute` would have logged it.
fn crafted(path: &Path, frames: u64, estimates: &BTreeMap<u64, (f64, Option<f64>)>, images: bool) {
    let compute = VirtualCompute::default();
    let metadata = FlightMetadata {
        flight: FlightInfo {
            id: "crafted".into(),
            source: "test".into(),
            time_mode: "virtual".into(),
            compute: Some(compute),
            ..FlightInfo::default()
        },
        pilot: Some(PilotInfo {
            controller_toml: ControllerConfig::default().to_toml(),
            ..PilotInfo::default()
        }),
        ..FlightMetadata::default()
    };
    let mut w = FlightWriter::create(path, &metadata).unwrap();
    for seq in 0..frames {
        let t = T0 + seq * PERIOD;
        if images {
            let image = CompressedImage {
                header: Header::new(t, "camera"),
                format: "jpeg".into(),
                data: jpeg(seq),
            };
            w.write_image(t, seq, &image).unwrap();
        }
        if let Some(&(theta_deg, d)) = estimates.get(&seq) {
            let angle_ns = t + compute.decode_ns + compute.preprocess_ns + compute.angle_ns;
            let distance_ns = d.map(|_| angle_ns + compute.distance_ns);
            let decided = distance_ns.unwrap_or(angle_ns) + compute.control_ns;
            w.write(
                distance_ns.unwrap_or(angle_ns),
                &CblEstimate {
                    header: Header::new(t, "camera"),
                    frame_seq: seq,
                    angle_rad: theta_deg.to_radians(),
                    distance_evaluated: d.is_some(),
                    distance: d.unwrap_or(f64::NAN),
                },
            )
            .unwrap();
            w.write(
                decided,
                &StageTiming {
                    header: Header::new(decided, ""),
                    frame_seq: seq,
                    capture_ns: t as i64,
                    receive_ns: t as i64,
                    decode_done_ns: (t + compute.decode_ns) as i64,
                    preprocess_done_ns: (t + compute.decode_ns + compute.preprocess_ns) as i64,
                    angle_done_ns: angle_ns as i64,
                    distance_done_ns: distance_ns.map(|x| x as i64).unwrap_or(-1),
                    decided_ns: decided as i64,
                    sent_ns: decided as i64,
                    measured_decode_ns: -1,
                    measured_preprocess_ns: -1,
                    measured_angle_ns: -1,
                    measured_distance_ns: -1,
                    measured_control_ns: -1,
                },
            )
            .unwrap();
        }
    }
    w.finish().unwrap();
}

fn actions(path: &Path) -> Vec<(u64, Action)> {
    FlightLog::open(path)
        .unwrap()
        .read::<ControlCommand>()
        .unwrap()
        .map(|c| {
            let c = c.unwrap().message;
            (c.frame_seq, c.action)
        })
        .collect()
}

#[test]
fn a_threshold_change_gives_exactly_the_command_changes_counted_by_hand() {
    // θ (degrees) and d of frames 0, 3, 6, …; δθ 5° and δd 0.05 as flown.
    let recorded: BTreeMap<u64, (f64, Option<f64>)> = [
        (0, (90.0, Some(0.50))),  // FORWARD; δθ 2 → FORWARD
        (3, (93.0, Some(0.50))),  // FORWARD; δθ 2 → ROLL_LEFT (93 > 92)
        (6, (86.0, Some(0.53))),  // FORWARD; δθ 2 → ROLL_RIGHT (86 < 88)
        (9, (97.0, None)),        // ROLL_LEFT either way
        (12, (91.5, Some(0.44))), // YAW_LEFT either way (d < 0.45)
        (15, (84.0, None)),       // ROLL_RIGHT either way
        (18, (94.9, Some(0.58))), // YAW_RIGHT; δθ 2 → ROLL_LEFT
    ]
    .into();
    let dir = tempfile::tempdir().unwrap();
    let flight = dir.path().join("crafted.mcap");
    crafted(&flight, 20, &recorded, false);
    let run = |sets: Vec<(String, String)>, name: &str| {
        let out = dir.path().join(name);
        let options = ReplayOptions {
            reuse_estimates: true,
            overrides: Overrides {
                sets,
                ..Overrides::default()
            },
            ..ReplayOptions::default()
        };
        let outcome = replay::replay(&flight, &out, &options, &mut |_| {}).unwrap();
        (actions(&out), outcome)
    };
    let (same, _) = run(vec![], "same.mcap");
    use Action::*;
    let seqs = [0, 3, 6, 9, 12, 15, 18];
    let expect = |a: [Action; 7]| seqs.iter().copied().zip(a).collect::<Vec<_>>();
    assert_eq!(
        same,
        expect([
            Forward, Forward, Forward, RollLeft, YawLeft, RollRight, YawRight
        ])
    );
    let (narrow, outcome) = run(vec![("delta_theta_deg".into(), "2".into())], "narrow.mcap");
    assert_eq!(
        narrow,
        expect([
            Forward, RollLeft, RollRight, RollLeft, YawLeft, RollRight, RollLeft
        ])
    );
    assert_eq!(outcome.distance_missing, 0);
    // Wider: frames 9 (97°) and 15 (84°) become centred, but their d was never computed.
    let (wide, outcome) = run(vec![("delta_theta_deg".into(), "8".into())], "wide.mcap");
    assert_eq!(outcome.distance_missing, 2);
    assert_eq!(wide[3], (9, Hover));
    assert_eq!(wide[5], (15, Hover));
    // The fast path of sweeps agrees with the flight loop.
    let config = ControllerConfig::default()
        .with_override("delta_theta_deg", "2")
        .unwrap();
    let triples: Vec<(u64, f64, Option<f64>)> = recorded
        .iter()
        .map(|(seq, (theta, d))| (T0 + seq * PERIOD, theta.to_radians(), *d))
        .collect();
    let (decisions, _) = replay::decide_all(&config, &triples);
    let fast: Vec<Action> = decisions.iter().map(|d| d.action).collect();
    assert_eq!(fast, narrow.iter().map(|(_, a)| *a).collect::<Vec<_>>());
}

#[test]
fn schedule_with_a_slower_model_processes_the_frames_counted_by_hand() {
    // 30 frames at 30 fps, arriving as captured. Each step takes exactly 100 ms (all in the
    // angle network): frame 0 starts at 0 and ends at 100 ms; frame 3 (99.99 ms) has arrived
    // and waits, so it starts at 100 ms; then 6, 9, …, 27 (ends 1 000 ms); frames 28 and 29
    // arrive meanwhile and 29, the newest, is processed last: 11 frames.
    let dir = tempfile::tempdir().unwrap();
    let flight = dir.path().join("crafted.mcap");
    let every: BTreeMap<u64, (f64, Option<f64>)> =
        (0..30).map(|s| (s, (90.0, Some(0.5)))).collect();
    crafted(&flight, 30, &every, true);
    let mut sets: Vec<(String, String)> = ["decode", "preprocess", "distance", "control"]
        .iter()
        .map(|k| (format!("compute.{k}_ms"), "0".to_string()))
        .collect();
    sets.push(("compute.angle_ms".into(), "100".into()));
    let options = ReplayOptions {
        overrides: Overrides {
            angle_model: Some(fixtures().join("angle_tiny.onnx")),
            distance_model: Some(fixtures().join("distance_tiny.onnx")),
            sets,
            ..Overrides::default()
        },
        selection: FrameSelection::Schedule,
        ..ReplayOptions::default()
    };
    let out = dir.path().join("schedule.mcap");
    let outcome = replay_with(&flight, &out, &options);
    let processed: Vec<u64> = actions(&out).iter().map(|(s, _)| *s).collect();
    assert_eq!(processed, [0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 29]);
    assert_eq!(outcome.report.frames, 30);
    // Every frame, and the recorded choice (all 30 here).
    let every_out = dir.path().join("every.mcap");
    let every_frame = ReplayOptions {
        selection: FrameSelection::EveryFrame,
        ..options.clone()
    };
    replay_with(&flight, &every_out, &every_frame);
    assert_eq!(actions(&every_out).len(), 30);
}

#[test]
fn bad_inputs_are_refused_with_one_clear_reason() {
    let dir = tempfile::tempdir().unwrap();
    let no_frames = dir.path().join("no-frames.mcap");
    crafted(&no_frames, 5, &[(0, (90.0, Some(0.5)))].into(), false);
    let out = dir.path().join("out.mcap");
    let options = ReplayOptions {
        overrides: Overrides {
            angle_model: Some(fixtures().join("angle_tiny.onnx")),
            ..Overrides::default()
        },
        ..ReplayOptions::default()
    };
    let error = replay::replay(&no_frames, &out, &options, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(error.contains("no camera frames"), "{error}");
    assert!(!out.exists());

    // The original models are found nowhere.
    let sim_flight = dir.path().join("sim.mcap");
    fly_sim(&sim_flight, 4, 1, 0.1);
    let error = replay::replay(&sim_flight, &out, &ReplayOptions::default(), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(error.contains("is in none of"), "{error}");

    // A model of the wrong input shape.
    let wrong = ReplayOptions {
        overrides: Overrides {
            angle_model: Some(fixtures().join("wrong_input.onnx")),
            ..options_with_fixture_models()
        },
        ..ReplayOptions::default()
    };
    let error = replay::replay(&sim_flight, &out, &wrong, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(error.contains("wrong_input.onnx"), "{error}");
    assert!(!out.exists());

    // Output equal to input.
    let error = replay::replay(
        &sim_flight,
        &sim_flight,
        &ReplayOptions::default(),
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("the output is the input"), "{error}");

    // An unknown key and a value out of range.
    assert!(replay::settings::check_set("delta", "3").is_err());
    assert!(replay::settings::check_set("delta_d", "0.7").is_err());
    assert!(replay::settings::check_set("compute.angle_ms", "-1").is_err());
}

#[test]
fn a_truncated_flight_is_replayed_as_far_as_it_goes() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("flight.mcap");
    fly_sim(&original, 5, 6, 0.1);
    let bytes = std::fs::read(&original).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let out = dir.path().join("out.mcap");
    let options = ReplayOptions {
        overrides: options_with_fixture_models(),
        include_frames: true,
        ..ReplayOptions::default()
    };
    let outcome = replay_with(&cut, &out, &options);
    assert!(outcome.data_lost());
    assert!(!outcome.source_problems.is_empty());
    let full = raw(&original, TOPIC_COMMAND);
    let part = raw(&out, TOPIC_COMMAND);
    assert!(
        !part.is_empty() && part.len() < full.len(),
        "{} of {}",
        part.len(),
        full.len()
    );
    assert_eq!(part[..], full[..part.len()]);
}
