//! `expf` on many values at once, with the bits of the pinned `libm`'s `expf` (FreeBSD's
//! `e_expf.c`): the same IEEE-754 operations in the same order, its branches taken lane by lane
//! as masks, so a vector of values gives what `libm::expf` gives each. The tests compare the two
//! on a sweep of every exponent and mantissa pattern (`examples/expf_exhaustive.rs` on all 2³²
//! inputs). Paths without a vector build here call `libm::expf`.

// Indices are bounded by the slices' lengths.
#![allow(clippy::indexing_slicing)]

use crate::KernelPath;

/// What is computed around `expf`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// `expf(x)`.
    Exp,
    /// `1 / (1 + expf(−x))`.
    Sigmoid,
}

impl Kind {
    fn scalar(self, v: f32) -> f32 {
        match self {
            Kind::Exp => libm::expf(v),
            Kind::Sigmoid => 1.0 / (1.0 + libm::expf(-v)),
        }
    }
}

/// `out[i] = libm::expf(x[i])`.
pub fn exp(path: KernelPath, x: &[f32], out: &mut [f32]) {
    map(path, x, out, Kind::Exp)
}

/// `out[i] = 1 / (1 + libm::expf(−x[i]))`, the logistic sigmoid as the engine defines it.
pub fn sigmoid(path: KernelPath, x: &[f32], out: &mut [f32]) {
    map(path, x, out, Kind::Sigmoid)
}

fn map(path: KernelPath, x: &[f32], out: &mut [f32], kind: Kind) {
    let n = x.len().min(out.len());
    let done = vector(path, &x[..n], &mut out[..n], kind);
    for (o, v) in out[done..n].iter_mut().zip(&x[done..n]) {
        *o = kind.scalar(*v);
    }
}

/// The values the vector code took (a multiple of its width), or 0.
fn vector(path: KernelPath, x: &[f32], out: &mut [f32], kind: Kind) -> usize {
    #[cfg(target_arch = "x86_64")]
    if matches!(path, KernelPath::Avx512) && KernelPath::Avx512.available() {
        // SAFETY: the CPU has AVX-512F (checked just above).
        return unsafe { x86::map_avx512(x, out, kind == Kind::Sigmoid) };
    }
    let _ = (path, x, out, kind);
    0
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    // libm's constants, written as libm writes them (the same float32 values).
    #[allow(clippy::excessive_precision)]
    const LN2_HI: f32 = 6.9314575195e-01;
    #[allow(clippy::excessive_precision)]
    const LN2_LO: f32 = 1.4286067653e-06;
    #[allow(clippy::excessive_precision)]
    const INV_LN2: f32 = 1.4426950216e+00;
    #[allow(clippy::excessive_precision)]
    const P1: f32 = 1.6666625440e-1;
    #[allow(clippy::excessive_precision)]
    const P2: f32 = -2.7667332906e-3;

    /// `expf` (or, with `logistic`, `1 / (1 + expf(−x))`) of 16 values at a time; returns how
    /// many it took.
    ///
    /// SAFETY: the CPU has AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn map_avx512(x: &[f32], out: &mut [f32], logistic: bool) -> usize {
        let mut done = 0;
        for (xs, os) in x.chunks_exact(16).zip(out.chunks_exact_mut(16)) {
            // SAFETY: 16 values each.
            unsafe {
                let mut v = _mm512_loadu_ps(xs.as_ptr());
                if logistic {
                    // −x: the sign flipped, as the scalar negation does.
                    v = _mm512_castsi512_ps(_mm512_xor_si512(
                        _mm512_castps_si512(v),
                        _mm512_set1_epi32(i32::MIN),
                    ));
                }
                let mut e = expf16(v);
                if logistic {
                    let one = _mm512_set1_ps(1.0);
                    e = _mm512_div_ps(one, _mm512_add_ps(one, e));
                }
                _mm512_storeu_ps(os.as_mut_ptr(), e);
            }
            done += 16;
        }
        done
    }

    /// libm 0.2.16's `expf` on 16 lanes (see `libm/src/math/expf.rs`, `generic/scalbn.rs`).
    #[target_feature(enable = "avx512f")]
    fn expf16(x: __m512) -> __m512 {
        let f = _mm512_set1_ps;
        let i = _mm512_set1_epi32;
        let bits = _mm512_castps_si512(x);
        let hx = _mm512_and_si512(bits, i(0x7fff_ffff));
        let negative = _mm512_cmplt_epi32_mask(bits, i(0));
        let above = |limit: i32| _mm512_cmpgt_epi32_mask(hx, i(limit));
        let at_least = |limit: i32| _mm512_cmpge_epi32_mask(hx, i(limit));

        // Argument reduction: k = (int)(INV_LN2·x ± 0.5) past 1.5 ln2, ±1 past 0.5 ln2, else 0.
        let half = _mm512_mask_blend_ps(negative, f(0.5), f(-0.5));
        let k_far = _mm512_cvttps_epi32(_mm512_add_ps(_mm512_mul_ps(f(INV_LN2), x), half));
        let k_near = _mm512_mask_blend_epi32(negative, i(1), i(-1));
        let k = _mm512_mask_blend_epi32(above(0x3f85_1592), _mm512_setzero_si512(), k_far);
        let k = _mm512_mask_blend_epi32(above(0x3eb1_7218) & !above(0x3f85_1592), k, k_near);
        let kf = _mm512_cvtepi32_ps(k);
        // k·ln2hi is exact; with k = 0, hi = x − 0 = x and lo = 0, as libm's middle branch.
        let hi = _mm512_sub_ps(x, _mm512_mul_ps(kf, f(LN2_HI)));
        let lo = _mm512_mul_ps(kf, f(LN2_LO));
        let r = _mm512_sub_ps(hi, lo);
        let xx = _mm512_mul_ps(r, r);
        let c = _mm512_sub_ps(
            r,
            _mm512_mul_ps(xx, _mm512_add_ps(f(P1), _mm512_mul_ps(xx, f(P2)))),
        );
        let q = _mm512_div_ps(_mm512_mul_ps(r, c), _mm512_sub_ps(f(2.0), c));
        let mut y = _mm512_add_ps(f(1.0), _mm512_add_ps(_mm512_sub_ps(q, lo), hi));

        // scalbn(y, k): prescaled by 2^127 past 127, by 2^-102 below -126, then × 2^n.
        let over = _mm512_cmpgt_epi32_mask(k, i(127));
        let under = _mm512_cmplt_epi32_mask(k, i(-126));
        y = _mm512_mask_mul_ps(y, over, y, f(f32::from_bits(0x7f00_0000)));
        y = _mm512_mask_mul_ps(y, under, y, f(f32::from_bits(0x0c80_0000)));
        let n = _mm512_mask_sub_epi32(k, over, k, i(127));
        let n = _mm512_mask_add_epi32(n, under, n, i(102));
        let scale = _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_add_epi32(n, i(0x7f))));
        let scaled = _mm512_mul_ps(y, scale);
        // k = 0 returns y itself (y · 1 is y, but say so).
        let zero_k = _mm512_cmpeq_epi32_mask(k, _mm512_setzero_si512());
        let mut result = _mm512_mask_blend_ps(zero_k, scaled, y);

        // |x| ≤ 2^-14: 1 + x.
        let tiny = !above(0x3900_0000);
        result = _mm512_mask_blend_ps(tiny, result, _mm512_add_ps(f(1.0), x));
        // Special cases, from |x| ≥ 87.33655: NaN itself, overflow x · 2^127, underflow to 0.
        let special = at_least(0x42ae_ac50);
        let nan = above(0x7f80_0000);
        let overflow = special & at_least(0x42b1_7218) & !negative;
        let flush = special & negative & at_least(0x42cf_f1b5);
        result = _mm512_mask_blend_ps(
            overflow,
            result,
            _mm512_mul_ps(x, f(f32::from_bits(0x7f00_0000))),
        );
        result = _mm512_mask_blend_ps(flush, result, _mm512_setzero_ps());
        _mm512_mask_blend_ps(nan, result, x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every 251st bit pattern (17 million inputs: every exponent, both signs, NaNs and
    /// infinities), and the boundaries of every branch with their neighbours.
    fn inputs() -> Vec<f32> {
        let mut v: Vec<f32> = (0..=u32::MAX).step_by(251).map(f32::from_bits).collect();
        for edge in [
            0x42ae_ac50u32,
            0x42b1_7218,
            0x42cf_f1b5,
            0x3f85_1592,
            0x3eb1_7218,
            0x3900_0000,
            0x7f80_0000,
            0x0000_0001,
            0x0080_0000,
        ] {
            for d in 0..8u32 {
                for sign in [0, 0x8000_0000u32] {
                    v.push(f32::from_bits((edge + d) | sign));
                    v.push(f32::from_bits((edge - d.min(edge)) | sign));
                }
            }
        }
        v
    }

    #[test]
    fn every_path_gives_libms_bits() {
        let x = inputs();
        let mut out = vec![0.0f32; x.len()];
        for path in KernelPath::all_available() {
            exp(path, &x, &mut out);
            for (v, e) in x.iter().zip(&out) {
                let want = libm::expf(*v);
                assert!(
                    e.to_bits() == want.to_bits(),
                    "expf({v:e} = {:#010x}) on {}: {e:e}, libm {want:e}",
                    v.to_bits(),
                    path.name()
                );
            }
            sigmoid(path, &x, &mut out);
            for (v, s) in x.iter().zip(&out) {
                let want = 1.0 / (1.0 + libm::expf(-v));
                assert!(
                    s.to_bits() == want.to_bits(),
                    "sigmoid({v:e}) on {}: {s:e}, want {want:e}",
                    path.name()
                );
            }
        }
    }
}
