//! Pilot latency, and its overhead over a bare `ort` session loop on the same inputs:
//! `cargo run --release -p pilot --example pilot_bench -- [ANGLE.onnx DISTANCE.onnx] [FRAMES] [ROUNDS]`
//! (default: the bench CNN fixture for both models, 300 frames, 7 rounds).
//!
//! Per frame, single thread: JPEG decoding, preprocessing, one model run. Then, in alternating
//! rounds so both see the same machine state:
//! * bare:  `Session::run` on tensors prepared in advance (borrowed, as the pilot does), angle
//!   then distance model;
//! * pilot: `Model::run` on the same tensors (the pilot's inference path);
//! * step:  `Pilot::step` on decoded frames (preprocess + both models + controller) against
//!   preprocessing + bare runs.
//!
//! Prints medians over the rounds and the ratios.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::TensorRef;
use pilot::{
    ControllerConfig, Engine, FrameData, Model, Pilot, Preprocessing, Role, Runtime, decode_image,
};
use sim::{Camera, CorridorFamily, Pose, Renderer};

fn bare_session(runtime: &Runtime, path: &Path) -> Session {
    Session::builder(runtime.environment())
        .and_then(|b| Ok(b.with_intra_threads(1)?))
        .and_then(|b| Ok(b.with_inter_threads(1)?))
        .and_then(|b| Ok(b.with_parallel_execution(false)?))
        .and_then(|b| Ok(b.with_deterministic_compute(true)?))
        .and_then(|b| Ok(b.with_optimization_level(GraphOptimizationLevel::Level3)?))
        .and_then(|mut b| b.commit_from_file(path))
        .expect("the bench model loads")
}

fn bare_run(session: &mut Session, tensor: &[f32]) -> f32 {
    let input = TensorRef::from_array_view(([1i64, 3, 180, 320], tensor)).expect("tensor");
    let outputs = session.run(ort::inputs![input]).expect("run");
    outputs[0]
        .try_extract_tensor::<f32>()
        .expect("f32 output")
        .1[0]
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bench_cnn.onnx");
    let numbers: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let paths: Vec<&String> = args
        .iter()
        .filter(|a| a.parse::<usize>().is_err())
        .collect();
    let (angle_path, distance_path) = match paths.as_slice() {
        [a, d, ..] => (PathBuf::from(a), PathBuf::from(d)),
        _ => (fixture.clone(), fixture.clone()),
    };
    let frames = numbers.first().copied().unwrap_or(300).max(1);
    let rounds = numbers.get(1).copied().unwrap_or(7).max(1);
    let runtime = Runtime::get().expect("ONNX Runtime (run scripts/setup.sh)");
    println!(
        "models: {} / {}; {frames} frames 320x180; ONNX Runtime {}",
        angle_path.display(),
        distance_path.display(),
        runtime.version()
    );

    let family = CorridorFamily { seed: 2 };
    let renderers: Vec<Renderer> = (0..4).map(|i| Renderer::new(&family.corridor(i))).collect();
    let jpegs: Vec<Vec<u8>> = (0..frames)
        .map(|k| {
            let pose = Pose {
                x_m: 1.0 + (k % 40) as f64 * 0.2,
                y_m: ((k % 9) as f64 - 4.0) * 0.1,
                yaw_rad: ((k % 13) as f64 - 6.0) * 0.03,
            };
            let img = renderers[k % 4].render(&Camera::default(), &pose, k as u64);
            let mut out = std::io::Cursor::new(Vec::new());
            img.write_to(&mut out, image::ImageFormat::Jpeg)
                .expect("jpeg");
            out.into_inner()
        })
        .collect();

    let start = Instant::now();
    let decoded: Vec<image::RgbImage> = jpegs
        .iter()
        .map(|j| decode_image(j, "bench").expect("decodes"))
        .collect();
    let decode_us = start.elapsed().as_secs_f64() * 1e6 / frames as f64;
    let p = Preprocessing::default();
    let tensors: Vec<Vec<f32>> = decoded.iter().map(|f| p.tensor(f)).collect();
    let mut scratch = Vec::with_capacity(p.tensor_len());
    let start = Instant::now();
    for f in &decoded {
        scratch.clear();
        p.append_tensor(f, &mut scratch);
    }
    let preprocess_us = start.elapsed().as_secs_f64() * 1e6 / frames as f64;

    let mut bare_angle = bare_session(runtime, &angle_path);
    let mut bare_distance = bare_session(runtime, &distance_path);
    let mut model_angle =
        Model::load(Engine::OnnxRuntime(runtime), &angle_path, Role::Angle).expect("angle model");
    let mut model_distance =
        Model::load(Engine::OnnxRuntime(runtime), &distance_path, Role::Distance)
            .expect("distance model");
    let always = ControllerConfig {
        always_run_distance: true,
        ..ControllerConfig::default()
    };
    let mut pilot = Pilot::load(
        Engine::OnnxRuntime(runtime),
        &angle_path,
        Some(&distance_path),
        always,
    )
    .expect("pilot");
    // Warm up every path once.
    for t in tensors.iter().take(10) {
        bare_run(&mut bare_angle, t);
        model_angle.run(t, 1).expect("run");
    }

    let (mut bare, mut model, mut step, mut bare_step) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut checksum = 0f64;
    for _ in 0..rounds {
        let t0 = Instant::now();
        for t in &tensors {
            checksum += f64::from(bare_run(&mut bare_angle, t) + bare_run(&mut bare_distance, t));
        }
        bare.push(t0.elapsed().as_secs_f64() * 1e6 / frames as f64);

        let t0 = Instant::now();
        for t in &tensors {
            let a = model_angle.run(t, 1).expect("run")[0]
                .angle_rad
                .unwrap_or(0.0);
            let d = model_distance.run(t, 1).expect("run")[0]
                .distance
                .unwrap_or(0.0);
            checksum += f64::from(a + d);
        }
        model.push(t0.elapsed().as_secs_f64() * 1e6 / frames as f64);

        let t0 = Instant::now();
        let mut scratch = Vec::with_capacity(p.tensor_len());
        for f in &decoded {
            scratch.clear();
            p.append_tensor(f, &mut scratch);
            checksum += f64::from(
                bare_run(&mut bare_angle, &scratch) + bare_run(&mut bare_distance, &scratch),
            );
        }
        bare_step.push(t0.elapsed().as_secs_f64() * 1e6 / frames as f64);

        pilot.reset();
        let t0 = Instant::now();
        for (k, f) in decoded.iter().enumerate() {
            let s = pilot
                .step(FrameData::Rgb(f), k as u64 * 33_333_333)
                .expect("step");
            checksum += s.angle_rad + s.distance.unwrap_or(0.0);
        }
        step.push(t0.elapsed().as_secs_f64() * 1e6 / frames as f64);
    }
    let (bare, model, step, bare_step) =
        (median(bare), median(model), median(step), median(bare_step));
    println!("decode JPEG          {decode_us:8.1} µs/frame");
    println!("preprocess           {preprocess_us:8.1} µs/frame");
    println!(
        "inference, 2 models  bare ort {bare:8.1} µs   pilot Model::run {model:8.1} µs   ratio {:.3}",
        model / bare
    );
    println!(
        "whole step           bare     {bare_step:8.1} µs   Pilot::step      {step:8.1} µs   ratio {:.3}",
        step / bare_step
    );
    println!(
        "overhead: inference {:+.1} %, step {:+.1} %  (median of {rounds} rounds)  [checksum {checksum:.3}]",
        (model / bare - 1.0) * 100.0,
        (step / bare_step - 1.0) * 100.0
    );
}
