//! The operators besides the matrix product, each one fixed sequence of float32 operations per
//! output element (see `kernels` for why that makes the bits independent of the CPU).

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use crate::kernels::{self, KernelPath, PackedA, PackedB};

/// Memory reused from run to run: one unfolded row, and the packed right-hand matrix.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    row: Vec<f32>,
    b: PackedB,
}

/// Geometry of a 2-D convolution or pooling window over NCHW data (one image).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub dilation: [usize; 2],
    /// Padding before (top, left) and after (bottom, right).
    pub pad_begin: [usize; 2],
    pub pad_end: [usize; 2],
    pub out_height: usize,
    pub out_width: usize,
}

impl Window {
    /// The input row and column of output (oy, ox) and window tap (ky, kx), if inside.
    #[inline(always)]
    fn source(&self, oy: usize, ox: usize, ky: usize, kx: usize) -> Option<(usize, usize)> {
        let iy = (oy * self.stride[0] + ky * self.dilation[0]).checked_sub(self.pad_begin[0])?;
        let ix = (ox * self.stride[1] + kx * self.dilation[1]).checked_sub(self.pad_begin[1])?;
        (iy < self.height && ix < self.width).then_some((iy, ix))
    }

    /// The output columns `lo..hi` whose kernel column `kx` falls inside the input.
    fn columns_inside(&self, kx: usize) -> (usize, usize) {
        let offset = kx * self.dilation[1];
        let s = self.stride[1];
        // ix = ox·s + offset − pad ≥ 0  ⇔  ox ≥ ceil((pad − offset) / s)
        let lo = self.pad_begin[1].saturating_sub(offset).div_ceil(s);
        // ix < width  ⇔  ox·s < width + pad − offset
        let hi = (self.width + self.pad_begin[1])
            .checked_sub(offset)
            .map_or(0, |limit| limit.div_ceil(s));
        (
            lo.min(self.out_width),
            hi.min(self.out_width).max(lo.min(self.out_width)),
        )
    }

    /// Whether tap (ky, kx) of output (oy, ox) falls inside the padded input.
    #[inline(always)]
    fn inside_padding(&self, oy: usize, ox: usize, ky: usize, kx: usize) -> bool {
        let py = oy * self.stride[0] + ky * self.dilation[0];
        let px = ox * self.stride[1] + kx * self.dilation[1];
        py < self.height + self.pad_begin[0] + self.pad_end[0]
            && px < self.width + self.pad_begin[1] + self.pad_end[1]
    }

    pub fn out_pixels(&self) -> usize {
        self.out_height * self.out_width
    }
}

/// A convolution: per group, weights packed as `out_per_group × (in_per_group·kh·kw)`.
#[derive(Debug, Clone)]
pub struct Conv {
    pub window: Window,
    pub groups: usize,
    pub out_channels: usize,
    pub weights: Vec<PackedA>,
    pub bias: Option<Vec<f32>>,
}

impl Conv {
    /// `y` (out_channels × out pixels) from `x` (channels × height × width), using `scratch`
    /// for the unfolded input.
    pub fn run(&self, path: KernelPath, x: &[f32], y: &mut [f32], scratch: &mut Scratch) {
        let w = &self.window;
        let in_per_group = w.channels / self.groups;
        let out_per_group = self.out_channels / self.groups;
        let pixels = w.out_pixels();
        let taps = w.kernel[0] * w.kernel[1];
        let depth = in_per_group * taps;
        scratch.row.clear();
        scratch.row.resize(pixels, 0.0);
        for (g, packed) in self.weights.iter().enumerate() {
            scratch.b.reset(depth, pixels);
            // Unfold: row (ci, ky, kx), column = output pixel; zeros outside the input.
            for ci in 0..in_per_group {
                let channel =
                    &x[(g * in_per_group + ci) * w.height * w.width..][..w.height * w.width];
                for ky in 0..w.kernel[0] {
                    for kx in 0..w.kernel[1] {
                        let row = ci * taps + ky * w.kernel[1] + kx;
                        let dst = &mut scratch.row;
                        let (lo, hi) = w.columns_inside(kx);
                        for oy in 0..w.out_height {
                            let seg = &mut dst[oy * w.out_width..(oy + 1) * w.out_width];
                            let iy = (oy * w.stride[0] + ky * w.dilation[0])
                                .checked_sub(w.pad_begin[0])
                                .filter(|iy| *iy < w.height);
                            let Some(iy) = iy.filter(|_| lo < hi) else {
                                seg.fill(0.0);
                                continue;
                            };
                            seg[..lo].fill(0.0);
                            seg[hi..].fill(0.0);
                            let src = &channel[iy * w.width..(iy + 1) * w.width];
                            // Input column of output column `lo`.
                            let first = lo * w.stride[1] + kx * w.dilation[1] - w.pad_begin[1];
                            if w.stride[1] == 1 {
                                seg[lo..hi].copy_from_slice(&src[first..first + (hi - lo)]);
                            } else {
                                for (i, v) in seg[lo..hi].iter_mut().enumerate() {
                                    *v = src[first + i * w.stride[1]];
                                }
                            }
                        }
                        scratch.b.set_row(row, &scratch.row);
                    }
                }
            }
            let out = &mut y[g * out_per_group * pixels..(g + 1) * out_per_group * pixels];
            let bias = self
                .bias
                .as_ref()
                .map(|b| &b[g * out_per_group..(g + 1) * out_per_group]);
            kernels::gemm(path, packed, &scratch.b, bias, out, pixels);
        }
    }
}

/// Max or average pooling over windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoolKind {
    Max,
    /// Average; `true`: padding counts in the divisor.
    Average {
        count_include_pad: bool,
    },
}

/// Pooling of one image: the window's taps in row-major order; the maximum keeps the first of
/// equal values and ignores NaN only when a later value is larger (`v > m`); the average is the
/// ordered sum divided by the count.
pub fn pool(kind: PoolKind, w: &Window, x: &[f32], y: &mut [f32]) {
    for c in 0..w.channels {
        let channel = &x[c * w.height * w.width..][..w.height * w.width];
        for oy in 0..w.out_height {
            for ox in 0..w.out_width {
                // The maximum in float32; the average's sum in float64, divided, rounded once.
                let mut acc = f32::NEG_INFINITY;
                let mut sum = 0.0f64;
                let (mut count, mut padded) = (0usize, 0usize);
                for ky in 0..w.kernel[0] {
                    for kx in 0..w.kernel[1] {
                        if w.inside_padding(oy, ox, ky, kx) {
                            padded += 1;
                        }
                        let Some((iy, ix)) = w.source(oy, ox, ky, kx) else {
                            continue;
                        };
                        let v = channel[iy * w.width + ix];
                        count += 1;
                        match kind {
                            PoolKind::Max => {
                                if v > acc {
                                    acc = v
                                }
                            }
                            PoolKind::Average { .. } => sum += f64::from(v),
                        }
                    }
                }
                if let PoolKind::Average { count_include_pad } = kind {
                    let divisor = if count_include_pad {
                        padded.max(1) as f64
                    } else {
                        count.max(1) as f64
                    };
                    acc = (sum / divisor) as f32;
                }
                y[(c * w.out_height + oy) * w.out_width + ox] = acc;
            }
        }
    }
}

/// Global pooling of `channels` planes of `plane` values: the maximum, or the mean — summed in
/// order in float64 (exact for any plane this engine holds, unlike a float32 sum of 57 600
/// values), divided by the count in float64 and rounded once to float32.
pub fn global_pool(max: bool, channels: usize, plane: usize, x: &[f32], y: &mut [f32]) {
    for c in 0..channels {
        let values = &x[c * plane..(c + 1) * plane];
        y[c] = if max {
            values
                .iter()
                .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m })
        } else {
            (values.iter().fold(0.0f64, |s, &v| s + f64::from(v)) / plane as f64) as f32
        };
    }
}

/// An element-wise function of one value.
#[derive(Debug, Clone, PartialEq)]
pub enum Unary {
    Relu,
    LeakyRelu(f32),
    /// Clip to [min, max].
    Clip(f32, f32),
    Sigmoid,
    Tanh,
    /// Per channel `x·scale[c] + shift[c]` over planes of `plane` values (inference batch norm).
    Affine {
        scale: Vec<f32>,
        shift: Vec<f32>,
        plane: usize,
    },
}

impl Unary {
    pub fn run(&self, x: &[f32], y: &mut [f32]) {
        match self {
            Unary::Relu => map(x, y, |v| if v < 0.0 { 0.0 } else { v }),
            Unary::LeakyRelu(alpha) => map(x, y, |v| if v < 0.0 { v * alpha } else { v }),
            Unary::Clip(lo, hi) => map(x, y, |v| {
                if v < *lo {
                    *lo
                } else if v > *hi {
                    *hi
                } else {
                    v
                }
            }),
            // libm: a pure-Rust exp/tanh, the same bits on every platform.
            Unary::Sigmoid => map(x, y, |v| 1.0 / (1.0 + libm::expf(-v))),
            Unary::Tanh => map(x, y, libm::tanhf),
            Unary::Affine {
                scale,
                shift,
                plane,
            } => {
                for (c, (xs, ys)) in x.chunks(*plane).zip(y.chunks_mut(*plane)).enumerate() {
                    let (a, b) = (scale[c % scale.len()], shift[c % shift.len()]);
                    for (o, v) in ys.iter_mut().zip(xs) {
                        *o = *v * a + b;
                    }
                }
            }
        }
    }
}

#[inline(always)]
fn map(x: &[f32], y: &mut [f32], f: impl Fn(f32) -> f32) {
    for (o, v) in y.iter_mut().zip(x) {
        *o = f(*v);
    }
}

/// An element-wise function of two values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Binary {
    Add,
    Sub,
    Mul,
    Div,
}

impl Binary {
    #[inline(always)]
    fn apply(self, a: f32, b: f32) -> f32 {
        match self {
            Binary::Add => a + b,
            Binary::Sub => a - b,
            Binary::Mul => a * b,
            Binary::Div => a / b,
        }
    }
}

/// A broadcast element-wise operation: `out_shape`, and the strides of each operand over it
/// (0 where the operand is broadcast).
#[derive(Debug, Clone, PartialEq)]
pub struct Broadcast {
    pub op: Binary,
    pub out_shape: Vec<usize>,
    pub a_strides: Vec<usize>,
    pub b_strides: Vec<usize>,
}

impl Broadcast {
    pub fn run(&self, a: &[f32], b: &[f32], y: &mut [f32]) {
        let rank = self.out_shape.len();
        let mut index = vec![0usize; rank];
        let (mut ia, mut ib) = (0usize, 0usize);
        for o in y.iter_mut() {
            *o = self.op.apply(a[ia], b[ib]);
            // Next index, odometer style, keeping the operands' offsets.
            for d in (0..rank).rev() {
                index[d] += 1;
                ia += self.a_strides[d];
                ib += self.b_strides[d];
                if index[d] < self.out_shape[d] {
                    break;
                }
                ia -= self.a_strides[d] * index[d];
                ib -= self.b_strides[d] * index[d];
                index[d] = 0;
            }
        }
    }
}

/// A fully connected product: `y[r][m] = alpha·(Σ_k x[r][k]·w[k][m]) + beta·c` with `w` given
/// as a `k × ldw` row-major matrix (columns past `m` zero).
#[derive(Debug, Clone)]
pub struct Dense {
    pub rows: usize,
    pub depth: usize,
    pub columns: usize,
    /// B packed, when constant.
    pub weights: Option<PackedB>,
    pub transpose_a: bool,
    pub transpose_b: bool,
    pub alpha: f32,
    pub beta: f32,
    /// `c` broadcast to rows × columns, when given.
    pub bias: Option<Broadcast>,
}

impl Dense {
    /// `x` is A as stored (rows × depth, or depth × rows with transpose_a); `b` is B as stored
    /// when the weights are not constant; `c` the bias operand.
    pub fn run(
        &self,
        path: KernelPath,
        x: &[f32],
        b: Option<&[f32]>,
        c: Option<&[f32]>,
        y: &mut [f32],
        scratch: &mut Scratch,
    ) {
        let (m, k, n) = (self.rows, self.depth, self.columns);
        let a_rows: Vec<f32> = if self.transpose_a {
            (0..m * k).map(|i| x[(i % k) * m + i / k]).collect()
        } else {
            x[..m * k].to_vec()
        };
        let packed = PackedA::pack(&a_rows, m, k, k);
        let weights = match &self.weights {
            Some(w) => w,
            None => {
                let b = b.unwrap_or(&[]);
                scratch.b.reset(k, n);
                scratch.row.clear();
                scratch.row.resize(n, 0.0);
                for kk in 0..k {
                    for col in 0..n {
                        scratch.row[col] = if self.transpose_b {
                            b[col * k + kk]
                        } else {
                            b[kk * n + col]
                        };
                    }
                    scratch.b.set_row(kk, &scratch.row);
                }
                &scratch.b
            }
        };
        kernels::gemm(path, &packed, weights, None, y, n);
        if self.alpha != 1.0 {
            for v in y[..m * n].iter_mut() {
                *v *= self.alpha;
            }
        }
        if let (Some(bias), Some(c)) = (&self.bias, c) {
            // beta·c broadcast to m × n (beta = 1 multiplies nothing), then added.
            let mut expanded = vec![0.0f32; m * n];
            expand(bias, c, &mut expanded);
            for (v, e) in y[..m * n].iter_mut().zip(&expanded) {
                let term = if self.beta == 1.0 { *e } else { self.beta * *e };
                *v += term;
            }
        }
    }
}

/// `c` broadcast to the shape of `bias` through its `b_strides` (a copy, no arithmetic).
fn expand(bias: &Broadcast, c: &[f32], out: &mut [f32]) {
    let rank = bias.out_shape.len();
    let mut index = vec![0usize; rank];
    let mut ic = 0usize;
    for o in out.iter_mut() {
        *o = c[ic];
        for d in (0..rank).rev() {
            index[d] += 1;
            ic += bias.b_strides[d];
            if index[d] < bias.out_shape[d] {
                break;
            }
            ic -= bias.b_strides[d] * index[d];
            index[d] = 0;
        }
    }
}

/// Concatenation: each input is `outer` blocks of `inner` values, written side by side.
pub fn concat(parts: &[(&[f32], usize)], outer: usize, y: &mut [f32]) {
    let mut at = 0;
    for o in 0..outer {
        for (data, inner) in parts {
            y[at..at + inner].copy_from_slice(&data[o * inner..(o + 1) * inner]);
            at += inner;
        }
    }
}
