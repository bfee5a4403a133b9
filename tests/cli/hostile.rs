//! The hostile-file set (tests/hostile/, made by `fuzz::hostile`) through every command that
//! reads a flight: no panic, the exit code committed in `expected/exits.tsv`, one clear line
//! naming the file when a command fails, no output left under its final name then, and
//! `cbl info --json` / `cbl recover --json` as committed. `CBL_BLESS=1` rewrites the files and
//! the expectations (review the diff).

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::Path;
use std::process::Command;

use fuzz::hostile::{self, HostileFile};

const SET: &str = "tests/hostile";

fn bless() -> bool {
    std::env::var_os("CBL_BLESS").is_some()
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn the_set() -> Vec<HostileFile> {
    let scratch = tempfile::tempdir().unwrap();
    hostile::make_set(scratch.path()).unwrap()
}

/// A command run on a hostile file: its name, its arguments (file relative to the repository,
/// scratch output directory), and the output file it writes, if any.
struct Case {
    name: &'static str,
    args: fn(&str, &HostileFile, &Path) -> Vec<OsString>,
    output: Option<&'static str>,
}

fn os(args: &[&str]) -> Vec<OsString> {
    args.iter().map(OsString::from).collect()
}

fn out(dir: &Path, name: &str) -> String {
    dir.join(name).to_str().unwrap().to_string()
}

const ANGLE: &str = "samples/models/angle_v2.onnx";
const DISTANCE: &str = "samples/models/distance_v2.onnx";

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "info",
            args: |f, _, _| os(&["info", f]),
            output: None,
        },
        Case {
            name: "info-json",
            args: |f, _, _| os(&["info", f, "--json"]),
            output: None,
        },
        Case {
            name: "cat",
            args: |f, _, _| os(&["cat", f, "--json"]),
            output: None,
        },
        Case {
            name: "recover",
            args: |f, _, o| os(&["recover", f, "-o", &out(o, "recovered.mcap"), "--json"]),
            output: Some("recovered.mcap"),
        },
        Case {
            name: "annotate",
            args: |f, _, o| os(&["annotate", f, "-o", &out(o, "annotated.mcap")]),
            output: Some("annotated.mcap"),
        },
        Case {
            name: "fly-bag",
            args: |f, h, o| {
                let source = format!("bag:{f}");
                os(&[
                    "fly",
                    "--source",
                    &source,
                    "--topic",
                    h.image_topic,
                    "-o",
                    &out(o, "fly.mcap"),
                ])
            },
            output: Some("fly.mcap"),
        },
        Case {
            name: "analyze",
            args: |f, _, _| os(&["analyze", f, "--json"]),
            output: None,
        },
        Case {
            name: "table",
            args: |f, _, o| os(&["table", f, "-o", &out(o, "frames.csv")]),
            output: Some("frames.csv"),
        },
        Case {
            name: "compare",
            args: |f, _, _| os(&["compare", f, f, "--json"]),
            output: None,
        },
        Case {
            name: "fleet",
            args: |f, _, _| os(&["fleet", f, "--json"]),
            output: None,
        },
        Case {
            name: "replay-controller",
            args: |f, _, o| {
                os(&[
                    "replay",
                    f,
                    "--reuse-estimates",
                    "-o",
                    &out(o, "replay.mcap"),
                ])
            },
            output: Some("replay.mcap"),
        },
        Case {
            name: "replay-models",
            args: |f, _, o| {
                os(&[
                    "replay",
                    f,
                    "--angle-model",
                    ANGLE,
                    "--distance-model",
                    DISTANCE,
                    "-o",
                    &out(o, "replay-models.mcap"),
                ])
            },
            output: Some("replay-models.mcap"),
        },
        Case {
            name: "sweep",
            args: |f, _, o| {
                os(&[
                    "sweep",
                    "--grid",
                    "delta_theta_deg=4,6",
                    f,
                    "-o",
                    &out(o, "sweep.csv"),
                ])
            },
            output: Some("sweep.csv"),
        },
        Case {
            name: "refly",
            args: |f, _, o| os(&["refly", f, "-o", &out(o, "refly.mcap")]),
            output: Some("refly.mcap"),
        },
        Case {
            name: "rerun",
            args: |f, _, o| os(&["rerun", f, "--save", &out(o, "flight.rrd")]),
            output: Some("flight.rrd"),
        },
        Case {
            name: "report",
            args: |f, _, o| os(&["report", f, "-o", &out(o, "report.html")]),
            output: Some("report.html"),
        },
        Case {
            name: "mine",
            args: |f, _, o| {
                os(&[
                    "mine",
                    f,
                    "--where",
                    "frame_seq >= 0",
                    "-o",
                    &out(o, "mined"),
                ])
            },
            output: Some("mined"),
        },
    ]
}

/// What one command did on one file.
struct Ran {
    code: i32,
    stdout: String,
}

fn run_case(case: &Case, file: &HostileFile) -> Result<Ran, String> {
    let rel = format!("{SET}/{}", file.name);
    let dir = tempfile::tempdir().unwrap();
    let args = (case.args)(&rel, file, dir.path());
    let output = Command::new(env!("CARGO_BIN_EXE_cbl"))
        .args(&args)
        .current_dir(root())
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    let stdout =
        String::from_utf8_lossy(&output.stdout).replace(dir.path().to_str().unwrap(), "OUT");
    let place = format!("{} on {}", case.name, file.name);
    let Some(code) = output.status.code() else {
        return Err(format!("{place}: killed by a signal: {stderr}"));
    };
    if stderr.contains("panicked")
        || stderr.contains("backtrace")
        || stderr.contains("RUST_BACKTRACE")
    {
        return Err(format!("{place}: panic: {stderr}"));
    }
    if ![0, 1, 3].contains(&code) {
        return Err(format!("{place}: exit {code}: {stderr}"));
    }
    if code == 1 {
        let lines: Vec<&str> = stderr.lines().collect();
        let [line] = lines.as_slice() else {
            return Err(format!(
                "{place}: exit 1 with {} lines on stderr:\n{stderr}",
                lines.len()
            ));
        };
        if !line.starts_with("cbl: ") {
            return Err(format!("{place}: {line}"));
        }
        if !line.contains(&file.name) {
            return Err(format!("{place}: the line does not name the file: {line}"));
        }
    }
    if let Some(name) = case.output {
        let path = dir.path().join(name);
        let part = dir.path().join(format!("{name}.part"));
        if code == 1 && (path.exists() || part.exists()) {
            return Err(format!(
                "{place}: failed, yet left {} behind",
                if path.exists() {
                    name.to_string()
                } else {
                    format!("{name}.part")
                }
            ));
        }
        if code != 1 && !path.exists() {
            return Err(format!("{place}: exit {code} without writing {name}"));
        }
    }
    Ok(Ran { code, stdout })
}

#[test]
fn the_hostile_set_regenerates_byte_for_byte() {
    let set = the_set();
    let dir = root().join(SET);
    let readme = hostile::readme(&set);
    if bless() {
        std::fs::create_dir_all(&dir).unwrap();
        for f in &set {
            std::fs::write(dir.join(&f.name), &f.bytes).unwrap();
        }
        std::fs::write(dir.join("README.md"), &readme).unwrap();
    }
    assert!(set.len() >= 30, "{} files", set.len());
    for f in &set {
        let committed =
            std::fs::read(dir.join(&f.name)).unwrap_or_else(|e| panic!("{}: {e}", f.name));
        assert!(committed == f.bytes, "{} does not regenerate", f.name);
    }
    assert_eq!(
        std::fs::read_to_string(dir.join("README.md")).unwrap(),
        readme
    );
}

#[test]
fn every_command_meets_every_hostile_file_with_its_documented_result() {
    let set = the_set();
    let cases = cases();
    let expected_dir = root().join(SET).join("expected");
    let jobs: Vec<(usize, usize)> = (0..set.len())
        .flat_map(|f| (0..cases.len()).map(move |c| (f, c)))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(BTreeMap::new());
    std::thread::scope(|scope| {
        for _ in 0..4 {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(f, c)) = jobs.get(i) else { return };
                    let result = run_case(&cases[c], &set[f]);
                    results.lock().unwrap().insert((f, c), result);
                }
            });
        }
    });
    let results = results.into_inner().unwrap();
    let mut failures = Vec::new();
    let mut table = String::from("file");
    for case in &cases {
        table.push('\t');
        table.push_str(case.name);
    }
    table.push('\n');
    for (f, file) in set.iter().enumerate() {
        table.push_str(&file.name);
        for (c, case) in cases.iter().enumerate() {
            match &results[&(f, c)] {
                Ok(ran) => {
                    table.push_str(&format!("\t{}", ran.code));
                    let golden = match case.name {
                        "info-json" => Some("info.json"),
                        "recover" => Some("recover.json"),
                        _ => None,
                    };
                    if let Some(suffix) = golden {
                        let path = expected_dir.join(format!("{}.{suffix}", file.name));
                        if bless() {
                            std::fs::create_dir_all(&expected_dir).unwrap();
                            std::fs::write(&path, &ran.stdout).unwrap();
                        }
                        let want = std::fs::read_to_string(&path).unwrap_or_default();
                        if want != ran.stdout {
                            failures.push(format!(
                                "{} on {}: stdout differs from {}:\n{}",
                                case.name,
                                file.name,
                                path.display(),
                                ran.stdout
                            ));
                        }
                    }
                }
                Err(why) => {
                    table.push_str("\t!");
                    failures.push(why.clone());
                }
            }
        }
        table.push('\n');
    }
    let exits = expected_dir.join("exits.tsv");
    if bless() {
        std::fs::create_dir_all(&expected_dir).unwrap();
        std::fs::write(&exits, &table).unwrap();
    }
    let want = std::fs::read_to_string(&exits).unwrap_or_default();
    if want != table {
        failures.push(format!(
            "exit codes differ from {}:\n{table}",
            exits.display()
        ));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}
