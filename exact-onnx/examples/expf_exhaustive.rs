//! `expf_exhaustive [PATH]`: the engine's vector `expf` against `libm::expf` on all 2³² float32
//! bit patterns (every kernel path this CPU has, or the one named). Prints the count of inputs
//! whose bits differ (0 expected) and the time; exit 1 on any difference.
use exact_onnx::KernelPath;

fn main() {
    let only = std::env::args().nth(1);
    let mut differ = 0u64;
    for path in KernelPath::all_available() {
        if only.as_deref().is_some_and(|o| o != path.name()) {
            continue;
        }
        let start = std::time::Instant::now();
        let chunk = 1u64 << 24;
        let mut x = vec![0.0f32; chunk as usize];
        let mut out = vec![0.0f32; chunk as usize];
        let mut here = 0u64;
        for base in (0..1u64 << 32).step_by(chunk as usize) {
            for (i, v) in x.iter_mut().enumerate() {
                *v = f32::from_bits((base + i as u64) as u32);
            }
            exact_onnx::testing::exp_values(path, &x, &mut out);
            for (v, e) in x.iter().zip(&out) {
                if e.to_bits() != libm::expf(*v).to_bits() {
                    if here < 5 {
                        eprintln!(
                            "{}: expf({:#010x}) = {:#010x}, libm {:#010x}",
                            path.name(),
                            v.to_bits(),
                            e.to_bits(),
                            libm::expf(*v).to_bits()
                        );
                    }
                    here += 1;
                }
            }
        }
        println!(
            "{}: {here} of 2^32 inputs differ from libm::expf ({:.0} s)",
            path.name(),
            start.elapsed().as_secs_f64()
        );
        differ += here;
    }
    if differ > 0 {
        std::process::exit(1);
    }
}
