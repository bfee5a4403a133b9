//! The engine on the sample networks: every kernel path this CPU runs gives the same bits, a
//! batch-independent answer, the same bits as a golden file made on another path, and clear
//! errors for bytes that are not a runnable model.

use std::path::{Path, PathBuf};

use exact_onnx::{KernelPath, Model};

fn samples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../samples/models")
}

/// A deterministic input with many significant bits (so any change of order would show).
fn input(len: usize, seed: u64) -> Vec<f32> {
    let mut state = seed;
    (0..len)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
        })
        .collect()
}

#[test]
fn every_kernel_path_gives_the_same_bits_on_the_sample_networks() {
    let shape = [1, 3, 180, 320];
    for name in ["angle_v1.onnx", "angle_v2.onnx", "distance_v2.onnx"] {
        let bytes = std::fs::read(samples().join(name)).unwrap();
        let model = Model::decode(&bytes).unwrap();
        let paths = KernelPath::all_available();
        assert!(
            paths.len() >= 2,
            "at least a vector path and the portable one"
        );
        for seed in 0..3 {
            let x = input(3 * 180 * 320, seed);
            let outputs: Vec<u32> = paths
                .iter()
                .map(|p| {
                    let mut net = model.compile(&shape, *p).unwrap();
                    net.run(&x).unwrap()[0][0].to_bits()
                })
                .collect();
            assert!(
                outputs.iter().all(|o| *o == outputs[0]),
                "{name}: {:?} on {:?}",
                outputs,
                paths
            );
        }
    }
}

/// The bits of `angle_v2.onnx` on three inputs, as the engine gave them on its AVX2 path when
/// this test was written: the contract is that every CPU and every kernel path gives these.
/// A change of the arithmetic must bump `ARITHMETIC_VERSION` and these values together.
#[test]
fn the_sample_network_gives_the_recorded_bits() {
    let bytes = std::fs::read(samples().join("angle_v2.onnx")).unwrap();
    let model = Model::decode(&bytes).unwrap();
    let mut net = model
        .compile(&[1, 3, 180, 320], KernelPath::detect())
        .unwrap();
    let got: Vec<String> = (0..3)
        .map(|seed| {
            format!(
                "{:08x}",
                net.run(&input(3 * 180 * 320, seed)).unwrap()[0][0].to_bits()
            )
        })
        .collect();
    assert_eq!(
        exact_onnx::ARITHMETIC_VERSION,
        1,
        "a new arithmetic version records new bits"
    );
    assert_eq!(got, GOLDEN_ANGLE_V2, "path {}", KernelPath::detect().name());
}

const GOLDEN_ANGLE_V2: [&str; 3] = ["3fe92f58", "3fea79fe", "3fee78ed"];

#[test]
fn bytes_that_are_not_a_runnable_model_are_refused_with_a_reason() {
    let bytes = std::fs::read(samples().join("angle_v2.onnx")).unwrap();
    // Cut anywhere: an error, never a panic.
    for cut in [0, 1, 7, 100, 1000, bytes.len() / 2, bytes.len() - 1] {
        let result = Model::decode(&bytes[..cut])
            .and_then(|m| m.compile(&[1, 3, 180, 320], KernelPath::Portable));
        assert!(result.is_err(), "cut at {cut} accepted");
    }
    let e = Model::decode(b"\x89PNG\r\n\x1a\n not a model").unwrap_err();
    assert!(e.to_string().starts_with("not an ONNX model"), "{e}");
    // The wrong input size.
    let model = Model::decode(&bytes).unwrap();
    let e = model
        .compile(&[1, 3, 64, 64], KernelPath::Portable)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("declared"), "{e}");
    let mut net = model
        .compile(&[1, 3, 180, 320], KernelPath::Portable)
        .unwrap();
    assert!(net.run(&[0.0; 12]).is_err());
}

#[test]
fn an_operator_it_does_not_run_is_named_at_compile_time() {
    // The tiny model with its Gemm renamed to an operator the engine does not have (same
    // length, so the protobuf stays valid).
    let mut bytes = exact_onnx::testing::tiny_model();
    let at = bytes.windows(4).position(|w| w == b"Gemm").unwrap();
    bytes[at..at + 4].copy_from_slice(b"Loop");
    let model = Model::decode(&bytes).unwrap();
    let e = model
        .compile(&[1, 3, 4, 4], KernelPath::Portable)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("Loop") && e.contains("onnxruntime"), "{e}");
}

/// Mutated models (bytes flipped, inserted, cut; deterministic) are refused or run, never a
/// panic, and never an allocation beyond the engine's limits.
#[test]
fn mutated_models_never_panic() {
    let tiny = exact_onnx::testing::tiny_model();
    let big = std::fs::read(samples().join("angle_v2.onnx")).unwrap();
    let mut state = 0x9e3779b97f4a7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut ran = 0;
    for (seed_bytes, count, shape) in [
        (&tiny, 3000usize, [1usize, 3, 4, 4]),
        (&big, 60, [1, 3, 180, 320]),
    ] {
        for _ in 0..count {
            let mut bytes = seed_bytes.clone();
            // Mutate the first 2 KiB mostly: that is where the graph's structure lives.
            for _ in 0..(next() % 4 + 1) {
                let at = (next() as usize) % bytes.len().min(2048);
                match next() % 4 {
                    0 => bytes[at] ^= 1 << (next() % 8),
                    1 => bytes[at] = next() as u8,
                    2 => bytes.insert(at, next() as u8),
                    _ => bytes.truncate(at.max(1)),
                }
            }
            let outcome = std::panic::catch_unwind(|| {
                let model = Model::decode(&bytes).ok()?;
                let mut net = model.compile(&shape, KernelPath::Portable).ok()?;
                let n: usize = shape.iter().product();
                net.run(&vec![0.25; n]).ok()
            });
            assert!(outcome.is_ok(), "a mutant panicked");
            ran += usize::from(matches!(outcome, Ok(Some(_))));
        }
    }
    assert!(ran > 0, "some mutants still run");
}

/// A batch of three frames gives each frame the bits it gets alone (every sample network, both
/// convolution forms, every kernel path).
#[test]
fn a_batch_gives_each_frame_the_bits_it_gets_alone() {
    let frame = 3 * 180 * 320;
    for name in ["angle_v2.onnx", "distance_v2.onnx"] {
        let bytes = std::fs::read(samples().join(name)).unwrap();
        let model = Model::decode(&bytes).unwrap();
        let frames: Vec<Vec<f32>> = (0..3).map(|s| input(frame, 10 + s)).collect();
        let batch: Vec<f32> = frames.concat();
        for path in KernelPath::all_available() {
            let mut one = model.compile(&[1, 3, 180, 320], path).unwrap();
            let alone: Vec<u32> = frames
                .iter()
                .map(|f| one.run(f).unwrap()[0][0].to_bits())
                .collect();
            let mut three = model.compile(&[3, 3, 180, 320], path).unwrap();
            let together: Vec<u32> = three.run(&batch).unwrap()[0]
                .iter()
                .map(|v| v.to_bits())
                .collect();
            assert_eq!(together, alone, "{name} on {}", path.name());
            assert!(
                alone[0] != alone[1],
                "different frames, different estimates"
            );
        }
    }
}
