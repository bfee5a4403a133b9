//! `cbl analyze`, `cbl table`, `cbl compare` and `cbl fleet` end to end.

use std::path::{Path, PathBuf};

use flightlog::messages::*;
use flightlog::{FlightLog, FlightWriter};

use crate::{cbl, cut_copy, stderr, stdout};

fn sim_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/sim-v1.mcap")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(output: &std::process::Output) -> serde_json::Value {
    assert!(output.status.success(), "{}", stderr(output));
    serde_json::from_slice(&output.stdout).unwrap()
}

#[test]
fn analyze_reports_estimates_and_truth_side_by_side_with_eval_accuracy() {
    let v = json(&cbl(["analyze", s(&sim_sample()), "--json"]));
    let f = &v["flights"][0];
    assert!(
        v["definitions"]["time_near_cbl"]
            .as_str()
            .unwrap()
            .contains("time-weighted")
    );
    assert!(f["near_cbl"]["centred_share"].as_f64().unwrap() > 0.0);
    assert!(f["near_cbl_truth"]["centred_share"].as_f64().is_some());
    assert_eq!(f["outcome"]["ending"], "TIMEOUT");
    // The accuracy figures are cbl eval's: recompute them from the file with its function.
    let log = FlightLog::open(&sim_sample()).unwrap();
    let truth: std::collections::BTreeMap<u64, f64> = log
        .read::<TruthState>()
        .unwrap()
        .map(|t| {
            let t = t.unwrap().message;
            (t.frame_seq, t.angle_rad)
        })
        .collect();
    let (mut p, mut t) = (vec![], vec![]);
    for e in log.read::<CblEstimate>().unwrap() {
        let e = e.unwrap().message;
        p.push(e.angle_rad);
        t.push(truth[&e.frame_seq]);
    }
    let m = accuracy::metrics(&p, &t, &[2f64.to_radians(), 5f64.to_radians()]);
    let a = &f["accuracy_theta"];
    assert_eq!(a["n"].as_u64().unwrap() as usize, m.n);
    assert!((a["mae"].as_f64().unwrap() - m.mae.to_degrees()).abs() < 1e-9);
    assert!((a["mre"].as_f64().unwrap() - m.mre).abs() < 1e-12);
    assert!((a["within"][0][1].as_f64().unwrap() - m.within[0].1).abs() < 1e-12);
    // The human report has the same sections.
    let text = stdout(&cbl(["analyze", s(&sim_sample())]));
    for needle in [
        "near CBL",
        "corrections",
        "end_to_end",
        "accuracy θ",
        "failures",
    ] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
}

#[test]
fn table_exports_parquet_and_csv() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("frames.csv");
    let out = cbl(["table", s(&sim_sample()), "-o", s(&csv)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    for col in [
        "frame_seq",
        "theta_deg",
        "end_to_end_ms",
        "y_m",
        "theta_true_deg",
    ] {
        assert!(header.split(',').any(|c| c == col), "{col}: {header}");
    }
    let frames = FlightLog::open(&sim_sample())
        .unwrap()
        .read::<TruthState>()
        .unwrap()
        .count();
    assert_eq!(text.lines().count() - 1, frames);
    let parquet = dir.path().join("frames.parquet");
    let out = cbl(["table", s(&sim_sample()), "-o", s(&parquet)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(&std::fs::read(&parquet).unwrap()[..4], b"PAR1");
    assert!(stdout(&cbl(["table", "--columns"])).contains("end_to_end_ms"));
}

#[test]
fn compare_a_flight_with_its_replay_at_other_thresholds() {
    let dir = tempfile::tempdir().unwrap();
    let replayed = dir.path().join("narrow.mcap");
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
    let v = json(&cbl(["compare", s(&sim_sample()), s(&replayed), "--json"]));
    assert_eq!(v["same_flight"], true);
    let agreement = v["command_agreement"].as_f64().unwrap();
    assert!(agreement < 1.0 && agreement > 0.0, "{agreement}");
    assert!(!v["divergences"].as_array().unwrap().is_empty());
    assert_eq!(
        v["theta_diff_max_deg"].as_f64().unwrap(),
        0.0,
        "same estimates"
    );
    // Every divergence is a frame whose θ lies between 2° and 5° off 90°: centred for the
    // original (FORWARD or YAW), a roll for δθ = 2°.
    let log = FlightLog::open(&sim_sample()).unwrap();
    let theta: std::collections::BTreeMap<u64, f64> = log
        .read::<CblEstimate>()
        .unwrap()
        .map(|e| {
            let e = e.unwrap().message;
            (e.frame_seq, (e.angle_rad.to_degrees() - 90.0).abs())
        })
        .collect();
    let expected: Vec<u64> = theta
        .iter()
        .filter(|(_, off)| **off > 2.0 && **off <= 5.0)
        .map(|(s, _)| *s)
        .collect();
    let mut diverging: Vec<u64> = Vec::new();
    for d in v["divergences"].as_array().unwrap() {
        let (a, b) = (
            d["first_frame"].as_u64().unwrap(),
            d["last_frame"].as_u64().unwrap(),
        );
        diverging.extend(theta.keys().filter(|s| **s >= a && **s <= b));
    }
    assert_eq!(diverging, expected);
    // A CI gate.
    let out = cbl([
        "compare",
        s(&sim_sample()),
        s(&replayed),
        "--fail-if",
        "command_agreement < 0.999",
    ]);
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    assert!(stderr(&out).contains("condition held"));
    let out = cbl([
        "compare",
        s(&sim_sample()),
        s(&replayed),
        "--fail-if",
        "crashed == 1",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let out = cbl([
        "compare",
        s(&sim_sample()),
        s(&replayed),
        "--fail-if",
        "nonsense > 1",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("unknown metric"));
}

#[test]
fn fleet_groups_flights_and_skips_what_is_not_a_flight() {
    let dir = tempfile::tempdir().unwrap();
    let flights = dir.path().join("flights");
    std::fs::create_dir(&flights).unwrap();
    std::fs::copy(sim_sample(), flights.join("a.mcap")).unwrap();
    let out = cbl([
        "replay",
        s(&sim_sample()),
        "--reuse-estimates",
        "--set",
        "delta_theta_deg=2",
        "-o",
        s(&flights.join("b.mcap")),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    // In a directory only *.mcap files are flights; one that is not is reported and skipped.
    std::fs::write(flights.join("notes.txt"), "not a flight").unwrap();
    std::fs::write(flights.join("junk.mcap"), "not a flight").unwrap();
    let csv = dir.path().join("flights.csv");
    let groups = dir.path().join("groups.csv");
    let out = cbl(["fleet", s(&flights), "-o", s(&csv), "--groups", s(&groups)]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("skipped") && stderr(&out).contains("junk.mcap"));
    assert!(!stderr(&out).contains("notes.txt"), "{}", stderr(&out));
    assert!(stdout(&out).contains("2 flights"), "{}", stdout(&out));
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 3);
    // Two controller configurations: two groups.
    assert_eq!(std::fs::read_to_string(&groups).unwrap().lines().count(), 3);
    let out = cbl(["fleet", s(&flights.join("notes.txt"))]);
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn bad_flights_get_one_line_and_the_right_exit_code() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, "").unwrap();
    let out = cbl(["analyze", s(&empty)]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("empty"), "{}", stderr(&out));

    // A flight with frames but no estimates.
    let no_estimates = dir.path().join("frames-only.mcap");
    let mut w = FlightWriter::create(&no_estimates, &Default::default()).unwrap();
    for seq in 0..5u64 {
        let image = CompressedImage {
            header: Header::new(1_000 + seq, "camera"),
            format: "jpeg".into(),
            data: vec![0xff, 0xd8, 0xff, 0xd9],
        };
        w.write_image(1_000 + seq, seq, &image).unwrap();
    }
    w.finish().unwrap();
    let out = cbl(["analyze", s(&no_estimates)]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("no estimates"), "{}", stderr(&out));
    assert_eq!(stderr(&out).lines().count(), 1);

    // A truncated flight: analysed as far as it goes, a warning, exit 3.
    let len = std::fs::metadata(sim_sample()).unwrap().len() as usize;
    let cut = cut_copy(&sim_sample(), len * 6 / 10, dir.path());
    let out = cbl(["analyze", s(&cut)]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("analysed as far as it goes"));
    assert!(stdout(&out).contains("near CBL"));

    // Unknown thresholds are refused before anything is read.
    let out = cbl(["analyze", s(&sim_sample()), "--set", "nonsense=1"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("unknown threshold"));
}

#[test]
fn plots_are_written_as_pictures_with_something_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let plots = dir.path().join("plots");
    let out = cbl(["analyze", s(&sim_sample()), "--plot", s(&plots)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let replayed = dir.path().join("narrow.mcap");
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
    let out = cbl([
        "compare",
        s(&sim_sample()),
        s(&replayed),
        "--plot",
        s(&plots),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    for name in [
        "sim-v1-estimates.png",
        "sim-v1-latency.png",
        "sim-v1-lateral.png",
        "compare-estimates.png",
    ] {
        let image = image::open(plots.join(name)).unwrap().to_rgb8();
        assert_eq!(image.width(), 1400, "{name}");
        // Not blank: blue data (estimates, histogram bars) is drawn.
        let blue = image
            .pixels()
            .filter(|p| u16::from(p.0[2]) > u16::from(p.0[0]) + 80)
            .count();
        assert!(blue > 500, "{name}: {blue} blue pixels");
        let distinct: std::collections::BTreeSet<[u8; 3]> = image.pixels().map(|p| p.0).collect();
        assert!(distinct.len() > 20, "{name}: {} colours", distinct.len());
    }
}

#[test]
fn fleet_reads_hundreds_of_flights() {
    // 400 flights overflowed a stack when analysis ran on rayon workers waiting on polars'
    // own pool (they stole more flights while waiting, nesting them).
    let dir = tempfile::tempdir().unwrap();
    let sample = sim_sample();
    for i in 0..400 {
        std::os::unix::fs::symlink(&sample, dir.path().join(format!("f{i:03}.mcap"))).unwrap();
    }
    let out = cbl(["fleet", s(dir.path()), "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["flights"], 400);
}
