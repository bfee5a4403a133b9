//! `cbl sim frame` and `cbl sim dataset` end to end.

use crate::{cbl, stderr, stdout};

#[test]
fn frame_prints_exact_labels_and_writes_the_image() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("f.png");
    let output = cbl([
        "sim",
        "frame",
        "--y",
        "0.3",
        "--yaw",
        "-5deg",
        "--overlay",
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    // θ = atan2(h·cos ψ, y), d = (c_u + f·tan ψ)/W with f = 160 px for 90° over 320 px.
    let yaw = (-5f64).to_radians();
    let theta = (1.0 * yaw.cos()).atan2(0.3);
    let d = (160.0 + 160.0 * yaw.tan()) / 320.0;
    assert!((report["angle_rad"].as_f64().unwrap() - theta).abs() < 1e-12);
    assert!((report["distance"].as_f64().unwrap() - d).abs() < 1e-12);
    assert!(
        report["distance"].as_f64().unwrap() < 0.5,
        "turned right: d < 0.5"
    );
    let image = image::open(&out).unwrap().to_rgb8();
    assert_eq!(image.dimensions(), (320, 180));
    assert!(
        image.pixels().any(|p| p.0 == [255, 0, 0]),
        "the overlay is drawn"
    );
    assert!(!dir.path().join("f.png.part").exists());

    let human = cbl([
        "sim",
        "frame",
        "--yaw",
        "0.1rad",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(human.status.success());
    assert!(stdout(&human).contains("θ = 90.000°"), "{}", stdout(&human));
}

#[test]
fn frame_rejects_bad_poses_and_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("f.png");
    let gif = dir.path().join("f.gif");
    let cases = [
        (
            vec!["--y", "9", "-o", png.to_str().unwrap()],
            "outside corridor",
            1,
        ),
        (vec!["-o", gif.to_str().unwrap()], ".png or .jpg", 1),
        // A value that does not parse is bad usage: clap's message, exit 2.
        (
            vec!["--yaw", "left", "-o", png.to_str().unwrap()],
            "not an angle",
            2,
        ),
    ];
    for (args, expected, code) in cases {
        let output = cbl(["sim", "frame"].into_iter().chain(args));
        assert_eq!(output.status.code(), Some(code));
        let err = stderr(&output);
        let first = err.lines().next().unwrap_or_default();
        assert!(first.contains(expected), "{err}");
        if code == 1 {
            assert_eq!(err.lines().count(), 1, "{err}");
        }
        assert!(!err.contains("panicked"));
        assert!(!png.exists());
    }
}

#[test]
fn dataset_small_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("set");
    let output = cbl([
        "sim",
        "dataset",
        "--out",
        out.to_str().unwrap(),
        "--corridors",
        "6",
        "--test-corridors",
        "2",
        "--translation-train",
        "36",
        "--translation-test",
        "18",
        "--rotation-train",
        "12",
        "--rotation-test",
        "6",
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let summary: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(summary["images"], 72);
    assert_eq!(summary["test_corridors"].as_array().unwrap().len(), 2);
    let listed = std::fs::read_dir(out.join("translation/test/images"))
        .unwrap()
        .count();
    assert_eq!(listed, 18);
    // A second run into the same directory is refused, not merged.
    let again = cbl([
        "sim",
        "dataset",
        "--out",
        out.to_str().unwrap(),
        "--corridors",
        "6",
        "--test-corridors",
        "2",
    ]);
    assert_eq!(again.status.code(), Some(1));
    assert!(stderr(&again).contains("already exists"));
}
