//! Softmax and LogSoftmax along one axis (before opset 13: over the input flattened to 2-D at
//! the axis). Each value: `e = expf(x − max)` in float32, the sum of the `e` in order in
//! float64, `y = e / sum` rounded once (LogSoftmax: `(x − max) − ln(sum)`).

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use super::{Ctx, Kernel};
use crate::Result;
use crate::compile::{Compiler, Node, Value, size};

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Softmax {
    outer: usize,
    dim: usize,
    inner: usize,
    log: bool,
}

impl Kernel for Softmax {
    fn run(&self, ctx: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let x = inputs[0];
        let (dim, inner) = (self.dim, self.inner);
        if inner == 1 {
            // Rows of contiguous values: the exponentials of a row at once (`vmath`, libm's
            // bits), the same operations as below.
            let mut shifted = std::mem::take(&mut ctx.scratch.row);
            shifted.resize(dim, 0.0);
            for (xs, ys) in x
                .chunks_exact(dim.max(1))
                .zip(out.chunks_exact_mut(dim.max(1)))
            {
                let mut max = f32::NEG_INFINITY;
                for v in xs {
                    if *v > max || v.is_nan() {
                        max = *v;
                    }
                }
                for (d, v) in shifted.iter_mut().zip(xs) {
                    *d = *v - max;
                }
                crate::vmath::exp(ctx.path, &shifted, ys);
                let sum = ys.iter().fold(0.0f64, |s, e| s + f64::from(*e));
                if self.log {
                    let ln = libm::log(sum);
                    for (y, d) in ys.iter_mut().zip(&shifted) {
                        *y = (f64::from(*d) - ln) as f32;
                    }
                } else {
                    for y in ys.iter_mut() {
                        *y = (f64::from(*y) / sum) as f32;
                    }
                }
            }
            ctx.scratch.row = shifted;
            return;
        }
        for o in 0..self.outer {
            for i in 0..inner {
                let at = |j: usize| o * dim * inner + j * inner + i;
                let mut max = f32::NEG_INFINITY;
                for j in 0..dim {
                    let v = x[at(j)];
                    if v > max || v.is_nan() {
                        max = v;
                    }
                }
                let mut sum = 0.0f64;
                for j in 0..dim {
                    let e = libm::expf(x[at(j)] - max);
                    out[at(j)] = e;
                    sum += f64::from(e);
                }
                if self.log {
                    let ln = libm::log(sum);
                    for j in 0..dim {
                        out[at(j)] = (f64::from(x[at(j)] - max) - ln) as f32;
                    }
                } else {
                    for j in 0..dim {
                        out[at(j)] = (f64::from(out[at(j)]) / sum) as f32;
                    }
                }
            }
        }
    }
}

/// Compiles Softmax and LogSoftmax.
pub(crate) fn compile(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (shape, x) = c.float_input(node, 0)?;
    let rank = shape.len().max(1);
    let legacy = node.opset < 13;
    let axis = node.axis(node.int("axis", if legacy { 1 } else { -1 }), rank)?;
    let kernel = if shape.is_empty() {
        Softmax {
            outer: 1,
            dim: 1,
            inner: 1,
            log: node.op() == "LogSoftmax",
        }
    } else if legacy {
        Softmax {
            outer: size(&shape[..axis]),
            dim: size(&shape[axis..]),
            inner: 1,
            log: node.op() == "LogSoftmax",
        }
    } else {
        Softmax {
            outer: size(&shape[..axis]),
            dim: shape[axis],
            inner: size(&shape[axis + 1..]),
            log: node.op() == "LogSoftmax",
        }
    };
    Ok(vec![c.step(node, vec![x], shape, kernel)?])
}
