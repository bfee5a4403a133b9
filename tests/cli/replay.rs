//! `cbl replay` and `cbl refly` end to end: faithful on the sample flight and on a fresh
//! `cbl fly`, the same bytes whatever `--jobs`, and one clear line for every bad input.

use std::path::{Path, PathBuf};

use flightlog::FlightLog;
use flightlog::messages::*;

use crate::{cbl, cut_copy, fixture, stderr, stdout};

fn sim_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/sim-v1.mcap")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every message on `topic` as (log time, CDR bytes).
fn raw(path: &Path, topic: &str) -> Vec<(u64, Vec<u8>)> {
    FlightLog::open(path)
        .unwrap()
        .messages(Some(&[topic]))
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.log_time_ns, m.data)
        })
        .collect()
}

/// A 4 s virtual flight with the tiny models.
fn fly(dir: &Path, name: &str, seed: &str) -> PathBuf {
    let out = dir.join(name);
    let output = cbl([
        "fly",
        "--angle-model",
        &fixture("angle_tiny.onnx"),
        "--distance-model",
        &fixture("distance_tiny.onnx"),
        "--duration",
        "4",
        "--seed",
        seed,
        "-o",
        s(&out),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    out
}

/// Every topic a re-fly writes again.
const EVERY_TOPIC: [&str; 6] = [
    TOPIC_IMAGE,
    TOPIC_ESTIMATE,
    TOPIC_COMMAND,
    TOPIC_TIMING,
    TOPIC_EVENT,
    TOPIC_TRUTH,
];

fn models_dir() -> String {
    fixture("")
}

#[test]
fn the_sample_flight_replays_bit_for_bit_with_its_own_models() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("replay.mcap");
    let output = cbl(["replay", s(&sim_sample()), "-o", s(&out), "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    // The sample was recorded before flights carried their compute time: the default is assumed
    // and said.
    assert!(
        stderr(&output).contains("assumed time mode"),
        "{}",
        stderr(&output)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(json[0]["models"].as_array().unwrap().len(), 2);
    for topic in [
        TOPIC_ESTIMATE,
        TOPIC_COMMAND,
        TOPIC_TIMING,
        TOPIC_EVENT,
        TOPIC_TRUTH,
        TOPIC_IMAGE,
    ] {
        let (a, b) = (raw(&sim_sample(), topic), raw(&out, topic));
        assert!(!a.is_empty());
        assert_eq!(a, b, "{topic}");
    }
}

#[test]
fn a_fresh_flight_replays_and_reflies_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let flight = fly(dir.path(), "flight.mcap", "3");
    let replayed = dir.path().join("replay.mcap");
    let output = cbl([
        "replay",
        s(&flight),
        "--models",
        &models_dir(),
        "-o",
        s(&replayed),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(stdout(&output).contains("processed"), "{}", stdout(&output));
    for topic in [TOPIC_ESTIMATE, TOPIC_COMMAND, TOPIC_TIMING, TOPIC_IMAGE] {
        assert_eq!(raw(&flight, topic), raw(&replayed, topic), "{topic}");
    }
    let reflown = dir.path().join("refly.mcap");
    let output = cbl([
        "refly",
        s(&flight),
        "--models",
        &models_dir(),
        "-o",
        s(&reflown),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    for topic in EVERY_TOPIC {
        assert_eq!(raw(&flight, topic), raw(&reflown, topic), "{topic}");
    }
    let replay = FlightLog::open(&reflown)
        .unwrap()
        .metadata()
        .replay
        .unwrap();
    assert_eq!(replay.mode, "refly");
    assert_eq!(
        replay.source_sha256,
        flightlog::sha256_file(&flight).unwrap()
    );
}

#[test]
fn outputs_are_the_same_bytes_for_one_job_and_two_twice() {
    let dir = tempfile::tempdir().unwrap();
    let flights = dir.path().join("flights");
    std::fs::create_dir(&flights).unwrap();
    fly(&flights, "a.mcap", "1");
    fly(&flights, "b.mcap", "2");
    let hashes = |jobs: &str, out: &str| -> Vec<String> {
        let out_dir = dir.path().join(out);
        let output = cbl([
            "replay",
            s(&flights),
            "--models",
            &models_dir(),
            "--schedule",
            "--set",
            "delta_theta_deg=3",
            "--no-frames",
            "--jobs",
            jobs,
            "--out-dir",
            s(&out_dir),
        ]);
        assert!(output.status.success(), "{}", stderr(&output));
        ["a.replay.mcap", "b.replay.mcap"]
            .iter()
            .map(|n| flightlog::sha256_file(&out_dir.join(n)).unwrap())
            .collect()
    };
    let one = hashes("1", "one");
    assert_eq!(one, hashes("2", "two"));
    assert_eq!(one, hashes("2", "three"));
    assert_ne!(one[0], one[1]);
}

#[test]
fn controller_only_replay_needs_no_models() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("controller.mcap");
    let output = cbl([
        "replay",
        s(&sim_sample()),
        "--reuse-estimates",
        "--set",
        "delta_theta_deg=2",
        "-o",
        s(&out),
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let original = raw(&sim_sample(), TOPIC_COMMAND);
    let replayed = raw(&out, TOPIC_COMMAND);
    assert_eq!(original.len(), replayed.len());
    assert_ne!(original, replayed, "a narrower δθ changes some commands");
    let meta = FlightLog::open(&out).unwrap().metadata();
    let replay = meta.replay.unwrap();
    assert_eq!(replay.mode, "controller-only");
    assert_eq!(replay.overrides, ["delta_theta_deg=2"]);
    assert!(!replay.frames_included);
}

#[test]
fn bad_input_gets_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mcap");
    let one_line = |args: &[&str], code: i32, needle: &str| {
        let output = cbl(args);
        assert_eq!(
            output.status.code(),
            Some(code),
            "{args:?}: {}",
            stderr(&output)
        );
        let err = stderr(&output);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
            "{err}"
        );
        assert!(!out.exists(), "{args:?} left {}", out.display());
    };
    let sample = sim_sample();
    one_line(
        &["replay", s(&sample), "--set", "delta=3", "-o", s(&out)],
        1,
        "unknown controller key",
    );
    one_line(
        &["replay", s(&sample), "--set", "delta_d=0.9", "-o", s(&out)],
        1,
        "delta_d",
    );
    one_line(
        &["replay", s(&sample), "-o", s(&sample)],
        1,
        "the output is the input",
    );
    one_line(
        &[
            "replay",
            s(&sample),
            "--angle-model",
            &fixture("wrong_input.onnx"),
            "-o",
            s(&out),
        ],
        1,
        "wrong_input.onnx",
    );
    // The synthetic sample names no models.
    let synthetic = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/synthetic.mcap");
    one_line(
        &["replay", s(&synthetic), "-o", s(&out)],
        1,
        "names no angle model",
    );
    let not_mcap = dir.path().join("notes.mcap");
    std::fs::write(&not_mcap, "hello").unwrap();
    one_line(
        &["replay", s(&not_mcap), "-o", s(&out)],
        1,
        "not an MCAP file",
    );
    one_line(
        &["refly", s(&synthetic), "-o", s(&out)],
        1,
        "only simulated flights can be re-flown",
    );

    // A truncated flight is replayed as far as it goes: a warning and exit 3.
    let len = std::fs::metadata(&sample).unwrap().len() as usize;
    let cut = cut_copy(&sample, len * 6 / 10, dir.path());
    let output = cbl(["replay", s(&cut), "-o", s(&out)]);
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("replayed as far as it goes"),
        "{}",
        stderr(&output)
    );
    assert!(out.exists());
}

#[test]
fn sweep_scores_every_combination_as_replay_and_analyze_would() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("sweep.csv");
    let out = cbl([
        "sweep",
        s(&sim_sample()),
        "--grid",
        "delta_theta_deg=2,5",
        "--grid",
        "roll=0.2:0.3:0.1",
        "-o",
        s(&csv),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["combinations"], 4);
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 5);
    let corrections = |settings: (&str, &str)| -> f64 {
        v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| {
                r["settings"]["delta_theta_deg"] == settings.0
                    && r["settings"]["roll"] == settings.1
            })
            .unwrap()["mean"]["corrections_per_min"]
            .as_f64()
            .unwrap()
    };
    // δθ = 5° is the flight's own: its commands, hence its corrections, are the original's.
    let original: serde_json::Value =
        serde_json::from_slice(&cbl(["analyze", s(&sim_sample()), "--json"]).stdout).unwrap();
    let original = original["flights"][0]["scalars"]["corrections_per_min"]
        .as_f64()
        .unwrap();
    assert!((corrections(("5", "0.3")) - original).abs() < 1e-9);
    // δθ = 2° as `cbl replay --reuse-estimates` + `cbl analyze` give it.
    let replayed = dir.path().join("dt2.mcap");
    let out = cbl([
        "replay",
        s(&sim_sample()),
        "--reuse-estimates",
        "--set",
        "delta_theta_deg=2",
        "-o",
        s(&replayed),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let narrow: serde_json::Value =
        serde_json::from_slice(&cbl(["analyze", s(&replayed), "--json"]).stdout).unwrap();
    let narrow = narrow["flights"][0]["scalars"]["corrections_per_min"]
        .as_f64()
        .unwrap();
    assert!((corrections(("2", "0.2")) - narrow).abs() < 1e-9);
    assert!(narrow > original, "a narrower band corrects more");
    let out = cbl(["sweep", s(&sim_sample()), "--grid", "nonsense=1,2"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("unknown controller key"));
}

#[test]
fn replaying_a_directory_twice_does_not_replay_the_replays() {
    let dir = tempfile::tempdir().unwrap();
    let flights = dir.path().join("flights");
    std::fs::create_dir(&flights).unwrap();
    std::fs::copy(sim_sample(), flights.join("a.mcap")).unwrap();
    for _ in 0..2 {
        let out = cbl(["replay", s(&flights), "--reuse-estimates", "--json"]);
        assert!(out.status.success(), "{}", stderr(&out));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v.as_array().unwrap().len(), 1, "{v}");
    }
    let mut names: Vec<String> = std::fs::read_dir(&flights)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["a.controller.mcap", "a.mcap"]);
}

/// A flight recorded before `cbl.sim` named its JPEG encoder (tests/fixtures: 3 s of
/// `cbl fly`, v2 models, made by the toolkit of 59e3d1e, whose only encoder was the `image`
/// crate's) re-flies bit for bit: every frame, estimate, command and truth the same bytes,
/// although new flights are encoded by another encoder. The re-fly records the encoder it
/// used.
#[test]
fn a_flight_recorded_before_the_encoder_was_recorded_reflies_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let before =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/before-jpeg-encoder-key.mcap");
    let sim = FlightLog::open(&before).unwrap().metadata().sim.unwrap();
    assert_eq!(sim.jpeg_encoder, "", "the fixture predates the key");
    let reflown = dir.path().join("refly.mcap");
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/models");
    let output = cbl([
        "refly",
        s(&before),
        "--models",
        s(&models),
        "-o",
        s(&reflown),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    for topic in EVERY_TOPIC {
        let (a, b) = (raw(&before, topic), raw(&reflown, topic));
        assert!(!a.is_empty(), "{topic}");
        assert!(a == b, "{topic}: differs from the flight as recorded");
    }
    let again = FlightLog::open(&reflown).unwrap().metadata().sim.unwrap();
    assert_eq!(again.jpeg_encoder, "image");
}

/// New flights name their encoder; the two encoders make different bytes of the same frames
/// (same size class, both decode), `--jpeg-encoder image` flies today's frames as before, and a
/// re-fly of either follows its record.
#[test]
fn the_jpeg_encoder_is_chosen_recorded_and_followed_by_a_refly() {
    let dir = tempfile::tempdir().unwrap();
    let fly_with = |encoder: Option<&str>, name: &str| -> PathBuf {
        let out = dir.path().join(name);
        let mut args = vec![
            "fly".to_string(),
            "--angle-model".into(),
            fixture("angle_tiny.onnx"),
            "--distance-model".into(),
            fixture("distance_tiny.onnx"),
            "--duration".into(),
            "2".into(),
            "-o".into(),
            s(&out).into(),
        ];
        if let Some(e) = encoder {
            args.extend(["--jpeg-encoder".into(), e.into()]);
        }
        let output = cbl(&args);
        assert!(output.status.success(), "{}", stderr(&output));
        out
    };
    let default = fly_with(None, "default.mcap");
    let image = fly_with(Some("image"), "image.mcap");
    let named = |p: &Path| {
        FlightLog::open(p)
            .unwrap()
            .metadata()
            .sim
            .unwrap()
            .jpeg_encoder
    };
    assert_eq!(named(&default), "libjpeg-turbo");
    assert_eq!(named(&image), "image");
    let (a, b) = (raw(&default, TOPIC_IMAGE), raw(&image, TOPIC_IMAGE));
    assert_eq!(a.len(), b.len());
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.1 != y.1),
        "different encoders, different bytes"
    );
    for flight in [&default, &image] {
        let reflown = dir.path().join("again.mcap");
        let output = cbl([
            "refly",
            s(flight),
            "--models",
            &models_dir(),
            "-o",
            s(&reflown),
        ]);
        assert!(output.status.success(), "{}", stderr(&output));
        assert!(raw(flight, TOPIC_IMAGE) == raw(&reflown, TOPIC_IMAGE));
        assert_eq!(named(flight), named(&reflown));
    }
    let bad = cbl(["fly", "--jpeg-encoder", "libjpeg", "--duration", "1"]);
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
}
