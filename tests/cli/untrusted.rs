//! Strings read from a file are untrusted. A flight whose metadata holds terminal escape
//! sequences (window title, colour, clipboard write, an 8-bit CSI, a right-to-left override)
//! goes through every command that prints metadata: nothing of them reaches the terminal raw,
//! the human output shows them escaped, and `--json` keeps them exact. A flight id never names a
//! file as it stands.

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::{cbl, stderr, stdout};

/// OSC 0: sets the window title.
const TITLE: &str = "\u{1b}]0;pwned\u{7}";
/// SGR: colours what follows.
const COLOUR: &str = "\u{1b}[31mred\u{1b}[0m";
/// OSC 52: writes the clipboard on terminals that allow it.
const CLIPBOARD: &str = "\u{1b}]52;c;cHduZWQ=\u{7}";
/// An 8-bit CSI: clears the screen on terminals that take C1 controls.
const CSI8: &str = "\u{9b}2J";
/// A right-to-left override: shows `exe.jpg` as `gpj.exe`.
const BIDI: &str = "\u{202e}gpj.exe";

fn hostile_flight(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(root.join("samples/flights/clean.mcap")).unwrap();
    let edited = fuzz::hostile::with_metadata(dir, &bytes, |name, map| match name {
        "cbl.flight" => {
            map.insert("id".into(), format!("{TITLE}evil-id"));
            map.insert("vehicle".into(), COLOUR.into());
            map.insert("corridor".into(), format!("corridor {CLIPBOARD}{CSI8}"));
            map.insert(format!("note{COLOUR}"), BIDI.into());
        }
        "cbl.pilot" => {
            map.insert("model.0.file".into(), format!("angle{COLOUR}.onnx"));
        }
        _ => {}
    })
    .unwrap();
    let path = dir.join("hostile.mcap");
    std::fs::write(&path, edited).unwrap();
    path
}

/// No byte of a terminal control sequence in what `cbl` printed.
fn assert_inert(what: &str, output: &Output) {
    for (stream, text) in [("stdout", stdout(output)), ("stderr", stderr(output))] {
        for bad in ['\u{1b}', '\u{7}', '\u{9b}', '\u{202e}'] {
            assert!(
                !text.contains(bad),
                "{what}: {stream} holds {:?} raw:\n{text}",
                bad
            );
        }
    }
}

#[test]
fn hostile_metadata_reaches_no_terminal_raw_and_json_keeps_it_exact() {
    let dir = tempfile::tempdir().unwrap();
    let flight = hostile_flight(dir.path());
    let flight_arg = flight.to_str().unwrap();
    let clean = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/clean.mcap");
    let fleet_dir = dir.path().join("fleet");
    std::fs::create_dir(&fleet_dir).unwrap();
    std::fs::copy(&flight, fleet_dir.join("hostile.mcap")).unwrap();
    let report = dir.path().join("report.html");
    let rrd = dir.path().join("hostile.rrd");
    let replayed = dir.path().join("replayed.mcap");

    let info = cbl(["info", flight_arg]);
    assert_eq!(info.status.code(), Some(0), "{}", stderr(&info));
    assert_inert("info", &info);
    let human = stdout(&info);
    for shown in [
        r"\u{1b}]0;pwned\u{7}evil-id",
        r"\u{1b}[31mred\u{1b}[0m",
        r"corridor \u{1b}]52;c;cHduZWQ=\u{7}\u{9b}2J",
        r"\u{202e}gpj.exe",
        r"angle\u{1b}[31mred\u{1b}[0m.onnx",
    ] {
        assert!(
            human.contains(shown),
            "info shows {shown:?} escaped:\n{human}"
        );
    }

    let info_json = cbl(["info", flight_arg, "--json"]);
    assert_eq!(info_json.status.code(), Some(0), "{}", stderr(&info_json));
    assert_inert("info --json", &info_json);
    let v: serde_json::Value = serde_json::from_slice(&info_json.stdout).unwrap();
    let record = &v[0]["metadata"]["cbl.flight"];
    assert_eq!(record["id"], format!("{TITLE}evil-id"));
    assert_eq!(record["vehicle"], COLOUR);
    assert_eq!(record["corridor"], format!("corridor {CLIPBOARD}{CSI8}"));
    assert_eq!(record[format!("note{COLOUR}")], BIDI);
    assert_eq!(v[0]["models"][0]["file"], format!("angle{COLOUR}.onnx"));

    let analyze = cbl(["analyze", flight_arg]);
    assert_eq!(analyze.status.code(), Some(0), "{}", stderr(&analyze));
    assert_inert("analyze", &analyze);
    assert!(
        stdout(&analyze).contains(r"\u{1b}]0;pwned\u{7}evil-id"),
        "{}",
        stdout(&analyze)
    );
    let analyze_json = cbl(["analyze", flight_arg, "--json"]);
    assert_inert("analyze --json", &analyze_json);
    let v: serde_json::Value = serde_json::from_slice(&analyze_json.stdout).unwrap();
    assert_eq!(v["flights"][0]["flight_id"], format!("{TITLE}evil-id"));

    let runs: Vec<(&str, Vec<&std::ffi::OsStr>)> = vec![
        (
            "compare",
            vec!["compare".as_ref(), clean.as_os_str(), flight.as_os_str()],
        ),
        ("fleet", vec!["fleet".as_ref(), fleet_dir.as_os_str()]),
        (
            "fleet --json",
            vec!["fleet".as_ref(), fleet_dir.as_os_str(), "--json".as_ref()],
        ),
        (
            "replay",
            vec![
                "replay".as_ref(),
                flight.as_os_str(),
                "--reuse-estimates".as_ref(),
                "-o".as_ref(),
                replayed.as_os_str(),
            ],
        ),
        (
            "report",
            vec![
                "report".as_ref(),
                flight.as_os_str(),
                "-o".as_ref(),
                report.as_os_str(),
            ],
        ),
        (
            "rerun",
            vec![
                "rerun".as_ref(),
                flight.as_os_str(),
                "--save".as_ref(),
                rrd.as_os_str(),
            ],
        ),
        ("cat", vec!["cat".as_ref(), flight.as_os_str()]),
    ];
    for (what, args) in runs {
        let output = cbl(&args);
        assert_eq!(output.status.code(), Some(0), "{what}: {}", stderr(&output));
        assert_inert(what, &output);
    }
    let fleet = stdout(&cbl(["fleet", fleet_dir.to_str().unwrap()]));
    assert!(fleet.contains(r"angle\u{1b}[31mred\u{1b}[0m"), "{fleet}");
    // The report escapes for HTML; the strings are there, inert, as text.
    let html = std::fs::read_to_string(&report).unwrap();
    assert!(
        html.contains("evil-id") && !html.contains("<script"),
        "report"
    );
}

#[test]
fn a_flight_id_names_no_file_as_it_stands() {
    // The id of a folder flight holds the folder's name; the default output is made safe.
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("cam 1;x");
    std::fs::create_dir(&frames).unwrap();
    let out = cbl([
        "sim",
        "frame",
        "-o",
        frames.join("img000.png").to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let fly = std::process::Command::new(env!("CARGO_BIN_EXE_cbl"))
        .current_dir(dir.path())
        .args(["fly", "--source"])
        .arg(format!("images:{}", frames.display()))
        .output()
        .unwrap();
    assert!(fly.status.success(), "{}", stderr(&fly));
    assert!(
        dir.path().join("flight-images-cam_1_x.mcap").is_file(),
        "{}",
        stdout(&fly)
    );
}
