//! The matrix product every convolution and fully connected layer runs through, in one fixed
//! order of float32 operations, with a build per instruction set that differs only in speed.
//!
//! Why the bits cannot depend on the path: each output element is computed by one sequence of
//! IEEE-754 binary32 operations, `acc = 0; for k in 0..K { acc = acc + a[k]·b[k] }` (the
//! product rounded, then the sum rounded: Rust never fuses a multiply and an add, and no build
//! here enables FMA), then `acc + bias`. Vector instructions compute several *independent*
//! elements side by side (lanes across output pixels); they never reorder one element's sum. So
//! an SSE2 build (4 lanes), an AVX2 build (8 lanes), NEON or plain scalar code give the same
//! bits, on every CPU, for any blocking, and for any number of threads.

// Indices here are bounded by shapes checked when the network was compiled (`Network::load`);
// an out-of-bounds index would be a bug of this crate, not of the model.
#![allow(clippy::indexing_slicing)]

/// Output rows (output channels) per register block.
pub const MR: usize = 6;
/// The row stride of the right-hand matrix is a multiple of this (the widest column block).
pub const COLUMN_ALIGN: usize = 16;

/// The instructions the kernels run on: a choice of speed only, every path gives the same bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KernelPath {
    /// x86-64 with AVX-512F (16-lane multiplies and adds, two 16-column panels at a time).
    Avx512,
    /// x86-64 with AVX2 (8-lane multiplies and adds; FMA is not used even where present).
    Avx2,
    /// x86-64 baseline (SSE2, 4 lanes): every x86-64 CPU.
    Sse2,
    /// aarch64 baseline (NEON, 4 lanes).
    Neon,
    /// Any other target: the compiler's own code for the same operations.
    Portable,
}

impl KernelPath {
    /// The fastest path this CPU runs.
    pub fn detect() -> KernelPath {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return KernelPath::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return KernelPath::Avx2;
            }
            KernelPath::Sse2
        }
        #[cfg(target_arch = "aarch64")]
        {
            KernelPath::Neon
        }
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        {
            KernelPath::Portable
        }
    }

    /// Its name in provenance records (`avx512`, `avx2`, `sse2`, `neon`, `portable`).
    pub fn name(self) -> &'static str {
        match self {
            KernelPath::Avx512 => "avx512",
            KernelPath::Avx2 => "avx2",
            KernelPath::Sse2 => "sse2",
            KernelPath::Neon => "neon",
            KernelPath::Portable => "portable",
        }
    }

    /// Parses [`KernelPath::name`].
    pub fn from_name(name: &str) -> Option<KernelPath> {
        KernelPath::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Every path, fastest first.
    pub const ALL: [KernelPath; 5] = [
        KernelPath::Avx512,
        KernelPath::Avx2,
        KernelPath::Sse2,
        KernelPath::Neon,
        KernelPath::Portable,
    ];

    /// Whether this CPU can run the path.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Sse2 => true,
            #[cfg(target_arch = "aarch64")]
            KernelPath::Neon => true,
            KernelPath::Portable => true,
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// Every path this CPU runs (the tests run each and compare bits).
    pub fn all_available() -> Vec<KernelPath> {
        KernelPath::ALL
            .into_iter()
            .filter(|p| p.available())
            .collect()
    }
}

/// A float buffer whose values start on a 64-byte boundary (a cache line: vector loads never
/// straddle two).
#[derive(Debug, Clone, Default)]
struct Aligned {
    storage: Vec<f32>,
    offset: usize,
    len: usize,
}

impl Aligned {
    fn zeroed(len: usize) -> Aligned {
        let mut a = Aligned::default();
        a.reset(len);
        a
    }

    fn reset(&mut self, len: usize) {
        self.storage.clear();
        self.storage.resize(len + 16, 0.0);
        let misalign = (self.storage.as_ptr() as usize / 4) % 16;
        self.offset = (16 - misalign) % 16;
        self.len = len;
    }
}

impl std::ops::Deref for Aligned {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.storage[self.offset..self.offset + self.len]
    }
}

impl std::ops::DerefMut for Aligned {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.storage[self.offset..self.offset + self.len]
    }
}

/// A left-hand matrix (weights) of `m` rows and `k` columns, packed for [`gemm`]: panels of
/// [`MR`] rows, column-major inside a panel; rows past `m` are zeros when packed by [`PackedA::pack`] (their products are never stored).
#[derive(Debug, Clone, Default)]
pub struct PackedA {
    m: usize,
    k: usize,
    data: Aligned,
}

impl PackedA {
    /// Packs row `i`, column `kk` = `rows[i * row_stride + kk]`.
    pub fn pack(rows: &[f32], m: usize, k: usize, row_stride: usize) -> PackedA {
        let panels = m.div_ceil(MR);
        let mut data = Aligned::zeroed(panels * MR * k);
        for i in 0..m {
            let (panel, lane) = (i / MR, i % MR);
            let base = panel * MR * k;
            for kk in 0..k {
                data[base + kk * MR + lane] = rows[i * row_stride + kk];
            }
        }
        PackedA { m, k, data }
    }

    /// Makes it an `m × k` matrix to be filled row by row ([`PackedA::set_row`]),
    /// reusing its memory.
    pub fn reset(&mut self, m: usize, k: usize) {
        self.m = m;
        self.k = k;
        let len = m.div_ceil(MR) * MR * k;
        if self.data.len != len {
            self.data.reset(len);
        }
    }

    /// Writes row `i` (one value per column) from `row`, at least `k` values.
    pub fn set_row(&mut self, i: usize, row: &[f32]) {
        let (panel, lane) = (i / MR, i % MR);
        let base = panel * MR * self.k;
        for (kk, v) in row[..self.k].iter().enumerate() {
            self.data[base + kk * MR + lane] = *v;
        }
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.m
    }

    /// Columns (the length of each sum).
    pub fn depth(&self) -> usize {
        self.k
    }
}

/// A right-hand matrix of `k` rows and `n` columns packed for [`gemm`]: panels of
/// [`COLUMN_ALIGN`] columns, row-major inside a panel (`k × 16` values each, contiguous);
/// columns past `n` are zeros when first allocated (their products are never stored).
#[derive(Debug, Clone, Default)]
pub struct PackedB {
    k: usize,
    n: usize,
    data: Aligned,
}

impl PackedB {
    /// An all-zero matrix of `k × n`, to be filled row by row with [`PackedB::set_row`].
    pub fn zeroed(k: usize, n: usize) -> PackedB {
        let mut b = PackedB::default();
        b.reset(k, n);
        b
    }

    /// Makes it a zero `k × n` matrix, reusing its memory.
    pub fn reset(&mut self, k: usize, n: usize) {
        self.k = k;
        self.n = n;
        let len = aligned(n) * k;
        // Columns past `n` keep what they held: their products are computed in lanes of their
        // own and never stored, so they need no zeros.
        if self.data.len != len {
            self.data.reset(len);
        }
    }

    /// Writes row `kk` from `row` (at least `n` values; columns past `n` stay zero).
    pub fn set_row(&mut self, kk: usize, row: &[f32]) {
        let k = self.k;
        for (panel, chunk) in row[..self.n].chunks(COLUMN_ALIGN).enumerate() {
            let at = (panel * k + kk) * COLUMN_ALIGN;
            self.data[at..at + chunk.len()].copy_from_slice(chunk);
        }
    }

    /// Packs row `kk`, column `p` = `rows[kk * row_stride + p]`.
    pub fn pack(rows: &[f32], k: usize, n: usize, row_stride: usize) -> PackedB {
        let mut b = PackedB::zeroed(k, n);
        for kk in 0..k {
            b.set_row(kk, &rows[kk * row_stride..kk * row_stride + n]);
        }
        b
    }
}

/// `c[i·ldc + p] = (Σ_{kk<K, in order} a[i][kk]·b[kk][p]) (+ bias[i])` for `i < a.rows()`,
/// `p < b`'s columns.
pub fn gemm(
    path: KernelPath,
    a: &PackedA,
    b: &PackedB,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
) {
    gemm_then(path, a, b, bias, c, ldc, |v| v)
}

/// [`gemm`], each output then mapped by `then` (an activation fused into the product's
/// write-back: the same values as applying it afterwards).
pub fn gemm_then<F: Fn(f32) -> f32 + Copy>(
    path: KernelPath,
    a: &PackedA,
    b: &PackedB,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    then: F,
) {
    let n = b.n;
    assert!(a.k == b.k && b.data.len() >= aligned(n) * b.k);
    assert!(a.m == 0 || n == 0 || c.len() >= (a.m - 1) * ldc + n);
    assert!(bias.is_none_or(|bias| bias.len() >= a.m));
    match path {
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx512 if KernelPath::Avx512.available() => {
            // SAFETY: the CPU has AVX-512F (checked just above).
            unsafe { gemm_avx512(a, b, bias, c, ldc, then) }
        }
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx2 | KernelPath::Avx512 if KernelPath::Avx2.available() => {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { gemm_avx2(a, b, bias, c, ldc, then) }
        }
        #[cfg(target_arch = "x86_64")]
        KernelPath::Sse2 | KernelPath::Avx2 | KernelPath::Avx512 => {
            gemm_blocked::<8, F>(a, b, bias, c, ldc, then, |ap, b, k| {
                // SAFETY: SSE2 is part of x86-64; `gemm_blocked` checked the lengths.
                unsafe { x86::block_sse2(ap, b, k) }
            })
        }
        _ => gemm_blocked::<8, F>(a, b, bias, c, ldc, then, block_portable::<8>),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gemm_avx2<F: Fn(f32) -> f32 + Copy>(
    a: &PackedA,
    b: &PackedB,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    then: F,
) {
    gemm_blocked::<16, F>(a, b, bias, c, ldc, then, |ap, b, k| {
        // SAFETY: this function runs only where AVX2 is (`gemm`); lengths checked by the caller.
        unsafe { x86::block_avx2(ap, b, k) }
    })
}

/// The product on AVX-512F: blocks of [`MR`] rows × 32 columns (two 16-column panels of B side
/// by side), the last block 16 columns wide when fewer remain.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn gemm_avx512<F: Fn(f32) -> f32 + Copy>(
    a: &PackedA,
    b: &PackedB,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    then: F,
) {
    let (k, n) = (a.k, b.n);
    let panels = a.m.div_ceil(MR);
    let panel_len = COLUMN_ALIGN * k;
    let mut col = 0;
    while col < n {
        let two = n - col > COLUMN_ALIGN;
        let width = if two {
            (2 * COLUMN_ALIGN).min(n - col)
        } else {
            n - col
        };
        let first = col / COLUMN_ALIGN * panel_len;
        let bp0 = &b.data[first..first + panel_len];
        let bp1 = if two {
            &b.data[first + panel_len..first + 2 * panel_len]
        } else {
            bp0
        };
        // Two panels (12 rows) per block where there are two: each value of B loaded serves
        // twelve products.
        let mut panel = 0;
        while panel < panels {
            if panel + 1 < panels {
                let ap = &a.data[panel * MR * k..(panel + 2) * MR * k];
                // SAFETY: this function runs only where AVX-512F is; `ap` holds two panels of
                // k·MR values and each B panel k·16.
                let [lo, hi] = unsafe { x86::block_avx512_twelve(ap, bp0, bp1, k) };
                store(&lo, c, ldc, (panel, a.m), (col, width), bias, then);
                store(&hi, c, ldc, (panel + 1, a.m), (col, width), bias, then);
                panel += 2;
            } else {
                let ap = &a.data[panel * MR * k..(panel + 1) * MR * k];
                // SAFETY: as above, one panel.
                let acc = unsafe { x86::block_avx512(ap, bp0, bp1, k) };
                store(&acc, c, ldc, (panel, a.m), (col, width), bias, then);
                panel += 1;
            }
        }
        col += 2 * COLUMN_ALIGN;
    }
}

/// Stores a block: `then(sum + bias)`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn store<const NR: usize, F: Fn(f32) -> f32 + Copy>(
    acc: &[[f32; NR]; MR],
    c: &mut [f32],
    ldc: usize,
    (panel, m): (usize, usize),
    (col, width): (usize, usize),
    bias: Option<&[f32]>,
    then: F,
) {
    for (lane, sums) in acc.iter().enumerate() {
        let row = panel * MR + lane;
        if row >= m {
            break;
        }
        let out = &mut c[row * ldc + col..row * ldc + col + width];
        match bias {
            Some(bias) => {
                let add = bias[row];
                for (o, s) in out.iter_mut().zip(sums) {
                    *o = then(*s + add);
                }
            }
            None => {
                for (o, s) in out.iter_mut().zip(sums) {
                    *o = then(*s);
                }
            }
        }
    }
}

/// The product in blocks of [`MR`] rows × `NR` columns held in registers; `block(ap, bp, k)`
/// computes one: `acc[i][j] = Σ_kk ap[kk·MR + i] · bp[kk·16 + j]` in order, `j < NR`.
#[inline(always)]
fn gemm_blocked<const NR: usize, F: Fn(f32) -> f32 + Copy>(
    a: &PackedA,
    b: &PackedB,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    then: F,
    block: impl Fn(&[f32], &[f32], usize) -> [[f32; NR]; MR],
) {
    let (k, n) = (a.k, b.n);
    let panels = a.m.div_ceil(MR);
    let mut col = 0;
    while col < n {
        let width = NR.min(n - col);
        let panel_b = col / COLUMN_ALIGN * COLUMN_ALIGN * k;
        let bp = &b.data[panel_b + col % COLUMN_ALIGN..panel_b + COLUMN_ALIGN * k];
        assert!(k == 0 || bp.len() >= (k - 1) * COLUMN_ALIGN + NR);
        for panel in 0..panels {
            let ap = &a.data[panel * MR * k..(panel + 1) * MR * k];
            let acc = block(ap, bp, k);
            store(&acc, c, ldc, (panel, a.m), (col, width), bias, then);
        }
        col += NR;
    }
}

/// A convolution computed directly from its input, without unfolding it: the product of `a`
/// (`m × k`) and the matrix whose row `kk` is `x[taps[kk] ..]` — output pixel `q` of tap `kk`
/// reads `x[q + taps[kk]]`, the input laid out so that this holds — so `c[i·ldc + q] =
/// then(Σ_{kk in order} a[i][kk] · x[q + taps[kk]] + bias[i])` for `q < n`: the very sums the
/// unfolded product computes, with nothing unfolded.
#[allow(clippy::too_many_arguments)]
pub fn conv_direct<F: Fn(f32) -> f32 + Copy>(
    path: KernelPath,
    a: &PackedA,
    x: &[f32],
    taps: &[u32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    then: F,
) {
    assert!(taps.len() == a.k && bias.is_none_or(|b| b.len() >= a.m));
    assert!(a.m == 0 || n == 0 || c.len() >= (a.m - 1) * ldc + n);
    let last = taps.iter().max().map_or(0, |t| *t as usize);
    let reach = |nr: usize| n.div_ceil(nr) * nr + last;
    match path {
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx512 if KernelPath::Avx512.available() => {
            assert!(x.len() >= reach(32));
            // SAFETY: the CPU has AVX-512F; every read is below `reach(32)` (checked).
            unsafe { direct_avx512(a, x, taps, n, bias, c, ldc, then) }
        }
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx2 | KernelPath::Avx512 if KernelPath::Avx2.available() => {
            assert!(x.len() >= reach(16));
            // SAFETY: the CPU has AVX2; every read is below `reach(16)` (checked).
            unsafe { direct_avx2(a, x, taps, n, bias, c, ldc, then) }
        }
        #[cfg(target_arch = "x86_64")]
        KernelPath::Sse2 | KernelPath::Avx2 | KernelPath::Avx512 => {
            assert!(x.len() >= reach(8));
            direct_blocked::<8, F>(a, x, taps, n, bias, c, ldc, then, |ap, x, t| {
                // SAFETY: SSE2 is x86-64's baseline; reads below `reach(8)` (checked).
                unsafe { x86::direct_sse2(ap, x, t) }
            })
        }
        _ => {
            assert!(x.len() >= reach(8));
            direct_blocked::<8, F>(a, x, taps, n, bias, c, ldc, then, direct_portable)
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
fn direct_avx512<F: Fn(f32) -> f32 + Copy>(
    a: &PackedA,
    x: &[f32],
    taps: &[u32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    then: F,
) {
    // Two panels (12 output channels) per block where there are two: each value of x loaded
    // serves twelve products.
    let k = a.k;
    let panels = a.m.div_ceil(MR);
    let mut q0 = 0;
    while q0 < n {
        let width = 32.min(n - q0);
        let xs = &x[q0..];
        let mut panel = 0;
        while panel < panels {
            if panel + 1 < panels {
                let ap = &a.data[panel * MR * k..(panel + 2) * MR * k];
                // SAFETY: this function runs only where AVX-512F is; the caller checked the
                // reach; `ap` holds two panels.
                let [lo, hi] = unsafe { x86::direct_avx512_twelve(ap, k, xs, taps) };
                store(&lo, c, ldc, (panel, a.m), (q0, width), bias, then);
                store(&hi, c, ldc, (panel + 1, a.m), (q0, width), bias, then);
                panel += 2;
            } else {
                let ap = &a.data[panel * MR * k..(panel + 1) * MR * k];
                // SAFETY: as above, one panel.
                let acc = unsafe { x86::direct_avx512(ap, xs, taps) };
                store(&acc, c, ldc, (panel, a.m), (q0, width), bias, then);
                panel += 1;
            }
        }
        q0 += 32;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn direct_avx2<F: Fn(f32) -> f32 + Copy>(
    a: &PackedA,
    x: &[f32],
    taps: &[u32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    then: F,
) {
    direct_blocked::<16, F>(a, x, taps, n, bias, c, ldc, then, |ap, x, t| {
        // SAFETY: this function runs only where AVX2 is; the caller checked the reach.
        unsafe { x86::direct_avx2(ap, x, t) }
    })
}

/// The direct convolution in blocks of [`MR`] output channels × `NR` pixels; `block(ap, x,
/// taps)` computes `acc[i][j] = Σ_kk ap[kk·MR + i] · x[taps[kk] + j]` in order.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn direct_blocked<const NR: usize, F: Fn(f32) -> f32 + Copy>(
    a: &PackedA,
    x: &[f32],
    taps: &[u32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    then: F,
    block: impl Fn(&[f32], &[f32], &[u32]) -> [[f32; NR]; MR],
) {
    let k = a.k;
    let panels = a.m.div_ceil(MR);
    let mut q0 = 0;
    while q0 < n {
        let width = NR.min(n - q0);
        let xs = &x[q0..];
        for panel in 0..panels {
            let ap = &a.data[panel * MR * k..(panel + 1) * MR * k];
            let acc = block(ap, xs, taps);
            store(&acc, c, ldc, (panel, a.m), (q0, width), bias, then);
        }
        q0 += NR;
    }
}

/// A depthwise convolution (one input channel per output channel) computed directly: `c[q] =
/// then(Σ_{kk in order} w[kk] · x[q + taps[kk]] + bias)` for `q < n` — the sums of every other
/// form, vectorized over pixels alone (no output channels to block).
#[allow(clippy::too_many_arguments)]
pub fn depthwise_direct<F: Fn(f32) -> f32 + Copy>(
    path: KernelPath,
    w: &[f32],
    x: &[f32],
    taps: &[u32],
    n: usize,
    bias: Option<f32>,
    c: &mut [f32],
    then: F,
) {
    assert!(w.len() == taps.len() && c.len() >= n);
    let last = taps.iter().max().map_or(0, |t| *t as usize);
    let reach = |nr: usize| n.div_ceil(nr) * nr + last;
    match path {
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx512 if KernelPath::Avx512.available() => {
            assert!(x.len() >= reach(128));
            // SAFETY: the CPU has AVX-512F (checked just above).
            unsafe { depthwise_avx512(w, x, taps, n, bias, c, then) }
        }
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx2 | KernelPath::Avx512 if KernelPath::Avx2.available() => {
            assert!(x.len() >= reach(64));
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { depthwise_avx2(w, x, taps, n, bias, c, then) }
        }
        _ => {
            assert!(x.len() >= reach(32));
            depthwise_blocked::<32, F>(w, x, taps, n, bias, c, then)
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn depthwise_avx512<F: Fn(f32) -> f32 + Copy>(
    w: &[f32],
    x: &[f32],
    taps: &[u32],
    n: usize,
    bias: Option<f32>,
    c: &mut [f32],
    then: F,
) {
    depthwise_blocked::<128, F>(w, x, taps, n, bias, c, then)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn depthwise_avx2<F: Fn(f32) -> f32 + Copy>(
    w: &[f32],
    x: &[f32],
    taps: &[u32],
    n: usize,
    bias: Option<f32>,
    c: &mut [f32],
    then: F,
) {
    depthwise_blocked::<64, F>(w, x, taps, n, bias, c, then)
}

/// Blocks of `NR` pixels in plain Rust, vectorized by the compiler for the instruction set of
/// the function it is inlined into: separate multiplies and adds (Rust never fuses them), each
/// lane its own sum in tap order.
#[inline(always)]
fn depthwise_blocked<const NR: usize, F: Fn(f32) -> f32 + Copy>(
    w: &[f32],
    x: &[f32],
    taps: &[u32],
    n: usize,
    bias: Option<f32>,
    c: &mut [f32],
    then: F,
) {
    let mut q0 = 0;
    while q0 < n {
        let width = NR.min(n - q0);
        let mut acc = [0.0f32; NR];
        for (wk, t) in w.iter().zip(taps) {
            let xs: &[f32; NR] = x[q0 + *t as usize..][..NR].try_into().unwrap_or(&[0.0; NR]);
            for (a, v) in acc.iter_mut().zip(xs) {
                *a += *wk * *v;
            }
        }
        for (o, a) in c[q0..q0 + width].iter_mut().zip(&acc) {
            *o = then(match bias {
                Some(b) => *a + b,
                None => *a,
            });
        }
        q0 += NR;
    }
}

/// The maximum over taps, computed directly: `c[q] = max over kk in order of x[q + taps[kk]]`
/// for `q < n`, each step `if v > m { m = v }` from −∞ (the first of equal values kept, a NaN
/// never taken) — a pool's rule, vectorized over pixels; padding laid out as −∞ is never taken,
/// as if skipped.
pub fn max_direct(path: KernelPath, x: &[f32], taps: &[u32], n: usize, c: &mut [f32]) {
    assert!(c.len() >= n);
    let last = taps.iter().max().map_or(0, |t| *t as usize);
    let reach = |nr: usize| n.div_ceil(nr) * nr + last;
    match path {
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx512 if KernelPath::Avx512.available() => {
            assert!(x.len() >= reach(128));
            // SAFETY: the CPU has AVX-512F (checked just above).
            unsafe { max_avx512(x, taps, n, c) }
        }
        #[cfg(target_arch = "x86_64")]
        KernelPath::Avx2 | KernelPath::Avx512 if KernelPath::Avx2.available() => {
            assert!(x.len() >= reach(64));
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { max_avx2(x, taps, n, c) }
        }
        _ => {
            assert!(x.len() >= reach(32));
            max_blocked::<32>(x, taps, n, c)
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn max_avx512(x: &[f32], taps: &[u32], n: usize, c: &mut [f32]) {
    max_blocked::<128>(x, taps, n, c)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn max_avx2(x: &[f32], taps: &[u32], n: usize, c: &mut [f32]) {
    max_blocked::<64>(x, taps, n, c)
}

#[inline(always)]
fn max_blocked<const NR: usize>(x: &[f32], taps: &[u32], n: usize, c: &mut [f32]) {
    let mut q0 = 0;
    while q0 < n {
        let width = NR.min(n - q0);
        let mut acc = [f32::NEG_INFINITY; NR];
        for t in taps {
            let xs: &[f32; NR] = x[q0 + *t as usize..][..NR]
                .try_into()
                .unwrap_or(&[f32::NEG_INFINITY; NR]);
            for (m, v) in acc.iter_mut().zip(xs) {
                *m = if *v > *m { *v } else { *m };
            }
        }
        c[q0..q0 + width].copy_from_slice(&acc[..width]);
        q0 += NR;
    }
}

/// A direct block in plain Rust.
fn direct_portable(ap: &[f32], x: &[f32], taps: &[u32]) -> [[f32; 8]; MR] {
    let mut acc = [[0.0f32; 8]; MR];
    for (kk, t) in taps.iter().enumerate() {
        let xs = &x[*t as usize..*t as usize + 8];
        let arow = &ap[kk * MR..kk * MR + MR];
        for (sums, w) in acc.iter_mut().zip(arow) {
            for (s, v) in sums.iter_mut().zip(xs) {
                // The product rounded, then the sum: never fused.
                *s += *w * *v;
            }
        }
    }
    acc
}

/// A block in plain Rust (other targets; the tests compare it with the others).
fn block_portable<const NR: usize>(ap: &[f32], b: &[f32], k: usize) -> [[f32; NR]; MR] {
    let mut acc = [[0.0f32; NR]; MR];
    for kk in 0..k {
        let brow = &b[kk * COLUMN_ALIGN..kk * COLUMN_ALIGN + NR];
        let arow = &ap[kk * MR..kk * MR + MR];
        for (sums, x) in acc.iter_mut().zip(arow) {
            for (s, y) in sums.iter_mut().zip(brow) {
                // The product rounded, then the sum: never fused.
                *s += *x * *y;
            }
        }
    }
    acc
}

/// The x86-64 blocks: explicit multiplies and adds (`mulps` then `addps`), never `vfmadd`.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{COLUMN_ALIGN as LDB, MR};
    use std::arch::x86_64::*;

    /// SAFETY: the CPU has AVX2; `ap` holds `k·MR` values, `b` at least `(k−1)·16 + 16`.
    #[target_feature(enable = "avx2")]
    pub unsafe fn block_avx2(ap: &[f32], b: &[f32], k: usize) -> [[f32; 16]; MR] {
        let bp = b.as_ptr();
        // SAFETY: within the lengths the caller guarantees.
        let row = |kk: usize| unsafe {
            let p = bp.add(kk * LDB);
            [_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8))]
        };
        // SAFETY: the caller's guarantees.
        unsafe { rows_avx2(ap, k, row) }
    }

    /// Two panels at once: `ap` holds two panels of `k·MR` values; as `direct_avx512`.
    ///
    /// SAFETY: the CPU has AVX-512F; `x` holds at least `max(taps) + 32` values.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn direct_avx512_twelve(
        ap: &[f32],
        k: usize,
        x: &[f32],
        taps: &[u32],
    ) -> [[[f32; 32]; MR]; 2] {
        let mut acc = [[_mm512_setzero_ps(); 2]; 2 * MR];
        let (a0, a1, xp) = (ap.as_ptr(), ap[k * MR..].as_ptr(), x.as_ptr());
        for (kk, t) in taps.iter().enumerate() {
            // SAFETY: within the lengths the caller guarantees.
            unsafe {
                let p = xp.add(*t as usize);
                let x0 = _mm512_loadu_ps(p);
                let x1 = _mm512_loadu_ps(p.add(16));
                let (r0, r1) = (a0.add(kk * MR), a1.add(kk * MR));
                for (i, sums) in acc.iter_mut().enumerate() {
                    let w = if i < MR { *r0.add(i) } else { *r1.add(i - MR) };
                    let w = _mm512_set1_ps(w);
                    sums[0] = _mm512_add_ps(sums[0], _mm512_mul_ps(w, x0));
                    sums[1] = _mm512_add_ps(sums[1], _mm512_mul_ps(w, x1));
                }
            }
        }
        let mut out = [[[0.0f32; 32]; MR]; 2];
        for (i, sums) in acc.iter().enumerate() {
            let o = &mut out[i / MR][i % MR];
            // SAFETY: `o` holds 32 values.
            unsafe {
                _mm512_storeu_ps(o.as_mut_ptr(), sums[0]);
                _mm512_storeu_ps(o.as_mut_ptr().add(16), sums[1]);
            }
        }
        out
    }

    /// SAFETY: the CPU has AVX-512F; `ap` holds `taps.len()·MR` values, `x` at least
    /// `max(taps) + 32`.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn direct_avx512(ap: &[f32], x: &[f32], taps: &[u32]) -> [[f32; 32]; MR] {
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        let (a, xp) = (ap.as_ptr(), x.as_ptr());
        for (kk, t) in taps.iter().enumerate() {
            // SAFETY: within the lengths the caller guarantees.
            unsafe {
                let p = xp.add(*t as usize);
                // The next block's values of this tap: many taps are many streams, more than
                // the hardware prefetchers follow.
                _mm_prefetch::<_MM_HINT_T0>(p.add(32) as *const i8);
                _mm_prefetch::<_MM_HINT_T0>(p.add(48) as *const i8);
                let x0 = _mm512_loadu_ps(p);
                let x1 = _mm512_loadu_ps(p.add(16));
                let row = a.add(kk * MR);
                for (i, sums) in acc.iter_mut().enumerate() {
                    let w = _mm512_set1_ps(*row.add(i));
                    sums[0] = _mm512_add_ps(sums[0], _mm512_mul_ps(w, x0));
                    sums[1] = _mm512_add_ps(sums[1], _mm512_mul_ps(w, x1));
                }
            }
        }
        let mut out = [[0.0f32; 32]; MR];
        for (o, sums) in out.iter_mut().zip(&acc) {
            // SAFETY: `o` holds 32 values.
            unsafe {
                _mm512_storeu_ps(o.as_mut_ptr(), sums[0]);
                _mm512_storeu_ps(o.as_mut_ptr().add(16), sums[1]);
            }
        }
        out
    }

    /// SAFETY: the CPU has AVX2; `ap` holds `taps.len()·MR` values, `x` at least
    /// `max(taps) + 16`.
    #[target_feature(enable = "avx2")]
    pub unsafe fn direct_avx2(ap: &[f32], x: &[f32], taps: &[u32]) -> [[f32; 16]; MR] {
        let xp = x.as_ptr();
        // SAFETY: within the lengths the caller guarantees.
        let row = |kk: usize| unsafe {
            let p = xp.add(taps[kk] as usize);
            [_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8))]
        };
        // SAFETY: the caller's guarantees.
        unsafe { rows_avx2(ap, taps.len(), row) }
    }

    /// [`MR`] rows × 16 columns (two 8-lane vectors): `acc[i][j] = Σ_{kk < depth, in order}
    /// ap[kk·MR + i] · row(kk)[j]`, a multiply then an add.
    ///
    /// SAFETY: the CPU has AVX2; `ap` holds `depth·MR` values; `row` reads only what its caller
    /// guarantees.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn rows_avx2(
        ap: &[f32],
        depth: usize,
        row: impl Fn(usize) -> [__m256; 2],
    ) -> [[f32; 16]; MR] {
        assert!(ap.len() >= depth * MR);
        let mut acc = [[_mm256_setzero_ps(); 2]; MR];
        let a = ap.as_ptr();
        for kk in 0..depth {
            let [x0, x1] = row(kk);
            // SAFETY: within `ap` (asserted above).
            let w = unsafe { a.add(kk * MR) };
            for (i, sums) in acc.iter_mut().enumerate() {
                // SAFETY: as above.
                let x = unsafe { _mm256_broadcast_ss(&*w.add(i)) };
                sums[0] = _mm256_add_ps(sums[0], _mm256_mul_ps(x, x0));
                sums[1] = _mm256_add_ps(sums[1], _mm256_mul_ps(x, x1));
            }
        }
        let mut out = [[0.0f32; 16]; MR];
        for (o, sums) in out.iter_mut().zip(&acc) {
            // SAFETY: `o` holds 16 values.
            unsafe {
                _mm256_storeu_ps(o.as_mut_ptr(), sums[0]);
                _mm256_storeu_ps(o.as_mut_ptr().add(8), sums[1]);
            }
        }
        out
    }

    /// SAFETY: `ap` holds `taps.len()·MR` values, `x` at least `max(taps) + 8` (SSE2 is
    /// x86-64's baseline).
    #[inline(always)]
    pub unsafe fn direct_sse2(ap: &[f32], x: &[f32], taps: &[u32]) -> [[f32; 8]; MR] {
        let xp = x.as_ptr();
        // SAFETY: within the lengths the caller guarantees.
        let row = |kk: usize| unsafe {
            let p = xp.add(taps[kk] as usize);
            [_mm_loadu_ps(p), _mm_loadu_ps(p.add(4))]
        };
        // SAFETY: the caller's guarantees.
        unsafe { rows_sse2(ap, taps.len(), row) }
    }

    /// [`MR`] rows × 8 columns (two 4-lane vectors), as `rows_avx2`.
    ///
    /// SAFETY: `ap` holds `depth·MR` values; `row` reads only what its caller guarantees.
    #[inline(always)]
    unsafe fn rows_sse2(
        ap: &[f32],
        depth: usize,
        row: impl Fn(usize) -> [__m128; 2],
    ) -> [[f32; 8]; MR] {
        assert!(ap.len() >= depth * MR);
        // SAFETY: SSE2 is always there on x86-64.
        let mut acc = [[unsafe { _mm_setzero_ps() }; 2]; MR];
        let a = ap.as_ptr();
        for kk in 0..depth {
            let [x0, x1] = row(kk);
            for (i, sums) in acc.iter_mut().enumerate() {
                // SAFETY: within `ap` (asserted above); SSE2 is x86-64's baseline.
                unsafe {
                    let x = _mm_set1_ps(*a.add(kk * MR + i));
                    sums[0] = _mm_add_ps(sums[0], _mm_mul_ps(x, x0));
                    sums[1] = _mm_add_ps(sums[1], _mm_mul_ps(x, x1));
                }
            }
        }
        let mut out = [[0.0f32; 8]; MR];
        for (o, sums) in out.iter_mut().zip(&acc) {
            // SAFETY: `o` holds 8 values.
            unsafe {
                _mm_storeu_ps(o.as_mut_ptr(), sums[0]);
                _mm_storeu_ps(o.as_mut_ptr().add(4), sums[1]);
            }
        }
        out
    }

    /// Two panels at once (12 rows × 32 columns): `ap` holds two panels of `k·MR` values.
    ///
    /// SAFETY: the CPU has AVX-512F; `b0` and `b1` hold `k·16` values each.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn block_avx512_twelve(
        ap: &[f32],
        b0: &[f32],
        b1: &[f32],
        k: usize,
    ) -> [[[f32; 32]; MR]; 2] {
        let mut acc = [[_mm512_setzero_ps(); 2]; 2 * MR];
        let (a0, a1, p0, p1) = (ap.as_ptr(), ap[k * MR..].as_ptr(), b0.as_ptr(), b1.as_ptr());
        for kk in 0..k {
            // SAFETY: within the lengths the caller guarantees.
            unsafe {
                let x0 = _mm512_loadu_ps(p0.add(kk * LDB));
                let x1 = _mm512_loadu_ps(p1.add(kk * LDB));
                let (r0, r1) = (a0.add(kk * MR), a1.add(kk * MR));
                for (i, sums) in acc.iter_mut().enumerate() {
                    let w = if i < MR { *r0.add(i) } else { *r1.add(i - MR) };
                    let w = _mm512_set1_ps(w);
                    sums[0] = _mm512_add_ps(sums[0], _mm512_mul_ps(w, x0));
                    sums[1] = _mm512_add_ps(sums[1], _mm512_mul_ps(w, x1));
                }
            }
        }
        let mut out = [[[0.0f32; 32]; MR]; 2];
        for (i, sums) in acc.iter().enumerate() {
            let o = &mut out[i / MR][i % MR];
            // SAFETY: `o` holds 32 values.
            unsafe {
                _mm512_storeu_ps(o.as_mut_ptr(), sums[0]);
                _mm512_storeu_ps(o.as_mut_ptr().add(16), sums[1]);
            }
        }
        out
    }

    /// SAFETY: the CPU has AVX-512F; `ap` holds `k·MR` values, `b0` and `b1` `k·16` each.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn block_avx512(ap: &[f32], b0: &[f32], b1: &[f32], k: usize) -> [[f32; 32]; MR] {
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        let (a, p0, p1) = (ap.as_ptr(), b0.as_ptr(), b1.as_ptr());
        for kk in 0..k {
            // SAFETY: within the lengths the caller guarantees.
            unsafe {
                let x0 = _mm512_loadu_ps(p0.add(kk * LDB));
                let x1 = _mm512_loadu_ps(p1.add(kk * LDB));
                let row = a.add(kk * MR);
                for (i, sums) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_ps(*row.add(i));
                    // The product rounded, then the sum: never fused.
                    sums[0] = _mm512_add_ps(sums[0], _mm512_mul_ps(x, x0));
                    sums[1] = _mm512_add_ps(sums[1], _mm512_mul_ps(x, x1));
                }
            }
        }
        let mut out = [[0.0f32; 32]; MR];
        for (o, sums) in out.iter_mut().zip(&acc) {
            // SAFETY: `o` holds 32 values.
            unsafe {
                _mm512_storeu_ps(o.as_mut_ptr(), sums[0]);
                _mm512_storeu_ps(o.as_mut_ptr().add(16), sums[1]);
            }
        }
        out
    }

    /// SAFETY: `ap` holds `k·MR` values, `b` at least `(k−1)·16 + 8` (SSE2 is x86-64's
    /// baseline).
    #[inline(always)]
    pub unsafe fn block_sse2(ap: &[f32], b: &[f32], k: usize) -> [[f32; 8]; MR] {
        let bp = b.as_ptr();
        // SAFETY: within the lengths the caller guarantees.
        let row = |kk: usize| unsafe {
            let p = bp.add(kk * LDB);
            [_mm_loadu_ps(p), _mm_loadu_ps(p.add(4))]
        };
        // SAFETY: the caller's guarantees.
        unsafe { rows_sse2(ap, k, row) }
    }
}

/// Rounds `n` up to a multiple of [`COLUMN_ALIGN`].
pub fn aligned(n: usize) -> usize {
    n.div_ceil(COLUMN_ALIGN) * COLUMN_ALIGN
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for p in 0..n {
                let mut acc = 0.0f32;
                for kk in 0..k {
                    acc += a[i * k + kk] * b[kk * n + p];
                }
                c[i * n + p] = acc;
            }
        }
        c
    }

    #[test]
    fn every_path_gives_the_bits_of_the_plain_loop() {
        // Values with many significant bits, so any reordering or fusing would show.
        let (m, k, n) = (7, 301, 45);
        let a: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 1013) as f32 / 97.3 - 5.1)
            .collect();
        let b: Vec<f32> = (0..k * n)
            .map(|i| ((i * 104729) % 997) as f32 / 13.7 - 36.0)
            .collect();
        let want = reference(&a, &b, m, k, n);
        let packed_b = PackedB::pack(&b, k, n, n);
        let packed = PackedA::pack(&a, m, k, k);
        for path in KernelPath::all_available() {
            let mut c = vec![f32::NAN; m * n];
            gemm(path, &packed, &packed_b, None, &mut c, n);
            let same = c.iter().zip(&want).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "{} differs from the plain loop", path.name());
        }
    }
}
