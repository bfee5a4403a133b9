//! `cbl report`: a self-contained HTML page for a flight and for an A/B pair.

use std::path::{Path, PathBuf};

use crate::{cbl, stderr};

fn sim_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/sim-v1.mcap")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn one_flight_and_an_ab_pair_make_self_contained_pages() {
    let dir = tempfile::tempdir().unwrap();
    let html = dir.path().join("report.html");
    let out = cbl(["report", s(&sim_sample()), "-o", s(&html)]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let page = std::fs::read_to_string(&html).unwrap();
    for needle in [
        "<!DOCTYPE html>",
        "Flight report — sim-v1.mcap",
        "Failure windows",
        "Latency per stage",
        "Model accuracy against the truth",
        "angle_v1.onnx",
        "delta_theta_deg = 5.0",
        "cbl rerun",
        "data:image/png;base64,",
    ] {
        assert!(page.contains(needle), "the page lacks {needle:?}");
    }
    // Every stage of the latency table, not only end to end.
    for stage in [
        "<td>transmission</td>",
        "<td>angle</td>",
        "<td>end_to_end</td>",
    ] {
        assert!(page.contains(stage), "the latency table lacks {stage}");
    }
    // Self-contained: nothing is fetched.
    for external in ["http://", "https://", "<script", "<link", "src=\"/", "url("] {
        assert!(!page.contains(external), "the page refers to {external:?}");
    }
    assert!(!dir.path().join("report.html.part").exists());

    let replayed = dir.path().join("dt3.mcap");
    let out = cbl([
        "replay",
        s(&sim_sample()),
        "--reuse-estimates",
        "--set",
        "delta_theta_deg=3",
        "-o",
        s(&replayed),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let ab = dir.path().join("ab.html");
    let out = cbl(["report", s(&sim_sample()), s(&replayed), "-o", s(&ab)]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let page = std::fs::read_to_string(&ab).unwrap();
    for needle in [
        "A/B report",
        "A against B",
        "B − A",
        "commands agree",
        "A · ",
        "B · ",
    ] {
        assert!(page.contains(needle), "the A/B page lacks {needle:?}");
    }
}

#[test]
fn bad_input_is_one_line_and_no_page() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, "not a flight").unwrap();
    let html = dir.path().join("r.html");
    let out = cbl(["report", s(&junk), "-o", s(&html)]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("junk.mcap"), "{}", stderr(&out));
    assert_eq!(stderr(&out).lines().count(), 1, "{}", stderr(&out));
    assert!(!html.exists() && !dir.path().join("r.html.part").exists());
    let out = cbl([
        "report",
        s(&sim_sample()),
        "-o",
        s(&dir.path().join("r.txt")),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("HTML"), "{}", stderr(&out));
}
