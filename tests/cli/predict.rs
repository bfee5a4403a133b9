//! `cbl predict` end to end, with the tiny fixture models and the PyPI ONNX Runtime.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::{cbl, stderr};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(crate::fixture(name))
}

fn frame(dir: &Path, name: &str, y: &str) -> PathBuf {
    let path = dir.join(name);
    let out = cbl(["sim", "frame", "--y", y, "-o", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    path
}

#[test]
fn predicts_every_image_with_json() {
    let dir = tempfile::tempdir().unwrap();
    let a = frame(dir.path(), "a.jpg", "0.0");
    let b = frame(dir.path(), "b.png", "0.5");
    let output = cbl([
        "predict".as_ref(),
        "--angle-model".as_ref(),
        fixture("angle_tiny.onnx").as_os_str(),
        "--distance-model".as_ref(),
        fixture("distance_tiny.onnx").as_os_str(),
        "--always-distance".as_ref(),
        a.as_os_str(),
        b.as_os_str(),
        "--json".as_ref(),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let rows: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for row in rows {
        let theta = row["angle_rad"].as_f64().unwrap();
        assert!((theta.to_degrees() - row["angle_deg"].as_f64().unwrap()).abs() < 1e-9);
        assert!(row["distance"].as_f64().is_some(), "--always-distance");
        assert!(row["action"].as_str().is_some());
    }
}

#[test]
fn bad_images_models_and_configs_get_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let good = frame(dir.path(), "good.jpg", "0.2");
    let junk = dir.path().join("junk.jpg");
    std::fs::write(&junk, b"definitely not a jpeg").unwrap();
    let bad_toml = dir.path().join("bad.toml");
    std::fs::write(&bad_toml, "delta_theta_deg = \"five\"\n").unwrap();
    let angle = fixture("angle_tiny.onnx");

    // One bad image among good ones: the rest is predicted, exit 3.
    let out = cbl([
        "predict".as_ref(),
        "--angle-model".as_ref(),
        fixture("combined_tiny.onnx").as_os_str(),
        good.as_os_str(),
        junk.as_os_str(),
    ]);
    assert_eq!(out.status.code(), Some(3));
    assert_eq!(stderr(&out).lines().count(), 1);
    assert!(
        stderr(&out).contains("junk.jpg: not an image"),
        "{}",
        stderr(&out)
    );

    let p = |path: &Path| path.to_str().unwrap().to_string();
    let (angle, good, junk) = (p(&angle), p(&good), p(&junk));
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "--angle-model".into(),
                p(&fixture("wrong_input.onnx")),
                good.clone(),
            ],
            "wrong_input.onnx",
        ),
        (
            vec![
                "--angle-model".into(),
                angle.clone(),
                "--distance-model".into(),
                angle.clone(),
                good.clone(),
            ],
            "target=angle",
        ),
        (
            vec!["--angle-model".into(), angle.clone(), good.clone()],
            "given alone",
        ),
        (
            vec![
                "--angle-model".into(),
                angle.clone(),
                "--config".into(),
                p(&bad_toml),
                good.clone(),
            ],
            "bad.toml",
        ),
        (
            vec![
                "--angle-model".into(),
                p(&fixture("combined_tiny.onnx")),
                junk.clone(),
            ],
            "junk.jpg",
        ),
    ];
    for (args, expected) in cases {
        let out = cbl(std::iter::once("predict".to_string()).chain(args));
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(expected), "expected {expected:?} in {err}");
        assert!(!err.contains("panicked"));
    }
}

#[test]
fn missing_onnx_runtime_says_what_to_run() {
    let dir = tempfile::tempdir().unwrap();
    let good = frame(dir.path(), "good.jpg", "0.0");
    let out = Command::new(env!("CARGO_BIN_EXE_cbl"))
        .args([
            "predict".as_ref(),
            "--engine".as_ref(),
            "onnxruntime".as_ref(),
            "--angle-model".as_ref(),
            fixture("combined_tiny.onnx").as_os_str(),
            good.as_os_str(),
        ])
        .env("ORT_DYLIB_PATH", dir.path().join("libonnxruntime.so"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("scripts/setup.sh") && err.contains("onnxruntime==1.31.1"),
        "{err}"
    );
}
