//! The ways to run the sample networks, side by side in one run: speed, and the bits they give.
//! `cargo run --release -p pilot --example engine_bench -- [MODEL.onnx…] [FRAMES] [ROUNDS]`
//! (default: samples/models/angle_v2.onnx and distance_v2.onnx, 40 frames, 5 rounds).
//!
//! For each model, on the same rendered corridor frames (preprocessed in advance), one thread:
//! * ONNX Runtime as the pilot runs it (all graph optimisations: NCHWc layouts, fused kernels);
//! * ONNX Runtime with graph optimisations off (plain im2col + MLAS SGEMM: does holding it to
//!   fewer kernels make it CPU-independent? it still picks its SGEMM kernel by CPU feature);
//! * the exact engine on every kernel path this CPU has (AVX2, SSE2, portable).
//!
//! Each row prints the median time per frame (the ways timed frame by frame in turn), its ratio
//! to ONNX Runtime, and a digest (sha256,
//! first 16 hex digits) of every output's bits over all frames. Run the same binary under
//! `qemu-x86_64 -cpu Nehalem` / `-cpu Haswell` to see which digests follow the CPU: the exact
//! engine's do not (BENCHMARKS.md, "Reproducible on every CPU").

use std::path::{Path, PathBuf};
use std::time::Instant;

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::TensorRef;
use pilot::{Preprocessing, Runtime};
use sha2::Digest;
use sim::{Camera, CorridorFamily, Pose, Renderer};

fn session(runtime: &Runtime, path: &Path, level: GraphOptimizationLevel) -> Session {
    Session::builder(runtime.environment())
        .and_then(|b| Ok(b.with_intra_threads(1)?))
        .and_then(|b| Ok(b.with_inter_threads(1)?))
        .and_then(|b| Ok(b.with_parallel_execution(false)?))
        .and_then(|b| Ok(b.with_deterministic_compute(true)?))
        .and_then(|b| Ok(b.with_optimization_level(level)?))
        .and_then(|mut b| b.commit_from_file(path))
        .expect("the model loads")
}

fn ort_run(session: &mut Session, tensor: &[f32]) -> f32 {
    let input = TensorRef::from_array_view(([1i64, 3, 180, 320], tensor)).expect("tensor");
    let outputs = session.run(ort::inputs![input]).expect("run");
    outputs[0].try_extract_tensor::<f32>().expect("f32").1[0]
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn digest(outputs: &[f32]) -> String {
    let mut h = sha2::Sha256::new();
    for o in outputs {
        h.update(o.to_bits().to_le_bytes());
    }
    h.finalize()
        .iter()
        .take(8)
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let numbers: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let samples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../samples/models");
    let mut models: Vec<PathBuf> = args
        .iter()
        .filter(|a| a.parse::<usize>().is_err())
        .map(PathBuf::from)
        .collect();
    if models.is_empty() {
        models = vec![
            samples.join("angle_v2.onnx"),
            samples.join("distance_v2.onnx"),
        ];
    }
    let frames = numbers.first().copied().unwrap_or(40).max(1);
    let rounds = numbers.get(1).copied().unwrap_or(5).max(1);
    let runtime = Runtime::get().expect("ONNX Runtime (run scripts/setup.sh)");
    let family = CorridorFamily { seed: 0 };
    let renderers: Vec<Renderer> = (0..4)
        .map(|i| Renderer::new(&family.corridor(15 + i)))
        .collect();
    let pre = Preprocessing::default();
    let tensors: Vec<Vec<f32>> = (0..frames)
        .map(|k| {
            let pose = Pose {
                x_m: 1.0 + (k % 30) as f64 * 0.3,
                y_m: ((k % 9) as f64 - 4.0) * 0.1,
                yaw_rad: ((k % 13) as f64 - 6.0) * 0.03,
            };
            pre.tensor(&renderers[k % 4].render(&Camera::default(), &pose, k as u64))
        })
        .collect();
    println!(
        "{frames} frames 320x180, {rounds} rounds, one thread; ONNX Runtime {} ({}); exact engine arithmetic {}; CPU {}",
        runtime.version(),
        pilot::mlas_kernels(),
        exact_onnx::ARITHMETIC_VERSION,
        pilot::cpu_description()
    );
    println!("| model | engine | per frame | vs ONNX Runtime | output bits (digest) |");
    println!("|---|---|---|---|---|");
    for path in &models {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let mut ort_full = session(runtime, path, GraphOptimizationLevel::Level3);
        let mut ort_plain = session(runtime, path, GraphOptimizationLevel::Disable);
        let model = exact_onnx::Model::decode(&std::fs::read(path).unwrap()).unwrap();
        let mut exact: Vec<(exact_onnx::KernelPath, exact_onnx::Network)> =
            exact_onnx::KernelPath::all_available()
                .into_iter()
                .map(|p| (p, model.compile(&[1, 3, 180, 320], p).unwrap()))
                .collect();
        let mut times: Vec<Vec<f64>> = vec![Vec::new(); 2 + exact.len()];
        let mut outputs: Vec<Vec<f32>> = vec![Vec::new(); 2 + exact.len()];
        // Frame by frame, every way in turn: a busy host slows all of them alike (timing one
        // way's 40 frames, then the next's, let bursts of load fall on one way).
        for round in 0..rounds {
            for x in &tensors {
                let mut timed = |i: usize, run: &mut dyn FnMut(&[f32]) -> f32| {
                    let t = Instant::now();
                    let out = run(x);
                    times[i].push(t.elapsed().as_secs_f64());
                    if round == 0 {
                        outputs[i].push(out);
                    }
                };
                timed(0, &mut |x| ort_run(&mut ort_full, x));
                timed(1, &mut |x| ort_run(&mut ort_plain, x));
                for (i, (_, net)) in exact.iter_mut().enumerate() {
                    timed(2 + i, &mut |x| net.run(x).unwrap()[0][0]);
                }
            }
        }
        let base = median(times[0].clone());
        let mut labels = vec![
            "ONNX Runtime, all optimisations (the pilot's)".to_string(),
            "ONNX Runtime, optimisations off".to_string(),
        ];
        labels.extend(
            exact
                .iter()
                .map(|(p, _)| format!("exact engine, {} kernels", p.name())),
        );
        let worst_vs_ort = outputs
            .iter()
            .skip(2)
            .flat_map(|o| o.iter().zip(&outputs[0]).map(|(a, b)| (a - b).abs()))
            .fold(0f32, f32::max);
        for (i, label) in labels.iter().enumerate() {
            let t = median(times[i].clone());
            println!(
                "| {name} | {label} | {:.2} ms | {:.2}× | {} |",
                t * 1e3,
                t / base,
                digest(&outputs[i])
            );
        }
        println!(
            "| {name} | largest |exact − ONNX Runtime| over the frames | {worst_vs_ort:.2e} | | |"
        );
    }
}
