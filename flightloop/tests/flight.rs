//! The flight loop: determinism, what a flight log holds, the frame selections.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use flightlog::messages::*;
use flightlog::metadata::FlightMetadata;
use flightlog::{FlightLog, sha256_file};
use flightloop::{Ending, FlyOptions, SimSource, fly};
use pilot::{ControllerConfig, Engine, Pilot};
use recorder::{Recorder, RecorderOptions};
use sim::{CorridorFamily, SimConfig};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../pilot/tests/fixtures")
        .join(name)
}

fn pilot() -> Pilot {
    Pilot::load(
        Engine::Exact,
        &fixture("angle_tiny.onnx"),
        Some(&fixture("distance_tiny.onnx")),
        ControllerConfig::default(),
    )
    .unwrap()
}

fn simulated(seed: u64) -> SimSource {
    let mut config = SimConfig::new(CorridorFamily { seed: 0 }.corridor(15));
    config.seed = seed;
    SimSource::new(config, "test corridor".into(), 85)
}

fn record_flight(path: &Path, seed: u64, max_s: u64) -> flightloop::FlightReport {
    let options = FlyOptions {
        max_duration_ns: max_s * 1_000_000_000,
        ..FlyOptions::default()
    };
    fly_to(path, seed, &options, false).0
}

/// Flies the simulator with the tiny models into `path`, with the next frame made on a second
/// thread when `speculate`; the report, and how many frames came from that thread and how many
/// not ([`SimSource::made_ahead`]).
fn fly_to(
    path: &Path,
    seed: u64,
    options: &FlyOptions,
    speculate: bool,
) -> (flightloop::FlightReport, (u64, u64)) {
    let mut recorder = Recorder::start(
        path,
        &FlightMetadata::default(),
        RecorderOptions {
            wall_clock_flush: false,
            ..RecorderOptions::default()
        },
    )
    .unwrap();
    let mut pilot = pilot();
    let mut source = simulated(seed);
    if speculate {
        source.speculate(Some(pilot.preparer()));
    }
    let report = fly(
        &mut source,
        &mut pilot,
        &mut recorder,
        options,
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .unwrap();
    recorder.finish().unwrap();
    (report, source.made_ahead())
}

#[test]
fn virtual_flights_with_the_same_seed_are_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a.mcap"),
        dir.path().join("b.mcap"),
        dir.path().join("c.mcap"),
    );
    record_flight(&a, 3, 4);
    record_flight(&b, 3, 4);
    record_flight(&c, 4, 4);
    assert_eq!(sha256_file(&a).unwrap(), sha256_file(&b).unwrap());
    assert_ne!(
        sha256_file(&a).unwrap(),
        sha256_file(&c).unwrap(),
        "the seed drives wind and jitter"
    );
}

#[test]
fn a_flight_log_joins_up() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.mcap");
    let report = record_flight(&path, 1, 3);
    let log = FlightLog::open(&path).unwrap();
    assert!(log.integrity().is_complete());
    let (rows, problems) = log.frames(true).unwrap();
    assert!(problems.is_empty());
    assert_eq!(rows.len() as u64, report.frames);
    let processed: Vec<_> = rows.iter().filter(|r| r.estimate.is_some()).collect();
    assert_eq!(processed.len() as u64, report.processed);
    assert!(
        report.processed < report.frames,
        "frames arriving while the pilot is busy are not processed"
    );
    for row in &rows {
        let image = row.image.as_ref().expect("no drops in this flight");
        let truth = row.truth.as_ref().unwrap();
        assert_eq!(
            image.message.header.stamp, truth.message.header.stamp,
            "stamp = capture time"
        );
        if let (Some(timing), Some(command)) = (&row.timing, &row.command) {
            let t = &timing.message;
            assert_eq!(t.capture_ns as u64, truth.message.header.stamp.as_ns());
            assert!(t.capture_ns < t.receive_ns && t.receive_ns <= t.decode_done_ns);
            assert!(
                t.decode_done_ns < t.preprocess_done_ns && t.preprocess_done_ns < t.angle_done_ns
            );
            assert!(t.angle_done_ns < t.decided_ns && t.decided_ns <= t.sent_ns);
            assert_eq!(
                t.measured_angle_ns, -1,
                "virtual time: no wall-clock values in the file"
            );
            assert_eq!(command.message.header.stamp.as_ns(), t.decided_ns as u64);
            assert_eq!(
                row.estimate.as_ref().unwrap().message.distance_evaluated,
                t.distance_done_ns >= 0
            );
        }
    }
    // The delay model: ≈0.21 s from capture to arrival.
    let delays: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.timing.as_ref())
        .map(|t| (t.message.receive_ns - t.message.capture_ns) as f64 * 1e-9)
        .collect();
    let mean = delays.iter().sum::<f64>() / delays.len() as f64;
    assert!((mean - 0.21).abs() < 0.02, "{mean}");
    let events: Vec<EventKind> = log
        .read::<FlightEvent>()
        .unwrap()
        .map(|e| e.unwrap().message.kind)
        .collect();
    assert_eq!(events.first(), Some(&EventKind::Takeoff));
    match report.ending {
        Ending::Timeout => assert_eq!(events.last(), Some(&EventKind::Timeout)),
        Ending::Crashed(_) => assert_eq!(events.last(), Some(&EventKind::Crash)),
        ref other => panic!("unexpected ending {other:?}"),
    }
}

/// Real-time pacing waits on the clock the flight is given: on a manual clock a real-time
/// flight runs at once, and the waits it asked for add up to the flight's duration.
#[test]
fn real_time_pacing_waits_on_the_clock_it_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let clock = std::sync::Arc::new(flightlog::clock::ManualClock::new());
    let mut recorder = Recorder::start(
        &dir.path().join("paced.mcap"),
        &FlightMetadata::default(),
        RecorderOptions {
            wall_clock_flush: false,
            ..RecorderOptions::default()
        },
    )
    .unwrap();
    let options = FlyOptions {
        realtime: true,
        max_duration_ns: 3_000_000_000,
        clock: clock.clone(),
        ..FlyOptions::default()
    };
    let report = fly(
        &mut simulated(3),
        &mut pilot(),
        &mut recorder,
        &options,
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .unwrap();
    recorder.finish().unwrap();
    let slept = clock.slept().as_secs_f64();
    assert!(report.duration_s > 1.0, "{report:?}");
    // The loop waits until each event is due; the last events are at most one frame early.
    assert!(
        (report.duration_s - slept).abs() < 0.1,
        "slept {slept} s on a {} s flight",
        report.duration_s
    );
    use flightlog::clock::Clock;
    assert_eq!(clock.now(), clock.slept(), "only the loop moved the clock");
}

/// A telemetry-only flight (images made on demand), with or without the next frame made on a
/// second thread; its file's sha256 and [`SimSource::made_ahead`].
fn lean_flight(path: &Path, seed: u64, speculate: bool) -> (String, (u64, u64)) {
    let options = FlyOptions {
        max_duration_ns: 20_000_000_000,
        record_images: false,
        ..FlyOptions::default()
    };
    let (_, made) = fly_to(path, seed, &options, speculate);
    (sha256_file(path).unwrap(), made)
}

#[test]
fn the_next_frame_made_on_a_second_thread_changes_no_byte() {
    let dir = tempfile::tempdir().unwrap();
    for seed in [3, 8] {
        let (plain, made_plain) = lean_flight(&dir.path().join("plain.mcap"), seed, false);
        let (ahead, made_ahead) = lean_flight(&dir.path().join("ahead.mcap"), seed, true);
        assert_eq!(plain, ahead, "seed {seed}");
        assert_eq!(made_plain.0, 0);
        let processed = made_plain.1;
        assert_eq!(
            made_ahead.0 + made_ahead.1,
            processed,
            "every processed frame made once"
        );
        // The guess (the frame that arrives last before the pilot is done, as when the
        // distance network ran on the frame before) is right nearly always.
        assert!(
            made_ahead.0 * 10 >= processed * 8,
            "seed {seed}: {made_ahead:?} of {processed}"
        );
    }
}
