//! `cbl mine`: frames chosen by an expression, written with the flights' exact labels and
//! recorded bytes in the layout `cbl eval` and training read; to-label sets for flights
//! without truth; duplicates by content; batch runs; mistakes named.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use flightlog::FlightLog;

use crate::{cbl, stderr, stdout};

/// Two short simulated flights (the v1 models: they make mistakes worth mining).
fn flights(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = |name: &str| root.join("samples/models").join(name);
    let flights = dir.join("flights");
    std::fs::create_dir_all(&flights).unwrap();
    for corridor in ["2", "6"] {
        let out = flights.join(format!("c{corridor}.mcap"));
        let fly = cbl([
            "fly",
            "--corridor",
            corridor,
            "--corridor-family",
            "5",
            "--duration",
            "5",
            "--angle-model",
            model("angle_v1.onnx").to_str().unwrap(),
            "--distance-model",
            model("distance_v1.onnx").to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(fly.status.success(), "{}", stderr(&fly));
    }
    flights
}

/// A CSV file as rows of column → value (no quoted commas in these files' numbers and names).
fn csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect()
}

/// Every recorded image of a flight by frame number.
fn images(flight: &Path) -> BTreeMap<u64, Vec<u8>> {
    let log = FlightLog::open(flight).unwrap();
    let (rows, _) = log.frames(true).unwrap();
    rows.into_iter()
        .filter_map(|r| Some((r.frame_seq, r.image?.message.data)))
        .collect()
}

fn mine(args: &[&str]) -> std::process::Output {
    cbl(std::iter::once("mine").chain(args.iter().copied()))
}

#[test]
fn mined_frames_carry_their_recorded_bytes_exact_labels_and_reasons() {
    let dir = tempfile::tempdir().unwrap();
    let flights = flights(dir.path());
    let out = dir.path().join("mined");
    let expr = "abs(theta_err_deg) > 1.5 or theta_wrong_side";
    let run = mine(&[
        flights.to_str().unwrap(),
        "--where",
        expr,
        "--context",
        "0.1",
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let labelled = summary["labelled"].as_u64().unwrap() as usize;
    assert!(labelled > 5, "the v1 models err somewhere: {summary}");
    assert_eq!(summary["to_label"], 0);
    assert_eq!(summary["where"], expr);

    let labels = csv(&out.join("translation/train/labels.csv"));
    let manifest = csv(&out.join("manifest.csv"));
    assert_eq!(labels.len(), labelled);
    assert_eq!(manifest.len(), labelled);
    assert_eq!(
        std::fs::read(out.join("rotation/train/labels.csv")).unwrap(),
        std::fs::read(out.join("translation/train/labels.csv")).unwrap()
    );
    let mut recorded = BTreeMap::new();
    let mut hits = 0;
    for (label, row) in labels.iter().zip(&manifest) {
        assert_eq!(label["file"], row["file"]);
        assert_eq!(label["pose"], "mined");
        assert_eq!(row["corridor_family"], "5");
        assert_eq!(label["corridor"], row["corridor_index"]);
        let source = PathBuf::from(&row["source"]);
        let frames = recorded
            .entry(source.clone())
            .or_insert_with(|| images(&source));
        let seq: u64 = row["frame_seq"].parse().unwrap();
        // The recorded bytes, in both subsets.
        for subset in ["translation", "rotation"] {
            let bytes =
                std::fs::read(out.join(subset).join("train/images").join(&label["file"])).unwrap();
            assert_eq!(
                &bytes,
                frames.get(&seq).unwrap(),
                "{} frame {seq}",
                source.display()
            );
        }
        // The label is the flight's truth, the error the estimate minus it.
        let truth: f64 = row["theta_true_deg"].parse().unwrap();
        let angle: f64 = label["angle_deg"].parse().unwrap();
        assert!((truth - angle).abs() < 1e-5, "{truth} vs {angle}");
        let d_true: f64 = row["d_true"].parse().unwrap();
        assert!((d_true - label["distance"].parse::<f64>().unwrap()).abs() < 1e-7);
        if row["reason"] == "hit" {
            hits += 1;
            let err: f64 = row["theta_err_deg"].parse().unwrap();
            let theta: f64 = row["theta_deg"].parse().unwrap();
            let wrong_side = (truth - 90.0).abs() > 5.0 && (theta - 90.0) * (truth - 90.0) < 0.0;
            assert!(err.abs() > 1.5 || wrong_side, "{row:?}");
        } else {
            assert!(row["reason"].starts_with("context of frame "), "{row:?}");
        }
    }
    assert_eq!(
        hits,
        summary["sources"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["hits"].as_u64().unwrap())
            .sum::<u64>()
    );

    // Our own reader of datasets takes it: the models evaluated on the mined frames.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let eval = cbl([
        "eval",
        "--dataset",
        out.to_str().unwrap(),
        "--split",
        "train",
        "--angle-model",
        root.join("samples/models/angle_v1.onnx").to_str().unwrap(),
        "--json",
    ]);
    assert!(eval.status.success(), "{}", stderr(&eval));
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert!(
        report.to_string().contains(&format!("\"n\":{labelled}")),
        "{report}"
    );

    // Mining again gives the same bytes.
    let again = dir.path().join("again");
    let run = mine(&[
        flights.to_str().unwrap(),
        "--where",
        expr,
        "--context",
        "0.1",
        "-o",
        again.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    for file in ["translation/train/labels.csv", "manifest.csv", "mine.json"] {
        assert_eq!(
            std::fs::read(out.join(file)).unwrap(),
            std::fs::read(again.join(file)).unwrap(),
            "{file}"
        );
    }
}

#[test]
fn the_same_frame_twice_is_written_once_and_a_test_split_can_be_held_out() {
    let dir = tempfile::tempdir().unwrap();
    let flights = flights(dir.path());
    let one = flights.join("c2.mcap");
    let out = dir.path().join("mined");
    let run = mine(&[
        one.to_str().unwrap(),
        flights.to_str().unwrap(),
        "--where",
        "processed and t_s < 2",
        "--split",
        "test",
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let sources = summary["sources"].as_array().unwrap();
    assert_eq!(sources.len(), 3);
    // c2 given first, then again through its directory: every frame of the second is a duplicate.
    assert_eq!(
        sources[1]["path"].as_str().unwrap(),
        flights.join("c2.mcap").to_str().unwrap()
    );
    assert_eq!(sources[1]["duplicates"], sources[0]["chosen"]);
    assert_eq!(sources[1]["labelled"], 0);
    let manifest = csv(&out.join("manifest.csv"));
    assert_eq!(manifest.len() as u64, summary["labelled"].as_u64().unwrap());
    assert!(manifest.iter().all(|r| r["set"] == "test"));
    assert!(
        manifest
            .iter()
            .filter(|r| r["source"].ends_with("c2.mcap"))
            .all(|r| r["duplicates_dropped"] == "1")
    );
    assert!(out.join("translation/test/labels.csv").is_file());
    assert!(!out.join("translation/train").exists());
}

#[test]
fn a_flight_without_truth_gives_a_set_to_label_with_no_labels_invented() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for i in 0..6 {
        let out = cbl([
            "sim",
            "frame",
            "--x",
            &format!("{}", 1.0 + i as f64 * 0.5),
            "--y",
            &format!("{}", 0.1 * i as f64),
            "-o",
            frames.join(format!("img{i}.jpg")).to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let flight = dir.path().join("real.mcap");
    let source = format!("images:{}", frames.display());
    let fly = cbl(["fly", "--source", &source, "-o", flight.to_str().unwrap()]);
    assert!(fly.status.success(), "{}", stderr(&fly));
    let out = dir.path().join("mined");
    let run = mine(&[
        flight.to_str().unwrap(),
        "--where",
        "frame_seq >= 0",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        stdout(&run).contains("0 labelled frames"),
        "{}",
        stdout(&run)
    );
    assert!(stdout(&run).contains("6 to label"), "{}", stdout(&run));
    let rows = csv(&out.join("to-label/frames.csv"));
    assert_eq!(rows.len(), 6);
    let recorded = images(&flight);
    for row in &rows {
        assert_eq!(row["angle_deg"], "");
        assert_eq!(row["distance"], "");
        let bytes = std::fs::read(out.join("to-label/images").join(&row["file"])).unwrap();
        assert_eq!(
            &bytes,
            recorded.get(&row["frame_seq"].parse().unwrap()).unwrap()
        );
    }
    assert!(rows.iter().any(|r| !r["estimated_angle_deg"].is_empty()));
    assert_eq!(csv(&out.join("translation/train/labels.csv")).len(), 0);
    // An expression over the truth chooses nothing in such a flight (missing is not true).
    let none = dir.path().join("none");
    let run = mine(&[
        flight.to_str().unwrap(),
        "--where",
        "abs(theta_err_deg) >= 0",
        "-o",
        none.to_str().unwrap(),
        "--json",
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(summary["sources"][0]["chosen"], 0);
}

#[test]
fn a_batch_run_is_mined_with_the_images_of_the_flights_it_planned() {
    let dir = tempfile::tempdir().unwrap();
    let flights = flights(dir.path());
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let variants = dir.path().join("variants.toml");
    let m = |name: &str| root.join("samples/models").join(name).display().to_string();
    std::fs::write(
        &variants,
        format!(
            "[[variant]]\nname = \"v2\"\nangle_model = {:?}\ndistance_model = {:?}\n\n\
             [[variant]]\nname = \"dt3\"\nmode = \"controller\"\nset = [\"delta_theta_deg=3\"]\n",
            m("angle_v2.onnx"),
            m("distance_v2.onnx")
        ),
    )
    .unwrap();
    let run = dir.path().join("run");
    let plan = cbl([
        "batch",
        "plan",
        flights.to_str().unwrap(),
        "--variants",
        variants.to_str().unwrap(),
        "-o",
        run.to_str().unwrap(),
    ]);
    assert!(plan.status.success(), "{}", stderr(&plan));
    let go = cbl(["batch", "run", run.to_str().unwrap(), "--all"]);
    assert!(go.status.success(), "{}", stderr(&go));

    let out = dir.path().join("mined");
    let expr = "t_s < 1.5 and processed";
    let mined = mine(&[
        run.to_str().unwrap(),
        "--where",
        expr,
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(mined.status.success(), "{}", stderr(&mined));
    let summary: serde_json::Value = serde_json::from_slice(&mined.stdout).unwrap();
    let sources = summary["sources"].as_array().unwrap();
    assert_eq!(sources.len(), 4, "2 flights × 2 variants");
    for s in sources {
        let from = s["images_from"].as_str().unwrap();
        assert!(from.starts_with(flights.to_str().unwrap()), "{s}");
    }
    // Both variants processed the same frames: the second variant's are all duplicates.
    let chosen: u64 = sources.iter().map(|s| s["chosen"].as_u64().unwrap()).sum();
    assert_eq!(summary["duplicates"].as_u64().unwrap() * 2, chosen);
    let manifest = csv(&out.join("manifest.csv"));
    for row in &manifest {
        let source = PathBuf::from(&row["images_from"]);
        let bytes = std::fs::read(out.join("translation/train/images").join(&row["file"])).unwrap();
        assert_eq!(
            &bytes,
            images(&source)
                .get(&row["frame_seq"].parse().unwrap())
                .unwrap()
        );
    }

    let one = dir.path().join("one");
    let mined = mine(&[
        run.to_str().unwrap(),
        "--variant",
        "dt3",
        "--where",
        expr,
        "-o",
        one.to_str().unwrap(),
        "--json",
    ]);
    assert!(mined.status.success(), "{}", stderr(&mined));
    let summary: serde_json::Value = serde_json::from_slice(&mined.stdout).unwrap();
    assert_eq!(summary["sources"].as_array().unwrap().len(), 2);
    assert_eq!(summary["duplicates"], 0);

    let bad = mine(&[
        run.to_str().unwrap(),
        "--variant",
        "v9",
        "--where",
        expr,
        "-o",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(
        stderr(&bad).contains("no variant \"v9\" (variants: v2, dt3)"),
        "{}",
        stderr(&bad)
    );

    // A replay whose source flight is gone: named, and nothing written.
    let replay = dir.path().join("lonely.mcap");
    let output = batch_output(&run, "v2", "sim-f5-c2-s0-v");
    std::fs::copy(&output, &replay).unwrap_or_else(|e| panic!("{}: {e}", output.display()));
    let gone = dir.path().join("gone");
    let lonely = mine(&[
        replay.to_str().unwrap(),
        "--where",
        expr,
        "-o",
        gone.to_str().unwrap(),
    ]);
    assert_eq!(lonely.status.code(), Some(1));
    assert!(
        stderr(&lonely).contains("its source flight \"c2.mcap\""),
        "{}",
        stderr(&lonely)
    );
    assert!(
        stderr(&lonely).contains("--images-from"),
        "{}",
        stderr(&lonely)
    );
    assert!(!gone.exists() && !dir.path().join("gone.part").exists());
    let found = mine(&[
        replay.to_str().unwrap(),
        "--where",
        expr,
        "--images-from",
        flights.to_str().unwrap(),
        "-o",
        gone.to_str().unwrap(),
    ]);
    assert!(found.status.success(), "{}", stderr(&found));
}

fn batch_output(run: &Path, variant: &str, flight: &str) -> PathBuf {
    run.join("out")
        .join(format!("variant={variant}"))
        .join(format!("{flight}.mcap"))
}

#[test]
fn mistakes_get_one_clear_message_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let sample = crate::sample_flight();
    let out = dir.path().join("m");
    let o = out.to_str().unwrap();
    let s = sample.to_str().unwrap();
    let foreign = dir.path().join("foreign.mcap");
    std::fs::write(&foreign, b"not a flight log at all").unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![s, "--where", "thta_err_deg > 3", "-o", o],
            "no column \"thta_err_deg\" in the frame table (columns: frame_seq",
        ),
        (
            vec![s, "--where", "abs(theta_err_deg) >", "-o", o],
            "ends too early",
        ),
        (
            vec![s, "--where", "theta_deg + 1", "-o", o],
            "not true or false",
        ),
        (
            vec![s, "--where", "theta_deg > 1", "--context=-1", "-o", o],
            "--context -1",
        ),
        (
            vec![s, "--where", "theta_deg > 1", "--split", "val", "-o", o],
            "--split \"val\": train or test",
        ),
        (
            vec![s, "--where", "theta_deg > 1", "--variant", "v2", "-o", o],
            "--variant is for a batch run",
        ),
        (
            vec![
                foreign.to_str().unwrap(),
                "--where",
                "theta_deg > 1",
                "-o",
                o,
            ],
            "foreign.mcap",
        ),
        (
            vec![empty.to_str().unwrap(), "--where", "theta_deg > 1", "-o", o],
            "empty.mcap",
        ),
        (
            vec![
                dir.path().to_str().unwrap(),
                "--where",
                "theta_deg > 1",
                "-o",
                o,
            ],
            "none of the 2 sources could be mined",
        ),
    ];
    for (args, want) in cases {
        let run = mine(&args);
        let err = stderr(&run);
        assert_eq!(run.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one message: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
            "{err}"
        );
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // An existing output is not touched.
    std::fs::create_dir(&out).unwrap();
    let run = mine(&[s, "--where", "theta_deg > 1", "-o", o]);
    assert_eq!(run.status.code(), Some(1));
    assert!(stderr(&run).contains("already exists"), "{}", stderr(&run));
    // One bad source among good ones: the rest is written, exit 3, the bad one named.
    let mixed = dir.path().join("mixed");
    let run = mine(&[
        s,
        foreign.to_str().unwrap(),
        "--where",
        "theta_deg > 1",
        "-o",
        mixed.to_str().unwrap(),
    ]);
    assert_eq!(run.status.code(), Some(3), "{}", stderr(&run));
    assert!(stderr(&run).contains("foreign.mcap"), "{}", stderr(&run));
    assert!(mixed.join("manifest.csv").is_file());
}

#[test]
fn the_columns_are_listed() {
    let run = mine(&["--columns"]);
    assert!(run.status.success(), "{}", stderr(&run));
    for c in [
        "theta_err_deg",
        "theta_wrong_side",
        "d_wrong_side",
        "failure",
        "theta_true_deg",
        "t_s",
    ] {
        assert!(stdout(&run).contains(c), "{c}");
    }
}
