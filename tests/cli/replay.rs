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

/// The samples flown with the exact engine replay through their own models bit for bit, on
/// every CPU (docs/DETERMINISM.md): every topic the same bytes, and the run says so.
#[test]
fn the_exact_engine_samples_replay_bit_for_bit_with_their_own_models() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["clean.mcap", "crash.mcap"] {
        let sample = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("samples/flights")
            .join(name);
        let out = dir.path().join(name);
        let output = cbl(["replay", s(&sample), "-o", s(&out), "--json"]);
        assert!(output.status.success(), "{}", stderr(&output));
        let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        let r = &json[0]["reproduction"];
        assert_eq!(r["verdict"], "identical", "{name}: {r}");
        assert_eq!(r["same_platform"], true, "{name}");
        assert_eq!(json[0]["engine"], "exact");
        for topic in [
            TOPIC_ESTIMATE,
            TOPIC_COMMAND,
            TOPIC_EVENT,
            TOPIC_TRUTH,
            TOPIC_IMAGE,
        ] {
            let (a, b) = (raw(&sample, topic), raw(&out, topic));
            assert!(!a.is_empty());
            assert!(a == b, "{name}: {topic}");
        }
        let human = cbl(["replay", s(&sample), "-o", s(&out)]);
        assert!(
            stdout(&human).contains("reproduces bit for bit"),
            "{}",
            stdout(&human)
        );
    }
}

/// A flight recorded before platforms were recorded (ONNX Runtime on a CPU nobody wrote down:
/// the sample of an earlier toolkit) replays through ONNX Runtime, as it was made, and through
/// the exact engine: neither promises its bits, so the estimates are compared within the
/// tolerance and the decisions exactly — every action the same, every other topic the same
/// bytes — and the output says why bits were not promised.
#[test]
fn a_flight_of_an_unrecorded_platform_replays_within_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let sample = sim_sample();
    for engine in [None, Some("exact")] {
        let out = dir.path().join(format!("replay-{engine:?}.mcap"));
        let mut args = vec!["replay", s(&sample), "-o", s(&out), "--json"];
        if let Some(e) = engine {
            args.extend(["--engine", e]);
        }
        let output = cbl(args);
        assert!(output.status.success(), "{}", stderr(&output));
        // The sample was recorded before flights carried their compute time or engine: the
        // defaults are assumed and said.
        let err = stderr(&output);
        assert!(err.contains("assumed time mode"), "{err}");
        if engine.is_none() {
            assert!(
                err.contains("assumed inference engine: onnxruntime"),
                "{err}"
            );
        }
        let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        assert_eq!(json[0]["models"].as_array().unwrap().len(), 2);
        let r = &json[0]["reproduction"];
        assert_eq!(r["same_platform"], false, "{r}");
        assert!(
            r["platform_note"]
                .as_str()
                .unwrap()
                .contains("does not record its inference platform"),
            "{r}"
        );
        let verdict = r["verdict"].as_str().unwrap();
        assert!(
            verdict == "identical" || verdict == "within-tolerance",
            "{r}"
        );
        assert!(r["max_theta_diff_rad"].as_f64().unwrap() <= replay::THETA_TOLERANCE_RAD);
        assert_eq!(r["actions_identical"], r["commands_compared"], "{r}");
        assert!(r["commands_compared"].as_u64().unwrap() > 50, "{r}");
        for topic in [TOPIC_EVENT, TOPIC_TRUTH, TOPIC_IMAGE] {
            assert!(raw(&sim_sample(), topic) == raw(&out, topic), "{topic}");
        }
        let actions = |p: &Path| -> Vec<(u64, Action)> {
            FlightLog::open(p)
                .unwrap()
                .decoded(Some(&[TOPIC_COMMAND]))
                .unwrap()
                .filter_map(|d| match d.unwrap().message {
                    Message::Command(c) => Some((c.frame_seq, c.action)),
                    _ => None,
                })
                .collect()
        };
        assert_eq!(actions(&sim_sample()), actions(&out));
    }
}

/// A run through another model or another threshold is not a reproduction: no verdict is
/// claimed, and its estimates or actions do differ (the check can fail).
#[test]
fn a_replay_with_another_model_or_threshold_is_not_called_a_reproduction() {
    let dir = tempfile::tempdir().unwrap();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/clean.mcap");
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/models");
    for extra in [
        vec!["--angle-model", "samples/models/angle_v1.onnx"],
        vec!["--set", "delta_theta_deg=1"],
    ] {
        let out = dir.path().join("other.mcap");
        let mut args = vec![
            "replay",
            s(&sample),
            "--models",
            s(&models),
            "-o",
            s(&out),
            "--json",
        ];
        args.extend(extra.iter().copied());
        let output = cbl(args);
        assert!(output.status.success(), "{}", stderr(&output));
        let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        assert!(json[0]["reproduction"].is_null(), "{extra:?}: {}", json[0]);
        let changed = raw(&sample, TOPIC_ESTIMATE) != raw(&out, TOPIC_ESTIMATE)
            || raw(&sample, TOPIC_COMMAND) != raw(&out, TOPIC_COMMAND);
        assert!(changed, "{extra:?} changed nothing");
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
/// crate's, on ONNX Runtime of a CPU it did not record) re-flies with the `image` encoder:
/// closed loop, so the frames are the same bytes only while every decision is; the estimates
/// come within the tolerance (the platform is not the recorded one) and every decision is the
/// same. The roll setpoints scale with θ (tuned.toml's shaping), so a last-bit difference of θ
/// moves the vehicle by nanometres: every frame and event is the same bytes, the truth within
/// 1e-6 m. The re-fly records the encoder and the platform it used.
#[test]
fn a_flight_recorded_before_the_encoder_was_recorded_reflies_within_tolerance() {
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
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let r = &json[0]["reproduction"];
    let verdict = r["verdict"].as_str().unwrap();
    assert!(
        verdict == "identical" || verdict == "within-tolerance",
        "{r}"
    );
    assert_eq!(r["actions_identical"], r["commands_compared"], "{r}");
    for topic in [TOPIC_IMAGE, TOPIC_EVENT] {
        let (a, b) = (raw(&before, topic), raw(&reflown, topic));
        assert!(!a.is_empty(), "{topic}");
        assert!(a == b, "{topic}: differs from the flight as recorded");
    }
    let truth = |p: &Path| -> Vec<TruthState> {
        FlightLog::open(p)
            .unwrap()
            .decoded(Some(&[TOPIC_TRUTH]))
            .unwrap()
            .filter_map(|d| match d.unwrap().message {
                Message::Truth(t) => Some(t),
                _ => None,
            })
            .collect()
    };
    let (a, b) = (truth(&before), truth(&reflown));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.frame_seq, y.frame_seq);
        assert!((x.x_m - y.x_m).abs() < 1e-6 && (x.y_m - y.y_m).abs() < 1e-6);
        assert!((x.yaw_rad - y.yaw_rad).abs() < 1e-6);
    }
    let meta = FlightLog::open(&reflown).unwrap().metadata();
    assert_eq!(meta.sim.unwrap().jpeg_encoder, "image");
    let inference = meta.pilot.unwrap().inference.unwrap();
    assert_eq!(inference.engine, "onnxruntime", "the flight's own engine");
    assert!(inference.bits.starts_with("onnxruntime/1.31.1/x86_64-"));
    assert!(
        inference.cpu.is_empty(),
        "a re-fly's bytes do not name the host"
    );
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

/// `[estimates] mirror_average` (samples/configs/smooth.toml): a flight records it, its replay
/// runs the models twice per frame and reproduces the flight bit for bit, a controller-only
/// replay that would change it is one line, and `cbl eval --mirror-average` adds a row per
/// model.
#[test]
fn mirror_averaged_estimates_are_recorded_replayed_and_evaluated() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("mirror.toml");
    std::fs::write(&config, "[estimates]\nmirror_average = true\n").unwrap();
    let config = config.to_str().unwrap();
    let tiny = fixture("angle_tiny.onnx");
    let models = Path::new(&tiny)
        .parent()
        .unwrap()
        .to_str()
        .unwrap()
        .to_string();
    let paper = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/configs/paper.toml");
    let flight = dir.path().join("mirror.mcap");
    let flown = cbl([
        "fly",
        "--angle-model",
        &fixture("angle_tiny.onnx"),
        "--distance-model",
        &fixture("distance_tiny.onnx"),
        "--duration",
        "1",
        "--config",
        config,
        "-o",
        flight.to_str().unwrap(),
    ]);
    assert!(flown.status.success(), "{}", stderr(&flown));
    let info = cbl(["info", flight.to_str().unwrap(), "--json"]);
    assert!(
        stdout(&info).contains("mirror_average = true"),
        "{}",
        stdout(&info)
    );

    // The same models without it: other estimates on the same first frame.
    let plain = dir.path().join("plain.mcap");
    let replayed = cbl([
        "replay",
        flight.to_str().unwrap(),
        "--models",
        &models,
        "--config",
        s(&paper),
        "-o",
        plain.to_str().unwrap(),
        "--json",
    ]);
    assert!(replayed.status.success(), "{}", stderr(&replayed));
    let first_angle = |path: &Path| raw(path, TOPIC_ESTIMATE)[0].1.clone();
    assert_ne!(first_angle(&flight), first_angle(&plain));

    let again = dir.path().join("again.mcap");
    let replayed = cbl([
        "replay",
        flight.to_str().unwrap(),
        "--models",
        &models,
        "-o",
        again.to_str().unwrap(),
    ]);
    assert!(replayed.status.success(), "{}", stderr(&replayed));
    assert!(
        stdout(&replayed).contains("reproduces bit for bit"),
        "{}",
        stdout(&replayed)
    );
    assert_eq!(first_angle(&flight), first_angle(&again));

    let refused = cbl([
        "replay",
        flight.to_str().unwrap(),
        "--models",
        &models,
        "--reuse-estimates",
        "--config",
        s(&paper),
        "-o",
        dir.path().join("no.mcap").to_str().unwrap(),
    ]);
    assert_eq!(refused.status.code(), Some(1));
    let message = stderr(&refused);
    assert_eq!(message.trim().lines().count(), 1, "{message}");
    assert!(
        message.contains("mirror_average = false, the flight's true"),
        "{message}"
    );
    assert!(!dir.path().join("no.mcap").exists());
}
