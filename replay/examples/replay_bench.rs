//! Replay throughput, side by side in one run:
//! `cargo run --release -p replay --example replay_bench -- [SECONDS] [ROUNDS]` (default a
//! 20 s flight, 5 rounds; medians printed).
//!
//! A virtual-time simulated flight is flown once with the v1 sample models (or the models
//! named by `CBL_BENCH_ANGLE`/`CBL_BENCH_DISTANCE`). Then, in alternating rounds:
//! * bare ort: `Session::run` of the angle model on every frame the replay processes and of
//!   the distance model on the frames where it ran, over tensors decoded and preprocessed in
//!   advance (one thread, sequential, as the pilot's sessions);
//! * bare ort + decode + preprocess: the same loop starting from the JPEG bytes in memory;
//! * replay: `replay::replay` of the flight with its own models (reading the file, decoding,
//!   the pilot, writing the output without images), one flight on one thread;
//! * replay with the pipeline: the same with the frames decoded and preprocessed ahead on a
//!   second thread (`ReplayOptions::pipeline`), and whether the output bytes are the same;
//! * replay ×2: the flight twice at once on two threads (`--jobs 2`), without and with the
//!   pipeline: how two cores scale on equal work;
//! * controller-only: Algorithm 1 on the recorded estimates (`replay::decide_all`), repeated
//!   over a million decisions.
//!
//! Also the batching question: both models on 8 frames per call (`Pilot::estimate_batch`)
//! against one frame per call, and whether the bits are the same.
//!
//! The flight above is flown with ONNX Runtime (`--engine onnxruntime`), so its replay runs
//! ONNX Runtime too, against bare ort. The exact engine, the default since issue 29, is then
//! measured the same way: the flight flown with it, its bare inference (`Network::run` over the
//! frames it processed) against its replay with the pipeline (goal ≤ 1.10×), and both engines
//! on the same tensors.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use flightlog::FlightLog;
use flightlog::messages::*;
use flightlog::metadata::{FlightInfo, FlightMetadata};
use flightloop::sim_record::SimSetup;
use flightloop::{FlyOptions, SimSource, TimeMode};
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::TensorRef;
use pilot::{ControllerConfig, Engine, Pilot, Preprocessing, Runtime, decode_image};
use recorder::{DirectRecorder, RecorderOptions};
use replay::{Overrides, ReplayOptions};

fn bare_session(runtime: &Runtime, path: &Path) -> Session {
    Session::builder(runtime.environment())
        .and_then(|b| Ok(b.with_intra_threads(1)?))
        .and_then(|b| Ok(b.with_inter_threads(1)?))
        .and_then(|b| Ok(b.with_parallel_execution(false)?))
        .and_then(|b| Ok(b.with_deterministic_compute(true)?))
        .and_then(|b| Ok(b.with_optimization_level(GraphOptimizationLevel::Level3)?))
        .and_then(|mut b| b.commit_from_file(path))
        .expect("the model loads")
}

fn bare_run(session: &mut Session, tensor: &[f32]) -> f32 {
    let input = TensorRef::from_array_view(([1i64, 3, 180, 320], tensor)).expect("tensor");
    let outputs = session.run(ort::inputs![input]).expect("run");
    outputs[0]
        .try_extract_tensor::<f32>()
        .expect("f32 output")
        .1[0]
}

/// Every camera frame's JPEG bytes, by frame sequence number.
fn images_of(log: &FlightLog) -> std::collections::BTreeMap<u64, Vec<u8>> {
    log.messages(Some(&[TOPIC_IMAGE]))
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let image: CompressedImage = decode(&m.data).unwrap();
            (u64::from(m.sequence), image.data)
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn fly(path: &Path, angle: &Path, distance: &Path, seconds: u64, seed: u64, engine: Engine) {
    let mut setup = SimSetup::new(0, 15, 90);
    setup.config.seed = seed;
    let mut pilot =
        Pilot::load(engine, angle, Some(distance), ControllerConfig::default()).unwrap();
    let options = FlyOptions {
        max_duration_ns: seconds * 1_000_000_000,
        ..FlyOptions::default()
    };
    let TimeMode::Virtual(compute) = options.time_mode else {
        unreachable!()
    };
    let metadata = FlightMetadata {
        flight: FlightInfo {
            id: format!("bench-{seed}"),
            source: "sim".into(),
            time_mode: "virtual".into(),
            compute: Some(compute),
            duration_limit_ns: Some(options.max_duration_ns),
            ..FlightInfo::default()
        },
        pilot: Some(pilot.metadata()),
        sim: Some(setup.to_record()),
        ..FlightMetadata::default()
    };
    let writer = RecorderOptions {
        wall_clock_flush: false,
        ..RecorderOptions::default()
    };
    let mut sink = DirectRecorder::create(path, &metadata, &writer).unwrap();
    flightloop::fly(
        &mut SimSource::from_setup(&setup),
        &mut pilot,
        &mut sink,
        &options,
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .unwrap();
    sink.finish().unwrap();
}

fn main() {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let seconds = args.first().copied().unwrap_or(20);
    let rounds = args.get(1).copied().unwrap_or(5) as usize;
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../samples/models");
    let angle = std::env::var_os("CBL_BENCH_ANGLE")
        .map(PathBuf::from)
        .unwrap_or_else(|| models.join("angle_v1.onnx"));
    let distance = std::env::var_os("CBL_BENCH_DISTANCE")
        .map(PathBuf::from)
        .unwrap_or_else(|| models.join("distance_v1.onnx"));
    let runtime = Runtime::get().expect("ONNX Runtime (scripts/setup.sh)");
    let dir = tempfile::tempdir().unwrap();
    let flights: Vec<PathBuf> = (0..1)
        .map(|i| {
            let p = dir.path().join(format!("flight-{i}.mcap"));
            fly(
                &p,
                &angle,
                &distance,
                seconds,
                i,
                Engine::OnnxRuntime(runtime),
            );
            p
        })
        .collect();

    // What the replay will process: the frames with an estimate, and where d was evaluated.
    let log = FlightLog::open(&flights[0]).unwrap();
    let estimates: Vec<CblEstimate> = log
        .read::<CblEstimate>()
        .unwrap()
        .map(|e| e.unwrap().message)
        .collect();
    let images = images_of(&log);
    let received = images.len();
    let jpegs: Vec<(&Vec<u8>, bool)> = estimates
        .iter()
        .map(|e| (&images[&e.frame_seq], e.distance_evaluated))
        .collect();
    let pre = Preprocessing::default();
    let tensors: Vec<(Vec<f32>, bool)> = jpegs
        .iter()
        .map(|(j, d)| (pre.tensor(&decode_image(j, "bench").unwrap()), *d))
        .collect();
    let processed = tensors.len();
    let distance_runs = tensors.iter().filter(|t| t.1).count();
    let mut sa = bare_session(runtime, &angle);
    let mut sd = bare_session(runtime, &distance);
    let options = ReplayOptions {
        overrides: Overrides {
            model_dirs: vec![models.clone()],
            ..Overrides::default()
        },
        include_frames: false,
        ..ReplayOptions::default()
    };

    let pipelined = ReplayOptions {
        pipeline: true,
        ..options.clone()
    };
    let (mut bare, mut bare_full, mut single, mut double, mut controller) =
        (vec![], vec![], vec![], vec![], vec![]);
    let (mut piped, mut double_piped, mut same_output) = (vec![], vec![], true);
    let mut bare_busy = vec![];
    let triples: Vec<(u64, f64, Option<f64>)> = estimates
        .iter()
        .map(|e| {
            (
                e.header.stamp.as_ns(),
                e.angle_rad,
                e.distance_evaluated.then_some(e.distance),
            )
        })
        .collect();
    let decisions_per_round = 1_000_000usize;
    let config = ControllerConfig::default();
    // Both networks over the tensors decoded in advance; the seconds it took.
    let bare_pass = |sa: &mut Session, sd: &mut Session| {
        let t = Instant::now();
        let mut sink = 0f32;
        for (tensor, d) in &tensors {
            sink += bare_run(sa, tensor);
            if *d {
                sink += bare_run(sd, tensor);
            }
        }
        std::hint::black_box(sink);
        t.elapsed().as_secs_f64()
    };
    for round in 0..rounds {
        bare.push(bare_pass(&mut sa, &mut sd));
        let mut sink = 0f32;
        let t = Instant::now();
        let mut buf = Vec::new();
        for (jpeg, d) in &jpegs {
            let rgb = decode_image(jpeg, "bench").unwrap();
            buf.clear();
            pre.append_tensor(&rgb, &mut buf);
            sink += bare_run(&mut sa, &buf);
            if *d {
                sink += bare_run(&mut sd, &buf);
            }
        }
        bare_full.push(t.elapsed().as_secs_f64());
        std::hint::black_box(sink);

        // The bare loop again while the other core decodes and preprocesses the same frames
        // (what the pipeline's worker does): the limit a pipelined replay can reach here.
        let stop = std::sync::atomic::AtomicBool::new(false);
        let t = std::thread::scope(|s| {
            s.spawn(|| {
                let mut k = 0;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let (jpeg, _) = jpegs[k % jpegs.len()];
                    std::hint::black_box(pre.tensor(&decode_image(jpeg, "bench").unwrap()));
                    k += 1;
                }
            });
            let elapsed = bare_pass(&mut sa, &mut sd);
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            elapsed
        });
        bare_busy.push(t);

        let t = Instant::now();
        let out = dir.path().join(format!("replay-{round}.mcap"));
        replay::replay(&flights[0], &out, &options, &mut |_| {}).unwrap();
        single.push(t.elapsed().as_secs_f64());

        let t = Instant::now();
        let piped_out = dir.path().join(format!("replay-{round}-pipeline.mcap"));
        replay::replay(&flights[0], &piped_out, &pipelined, &mut |_| {}).unwrap();
        piped.push(t.elapsed().as_secs_f64());
        same_output &= std::fs::read(&out).unwrap() == std::fs::read(&piped_out).unwrap();

        // The same flight twice at once: how two cores scale on equal work.
        let twice = [&flights[0], &flights[0]];
        for (times, options) in [(&mut double, &options), (&mut double_piped, &pipelined)] {
            let t = Instant::now();
            std::thread::scope(|s| {
                for (i, f) in twice.into_iter().enumerate() {
                    let out = dir.path().join(format!("replay-{round}-{i}.mcap"));
                    s.spawn(move || {
                        replay::replay(f, &out, options, &mut |_| {}).unwrap();
                    });
                }
            });
            times.push(t.elapsed().as_secs_f64());
        }

        let t = Instant::now();
        let mut n = 0;
        while n < decisions_per_round {
            let (d, _) = replay::decide_all(&config, &triples);
            n += d.len();
            std::hint::black_box(&d);
        }
        controller.push(n as f64 / t.elapsed().as_secs_f64());
    }

    // Where the replay's fixed costs go: reading the flight's non-image messages, loading the
    // two models.
    let (mut open, mut load) = (vec![], vec![]);
    for _ in 0..rounds {
        let t = Instant::now();
        std::hint::black_box(replay::RecordedFlight::open(&flights[0]).unwrap());
        open.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        std::hint::black_box(
            Pilot::load(
                Engine::OnnxRuntime(runtime),
                &angle,
                Some(&distance),
                config.clone(),
            )
            .unwrap(),
        );
        load.push(t.elapsed().as_secs_f64());
    }

    // Batching: both models on 8 frames per call against one per call, same frames.
    let mut pilot = Pilot::load(
        Engine::OnnxRuntime(runtime),
        &angle,
        Some(&distance),
        config.clone(),
    )
    .unwrap();
    let rgbs: Vec<image::RgbImage> = jpegs
        .iter()
        .map(|(j, _)| decode_image(j, "bench").unwrap())
        .collect();
    let (mut singles, mut batched) = (vec![], vec![]);
    let mut same_bits = true;
    for _ in 0..rounds {
        let t = Instant::now();
        let one: Vec<_> = rgbs
            .iter()
            .flat_map(|r| pilot.estimate_batch(std::slice::from_ref(r)).unwrap())
            .collect();
        singles.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let eight: Vec<_> = rgbs
            .chunks(8)
            .flat_map(|c| pilot.estimate_batch(c).unwrap())
            .collect();
        batched.push(t.elapsed().as_secs_f64());
        same_bits &= one == eight;
    }

    let (bare, bare_full, single, double) = (
        median(bare),
        median(bare_full),
        median(single),
        median(double),
    );
    let (piped, double_piped, bare_busy) = (median(piped), median(double_piped), median(bare_busy));
    let (singles, batched) = (median(singles), median(batched));
    println!(
        "flight: {seconds} s simulated, {received} frames received, {processed} processed, distance model on {distance_runs}"
    );
    println!("models: {} + {}", angle.display(), distance.display());
    println!("| run | time | per processed frame | vs bare ort |");
    println!("|---|---|---|---|");
    let row = |name: &str, t: f64, frames: usize| {
        println!(
            "| {name} | {:.3} s | {:.3} ms | {:.2}× |",
            t,
            t * 1e3 / frames as f64,
            (t / frames as f64) / (bare / processed as f64)
        );
    };
    row("bare ort (decoded, preprocessed)", bare, processed);
    row(
        "bare ort + JPEG decode + preprocessing",
        bare_full,
        processed,
    );
    row(
        "bare ort while the other core decodes and preprocesses",
        bare_busy,
        processed,
    );
    row("replay, 1 flight, 1 thread", single, processed);
    row(
        "replay, 1 flight, pipeline (decode ahead on the 2nd core)",
        piped,
        processed,
    );
    row(
        "replay, the flight twice at once, 2 threads",
        double,
        2 * processed,
    );
    row(
        "replay, the flight twice at once, each with the pipeline",
        double_piped,
        2 * processed,
    );
    println!();
    println!(
        "two replays at once on two cores vs one alone: {:.2}× the throughput ({:.2}× with pipelines; goal ≥ 1.85×)",
        2.0 * single / double,
        2.0 * single / double_piped
    );
    println!(
        "replay vs bare ort + decode + preprocessing: {:+.1} % (1 thread)",
        (single / bare_full - 1.0) * 100.0
    );
    println!(
        "replay with the pipeline vs bare ort over frames decoded in advance: {:.2}× (goal ≤ 1.10×); vs the same bare loop with the other core decoding: {:.2}×; same output bytes as without: {same_output}",
        piped / bare,
        piped / bare_busy
    );
    println!(
        "real-time factor, one flight: 1 core {:.1}×, 2 cores (pipeline) {:.1}×; two at once: {:.1}× ({:.1}× with pipelines) ({} s of flight each)",
        seconds as f64 / single,
        seconds as f64 / piped,
        2.0 * seconds as f64 / double,
        2.0 * seconds as f64 / double_piped,
        seconds
    );
    println!(
        "fixed costs per replayed flight: reading the non-image messages {:.1} ms, loading both models {:.1} ms",
        median(open) * 1e3,
        median(load) * 1e3
    );
    println!(
        "controller-only: {:.2} M decisions/s (median of {rounds} rounds of ≥ 1 M)",
        median(controller) / 1e6
    );
    println!(
        "batching, both models: 1 frame per call {:.3} ms/frame, 8 per call {:.3} ms/frame ({:+.1} %), same bits: {same_bits}",
        singles * 1e3 / rgbs.len() as f64,
        batched * 1e3 / rgbs.len() as f64,
        (batched / singles - 1.0) * 100.0
    );

    // The exact engine, the default: the same flight flown with it, its bare inference
    // (`exact_onnx::Network::run` over the frames it processed, decoded and preprocessed in
    // advance) against its replay with the pipeline, and against bare ort on the same tensors.
    let exact_flight = dir.path().join("flight-exact.mcap");
    fly(&exact_flight, &angle, &distance, seconds, 0, Engine::Exact);
    let network = |path: &Path| {
        exact_onnx::Model::decode(&std::fs::read(path).unwrap())
            .unwrap()
            .compile(&[1, 3, 180, 320], exact_onnx::KernelPath::detect())
            .unwrap()
    };
    let (mut na, mut nd) = (network(&angle), network(&distance));
    let exact_log = FlightLog::open(&exact_flight).unwrap();
    let exact_images = images_of(&exact_log);
    let exact_tensors: Vec<(Vec<f32>, bool)> = exact_log
        .read::<CblEstimate>()
        .unwrap()
        .map(|e| e.unwrap().message)
        .map(|e| {
            let rgb = decode_image(&exact_images[&e.frame_seq], "bench").unwrap();
            (pre.tensor(&rgb), e.distance_evaluated)
        })
        .collect();
    let exact_pass = |na: &mut exact_onnx::Network,
                      nd: &mut exact_onnx::Network,
                      tensors: &[(Vec<f32>, bool)]| {
        let t = Instant::now();
        let mut sink = 0f32;
        for (tensor, d) in tensors {
            sink += na.run(tensor).unwrap()[0][0];
            if *d {
                sink += nd.run(tensor).unwrap()[0][0];
            }
        }
        std::hint::black_box(sink);
        t.elapsed().as_secs_f64()
    };
    let (mut bare_exact, mut bare_exact_ort_frames, mut replay_exact, mut bare_ort_again) =
        (vec![], vec![], vec![], vec![]);
    for round in 0..rounds {
        bare_exact.push(exact_pass(&mut na, &mut nd, &exact_tensors));
        bare_exact_ort_frames.push(exact_pass(&mut na, &mut nd, &tensors));
        bare_ort_again.push(bare_pass(&mut sa, &mut sd));
        let t = Instant::now();
        let out = dir.path().join(format!("replay-exact-{round}.mcap"));
        replay::replay(&exact_flight, &out, &pipelined, &mut |_| {}).unwrap();
        replay_exact.push(t.elapsed().as_secs_f64());
    }
    let (bare_exact, bare_exact_ort_frames, replay_exact, bare_ort_again) = (
        median(bare_exact),
        median(bare_exact_ort_frames),
        median(replay_exact),
        median(bare_ort_again),
    );
    let exact_processed = exact_tensors.len();
    println!(
        "exact engine ({} kernels): bare {:.3} ms per processed frame ({exact_processed} frames, distance on {}); replay with the pipeline {:.3} ms: {:.2}× its bare inference (goal ≤ 1.10×)",
        exact_onnx::KernelPath::detect().name(),
        bare_exact * 1e3 / exact_processed as f64,
        exact_tensors.iter().filter(|t| t.1).count(),
        replay_exact * 1e3 / exact_processed as f64,
        replay_exact / bare_exact
    );
    println!(
        "exact engine vs ort, both models on the same {processed} tensors: {:.3} ms vs {:.3} ms per frame: {:.2}×",
        bare_exact_ort_frames * 1e3 / processed as f64,
        bare_ort_again * 1e3 / processed as f64,
        bare_exact_ort_frames / bare_ort_again
    );
}
