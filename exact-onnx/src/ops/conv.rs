//! Conv: 2-D convolution (grouped, strided, dilated, padded explicitly or SAME), as the matrix
//! product of its packed weights and its unfolded input (`kernels::gemm`), image by image.

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use std::sync::Arc;

use super::elementwise::Unary;
use super::{Ctx, Kernel, Scratch};
use crate::compile::{Compiler, Node, Value};
use crate::kernels::{self, KernelPath, PackedA, PackedB};
use crate::{MAX_TENSOR_VALUES, Result};

/// Geometry of a 2-D convolution or pooling window over NCHW data (one image).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Window {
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
    pub fn source(&self, oy: usize, ox: usize, ky: usize, kx: usize) -> Option<(usize, usize)> {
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
    pub fn inside_padding(&self, oy: usize, ox: usize, ky: usize, kx: usize) -> bool {
        let py = oy * self.stride[0] + ky * self.dilation[0];
        let px = ox * self.stride[1] + kx * self.dilation[1];
        py < self.height + self.pad_begin[0] + self.pad_end[0]
            && px < self.width + self.pad_begin[1] + self.pad_end[1]
    }

    pub fn out_pixels(&self) -> usize {
        self.out_height * self.out_width
    }
}

/// A convolution's weights, per group, in the form its products run in (the same sums either
/// way: each output value is `Σ w·x` over (input channel, kernel row, kernel column) in order,
/// then `+ bias`, then the fused activation).
#[derive(Debug, Clone)]
pub(crate) enum Weights {
    /// `out_per_group × depth` on the left, the unfolded input (depth × pixels) on the right:
    /// for outputs of many pixels.
    Rows(Vec<PackedA>),
    /// `depth × out_per_group` on the right, the unfolded input transposed (pixels × depth) on
    /// the left: for outputs of few pixels and many channels (the product's blocks fill up).
    Columns(Vec<PackedB>),
    /// `out_per_group × depth` on the left, the input itself on the right, laid out once so
    /// that neighbouring output pixels read neighbouring values (`kernels::conv_direct`): no
    /// unfolding, for outputs of wide rows.
    Direct(Vec<PackedA>, Direct),
    /// One input channel per output channel (a depthwise convolution): each channel's taps'
    /// weights, the input laid out as for `Direct` one channel at a time.
    Depthwise(Vec<f32>, Direct),
}

/// How a convolution's products run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Form {
    Rows,
    Columns,
    Direct,
    Depthwise,
}

/// The input of a direct convolution, per group: the zero-padded input split by row and column
/// phase (`row mod stride`, `column mod stride`), so that output pixel `(oy, ox)` of tap
/// `(ci, ky, kx)` reads `oy·row_len + ox + taps[(ci, ky, kx)]`: neighbouring pixels, even across
/// output rows, read neighbouring values. The output is computed on the grid of `out_height ×
/// row_len` pixels (the columns past `out_width` are dropped).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Direct {
    /// Row and column strides: the number of phases of each.
    phases: [usize; 2],
    /// Rows and values per row of each phase's plane.
    rows: usize,
    pub row_len: usize,
    /// Where tap (ci, ky, kx) of output pixel (0, 0) reads.
    pub taps: Vec<u32>,
}

/// Values read past the end of the laid-out input by the last block (the widest is 128).
const SLACK: usize = 256;

impl Direct {
    pub fn new(w: &Window, in_per_group: usize) -> Option<Direct> {
        let phases = w.stride;
        // The padded input, or as far as the last window reaches (a pool's ceil mode).
        let extent = |d: usize, size: usize, out: usize| {
            let padded = size + w.pad_begin[d] + w.pad_end[d];
            let reach = out.saturating_sub(1) * w.stride[d] + (w.kernel[d] - 1) * w.dilation[d] + 1;
            padded.max(reach)
        };
        let rows = extent(0, w.height, w.out_height).div_ceil(phases[0]);
        let row_len = extent(1, w.width, w.out_width).div_ceil(phases[1]);
        let plane = rows * row_len;
        let mut taps = Vec::with_capacity(in_per_group * w.kernel[0] * w.kernel[1]);
        for ci in 0..in_per_group {
            for ky in 0..w.kernel[0] {
                for kx in 0..w.kernel[1] {
                    let (r, c) = (ky * w.dilation[0], kx * w.dilation[1]);
                    let phase = (ci * phases[0] + r % phases[0]) * phases[1] + c % phases[1];
                    let at = phase * plane + (r / phases[0]) * row_len + c / phases[1];
                    taps.push(u32::try_from(at).ok()?);
                }
            }
        }
        let len = in_per_group * phases[0] * phases[1] * plane + SLACK;
        (len < u32::MAX as usize).then_some(Direct {
            phases,
            rows,
            row_len,
            taps,
        })
    }

    /// The output from values computed on the grid (rows of `row_len`, as many planes as
    /// `out` holds): each row without its columns past the output's width.
    pub fn compact(&self, w: &Window, grid: &[f32], out: &mut [f32]) {
        for (o, computed) in out
            .chunks_exact_mut(w.out_width.max(1))
            .zip(grid.chunks_exact(self.row_len.max(1)))
        {
            o.copy_from_slice(&computed[..w.out_width]);
        }
    }

    /// Values per input channel.
    pub fn len(&self) -> usize {
        self.phases[0] * self.phases[1] * self.rows * self.row_len
    }

    /// Pixels of the grid the output is computed on.
    pub fn grid(&self, w: &Window) -> usize {
        w.out_height * self.row_len
    }

    /// Lays out the `channels` planes of `x` (one group's input) into `out`, the padding 0.
    pub fn lay_out(&self, w: &Window, x: &[f32], channels: usize, out: &mut Vec<f32>) {
        self.lay_out_filled(w, x, channels, 0.0, out)
    }

    /// Lays out the `channels` planes of `x` into `out`, the padding `fill`.
    pub fn lay_out_filled(
        &self,
        w: &Window,
        x: &[f32],
        channels: usize,
        fill: f32,
        out: &mut Vec<f32>,
    ) {
        let per_channel = self.len();
        out.clear();
        out.resize(per_channel * channels + SLACK, fill);
        let (top, left) = (w.pad_begin[0], w.pad_begin[1]);
        let [sy, sx] = self.phases;
        let plane = self.rows * self.row_len;
        for ci in 0..channels {
            let src_plane = &x[ci * w.height * w.width..(ci + 1) * w.height * w.width];
            for iy in 0..w.height {
                // Padded row r = iy + top is row r / sy of row phase r mod sy.
                let r = iy + top;
                let src = &src_plane[iy * w.width..(iy + 1) * w.width];
                let row =
                    |ph: usize| ((ci * sy + r % sy) * sx + ph) * plane + (r / sy) * self.row_len;
                if sx == 1 {
                    let at = row(0) + left;
                    out[at..at + w.width].copy_from_slice(src);
                    continue;
                }
                // Padded column pc = c + left is value pc / sx of column phase pc mod sx: one
                // pass over the row, in runs of sx columns (phases 0 … sx−1, the same j).
                let head = ((sx - left % sx) % sx).min(w.width);
                for (c, v) in src[..head].iter().enumerate() {
                    let pc = c + left;
                    out[row(pc % sx) + pc / sx] = *v;
                }
                let j = (head + left) / sx;
                let body = &src[head..];
                let runs = body.len() / sx;
                let region = &mut out[row(0)..row(sx - 1) + self.row_len];
                match sx {
                    2 => deinterleave::<2>(region, plane, j, runs, body),
                    4 => deinterleave::<4>(region, plane, j, runs, body),
                    _ => {
                        for (t, run) in body.chunks_exact(sx).enumerate() {
                            for (ph, v) in run.iter().enumerate() {
                                region[ph * plane + j + t] = *v;
                            }
                        }
                    }
                }
                for (ph, v) in body[runs * sx..].iter().enumerate() {
                    region[ph * plane + j + runs] = *v;
                }
            }
        }
    }
}

/// `region[ph·plane + j + t] = src[t·S + ph]` for `t < runs`: one row's columns split into
/// their `S` phases (the phases' rows are `plane` apart in `region`).
fn deinterleave<const S: usize>(
    region: &mut [f32],
    plane: usize,
    j: usize,
    runs: usize,
    src: &[f32],
) {
    let mut rows: [&mut [f32]; S] = std::array::from_fn(|_| &mut [][..]);
    let mut rest = region;
    for r in rows.iter_mut() {
        let taken = std::mem::take(&mut rest);
        let (here, after) = taken.split_at_mut(plane.min(taken.len()));
        *r = &mut here[j..j + runs];
        rest = after;
    }
    for (t, run) in src.chunks_exact(S).take(runs).enumerate() {
        for (r, v) in rows.iter_mut().zip(run) {
            r[t] = *v;
        }
    }
}

/// A convolution, with the activation that follows it fused when nothing else reads its
/// output.
#[derive(Debug, Clone)]
pub(crate) struct Conv {
    pub window: Window,
    pub groups: usize,
    pub out_channels: usize,
    pub weights: Weights,
    pub bias: Option<Vec<f32>>,
    pub activation: Option<Unary>,
}

/// Padded work of an `m × n` product in blocks of [`kernels::MR`] × 32.
fn padded_work(m: usize, n: usize) -> usize {
    m.div_ceil(kernels::MR) * kernels::MR * n.div_ceil(32) * 32
}

impl Conv {
    /// Packs per-group weights (`out_channels × depth` rows) in the cheapest form for the
    /// window: every form computes the same sums, so the choice is one of speed only. The cost
    /// of each is its padded work plus its passes over memory, weighed as measured on the
    /// sample network's layers (`exact_run` with `EXACT_FORMS=1`): an unfolded value costs
    /// about 40 multiply-adds in rows, 200 transposed (a scattered store each), a laid-out
    /// value 8.
    pub fn pack(w: &[f32], window: &Window, groups: usize, out_channels: usize) -> Weights {
        let out_per_group = out_channels / groups;
        let in_per_group = window.channels / groups;
        let depth = in_per_group * window.kernel[0] * window.kernel[1];
        let pixels = window.out_pixels();
        let rows = padded_work(out_per_group, pixels) * depth + 40 * depth * pixels;
        let columns = padded_work(pixels, out_per_group) * depth + 200 * depth * pixels;
        let direct = Direct::new(window, in_per_group).map_or(usize::MAX, |d| {
            padded_work(out_per_group, d.grid(window)) * depth + 8 * d.len() * in_per_group
        });
        if groups == window.channels
            && out_per_group == 1
            && let Some(weights) = Conv::pack_as(Form::Depthwise, w, window, groups, out_channels)
        {
            return weights;
        }
        let form = if direct <= rows.min(columns) {
            Form::Direct
        } else if columns < rows {
            Form::Columns
        } else {
            Form::Rows
        };
        Conv::pack_as(form, w, window, groups, out_channels).unwrap_or_else(|| {
            Conv::pack_as(Form::Rows, w, window, groups, out_channels)
                .unwrap_or(Weights::Rows(Vec::new()))
        })
    }

    /// Packs the weights in `form` (`None`: a direct layout too large to index).
    pub fn pack_as(
        form: Form,
        w: &[f32],
        window: &Window,
        groups: usize,
        out_channels: usize,
    ) -> Option<Weights> {
        let out_per_group = out_channels / groups;
        let depth = window.channels / groups * window.kernel[0] * window.kernel[1];
        let rows = w.chunks(out_per_group * depth).take(groups);
        Some(match form {
            Form::Depthwise if window.channels == groups && out_per_group == 1 => {
                Weights::Depthwise(w.to_vec(), Direct::new(window, 1)?)
            }
            Form::Depthwise => return None,
            Form::Direct => Weights::Direct(
                rows.map(|g| PackedA::pack(g, out_per_group, depth, depth))
                    .collect(),
                Direct::new(window, window.channels / groups)?,
            ),
            Form::Columns => Weights::Columns(
                rows.map(|g| {
                    let mut b = PackedB::zeroed(depth, out_per_group);
                    let mut column = vec![0.0f32; out_per_group];
                    for kk in 0..depth {
                        for (o, v) in column.iter_mut().enumerate() {
                            *v = g[o * depth + kk];
                        }
                        b.set_row(kk, &column);
                    }
                    b
                })
                .collect(),
            ),
            Form::Rows => Weights::Rows(
                rows.map(|g| PackedA::pack(g, out_per_group, depth, depth))
                    .collect(),
            ),
        })
    }

    /// Row `(ci, ky, kx)` of the unfolded input: for each output pixel, the input value its tap
    /// reads (0 outside the input).
    fn unfold_row(&self, channel: &[f32], ky: usize, kx: usize, dst: &mut [f32]) {
        let w = &self.window;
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
    }

    /// One group's unfolded input transposed (pixels × taps) into `a`, row by row: for each
    /// output pixel, the value each tap (ci, ky, kx) reads, 0 outside the input.
    fn unfold_columns(&self, x: &[f32], a: &mut PackedA) {
        let w = &self.window;
        let in_per_group = w.channels / self.groups;
        let depth = in_per_group * w.kernel[0] * w.kernel[1];
        a.reset(w.out_pixels(), depth);
        // Per tap: its offset within the channel planes and its row and column displacement.
        let mut taps = Vec::with_capacity(depth);
        for ci in 0..in_per_group {
            for ky in 0..w.kernel[0] {
                for kx in 0..w.kernel[1] {
                    taps.push((
                        ci * w.height * w.width,
                        ky * w.dilation[0],
                        kx * w.dilation[1],
                    ));
                }
            }
        }
        let mut row = vec![0.0f32; depth];
        for p in 0..w.out_pixels() {
            let (oy, ox) = (p / w.out_width, p % w.out_width);
            let (by, bx) = (oy * w.stride[0], ox * w.stride[1]);
            for (v, (plane, dy, dx)) in row.iter_mut().zip(&taps) {
                let (py, px) = (by + dy, bx + dx);
                *v = match (
                    py.checked_sub(w.pad_begin[0]),
                    px.checked_sub(w.pad_begin[1]),
                ) {
                    (Some(iy), Some(ix)) if iy < w.height && ix < w.width => {
                        x[plane + iy * w.width + ix]
                    }
                    _ => 0.0,
                };
            }
            a.set_row(p, &row);
        }
    }

    /// `y` (out_channels × out pixels) from `x` (channels × height × width), using `scratch`
    /// for the unfolded input.
    pub fn run_image(&self, path: KernelPath, x: &[f32], y: &mut [f32], scratch: &mut Scratch) {
        // The activation chosen once, so that the store loops are compiled for it.
        match self.activation {
            None => self.run_with(path, x, y, scratch, |v| v),
            Some(Unary::Relu) => self.run_with(path, x, y, scratch, |v| Unary::Relu.apply(v)),
            Some(Unary::Clip(lo, hi)) => {
                self.run_with(path, x, y, scratch, move |v| Unary::Clip(lo, hi).apply(v))
            }
            Some(f) => self.run_with(path, x, y, scratch, move |v| f.apply(v)),
        }
    }

    fn run_with<F: Fn(f32) -> f32 + Copy>(
        &self,
        path: KernelPath,
        x: &[f32],
        y: &mut [f32],
        scratch: &mut Scratch,
        then: F,
    ) {
        let w = &self.window;
        let in_per_group = w.channels / self.groups;
        let out_per_group = self.out_channels / self.groups;
        let pixels = w.out_pixels();
        let taps = w.kernel[0] * w.kernel[1];
        let depth = in_per_group * taps;
        if let Weights::Depthwise(weights, direct) = &self.weights {
            let grid = direct.grid(w);
            let plane = w.height * w.width;
            let taps = direct.taps.len();
            for g in 0..self.groups {
                direct.lay_out(w, &x[g * plane..(g + 1) * plane], 1, &mut scratch.out);
                scratch.row.clear();
                scratch.row.resize(grid, 0.0);
                kernels::depthwise_direct(
                    path,
                    &weights[g * taps..(g + 1) * taps],
                    &scratch.out,
                    &direct.taps,
                    grid,
                    self.bias.as_ref().map(|b| b[g]),
                    &mut scratch.row,
                    then,
                );
                direct.compact(w, &scratch.row, &mut y[g * pixels..(g + 1) * pixels]);
            }
            return;
        }
        if let Weights::Direct(packed, direct) = &self.weights {
            let grid = direct.grid(w);
            for (g, a) in packed.iter().enumerate() {
                let plane = w.height * w.width;
                let xs = &x[g * in_per_group * plane..][..in_per_group * plane];
                direct.lay_out(w, xs, in_per_group, &mut scratch.out);
                let bias = self
                    .bias
                    .as_ref()
                    .map(|b| &b[g * out_per_group..(g + 1) * out_per_group]);
                scratch.row.clear();
                scratch.row.resize(out_per_group * grid, 0.0);
                kernels::conv_direct(
                    path,
                    a,
                    &scratch.out,
                    &direct.taps,
                    grid,
                    bias,
                    &mut scratch.row,
                    grid,
                    then,
                );
                // The grid's rows without their columns past the output's width.
                let out = &mut y[g * out_per_group * pixels..(g + 1) * out_per_group * pixels];
                direct.compact(w, &scratch.row, out);
            }
            return;
        }
        scratch.row.clear();
        scratch.row.resize(pixels, 0.0);
        for g in 0..self.groups {
            let columns = matches!(self.weights, Weights::Columns(_));
            if columns {
                // The unfolded input transposed, pixel by pixel: few pixels, many taps.
                let xs = &x[g * in_per_group * w.height * w.width..]
                    [..in_per_group * w.height * w.width];
                self.unfold_columns(xs, &mut scratch.a);
            } else {
                scratch.b.reset(depth, pixels);
            }
            for ci in (0..in_per_group).filter(|_| !columns) {
                let channel =
                    &x[(g * in_per_group + ci) * w.height * w.width..][..w.height * w.width];
                for ky in 0..w.kernel[0] {
                    for kx in 0..w.kernel[1] {
                        let row = ci * taps + ky * w.kernel[1] + kx;
                        let mut dst = std::mem::take(&mut scratch.row);
                        self.unfold_row(channel, ky, kx, &mut dst);
                        scratch.b.set_row(row, &dst);
                        scratch.row = dst;
                    }
                }
            }
            let out = &mut y[g * out_per_group * pixels..(g + 1) * out_per_group * pixels];
            let bias = self
                .bias
                .as_ref()
                .map(|b| &b[g * out_per_group..(g + 1) * out_per_group]);
            match &self.weights {
                Weights::Rows(packed) => {
                    kernels::gemm_then(path, &packed[g], &scratch.b, bias, out, pixels, then)
                }
                Weights::Direct(..) | Weights::Depthwise(..) => {}
                Weights::Columns(packed) => {
                    // pixels × out_per_group, then transposed into place with the bias and the
                    // activation (the same single rounding of `sum + bias`).
                    scratch.out.clear();
                    scratch.out.resize(pixels * out_per_group, 0.0);
                    kernels::gemm(
                        path,
                        &scratch.a,
                        &packed[g],
                        None,
                        &mut scratch.out,
                        out_per_group,
                    );
                    for (p, sums) in scratch.out.chunks_exact(out_per_group).enumerate() {
                        for (o, s) in sums.iter().enumerate() {
                            let v = match bias {
                                Some(b) => *s + b[o],
                                None => *s,
                            };
                            out[o * pixels + p] = then(v);
                        }
                    }
                }
            }
        }
    }
}

impl Kernel for Conv {
    fn run(&self, ctx: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let w = &self.window;
        let image = w.channels * w.height * w.width;
        let result = self.out_channels * w.out_pixels();
        if image == 0 || result == 0 {
            return;
        }
        // Each image alone: its bits do not depend on the batch.
        for (x, y) in inputs[0]
            .chunks_exact(image)
            .zip(out.chunks_exact_mut(result))
        {
            self.run_image(ctx.path, x, y, &mut ctx.scratch);
        }
    }

    fn fuse(&self, activation: Unary) -> Option<Arc<dyn Kernel>> {
        self.activation.is_none().then(|| {
            Arc::new(Conv {
                activation: Some(activation),
                ..self.clone()
            }) as Arc<dyn Kernel>
        })
    }
}

/// Spatial window of a Conv or pool node over input `x` (rank 4), kernel `kernel`.
pub(crate) fn window(
    node: Node<'_>,
    x: &[usize],
    kernel: [usize; 2],
    ceil_mode: bool,
) -> Result<Window> {
    let [_, channels, height, width] = x else {
        return Err(node.unsupported(format!(
            "input of rank {}; only 2-D windows (rank-4 NCHW input) are run",
            x.len()
        )));
    };
    let pair = |name: &str| -> Result<[usize; 2]> {
        match node.ints(name).as_deref() {
            None => Ok([1, 1]),
            Some([a, b]) => Ok([node.positive(*a, name)?, node.positive(*b, name)?]),
            Some(other) => Err(node.invalid(format!("{name} {other:?}, two values expected"))),
        }
    };
    let stride = pair("strides")?;
    let dilation = pair("dilations")?;
    let extent = [
        (kernel[0] - 1) * dilation[0] + 1,
        (kernel[1] - 1) * dilation[1] + 1,
    ];
    let size = [*height, *width];
    let [sy, sx] = size;
    let [ky, kx] = extent;
    let [stride_y, stride_x] = stride;
    let auto_pad = node.string("auto_pad").unwrap_or_default();
    let (begin, end) = match auto_pad.as_str() {
        "" | "NOTSET" => match node.ints("pads").as_deref() {
            None => ([0, 0], [0, 0]),
            Some([t, l, b, r]) => (
                [node.non_negative(*t, "pad")?, node.non_negative(*l, "pad")?],
                [node.non_negative(*b, "pad")?, node.non_negative(*r, "pad")?],
            ),
            Some(other) => {
                return Err(node.invalid(format!("pads {other:?}, four values expected")));
            }
        },
        "VALID" => ([0, 0], [0, 0]),
        "SAME_UPPER" | "SAME_LOWER" => {
            let upper = auto_pad == "SAME_UPPER";
            let [(b0, e0), (b1, e1)] = [(sy, stride_y, ky), (sx, stride_x, kx)].map(|dim| {
                let (size, stride, extent) = dim;
                let out = size.div_ceil(stride);
                let total = (out.saturating_sub(1) * stride + extent).saturating_sub(size);
                let small = total / 2;
                if upper {
                    (small, total - small)
                } else {
                    (total - small, small)
                }
            });
            ([b0, b1], [e0, e1])
        }
        other => {
            return Err(node.invalid(format!("auto_pad {other:?}")));
        }
    };
    let out_size = |size: usize, begin: usize, end: usize, extent: usize, stride: usize| {
        let padded = size + begin + end;
        if padded < extent {
            return Err(node.invalid(format!(
                "a window of {extent} does not fit an input of {padded} (padded)"
            )));
        }
        let span = padded - extent;
        Ok(if ceil_mode {
            let mut o = span.div_ceil(stride) + 1;
            // The last window must start inside the input or its leading padding.
            if (o - 1) * stride >= size + begin {
                o -= 1;
            }
            o
        } else {
            span / stride + 1
        })
    };
    let out = [
        out_size(sy, begin[0], end[0], ky, stride_y)?,
        out_size(sx, begin[1], end[1], kx, stride_x)?,
    ];
    Ok(Window {
        channels: *channels,
        height: *height,
        width: *width,
        kernel,
        stride,
        dilation,
        pad_begin: begin,
        pad_end: end,
        out_height: out[0],
        out_width: out[1],
    })
}

/// Compiles Conv: weights (and bias) must be constants.
pub(crate) fn compile(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (shape, x) = c.float_input(node, 0)?;
    let (w_shape, w) = c
        .const_floats(node, 1)?
        .ok_or_else(|| node.invalid("no weights"))?;
    let [out_channels, in_per_group, kh, kw] = w_shape.as_slice() else {
        return Err(node.unsupported(format!(
            "weights of shape {w_shape:?}; 2-D convolutions only"
        )));
    };
    if let Some(declared) = node.ints("kernel_shape")
        && declared != [*kh as i64, *kw as i64]
    {
        return Err(node.invalid(format!("kernel_shape {declared:?} but weights {w_shape:?}")));
    }
    let groups = node.positive(node.int("group", 1), "group")?;
    let channels = shape.get(1).copied().unwrap_or(0);
    if *kh == 0 || *kw == 0 || channels != in_per_group * groups || out_channels % groups != 0 {
        return Err(node.invalid(format!(
            "input {shape:?}, weights {w_shape:?} and {groups} groups do not agree"
        )));
    }
    let window = window(node, &shape, [*kh, *kw], false)?;
    let bias = match c.const_floats(node, 2)? {
        None => None,
        Some((_, b)) if b.len() == *out_channels => Some(b),
        Some((s, _)) => {
            return Err(node.invalid(format!(
                "bias of shape {s:?} for {out_channels} output channels"
            )));
        }
    };
    let depth = in_per_group * kh * kw;
    let unfolded = depth.checked_mul(kernels::aligned(window.out_pixels()));
    if unfolded.is_none_or(|n| n > MAX_TENSOR_VALUES) {
        return Err(node.invalid(format!(
            "its unfolded input ({depth} × {} values) is too large",
            window.out_pixels()
        )));
    }
    if w.len() != out_channels * depth {
        return Err(node.invalid(format!("weights of shape {w_shape:?}")));
    }
    let weights = Conv::pack(&w, &window, groups, *out_channels);
    let out_shape = vec![
        shape.first().copied().unwrap_or(1),
        *out_channels,
        window.out_height,
        window.out_width,
    ];
    let conv = Conv {
        window,
        groups,
        out_channels: *out_channels,
        weights,
        bias,
        activation: None,
    };
    Ok(vec![c.step(node, vec![x], out_shape, conv)?])
}

/// Times one convolution in each form, interleaved (`rounds` each, median seconds), on `path`:
/// `[(form, seconds)]`, the chosen form first. For `examples/exact_run.rs`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn time_forms(
    path: KernelPath,
    (channels, height, width): (usize, usize, usize),
    out_channels: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
    rounds: usize,
) -> Vec<(String, f64)> {
    let out_height = (height + 2 * pad - kernel) / stride + 1;
    let out_width = (width + 2 * pad - kernel) / stride + 1;
    let window = Window {
        channels,
        height,
        width,
        kernel: [kernel, kernel],
        stride: [stride, stride],
        dilation: [1, 1],
        pad_begin: [pad, pad],
        pad_end: [pad, pad],
        out_height,
        out_width,
    };
    let depth = channels * kernel * kernel;
    let w: Vec<f32> = (0..out_channels * depth)
        .map(|i| (i % 13) as f32 * 0.01)
        .collect();
    let x: Vec<f32> = (0..channels * height * width)
        .map(|i| (i % 7) as f32 * 0.1)
        .collect();
    let chosen = form_of(&Conv::pack(&w, &window, 1, out_channels));
    let mut convs: Vec<(String, Conv)> = Vec::new();
    for form in [Form::Rows, Form::Columns, Form::Direct, Form::Depthwise] {
        if let Some(weights) = Conv::pack_as(form, &w, &window, 1, out_channels) {
            let mark = if form == chosen { " (chosen)" } else { "" };
            convs.push((
                format!("{form:?}{mark}"),
                Conv {
                    window,
                    groups: 1,
                    out_channels,
                    weights,
                    bias: None,
                    activation: Some(Unary::Relu),
                },
            ));
        }
    }
    let mut y = vec![0.0f32; out_channels * out_height * out_width];
    let mut ctx = Ctx::new(path);
    let mut times = vec![Vec::with_capacity(rounds); convs.len()];
    for _ in 0..rounds {
        for ((_, conv), t) in convs.iter().zip(times.iter_mut()) {
            let start = std::time::Instant::now();
            conv.run(&mut ctx, &[&x], &mut y);
            t.push(start.elapsed().as_secs_f64());
        }
    }
    convs
        .into_iter()
        .zip(times)
        .map(|((name, _), mut t)| {
            t.sort_by(f64::total_cmp);
            (name, t.get(t.len() / 2).copied().unwrap_or(0.0))
        })
        .collect()
}

fn form_of(w: &Weights) -> Form {
    match w {
        Weights::Rows(_) => Form::Rows,
        Weights::Columns(_) => Form::Columns,
        Weights::Direct(..) => Form::Direct,
        Weights::Depthwise(..) => Form::Depthwise,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain loop: each output `Σ_{ci, ky, kx in order} w·x`, then `+ bias`, then the
    /// activation, every operation rounded to float32 on its own.
    fn reference(
        w: &Window,
        groups: usize,
        out_channels: usize,
        weights: &[f32],
        bias: Option<&[f32]>,
        act: Option<Unary>,
        x: &[f32],
    ) -> Vec<f32> {
        let in_per_group = w.channels / groups;
        let out_per_group = out_channels / groups;
        let mut y = vec![0.0f32; out_channels * w.out_pixels()];
        for o in 0..out_channels {
            let g = o / out_per_group;
            for oy in 0..w.out_height {
                for ox in 0..w.out_width {
                    let mut acc = 0.0f32;
                    for ci in 0..in_per_group {
                        for ky in 0..w.kernel[0] {
                            for kx in 0..w.kernel[1] {
                                let v = w.source(oy, ox, ky, kx).map_or(0.0, |(iy, ix)| {
                                    x[((g * in_per_group + ci) * w.height + iy) * w.width + ix]
                                });
                                let wi =
                                    ((o * in_per_group + ci) * w.kernel[0] + ky) * w.kernel[1] + kx;
                                acc += weights[wi] * v;
                            }
                        }
                    }
                    let mut v = acc;
                    if let Some(b) = bias {
                        v += b[o];
                    }
                    if let Some(f) = act {
                        v = f.apply(v);
                    }
                    y[(o * w.out_height + oy) * w.out_width + ox] = v;
                }
            }
        }
        y
    }

    use crate::ops::test_values as values;

    #[test]
    fn both_forms_on_every_path_give_the_bits_of_the_plain_loop() {
        // (channels, h, w, out, groups, kernel, stride, dilation, pads): wide outputs (rows
        // form), few pixels and many channels (columns form), grouped, dilated, padded.
        let cases = [
            (3, 23, 37, 16, 1, [5, 5], [4, 4], [1, 1], [2, 2, 2, 2]),
            (8, 9, 11, 12, 2, [3, 3], [1, 2], [2, 1], [1, 0, 2, 1]),
            (64, 6, 10, 40, 1, [5, 5], [1, 1], [1, 1], [0, 0, 0, 0]),
            (32, 4, 5, 64, 1, [1, 1], [1, 1], [1, 1], [0, 0, 0, 0]),
            (6, 7, 7, 6, 6, [3, 3], [1, 1], [1, 1], [1, 1, 1, 1]),
            (4, 13, 17, 8, 1, [3, 3], [3, 3], [1, 1], [1, 2, 1, 0]),
        ];
        let mut forms = [0, 0, 0, 0];
        for (i, (ch, h, wd, out, groups, kernel, stride, dilation, pads)) in
            cases.into_iter().enumerate()
        {
            let extent = |d: usize| (kernel[d] - 1) * dilation[d] + 1;
            let oh = (h + pads[0] + pads[2] - extent(0)) / stride[0] + 1;
            let ow = (wd + pads[1] + pads[3] - extent(1)) / stride[1] + 1;
            let window = Window {
                channels: ch,
                height: h,
                width: wd,
                kernel,
                stride,
                dilation,
                pad_begin: [pads[0], pads[1]],
                pad_end: [pads[2], pads[3]],
                out_height: oh,
                out_width: ow,
            };
            let depth = ch / groups * kernel[0] * kernel[1];
            let w = values(out * depth, 1 + i as u64);
            let bias = values(out, 50 + i as u64);
            let x = values(ch * h * wd, 100 + i as u64);
            for (act, form) in [None, Some(Unary::Relu), Some(Unary::HardSwish)]
                .into_iter()
                .flat_map(|a| {
                    [Form::Rows, Form::Columns, Form::Direct, Form::Depthwise].map(|f| (a, f))
                })
            {
                let want = reference(&window, groups, out, &w, Some(&bias), act, &x);
                let Some(weights) = Conv::pack_as(form, &w, &window, groups, out) else {
                    assert!(form == Form::Depthwise && groups < ch, "{form:?} refused");
                    continue;
                };
                forms[form as usize] += 1;

                let conv = Conv {
                    window,
                    groups,
                    out_channels: out,
                    weights,
                    bias: Some(bias.clone()),
                    activation: act,
                };
                for path in KernelPath::all_available() {
                    let mut y = vec![f32::NAN; want.len()];
                    let mut ctx = Ctx::new(path);
                    conv.run(&mut ctx, &[&x], &mut y);
                    let same = y.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "case {i} {act:?} {form:?} on {}", path.name());
                }
            }
        }
        assert!(forms.iter().all(|n| *n > 0), "every form tested: {forms:?}");
    }
}
