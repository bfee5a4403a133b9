//! `fma_bench`: what a fused multiply-add would buy the exact engine's products on this CPU.
//!
//! The engine's AVX-512 register block (6 output rows × 32 columns, the shared dimension 288
//! long, every operand in the first-level cache) run two ways, interleaved 200 times: with a
//! separate multiply and add (the engine's arithmetic version 1) and with `vfmadd` (what an
//! FMA arithmetic would run). Prints the best rate of each in GMAC/s. x86-64 with AVX-512F only.

#[cfg(target_arch = "x86_64")]
mod block {
    use std::arch::x86_64::*;

    pub const MR: usize = 6;

    /// SAFETY: the CPU has AVX-512F; `ap` holds `k·MR` values, `b0` and `b1` `k·16`.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn run(ap: &[f32], b0: &[f32], b1: &[f32], k: usize, fused: bool) -> f32 {
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        let (a, p0, p1) = (ap.as_ptr(), b0.as_ptr(), b1.as_ptr());
        for kk in 0..k {
            // SAFETY: within the lengths the caller guarantees.
            unsafe {
                let x0 = _mm512_loadu_ps(p0.add(kk * 16));
                let x1 = _mm512_loadu_ps(p1.add(kk * 16));
                let row = a.add(kk * MR);
                for (i, s) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_ps(*row.add(i));
                    if fused {
                        s[0] = _mm512_fmadd_ps(x, x0, s[0]);
                        s[1] = _mm512_fmadd_ps(x, x1, s[1]);
                    } else {
                        s[0] = _mm512_add_ps(s[0], _mm512_mul_ps(x, x0));
                        s[1] = _mm512_add_ps(s[1], _mm512_mul_ps(x, x1));
                    }
                }
            }
        }
        let mut sum = 0.0;
        for s in &acc {
            sum += _mm512_reduce_add_ps(_mm512_add_ps(s[0], s[1]));
        }
        sum
    }
}

fn main() {
    #[cfg(target_arch = "x86_64")]
    {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            eprintln!("fma_bench: this CPU has no AVX-512F");
            std::process::exit(2);
        }
        let (mr, k) = (block::MR, 288);
        let a: Vec<f32> = (0..mr * k).map(|i| (i % 7) as f32 * 0.1).collect();
        let b: Vec<f32> = (0..32 * k).map(|i| (i % 5) as f32 * 0.1).collect();
        let mut best = [f64::INFINITY; 2];
        let mut sink = 0.0f32;
        for _ in 0..200 {
            for fused in [false, true] {
                let start = std::time::Instant::now();
                for _ in 0..1000 {
                    // SAFETY: AVX-512F checked above; the lengths are the block's.
                    sink += unsafe { block::run(&a, &b[..16 * k], &b[16 * k..], k, fused) };
                }
                let t = start.elapsed().as_secs_f64();
                best[usize::from(fused)] = best[usize::from(fused)].min(t);
            }
        }
        let macs = (mr * 32 * k * 1000) as f64;
        println!(
            "multiply then add {:.1} GMAC/s, fused multiply-add {:.1} GMAC/s (ratio {:.3}; {sink:e})",
            macs / best[0] / 1e9,
            macs / best[1] / 1e9,
            best[0] / best[1]
        );
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        eprintln!("fma_bench: x86-64 only");
        std::process::exit(2);
    }
}
