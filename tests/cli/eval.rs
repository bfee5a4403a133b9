//! `cbl eval` end to end on a small dataset made in the test.

use std::path::Path;

use crate::{cbl, fixture, stderr};

#[test]
fn evaluates_models_against_the_constant_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("set");
    let made = cbl([
        "sim",
        "dataset",
        "--out",
        data.to_str().unwrap(),
        "--corridors",
        "6",
        "--test-corridors",
        "2",
        "--translation-train",
        "12",
        "--translation-test",
        "40",
        "--rotation-train",
        "6",
        "--rotation-test",
        "20",
    ]);
    assert!(made.status.success(), "{}", stderr(&made));
    let output = cbl([
        "eval",
        "--angle-model",
        &fixture("angle_tiny.onnx"),
        "--angle-model",
        &fixture("bench_cnn.onnx"),
        "--distance-model",
        &fixture("distance_tiny.onnx"),
        "--dataset",
        data.to_str().unwrap(),
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();

    // The baseline, recomputed from labels.csv: always 90° / always 0.5.
    let labels = |subset: &str, column: usize| -> Vec<f64> {
        std::fs::read_to_string(data.join(subset).join("test/labels.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(column).unwrap().parse().unwrap())
            .collect()
    };
    let angles = labels("translation", 6);
    let mae = angles
        .iter()
        .map(|a| (a - std::f64::consts::FRAC_PI_2).abs())
        .sum::<f64>()
        / angles.len() as f64;
    let angle = &report["angle"];
    assert_eq!(angle["images"], 40);
    let models = angle["models"].as_array().unwrap();
    assert_eq!(models.len(), 3, "baseline + two models");
    assert_eq!(models[0]["model"], "constant baseline");
    assert!((models[0]["metrics"]["mae"].as_f64().unwrap() - mae).abs() < 1e-12);
    for m in models {
        let metrics = &m["metrics"];
        assert_eq!(metrics["n"], 40);
        assert!(metrics["mae"].as_f64().unwrap().is_finite());
        assert!(metrics["rmse"].as_f64().unwrap() >= metrics["mae"].as_f64().unwrap() - 1e-12);
        assert_eq!(metrics["within"].as_array().unwrap().len(), 2);
    }
    assert_eq!(
        models[1]["sha256"],
        flightlog::sha256_file(Path::new(&fixture("angle_tiny.onnx"))).unwrap()
    );
    // The second model paired with the first image by image: the mean of the differences of
    // absolute errors is the difference of the MAEs; the interval holds it; the counts add up.
    let paired = angle["paired"].as_array().unwrap();
    assert_eq!(paired.len(), 1);
    let p = &paired[0];
    assert_eq!(p["model"], "bench_cnn.onnx");
    assert_eq!(p["against"], "angle_tiny.onnx");
    let delta = models[2]["metrics"]["mae"].as_f64().unwrap()
        - models[1]["metrics"]["mae"].as_f64().unwrap();
    assert!(
        (p["mean_delta_abs_error"].as_f64().unwrap() - delta).abs() < 1e-9,
        "{p}"
    );
    let ci = p["ci95"].as_array().unwrap();
    assert!(
        ci[0].as_f64().unwrap() <= delta && delta <= ci[1].as_f64().unwrap(),
        "{p}"
    );
    let counted = ["better", "worse", "level"]
        .iter()
        .map(|k| p[k].as_u64().unwrap())
        .sum::<u64>();
    assert_eq!(counted, 40);
    let p_value = p["sign_test_p"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&p_value));
    // One model of a role: nothing to pair.
    assert_eq!(report["distance"]["paired"].as_array().unwrap().len(), 0);
    let distance = &report["distance"];
    assert_eq!(distance["images"], 20);
    let d = labels("rotation", 8);
    let d_mae = d.iter().map(|x| (x - 0.5).abs()).sum::<f64>() / d.len() as f64;
    assert!((distance["models"][0]["metrics"]["mae"].as_f64().unwrap() - d_mae).abs() < 1e-12);

    let human = cbl([
        "eval",
        "--angle-model",
        &fixture("angle_tiny.onnx"),
        "--dataset",
        data.to_str().unwrap(),
    ]);
    assert!(human.status.success());
    let text = String::from_utf8_lossy(&human.stdout);
    assert!(
        text.contains("constant baseline") && text.contains("MAE °") && text.contains("≤ 5°"),
        "{text}"
    );

    // Mirror averaging: a row "MODEL + mirror" after the model's, paired with the first.
    let mirrored = cbl([
        "eval",
        "--angle-model",
        &fixture("angle_tiny.onnx"),
        "--distance-model",
        &fixture("distance_tiny.onnx"),
        "--mirror-average",
        "--dataset",
        data.to_str().unwrap(),
        "--json",
    ]);
    assert!(mirrored.status.success(), "{}", stderr(&mirrored));
    let mirrored: serde_json::Value = serde_json::from_slice(&mirrored.stdout).unwrap();
    for (role, first) in [
        ("angle", "angle_tiny.onnx"),
        ("distance", "distance_tiny.onnx"),
    ] {
        let rows = mirrored[role]["models"].as_array().unwrap();
        let names: Vec<&str> = rows.iter().map(|m| m["model"].as_str().unwrap()).collect();
        assert_eq!(
            names,
            ["constant baseline", first, &format!("{first} + mirror")],
            "{role}"
        );
        assert_ne!(
            rows[1]["metrics"]["mae"], rows[2]["metrics"]["mae"],
            "{role}"
        );
        assert_eq!(mirrored[role]["paired"][0]["against"], first);
    }

    let missing = cbl([
        "eval",
        "--angle-model",
        &fixture("angle_tiny.onnx"),
        "--dataset",
        dir.path().join("nope").to_str().unwrap(),
    ]);
    assert_eq!(missing.status.code(), Some(1));
    assert_eq!(stderr(&missing).lines().count(), 1);
}
