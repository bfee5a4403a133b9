//! `cbl rerun` end to end: what it writes, and one line for each bad input.

use std::path::{Path, PathBuf};

use crate::{cbl, cut_copy, stderr};

fn sim_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/sim-v1.mcap")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_recording_is_written_and_bad_input_is_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("flight.rrd");
    let out = cbl(["rerun", s(&sim_sample()), "--save", s(&rrd)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("174 frames, 77 CBL overlays"),
        "{}",
        stderr(&out)
    );
    assert_eq!(&std::fs::read(&rrd).unwrap()[..4], b"RRF2", "an .rrd file");
    assert!(!flightlog::PartFile::part_path_for(&rrd).exists());

    // A truncated flight: exported as far as it goes, a warning, exit 3.
    let len = std::fs::metadata(sim_sample()).unwrap().len() as usize;
    let cut = cut_copy(&sim_sample(), len * 6 / 10, dir.path());
    let out = cbl(["rerun", s(&cut), "--save", s(&dir.path().join("cut.rrd"))]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("exported as far as it goes"));

    // A flight without frames: plots only.
    let no_frames = dir.path().join("controller.mcap");
    let out = cbl([
        "replay",
        s(&sim_sample()),
        "--reuse-estimates",
        "-o",
        s(&no_frames),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = cbl([
        "rerun",
        s(&no_frames),
        "--save",
        s(&dir.path().join("plots.rrd")),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("(0 frames, 77 CBL overlays"),
        "{}",
        stderr(&out)
    );

    // An output nobody can write.
    let out = cbl([
        "rerun",
        s(&sim_sample()),
        "--save",
        "/nonexistent/dir/x.rrd",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(stderr(&out).lines().count(), 1, "{}", stderr(&out));
    assert!(stderr(&out).contains("not a directory"), "{}", stderr(&out));
}

#[test]
fn fly_and_replay_write_the_timeline_beside_their_output() {
    let dir = tempfile::tempdir().unwrap();
    let flight = dir.path().join("f.mcap");
    let out = cbl([
        "fly",
        "--angle-model",
        &crate::fixture("angle_tiny.onnx"),
        "--distance-model",
        &crate::fixture("distance_tiny.onnx"),
        "--duration",
        "2",
        "--rerun",
        "-o",
        s(&flight),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(dir.path().join("f.rrd").is_file(), "{}", stderr(&out));
    let replayed = dir.path().join("f.dt3.mcap");
    let out = cbl([
        "replay",
        s(&flight),
        "--reuse-estimates",
        "--set",
        "delta_theta_deg=3",
        "--rerun",
        "-o",
        s(&replayed),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(dir.path().join("f.dt3.rrd").is_file(), "{}", stderr(&out));
}
