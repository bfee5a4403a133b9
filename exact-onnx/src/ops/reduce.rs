//! Reductions over axes: ReduceMean, ReduceSum, ReduceL2 (sums in float64, in the input's
//! row-major order, rounded once), ReduceMax and ReduceMin.

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use super::{Ctx, Kernel};
use crate::Result;
use crate::compile::{Compiler, Node, Value, size};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum How {
    Mean,
    Sum,
    L2,
    Max,
    Min,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Reduce {
    how: How,
    shape: Vec<usize>,
    /// Per input dimension, the output stride (0 where reduced).
    out_strides: Vec<usize>,
    /// Input values per output value.
    count: usize,
}

impl Kernel for Reduce {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let x = inputs[0];
        let rank = self.shape.len();
        let mut sums = vec![0.0f64; out.len()];
        match self.how {
            How::Max => out.fill(f32::NEG_INFINITY),
            How::Min => out.fill(f32::INFINITY),
            _ => {}
        }
        let mut index = vec![0usize; rank];
        let mut o = 0usize;
        for v in x {
            match self.how {
                How::Mean | How::Sum => sums[o] += f64::from(*v),
                How::L2 => sums[o] += f64::from(*v) * f64::from(*v),
                How::Max => {
                    if *v > out[o] || v.is_nan() {
                        out[o] = *v
                    }
                }
                How::Min => {
                    if *v < out[o] || v.is_nan() {
                        out[o] = *v
                    }
                }
            }
            for d in (0..rank).rev() {
                index[d] += 1;
                o += self.out_strides[d];
                if index[d] < self.shape[d] {
                    break;
                }
                o -= self.out_strides[d] * index[d];
                index[d] = 0;
            }
        }
        match self.how {
            How::Mean => {
                for (y, s) in out.iter_mut().zip(&sums) {
                    *y = (s / self.count as f64) as f32;
                }
            }
            How::Sum => {
                for (y, s) in out.iter_mut().zip(&sums) {
                    *y = *s as f32;
                }
            }
            How::L2 => {
                for (y, s) in out.iter_mut().zip(&sums) {
                    *y = s.sqrt() as f32;
                }
            }
            How::Max | How::Min => {}
        }
    }
}

/// Compiles the reductions: axes as an attribute (before opset 18; ReduceSum before 13) or a
/// constant input; `keepdims` (default 1); `noop_with_empty_axes`.
pub(crate) fn compile(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let how = match node.op() {
        "ReduceMean" => How::Mean,
        "ReduceSum" => How::Sum,
        "ReduceL2" => How::L2,
        "ReduceMax" => How::Max,
        _ => How::Min,
    };
    let (shape, x) = c.float_input(node, 0)?;
    let from_input = if how == How::Sum {
        node.opset >= 13
    } else {
        node.opset >= 18
    };
    let axes = if from_input {
        c.ints_input(node, 1)?
    } else {
        node.ints("axes")
    };
    let rank = shape.len();
    let axes: Vec<usize> = match axes {
        Some(a) if !a.is_empty() => a
            .iter()
            .map(|v| node.axis(*v, rank))
            .collect::<Result<_>>()?,
        _ if node.int("noop_with_empty_axes", 0) != 0 => {
            return Ok(vec![c.required(node, 0)?]);
        }
        _ => (0..rank).collect(),
    };
    let keep = node.int("keepdims", 1) != 0;
    let kept: Vec<usize> = (0..rank)
        .map(|d| if axes.contains(&d) { 1 } else { shape[d] })
        .collect();
    let mut out_strides = vec![0usize; rank];
    let mut stride = 1usize;
    for d in (0..rank).rev() {
        if !axes.contains(&d) {
            out_strides[d] = stride;
            stride *= shape[d];
        }
    }
    let out_shape: Vec<usize> = if keep {
        kept
    } else {
        (0..rank)
            .filter(|d| !axes.contains(d))
            .map(|d| shape[d])
            .collect()
    };
    let count = axes.iter().map(|d| shape[*d]).product::<usize>();
    if size(&shape) == 0 {
        return Err(node.unsupported(format!("an empty input {shape:?}")));
    }
    let kernel = Reduce {
        how,
        shape,
        out_strides,
        count,
    };
    Ok(vec![c.step(node, vec![x], out_shape, kernel)?])
}
