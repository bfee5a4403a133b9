//! Bad input gets one clear line on stderr naming the file, a non-zero exit, and no panic.

use crate::{cbl, cut_copy, sample_flight, stderr};

fn assert_one_clear_line(args: &[&std::ffi::OsStr], name: &str, expected: &str, code: i32) {
    let output = cbl(args);
    let err = stderr(&output);
    assert_eq!(output.status.code(), Some(code), "stderr: {err}");
    assert!(
        !err.contains("panicked") && !err.contains("internal error"),
        "{err}"
    );
    assert!(!err.contains("backtrace"), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "expected one line, got: {err}");
    assert!(lines[0].starts_with("cbl: "), "{err}");
    assert!(lines[0].contains(name), "the line names the file: {err}");
    assert!(lines[0].contains(expected), "{err}");
}

#[test]
fn info_on_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let foreign = dir.path().join("notes.mcap");
    std::fs::write(&foreign, b"# a markdown file, not a flight\n").unwrap();
    let magic_only = dir.path().join("magic.mcap");
    std::fs::write(&magic_only, &std::fs::read(sample_flight()).unwrap()[..5]).unwrap();
    let truncated = cut_copy(&sample_flight(), 150_000, dir.path());
    let missing = dir.path().join("missing.mcap");

    let cases: [(&std::path::Path, &str, &str, i32); 6] = [
        (&empty, "empty.mcap", "empty file", 1),
        (&foreign, "notes.mcap", "not an MCAP file", 1),
        (&magic_only, "magic.mcap", "cut inside its magic", 1),
        (
            dir.path(),
            dir.path().to_str().unwrap(),
            "is a directory",
            1,
        ),
        (&missing, "missing.mcap", "No such file", 1),
        // A truncated file is read as far as it goes; exit 3 says data was lost.
        (&truncated, "cut-150000.mcap", "truncated at byte", 3),
    ];
    for (path, name, expected, code) in cases {
        for json in [false, true] {
            let mut args = vec!["info".as_ref(), path.as_os_str()];
            if json {
                args.push("--json".as_ref());
            }
            assert_one_clear_line(&args, name, expected, code);
        }
    }
}

#[test]
fn cat_and_recover_on_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let foreign = dir.path().join("data.bin");
    std::fs::write(&foreign, [0u8, 1, 2, 3, 4, 5, 6, 7, 8, 9]).unwrap();
    let out = dir.path().join("out.mcap");
    assert_one_clear_line(
        &["cat".as_ref(), foreign.as_os_str()],
        "data.bin",
        "not an MCAP",
        1,
    );
    assert_one_clear_line(
        &[
            "recover".as_ref(),
            foreign.as_os_str(),
            "-o".as_ref(),
            out.as_os_str(),
        ],
        "data.bin",
        "not an MCAP",
        1,
    );
    assert!(!out.exists() && !dir.path().join("out.mcap.part").exists());
}

#[test]
fn unknown_topic_is_named() {
    let sample = sample_flight();
    assert_one_clear_line(
        &[
            "cat".as_ref(),
            sample.as_os_str(),
            "--topic".as_ref(),
            "/nope".as_ref(),
        ],
        "synthetic.mcap",
        "no topic /nope",
        1,
    );
}

#[test]
fn bad_usage_exits_2() {
    let output = cbl(["info"]);
    assert_eq!(output.status.code(), Some(2));
    let output = cbl(["frobnicate"]);
    assert_eq!(output.status.code(), Some(2));
}

#[test]
fn every_subcommand_has_help() {
    for sub in [
        "info", "cat", "recover", "sim", "predict", "fly", "eval", "replay", "refly", "sweep",
        "analyze", "table", "compare", "fleet", "rerun",
    ] {
        let out = crate::cbl([sub, "--help"]);
        assert!(out.status.success(), "{sub} --help");
        let text = crate::stdout(&out);
        assert!(text.contains("Usage: cbl"), "{sub}: {text}");
    }
}
