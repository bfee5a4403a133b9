//! `exact_run MODEL.onnx [ROUNDS]`: runs the model on a fixed pseudo-random 1×3×180×320 input on
//! every kernel path this CPU has (`EXACT_PATH=avx2` one), prints each output's bits and the
//! time per run; `EXACT_PROFILE=1` the time of each step, `EXACT_FORMS=1` each convolution of
//! the sample network in every form, `EXACT_GEMM=1` matrix products alone.
use std::time::Instant;

fn main() {
    if std::env::var_os("EXACT_GEMM").is_some() {
        gemm_bench();
    }
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).expect("MODEL.onnx");
    let rounds: usize = args.get(2).and_then(|r| r.parse().ok()).unwrap_or(20);
    let bytes = std::fs::read(path).expect("read the model");
    let model = exact_onnx::Model::decode(&bytes).expect("decode");
    let shape = [1, 3, 180, 320];
    let n: usize = shape.iter().product();
    let mut state = 12345u64;
    let input: Vec<f32> = (0..n)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
        })
        .collect();
    std::fs::write(
        "/tmp/exact_input.f32",
        input
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .ok();
    if std::env::var_os("EXACT_FORMS").is_some() {
        // The sample network's convolutions, each in every form.
        for (input, out, k, s, p) in [
            ((3, 180, 320), 16, 5, 4, 2),
            ((16, 45, 80), 32, 3, 2, 1),
            ((32, 23, 40), 32, 3, 1, 1),
            ((32, 23, 40), 64, 3, 2, 1),
            ((64, 12, 20), 64, 3, 1, 1),
            ((64, 12, 20), 128, 3, 2, 1),
            ((128, 6, 10), 128, 3, 1, 1),
            ((256, 6, 10), 64, 5, 1, 0),
        ] {
            let times = exact_onnx::testing::time_conv_forms(
                exact_onnx::KernelPath::detect(),
                input,
                out,
                k,
                s,
                p,
                rounds,
            );
            let row: Vec<String> = times
                .iter()
                .map(|(f, t)| format!("{f} {:.3} ms", t * 1e3))
                .collect();
            println!("conv {input:?} → {out} k{k} s{s}: {}", row.join(", "));
        }
    }
    if std::env::var_os("EXACT_PROFILE").is_some() {
        let mut net = model
            .compile(&shape, exact_onnx::KernelPath::detect())
            .expect("compile");
        let steps = net.profile(&[&input], rounds).expect("profile");
        let total: f64 = steps.iter().map(|s| s.2).sum();
        for (kind, len, t) in &steps {
            println!(
                "{kind:14} {len:8} {:.3} ms {:4.1} %",
                t * 1e3,
                t / total * 100.0
            );
        }
        println!(
            "total {:.3} ms on {}",
            total * 1e3,
            net.kernel_path().name()
        );
    }
    let only = std::env::var("EXACT_PATH").ok();
    for path in exact_onnx::KernelPath::all_available() {
        if only.as_deref().is_some_and(|o| o != path.name()) {
            continue;
        }
        let mut net = model.compile(&shape, path).expect("compile");
        let out = net.run(&input).expect("run");
        let start = Instant::now();
        for _ in 0..rounds {
            std::hint::black_box(net.run(&input).expect("run"));
        }
        let per = start.elapsed().as_secs_f64() / rounds as f64;
        println!(
            "{:8} {:?} {:08x} {:.3} ms",
            path.name(),
            out[0],
            out[0][0].to_bits(),
            per * 1e3
        );
    }
}

#[allow(dead_code)]
pub fn gemm_bench() {
    for (m, k, n) in [
        (32, 288, 920),
        (36, 32, 928),
        (128, 1152, 60),
        (64, 6400, 12),
    ] {
        gemm_case(m, k, n);
    }
}

fn gemm_case(m: usize, k: usize, n: usize) {
    use exact_onnx::kernels::*;
    let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
    let b = PackedB::pack(&b, k, n, n);
    let p = PackedA::pack(&a, m, k, k);
    let mut c = vec![0.0; m * n];
    for path in KernelPath::all_available() {
        let start = Instant::now();
        for _ in 0..50 {
            gemm(path, &p, &b, None, &mut c, n);
        }
        let s = start.elapsed().as_secs_f64() / 50.0;
        println!(
            "gemm {m}x{k}x{n} {} {:.3} ms, {:.1} GMAC/s",
            path.name(),
            s * 1e3,
            (m * k * n) as f64 / s / 1e9
        );
    }
}
