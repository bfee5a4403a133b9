//! `cbl batch` and `cbl ab`: a run planned, sharded by the engines' environment variables in
//! any order, killed and resumed, merged, and answered; the sharded result equal to a
//! one-process run row for row and replay for replay.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::{cbl, stderr, stdout};

/// Four short simulated flights and one without images (bad input for a model replay).
fn flights(dir: &Path) -> PathBuf {
    let flights = dir.join("flights");
    std::fs::create_dir_all(&flights).unwrap();
    for corridor in ["1", "2", "3", "4"] {
        let out = flights.join(format!("c{corridor}.mcap"));
        let fly = cbl([
            "fly",
            "--corridor",
            corridor,
            "--duration",
            "4",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(fly.status.success(), "{}", stderr(&fly));
    }
    let out = flights.join("no-images.mcap");
    let fly = cbl([
        "fly",
        "--corridor",
        "5",
        "--duration",
        "3",
        "--no-images",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(fly.status.success(), "{}", stderr(&fly));
    flights
}

fn variants(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = dir.join("variants.toml");
    let m = |name: &str| root.join("samples/models").join(name).display().to_string();
    std::fs::write(
        &path,
        format!(
            "[[variant]]\nname = \"v1\"\nangle_model = {:?}\ndistance_model = {:?}\n\n\
             [[variant]]\nname = \"v2\"\nangle_model = {:?}\ndistance_model = {:?}\n\n\
             [[variant]]\nname = \"dt3\"\nmode = \"controller\"\nset = [\"delta_theta_deg=3\"]\n",
            m("angle_v1.onnx"),
            m("distance_v1.onnx"),
            m("angle_v2.onnx"),
            m("distance_v2.onnx")
        ),
    )
    .unwrap();
    path
}

fn plan(flights: &Path, variants: &Path, shards: &str, run: &Path) {
    let out = cbl([
        "batch",
        "plan",
        flights.to_str().unwrap(),
        "--variants",
        variants.to_str().unwrap(),
        "--shards",
        shards,
        "-o",
        run.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
}

fn run_with(run: &Path, env: (&str, &str)) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cbl"))
        .args(["batch", "run", run.to_str().unwrap()])
        .env_remove("JOB_COMPLETION_INDEX")
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env(env.0, env.1)
        .output()
        .unwrap()
}

/// The merged table as CSV lines keyed by (variant, flight).
fn merged(run: &Path) -> BTreeMap<(String, String), BTreeMap<String, String>> {
    let out = cbl(["batch", "merge", run.to_str().unwrap(), "--csv"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(run.join("merged.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut rows = BTreeMap::new();
    for line in lines {
        let cells = csv_cells(line);
        let row: BTreeMap<String, String> = header
            .iter()
            .zip(&cells)
            .map(|(h, c)| (h.to_string(), c.to_string()))
            .collect();
        let key = (row["variant"].clone(), row["flight"].clone());
        rows.insert(key, row);
    }
    rows
}

/// The cells of a CSV line, quotes (`"a, b"`, `""`) understood.
fn csv_cells(line: &str) -> Vec<String> {
    let (mut cells, mut cell, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                cell.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ',' if !quoted => cells.push(std::mem::take(&mut cell)),
            c => cell.push(c),
        }
    }
    cells.push(cell);
    cells
}

fn replays(run: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for variant in std::fs::read_dir(run.join("out")).unwrap() {
        let variant = variant.unwrap().path();
        for file in std::fs::read_dir(&variant).unwrap() {
            let file = file.unwrap().path();
            let key = format!(
                "{}/{}",
                variant.file_name().unwrap().to_string_lossy(),
                file.file_name().unwrap().to_string_lossy()
            );
            out.insert(key, std::fs::read(&file).unwrap());
        }
    }
    out
}

#[test]
fn a_sharded_run_in_any_order_killed_and_resumed_equals_a_one_process_run() {
    let dir = tempfile::tempdir().unwrap();
    let flights = flights(dir.path());
    let variants = variants(dir.path());

    // The reference: one process, every shard.
    let whole = dir.path().join("whole");
    plan(&flights, &variants, "1", &whole);
    let all = cbl(["batch", "run", whole.to_str().unwrap(), "--all", "--json"]);
    assert_eq!(
        all.status.code(),
        Some(3),
        "failed rows: exit 3\n{}",
        stderr(&all)
    );
    let summary: serde_json::Value = serde_json::from_slice(&all.stdout).unwrap();
    // 5 flights × 3 variants; the no-image flight fails both model variants.
    assert_eq!(summary["items"], 15);
    assert_eq!(summary["done"], 13);
    assert_eq!(summary["failed"].as_array().unwrap().len(), 2);

    // Sharded: 4 shards, as a Kubernetes Indexed Job would in shuffled order, one as a Slurm
    // array task; shard 1 killed mid-way first, then resubmitted as status says.
    let run = dir.path().join("run");
    plan(&flights, &variants, "4", &run);
    let plan_again = cbl([
        "batch",
        "plan",
        flights.to_str().unwrap(),
        "--variants",
        variants.to_str().unwrap(),
        "--shards",
        "3",
        "-o",
        run.to_str().unwrap(),
    ]);
    assert_eq!(plan_again.status.code(), Some(1), "a plan is frozen");
    assert!(stderr(&plan_again).contains("already planned differently"));
    let mut killed = Command::new(env!("CARGO_BIN_EXE_cbl"))
        .args(["batch", "run", run.to_str().unwrap(), "--shard", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let _ = killed.kill();
    let _ = killed.wait();
    for (var, index) in [
        ("JOB_COMPLETION_INDEX", "3"),
        ("JOB_COMPLETION_INDEX", "0"),
        ("SLURM_ARRAY_TASK_ID", "2"),
    ] {
        let out = run_with(&run, (var, index));
        assert!(
            matches!(out.status.code(), Some(0) | Some(3)),
            "{var}={index}: {}",
            stderr(&out)
        );
    }
    let status = cbl(["batch", "status", run.to_str().unwrap(), "--json"]);
    assert!(status.status.success(), "{}", stderr(&status));
    let s: serde_json::Value = serde_json::from_slice(&status.stdout).unwrap();
    let resubmit: Vec<u64> = s["resubmit"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    // Only the killed shard can be left, if it was killed before it finished.
    assert!(resubmit.is_empty() || resubmit == [1], "{s}");
    let text = stdout(&cbl(["batch", "status", run.to_str().unwrap()]));
    if resubmit == [1] {
        assert!(text.contains("sbatch --array=1"), "{text}");
    }
    for index in resubmit {
        let out = run_with(&run, ("SLURM_ARRAY_TASK_ID", &index.to_string()));
        assert!(
            matches!(out.status.code(), Some(0) | Some(3)),
            "{}",
            stderr(&out)
        );
    }
    let s: serde_json::Value =
        serde_json::from_slice(&cbl(["batch", "status", run.to_str().unwrap(), "--json"]).stdout)
            .unwrap();
    assert_eq!(s["resubmit"], serde_json::json!([]), "{s}");
    // Running a finished shard again does nothing.
    let again = cbl([
        "batch",
        "run",
        run.to_str().unwrap(),
        "--shard",
        "0",
        "--json",
    ]);
    let again: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(again["done"], 0);

    // Row for row, replay for replay.
    assert_eq!(merged(&run), merged(&whole));
    let (a, b) = (replays(&run), replays(&whole));
    assert_eq!(a.len(), 13);
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(bytes == &b[name], "{name} differs from the one-process run");
    }
    // Balanced by size: the flights spread differently, the rows are the same.
    let balanced = dir.path().join("balanced");
    let out = cbl([
        "batch",
        "plan",
        flights.to_str().unwrap(),
        "--variants",
        variants.to_str().unwrap(),
        "--shards",
        "2",
        "--balance",
        "size",
        "-o",
        balanced.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(balanced.join("manifest.json")).unwrap())
            .unwrap();
    assert!(
        manifest["sharding"]
            .as_str()
            .unwrap()
            .starts_with("size-balanced")
    );
    assert!(
        manifest["flights"]
            .as_array()
            .unwrap()
            .iter()
            .all(|f| f["shard"].is_u64())
    );
    for shard in ["0", "1"] {
        let out = cbl(["batch", "run", balanced.to_str().unwrap(), "--shard", shard]);
        assert!(
            matches!(out.status.code(), Some(0) | Some(3)),
            "{}",
            stderr(&out)
        );
    }
    assert_eq!(merged(&balanced), merged(&whole));
    // No leftovers of the killed task.
    for entry in walk(&run) {
        assert!(
            !entry.to_string_lossy().ends_with(".part"),
            "{}",
            entry.display()
        );
    }

    // The answer, against a hand computation from the merged table.
    let ab = cbl([
        "ab",
        run.to_str().unwrap(),
        "--a",
        "v1",
        "--b",
        "v2",
        "--json",
    ]);
    assert!(ab.status.success(), "{}", stderr(&ab));
    let r: serde_json::Value = serde_json::from_slice(&ab.stdout).unwrap();
    assert_eq!(r["paired_flights"], 4);
    assert_eq!(r["unpaired_flights"], 1);
    let rows = merged(&run);
    let metric = "time_near_cbl_share";
    let mut deltas = Vec::new();
    for ((variant, flight), row) in &rows {
        if variant == "v1" && row["status"] == "ok" {
            let b = &rows[&("v2".to_string(), flight.clone())];
            let x: f64 = row[metric].parse().unwrap();
            let y: f64 = b[metric].parse().unwrap();
            deltas.push(y - x);
        }
    }
    let m = r["metrics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["metric"] == metric && m["group"] == "all")
        .unwrap();
    let mean = deltas.iter().sum::<f64>() / deltas.len() as f64;
    assert!(
        (m["mean_delta"].as_f64().unwrap() - mean).abs() < 1e-9,
        "{m}"
    );
    let higher = deltas.iter().filter(|d| **d > 0.0).count() as u64;
    let lower = deltas.iter().filter(|d| **d < 0.0).count() as u64;
    assert_eq!(
        (m["b_higher"].as_u64(), m["b_lower"].as_u64()),
        (Some(higher), Some(lower))
    );
    let (lo, hi) = (
        m["ci_low"].as_f64().unwrap(),
        m["ci_high"].as_f64().unwrap(),
    );
    let (min, max) = deltas
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), d| (a.min(*d), b.max(*d)));
    assert!(
        min - 1e-12 <= lo && lo <= mean && mean <= hi && hi <= max + 1e-12,
        "{m}"
    );
    // A gate: exit 4 when it holds, 0 when not.
    let gate = |cond: &str| {
        cbl([
            "ab",
            run.to_str().unwrap(),
            "--a",
            "v1",
            "--b",
            "v2",
            "--fail-if",
            cond,
        ])
        .status
        .code()
    };
    // The same answer from plain directories: the original flights (flown with v1) against
    // the run's v2 replays, paired by source sha256 — a v1 replay reproduces its original.
    let dirs = cbl([
        "ab",
        flights.to_str().unwrap(),
        run.join("out/variant=v2").to_str().unwrap(),
        "--json",
    ]);
    assert!(dirs.status.success(), "{}", stderr(&dirs));
    let d: serde_json::Value = serde_json::from_slice(&dirs.stdout).unwrap();
    assert_eq!(d["paired_flights"], 4, "{d}");
    for metric in [
        "time_near_cbl_share",
        "corrections_per_min",
        "theta_mae_deg",
    ] {
        let pick = |v: &serde_json::Value| {
            v["metrics"]
                .as_array()
                .unwrap()
                .iter()
                .find(|m| m["metric"] == metric && m["group"] == "all")
                .map(|m| (m["mean_delta"].as_f64().unwrap(), m["b_higher"].clone()))
                .unwrap()
        };
        let (x, y) = (pick(&r), pick(&d));
        assert!(
            (x.0 - y.0).abs() < 1e-9 && x.1 == y.1,
            "{metric}: {x:?} vs {y:?}"
        );
    }
    // cbl fleet reads the run's rows as they are: one group per variant.
    let fleet = cbl(["fleet", run.to_str().unwrap(), "--json"]);
    assert!(fleet.status.success(), "{}", stderr(&fleet));
    let f: serde_json::Value = serde_json::from_slice(&fleet.stdout).unwrap();
    assert_eq!(f["flights"], 13, "{f}");
    let groups: Vec<(String, f64)> = f["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| {
            (
                g["models"].as_str().unwrap().to_string(),
                g["flights"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        groups,
        [
            ("dt3".to_string(), 5.0),
            ("v1".to_string(), 4.0),
            ("v2".to_string(), 4.0)
        ],
        "{f}"
    );
    // The run's A/B page: self-contained, the paired table, the failed flights, the variants.
    let html = dir.path().join("run.html");
    let report = cbl([
        "report",
        run.to_str().unwrap(),
        "--a",
        "v1",
        "--b",
        "v2",
        "-o",
        html.to_str().unwrap(),
    ]);
    assert!(report.status.success(), "{}", stderr(&report));
    let page = std::fs::read_to_string(&html).unwrap();
    for part in [
        "Batch A/B report — v2 against v1",
        "Paired differences",
        "time_near_cbl_share",
        "Failed flights",
        "angle_v2.onnx",
    ] {
        assert!(page.contains(part), "{part}");
    }
    assert!(!page.contains("<script") && !page.contains("http://") && !page.contains("https://"));
    assert_eq!(gate("frames_received.delta != 0"), Some(0));
    assert_eq!(gate("frames_received.delta == 0"), Some(4));
    assert_eq!(gate("nonsense.delta > 0"), Some(1));
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(walk(&path));
        } else {
            out.push(path);
        }
    }
    out
}

#[test]
fn a_shard_without_an_index_and_a_run_without_a_plan_are_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cbl"))
        .args(["batch", "run", dir.path().to_str().unwrap()])
        .env_remove("JOB_COMPLETION_INDEX")
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("which shard?"), "{}", stderr(&out));
    let out = cbl(["batch", "status", dir.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("manifest.json") && err.contains("cbl batch plan"),
        "{err}"
    );
    std::fs::write(dir.path().join("manifest.json"), "{\"format\": 1").unwrap();
    let out = cbl(["batch", "run", dir.path().to_str().unwrap(), "--all"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("not a run manifest"),
        "{}",
        stderr(&out)
    );
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[[variant]]\nname = \"../up\"\n").unwrap();
    let out = cbl([
        "batch",
        "plan",
        dir.path().to_str().unwrap(),
        "--variants",
        bad.to_str().unwrap(),
        "-o",
        dir.path().join("r").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("names a directory"),
        "{}",
        stderr(&out)
    );
}
