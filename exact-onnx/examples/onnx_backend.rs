//! `onnx_backend CASES_DIR [--path NAME] [--only node|light] [--case NAME]… [--json OUT] [--markdown OUT]`
//!
//! Runs ONNX's own backend test cases (written by `tests/onnx-backend/generate.py`) through the
//! exact engine and reports each case and each operator: passed (every output within the case's
//! `rtol`/`atol`, numpy's `assert_allclose` rule), failed (with the worst error), not supported
//! (the engine's refusal), another element type (the engine computes in float32), or not run
//! (inputs that are not tensors). Each case's outputs are digested (sha256 of their bits) so two
//! CPUs can be compared. Exit 1 when any case failed.
//!
//! How inputs are fed: the first float32 input at run time; every other input frozen into the
//! model as an initializer (`exact_onnx::testing::freeze_inputs`), as an exported network holds
//! its weights and its shapes.
use std::collections::BTreeMap;
use std::ops::Not;
use std::path::{Path, PathBuf};

use exact_onnx::testing::{TestTensor, decode_tensor, freeze_inputs};
use exact_onnx::{Error, KernelPath, Model};
use serde::Serialize;
use sha2::{Digest, Sha256};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
enum Status {
    Passed,
    Failed,
    NotSupported,
    OtherType,
    NotRun,
}

impl Status {
    fn label(self) -> &'static str {
        match self {
            Status::Passed => "passed",
            Status::Failed => "failed",
            Status::NotSupported => "not supported",
            Status::OtherType => "other type",
            Status::NotRun => "not run",
        }
    }
}

#[derive(Debug, Serialize)]
struct CaseReport {
    name: String,
    kind: String,
    operators: Vec<String>,
    status: Status,
    /// Why it failed or was not run.
    #[serde(skip_serializing_if = "String::is_empty")]
    reason: String,
    /// sha256 of every output's bits, data set after data set (passed and failed cases).
    #[serde(skip_serializing_if = "String::is_empty")]
    digest: String,
    /// Largest |got − want| / (atol + rtol·|want|) over the outputs (≤ 1 passes).
    #[serde(skip_serializing_if = "Option::is_none")]
    worst: Option<f64>,
    /// Seconds it took (compile and run).
    seconds: f64,
}

#[derive(Debug, Deserialize)]
struct CaseMeta {
    rtol: f64,
    atol: f64,
    kind: String,
    #[serde(default)]
    not_run: Option<String>,
}

use serde::Deserialize;

fn read(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// The operators of a model (default domain or not), sorted, each once.
fn operators(model: &[u8]) -> Vec<String> {
    exact_onnx::testing::operator_types(model).unwrap_or_default()
}

fn data_sets(dir: &Path) -> Vec<PathBuf> {
    let mut sets: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("test_data_set_"))
                })
                .collect()
        })
        .unwrap_or_default();
    sets.sort();
    sets
}

fn numbered(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    (0..)
        .map(|i| dir.join(format!("{prefix}_{i}.pb")))
        .take_while(|p| p.exists())
        .collect()
}

/// numpy's `assert_allclose(got, want, rtol, atol)` (NaN equal to NaN, infinities exact): the
/// largest |got − want| / (atol + rtol·|want|), or None when some value breaks the rule outright.
fn closeness(got: &[f32], want: &[f32], rtol: f64, atol: f64) -> Option<f64> {
    let mut worst = 0.0f64;
    for (g, w) in got.iter().zip(want) {
        let (g, w) = (f64::from(*g), f64::from(*w));
        if w.is_nan() || g.is_nan() {
            if w.is_nan() && g.is_nan() {
                continue;
            }
            return None;
        }
        if w.is_infinite() || g.is_infinite() {
            if g == w {
                continue;
            }
            return None;
        }
        let bound = atol + rtol * w.abs();
        let err = (g - w).abs();
        let r = if bound > 0.0 {
            err / bound
        } else if err == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        worst = worst.max(r);
    }
    Some(worst)
}

fn run_case(dir: &Path, path: KernelPath) -> CaseReport {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut report = CaseReport {
        name,
        kind: String::new(),
        operators: Vec::new(),
        status: Status::NotRun,
        reason: String::new(),
        digest: String::new(),
        worst: None,
        seconds: 0.0,
    };
    let started = std::time::Instant::now();
    let outcome = (|| -> Result<(), (Status, String)> {
        let meta: CaseMeta = read(&dir.join("case.json"))
            .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()))
            .map_err(|e| (Status::NotRun, e))?;
        report.kind = meta.kind.clone();
        let model_bytes = read(&dir.join("model.onnx")).map_err(|e| (Status::NotRun, e))?;
        report.operators = operators(&model_bytes);
        if let Some(why) = meta.not_run {
            return Err((Status::NotRun, why));
        }
        let sets = data_sets(dir);
        if sets.is_empty() {
            return Err((Status::NotRun, "no data sets".into()));
        }
        let mut digest = Sha256::new();
        let mut worst = 0.0f64;
        for set in sets {
            let input_files = numbered(&set, "input");
            let output_files = numbered(&set, "output");
            let load = |p: &PathBuf| -> Result<(Vec<u8>, TestTensor), (Status, String)> {
                let bytes = read(p).map_err(|e| (Status::NotRun, e))?;
                let t = decode_tensor(&bytes)
                    .map_err(|e| (Status::NotRun, format!("{}: {e}", p.display())))?;
                Ok((bytes, t))
            };
            let inputs = input_files
                .iter()
                .map(load)
                .collect::<Result<Vec<_>, _>>()?;
            let outputs = output_files
                .iter()
                .map(load)
                .collect::<Result<Vec<_>, _>>()?;
            let foreign = inputs
                .iter()
                .chain(&outputs)
                .map(|(_, t)| t.element_type)
                .find(|e| !matches!(*e, "float32" | "int64" | "int32"));
            if let Some(e) = foreign.or_else(|| {
                outputs
                    .iter()
                    .map(|(_, t)| t.element_type)
                    .find(|e| *e != "float32")
            }) {
                return Err((Status::OtherType, format!("a tensor of {e}")));
            }
            let runtime = inputs.iter().position(|(_, t)| t.floats.is_some());
            let frozen: Vec<(usize, &[u8])> = inputs
                .iter()
                .enumerate()
                .filter(|(i, _)| Some(*i) != runtime)
                .map(|(i, (b, _))| (i, b.as_slice()))
                .collect();
            let model_bytes = freeze_inputs(&model_bytes, &frozen)
                .map_err(|e| (Status::NotRun, e.to_string()))?;
            let refused = |e: Error| match e {
                Error::Unsupported(m) => (Status::NotSupported, m),
                other => (Status::Failed, other.to_string()),
            };
            let model = Model::decode(&model_bytes).map_err(refused)?;
            let (shape, values): (Vec<usize>, Vec<f32>) = match runtime {
                Some(i) => {
                    let t = &inputs[i].1;
                    (t.dims.clone(), t.floats.clone().unwrap_or_default())
                }
                None => (Vec::new(), Vec::new()),
            };
            let (network, got) = if runtime.is_some() {
                let mut network = model.compile(&shape, path).map_err(refused)?;
                let got = network.run(&values).map_err(refused)?;
                (network, got)
            } else {
                let mut network = model.compile_inputs(&[], path).map_err(refused)?;
                let got = network.run_inputs(&[]).map_err(refused)?;
                (network, got)
            };
            if got.len() != outputs.len() {
                return Err((
                    Status::Failed,
                    format!("{} outputs, {} expected", got.len(), outputs.len()),
                ));
            }
            for (k, (values, (_, want))) in got.iter().zip(&outputs).enumerate() {
                let shape = network.outputs().get(k).map(|(_, s)| s.to_vec());
                if shape.as_deref() != Some(want.dims.as_slice())
                    && !(want.dims.is_empty() && values.len() == 1)
                {
                    return Err((
                        Status::Failed,
                        format!("output {k} of shape {shape:?}, {:?} expected", want.dims),
                    ));
                }
                for v in values {
                    digest.update(v.to_bits().to_le_bytes());
                }
                let want_values = want.floats.as_deref().unwrap_or(&[]);
                match closeness(values, want_values, meta.rtol, meta.atol) {
                    None => {
                        report.digest = hex(digest.clone().finalize().as_slice());
                        return Err((
                            Status::Failed,
                            format!(
                                "output {k}: a NaN or an infinity where the reference has none"
                            ),
                        ));
                    }
                    Some(w) => worst = worst.max(w),
                }
            }
        }
        report.digest = hex(digest.finalize().as_slice());
        report.worst = Some(worst);
        if worst > 1.0 {
            return Err((
                Status::Failed,
                format!(
                    "outside rtol {} / atol {} by {worst:.3}×",
                    meta.rtol, meta.atol
                ),
            ));
        }
        Ok(())
    })();
    report.seconds = started.elapsed().as_secs_f64();
    match outcome {
        Ok(()) => report.status = Status::Passed,
        Err((status, reason)) => {
            report.status = status;
            report.reason = match unreachable(&report.name) {
                Some(known) if status == Status::Failed => format!("{known} ({reason})"),
                _ => reason,
            };
        }
    }
    report
}

/// Cases whose reference no float32 evaluation of the graph reaches: they fail here, named, and
/// do not fail the run.
fn unreachable(name: &str) -> Option<&'static str> {
    (name.starts_with("test_logsoftmax_small_log_probability_float32_")
        && (name.ends_with("_expanded") || name.ends_with("_expanded_ver18")))
    .then_some(
        "known: the expanded graph rounds the sum of exponentials to float32 before Log \
         (1 + 3.0e-8 becomes 1), so no float32 evaluation of it reaches the reference, which \
         the fused LogSoftmax made; the fused operator's cases pass",
    )
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Cuts a refusal to its first clause (the report's reasons are read by people).
fn short(reason: &str) -> String {
    let first = reason.split("; ONNX Runtime").next().unwrap_or(reason);
    let first = first.split(" (it runs ").next().unwrap_or(first);
    first.chars().take(140).collect()
}

fn markdown(cases: &[CaseReport], onnx_version: &str) -> String {
    let supported: std::collections::HashSet<&str> =
        exact_onnx::SUPPORTED_OPERATORS.iter().copied().collect();
    let mut by_op: BTreeMap<&str, BTreeMap<Status, usize>> = BTreeMap::new();
    let mut reasons: BTreeMap<&str, BTreeMap<String, usize>> = BTreeMap::new();
    for c in cases.iter().filter(|c| c.kind != "light") {
        for op in &c.operators {
            *by_op.entry(op).or_default().entry(c.status).or_default() += 1;
            if c.status != Status::Passed {
                let why = if c.status == Status::NotSupported {
                    short(&c.reason)
                        .split(": ")
                        .last()
                        .unwrap_or_default()
                        .to_string()
                } else {
                    short(&c.reason)
                };
                *reasons.entry(op).or_default().entry(why).or_default() += 1;
            }
        }
    }
    let mut out = String::new();
    let total = |s: Status| cases.iter().filter(|c| c.status == s).count();
    out.push_str(&format!(
        "# The exact engine against ONNX's backend test suite\n\n\
         Generated by `scripts/onnx-conformance.sh` (onnx {onnx_version}, arithmetic version {}; \
         every kernel path and every CPU gives the same bits). Do not edit by hand.\n\n\
         {} cases: {} passed, {} failed, {} not supported, {} of another element type, {} not \
         run.\n\n",
        exact_onnx::ARITHMETIC_VERSION,
        cases.len(),
        total(Status::Passed),
        total(Status::Failed),
        total(Status::NotSupported),
        total(Status::OtherType),
        total(Status::NotRun),
    ));
    out.push_str("## The light model-zoo networks\n\n| network | result | worst error / tolerance |\n|---|---|---|\n");
    for c in cases.iter().filter(|c| c.kind == "light") {
        let result = if c.status == Status::Passed {
            "passed".to_string()
        } else {
            format!("{}: {}", c.status.label(), short(&c.reason))
        };
        out.push_str(&format!(
            "| {} | {} | {} |\n",
            c.name.trim_start_matches("test_"),
            result.replace('|', "\\|"),
            c.worst.map_or("–".into(), |w| format!("{w:.2e}"))
        ));
    }
    out.push_str(
        "\n## Per operator\n\nA case counts once for each operator it holds. \
         *Supported*: the operator is in `exact_onnx::SUPPORTED_OPERATORS`.\n\n\
         | operator | supported | passed | failed | not supported | other type | not run | why not |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for (op, counts) in &by_op {
        let n = |s: Status| counts.get(&s).copied().unwrap_or(0);
        let why: Vec<String> = reasons
            .get(op)
            .map(|r| {
                let mut r: Vec<(&String, &usize)> = r.iter().collect();
                r.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
                r.iter()
                    .take(3)
                    .map(|(why, n)| format!("{why} ({n})"))
                    .collect()
            })
            .unwrap_or_default();
        out.push_str(&format!(
            "| {op} | {} | {} | {} | {} | {} | {} | {} |\n",
            if supported.contains(op) { "yes" } else { "no" },
            n(Status::Passed),
            n(Status::Failed),
            n(Status::NotSupported),
            n(Status::OtherType),
            n(Status::NotRun),
            why.join("; ").replace('|', "\\|")
        ));
    }
    out
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut dir = None;
    let mut path = KernelPath::detect();
    let mut only: Option<String> = None;
    let mut names: Vec<String> = Vec::new();
    let mut json_out = None;
    let mut md_out = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--path" => {
                let name = it.next().map(String::as_str).unwrap_or_default();
                path = KernelPath::from_name(name)
                    .filter(|p| p.available())
                    .unwrap_or_else(|| {
                        eprintln!("onnx_backend: kernel path {name:?} is not available here");
                        std::process::exit(2)
                    });
            }
            "--only" => only = it.next().cloned(),
            "--case" => names.extend(it.next().cloned()),
            "--json" => json_out = it.next().cloned(),
            "--markdown" => md_out = it.next().cloned(),
            "-h" | "--help" => {
                println!(
                    "onnx_backend CASES_DIR [--path NAME] [--only node|light] [--json OUT] [--markdown OUT]"
                );
                return;
            }
            other => dir = Some(PathBuf::from(other)),
        }
    }
    let Some(dir) = dir else {
        eprintln!("onnx_backend: CASES_DIR (from tests/onnx-backend/generate.py) expected");
        std::process::exit(2)
    };
    let mut case_dirs = Vec::new();
    for kind in ["node", "light"] {
        if only.as_deref().is_some_and(|o| o != kind) {
            continue;
        }
        let Ok(entries) = std::fs::read_dir(dir.join(kind)) else {
            eprintln!(
                "onnx_backend: {}: no {kind} cases",
                dir.join(kind).display()
            );
            std::process::exit(2)
        };
        let mut found: Vec<PathBuf> = entries.filter_map(|e| e.ok()).map(|e| e.path()).collect();
        found.sort();
        case_dirs.extend(found.into_iter().filter(|d| {
            names.is_empty()
                || d.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| names.iter().any(|m| m == n))
        }));
    }
    std::panic::set_hook(Box::new(|_| {}));
    let cases: Vec<CaseReport> = case_dirs
        .iter()
        .map(|d| {
            std::panic::catch_unwind(|| run_case(d, path)).unwrap_or_else(|panic| {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                CaseReport {
                    name: d
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                    kind: String::new(),
                    operators: Vec::new(),
                    status: Status::Failed,
                    reason: format!("the engine panicked: {what}"),
                    digest: String::new(),
                    worst: None,
                    seconds: 0.0,
                }
            })
        })
        .collect();
    let onnx_version = std::fs::read_to_string(dir.join("onnx-version"))
        .unwrap_or_default()
        .trim()
        .to_string();
    if let Some(out) = json_out {
        let text = serde_json::to_string_pretty(&cases).unwrap_or_default();
        write(&out, &(text + "\n"));
    }
    if let Some(out) = md_out {
        write(&out, &markdown(&cases, &onnx_version));
    }
    let failed: Vec<&CaseReport> = cases
        .iter()
        .filter(|c| c.status == Status::Failed && c.reason.starts_with("known: ").not())
        .collect();
    for c in &failed {
        eprintln!("FAILED {}: {}", c.name, c.reason);
    }
    let count = |s: Status| cases.iter().filter(|c| c.status == s).count();
    eprintln!(
        "onnx_backend: {} cases on {}: {} passed, {} failed, {} not supported, {} other type, {} not run",
        cases.len(),
        path.name(),
        count(Status::Passed),
        count(Status::Failed),
        count(Status::NotSupported),
        count(Status::OtherType),
        count(Status::NotRun)
    );
    if !failed.is_empty() {
        std::process::exit(1);
    }
}

/// Written to a temporary file beside `out`, then renamed.
fn write(out: &str, text: &str) {
    let tmp = format!("{out}.tmp");
    if let Err(e) = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, out)) {
        eprintln!("onnx_backend: {out}: {e}");
        std::process::exit(2);
    }
}
