//! `cbl info` on good files.

use crate::{cbl, sample_flight, stdout};

#[test]
fn reports_the_sample_flight() {
    let output = cbl(["info".as_ref(), sample_flight().as_os_str()]);
    assert!(output.status.success(), "{}", crate::stderr(&output));
    let text = stdout(&output);
    for expected in [
        "complete, indexed",
        "/camera/image/compressed",
        "/cbl/estimate",
        "/sim/truth",
        "320x180",
        "cbl.flight",
        "synthetic",
    ] {
        assert!(text.contains(expected), "missing {expected:?} in:\n{text}");
    }
}

#[test]
fn json_gives_counts_rates_and_metadata() {
    let sample = sample_flight();
    let output = cbl([
        "info".as_ref(),
        sample.as_os_str(),
        sample.as_os_str(),
        "--json".as_ref(),
    ]);
    assert!(output.status.success());
    let reports: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let reports = reports.as_array().unwrap();
    assert_eq!(reports.len(), 2);
    let report = &reports[0];
    assert_eq!(report["integrity"], "complete");
    assert_eq!(report["indexed"], true);
    let topics = report["topics"].as_array().unwrap();
    let count = |topic: &str| {
        topics
            .iter()
            .find(|t| t["topic"] == topic)
            .map(|t| t["message_count"].as_u64().unwrap())
            .unwrap()
    };
    // 150 frames, one dropped, every fifth not processed (see flightlog::synthetic).
    assert_eq!(count("/camera/image/compressed"), 149);
    assert_eq!(count("/sim/truth"), 150);
    assert_eq!(count("/cbl/estimate"), 120);
    assert_eq!(count("/cbl/event"), 3);
    let truth_rate = topics.iter().find(|t| t["topic"] == "/sim/truth").unwrap()["rate_hz"]
        .as_f64()
        .unwrap();
    assert!((truth_rate - 30.0).abs() < 0.01, "{truth_rate}");
    assert_eq!(report["frames"]["dimensions"]["320x180"], 149);
    assert_eq!(report["metadata"]["cbl.flight"]["source"], "synthetic");
    assert!(report["duration_s"].as_f64().unwrap() > 4.9);
}
