//! `cbl recover` turns a cut file into a complete one and says what was lost.

use crate::{cbl, cut_copy, sample_flight};

#[test]
fn recovers_a_cut_flight() {
    let dir = tempfile::tempdir().unwrap();
    let broken = cut_copy(&sample_flight(), 200_000, dir.path());
    let fixed = dir.path().join("fixed.mcap");
    let output = cbl([
        "recover".as_ref(),
        broken.as_os_str(),
        "-o".as_ref(),
        fixed.as_os_str(),
        "--json".as_ref(),
    ]);
    assert_eq!(output.status.code(), Some(3), "data was lost: exit 3");
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let recovered = report["messages_recovered"].as_u64().unwrap();
    assert!(recovered > 100, "{report}");
    assert!(report["bytes_lost_at_end"].as_u64().unwrap() > 0);
    assert!(!dir.path().join("fixed.mcap.part").exists());

    let info = cbl(["info".as_ref(), fixed.as_os_str(), "--json".as_ref()]);
    assert!(info.status.success(), "the recovered file is complete");
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info[0]["integrity"], "complete");
    assert_eq!(info[0]["message_count"].as_u64().unwrap(), recovered);
    assert_eq!(info[0]["metadata"]["cbl.flight"]["id"], "synthetic-0001");
}

#[test]
fn recovering_a_complete_flight_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let fixed = dir.path().join("copy.mcap");
    let output = cbl([
        "recover".as_ref(),
        sample_flight().as_os_str(),
        "-o".as_ref(),
        fixed.as_os_str(),
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", crate::stderr(&output));
    let a: serde_json::Value = serde_json::from_slice(
        &cbl([
            "info".as_ref(),
            sample_flight().as_os_str(),
            "--json".as_ref(),
        ])
        .stdout,
    )
    .unwrap();
    let b: serde_json::Value = serde_json::from_slice(
        &cbl(["info".as_ref(), fixed.as_os_str(), "--json".as_ref()]).stdout,
    )
    .unwrap();
    assert_eq!(a[0]["topics"], b[0]["topics"]);
    assert_eq!(a[0]["metadata"], b[0]["metadata"]);
}

#[test]
fn refuses_to_overwrite_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let broken = cut_copy(&sample_flight(), 100_000, dir.path());
    let output = cbl([
        "recover".as_ref(),
        broken.as_os_str(),
        "-o".as_ref(),
        broken.as_os_str(),
    ]);
    assert_eq!(output.status.code(), Some(1));
    assert_eq!(std::fs::metadata(&broken).unwrap().len(), 100_000);
}
