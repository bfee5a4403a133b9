//! Pooling: MaxPool and AveragePool over 2-D windows (strided, dilated, padded, ceil mode),
//! GlobalAveragePool and GlobalMaxPool. Every plane (image × channel) alone.

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use super::conv::{Direct, Window, window};
use super::{Ctx, Kernel, Scratch};
use crate::Result;
use crate::compile::{Compiler, Node, Value, count};
use crate::kernels;

/// Max or average pooling over windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PoolKind {
    Max,
    /// Average; `true`: padding counts in the divisor.
    Average {
        count_include_pad: bool,
    },
}

/// Pooling of one image: the window's taps in row-major order; the maximum keeps the first of
/// equal values and ignores NaN only when a later value is larger (`v > m`); the average is the
/// ordered sum divided by the count.
fn pool(kind: PoolKind, w: &Window, x: &[f32], y: &mut [f32]) {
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
fn global_pool_values(max: bool, channels: usize, plane: usize, x: &[f32], y: &mut [f32]) {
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

/// A windowed pool over `planes` planes (images × channels) of the window's geometry.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct WindowPool {
    kind: PoolKind,
    window: Window,
    /// One plane laid out for the direct maximum (max pooling).
    direct: Option<Direct>,
}

impl Kernel for WindowPool {
    fn run(&self, ctx: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let w = &self.window;
        let image = w.channels * w.height * w.width;
        let result = w.channels * w.out_pixels();
        if image == 0 || result == 0 {
            return;
        }
        if let (PoolKind::Max, Some(direct)) = (self.kind, &self.direct) {
            // Plane by plane, the padding −∞ (never taken: the same as skipping it).
            let plane = w.height * w.width;
            let grid = direct.grid(w);
            for (x, y) in inputs[0]
                .chunks_exact(plane)
                .zip(out.chunks_exact_mut(w.out_pixels()))
            {
                let Scratch { out: laid, row, .. } = &mut ctx.scratch;
                direct.lay_out_filled(w, x, 1, f32::NEG_INFINITY, laid);
                row.clear();
                row.resize(grid, 0.0);
                kernels::max_direct(ctx.path, laid, &direct.taps, grid, row);
                direct.compact(w, row, y);
            }
            return;
        }
        for (x, y) in inputs[0]
            .chunks_exact(image)
            .zip(out.chunks_exact_mut(result))
        {
            pool(self.kind, w, x, y);
        }
    }
}

/// Compiles MaxPool and AveragePool.
pub(crate) fn window_pool(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (shape, x) = c.float_input(node, 0)?;
    let kernel = match node.ints("kernel_shape").as_deref() {
        Some([a, b]) => [
            node.positive(*a, "kernel_shape")?,
            node.positive(*b, "kernel_shape")?,
        ],
        other => {
            return Err(node.unsupported(format!("kernel_shape {other:?}; 2-D pooling only")));
        }
    };
    let max = node.op() == "MaxPool";
    if max && node.int("storage_order", 0) != 0 {
        return Err(node.unsupported("storage_order 1"));
    }
    let window = window(node, &shape, kernel, node.int("ceil_mode", 0) != 0)?;
    let kind = if max {
        PoolKind::Max
    } else {
        PoolKind::Average {
            count_include_pad: node.int("count_include_pad", 0) != 0,
        }
    };
    let out_shape = vec![
        shape.first().copied().unwrap_or(1),
        window.channels,
        window.out_height,
        window.out_width,
    ];
    let direct = if max {
        let mut one = window;
        one.channels = 1;
        Direct::new(&one, 1)
    } else {
        None
    };
    let kernel = WindowPool {
        kind,
        window,
        direct,
    };
    Ok(vec![c.step(node, vec![x], out_shape, kernel)?])
}

/// A global pool of `planes` planes of `plane` values.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct GlobalPool {
    max: bool,
    planes: usize,
    plane: usize,
}

impl Kernel for GlobalPool {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        global_pool_values(self.max, self.planes, self.plane, inputs[0], out);
    }
}

/// Compiles GlobalAveragePool and GlobalMaxPool (any number of spatial dimensions).
pub(crate) fn global_pool(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (shape, x) = c.float_input(node, 0)?;
    if shape.len() < 3 {
        return Err(node.invalid(format!("input of rank {}", shape.len())));
    }
    let planes = count(shape.get(..2).unwrap_or(&[])).unwrap_or(0);
    let plane = count(shape.get(2..).unwrap_or(&[])).unwrap_or(0).max(1);
    let mut out_shape = shape.clone();
    for d in out_shape.iter_mut().skip(2) {
        *d = 1;
    }
    let kernel = GlobalPool {
        max: node.op() == "GlobalMaxPool",
        planes,
        plane,
    };
    Ok(vec![c.step(node, vec![x], out_shape, kernel)?])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::KernelPath;

    #[test]
    fn the_direct_maximum_on_every_path_gives_the_bits_of_the_plain_loop() {
        // Values with ties of ±0, NaNs and infinities, so that the order of comparisons shows.
        let special = [
            0.0f32,
            -0.0,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1.5,
            -1.5,
        ];
        // (channels, h, w, kernel, stride, dilation, pads, ceil mode)
        let cases = [
            (3, 17, 23, [3, 3], [2, 2], [1, 1], [1, 1, 1, 1], false),
            (2, 12, 41, [3, 3], [1, 1], [1, 1], [1, 1, 1, 1], false),
            (2, 9, 14, [2, 3], [2, 3], [2, 1], [0, 1, 1, 0], true),
            (1, 33, 70, [5, 5], [4, 4], [1, 1], [2, 2, 2, 2], true),
        ];
        for (i, (ch, h, wd, kernel, stride, dilation, pads, ceil)) in cases.into_iter().enumerate()
        {
            let extent = |d: usize| (kernel[d] - 1) * dilation[d] + 1;
            let size = |n: usize, b: usize, e: usize, d: usize| {
                let span = n + b + e - extent(d);
                if ceil {
                    let mut o = span.div_ceil(stride[d]) + 1;
                    if (o - 1) * stride[d] >= n + b {
                        o -= 1;
                    }
                    o
                } else {
                    span / stride[d] + 1
                }
            };
            let window = Window {
                channels: ch,
                height: h,
                width: wd,
                kernel,
                stride,
                dilation,
                pad_begin: [pads[0], pads[1]],
                pad_end: [pads[2], pads[3]],
                out_height: size(h, pads[0], pads[2], 0),
                out_width: size(wd, pads[1], pads[3], 1),
            };
            let x: Vec<f32> = (0..ch * h * wd)
                .map(|j| {
                    let r = (j * 7919 + i * 31) % 97;
                    if r < special.len() {
                        special[r]
                    } else {
                        r as f32 * 0.37 - 17.0
                    }
                })
                .collect();
            let mut want = vec![0.0f32; ch * window.out_pixels()];
            pool(PoolKind::Max, &window, &x, &mut want);
            let mut one = window;
            one.channels = 1;
            let kernel = WindowPool {
                kind: PoolKind::Max,
                window,
                direct: Direct::new(&one, 1),
            };
            assert!(kernel.direct.is_some());
            for path in KernelPath::all_available() {
                let mut y = vec![f32::NAN; want.len()];
                kernel.run(&mut Ctx::new(path), &[&x], &mut y);
                let same = y.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "case {i} on {}", path.name());
            }
        }
    }
}
