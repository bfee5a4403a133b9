//! Normalizations: BatchNormalization (inference: a per-channel affine map), LayerNormalization
//! and LRN (local response normalization across channels).

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use super::{Ctx, Kernel};
use crate::Result;
use crate::compile::{Compiler, Node, Value, count, size};

/// Per channel `x·scale[c] + shift[c]` over planes of `plane` values (inference batch norm);
/// the channel of plane `p` is `p mod channels`, so any batch.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Affine {
    scale: Vec<f32>,
    shift: Vec<f32>,
    plane: usize,
}

impl Kernel for Affine {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let Affine {
            scale,
            shift,
            plane,
        } = self;
        for (c, (xs, ys)) in inputs[0]
            .chunks(*plane)
            .zip(out.chunks_mut(*plane))
            .enumerate()
        {
            let (a, b) = (scale[c % scale.len()], shift[c % shift.len()]);
            for (o, v) in ys.iter_mut().zip(xs) {
                *o = *v * a + b;
            }
        }
    }
}

/// Compiles BatchNormalization in inference mode: `y = x·a + b`, `a = scale / sqrt(var + ε)`,
/// `b = bias − mean·a` (each rounded to float32).
pub(crate) fn batch_normalization(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    if node.int("training_mode", 0) != 0 {
        return Err(node.unsupported("training mode"));
    }
    let (shape, x) = c.float_input(node, 0)?;
    let channels = shape.get(1).copied().unwrap_or(1);
    let mut params = Vec::new();
    for i in 1..5 {
        let (s, v) = c
            .const_floats(node, i)?
            .ok_or_else(|| node.invalid(format!("input {} missing", i + 1)))?;
        if v.len() != channels {
            return Err(node.invalid(format!(
                "input {} of shape {s:?} for {channels} channels",
                i + 1
            )));
        }
        params.push(v);
    }
    let eps = node.float("epsilon", 1e-5);
    let Ok([scale, bias, mean, var]) = <[Vec<f32>; 4]>::try_from(params) else {
        return Err(node.invalid("inputs missing"));
    };
    let a: Vec<f32> = scale
        .iter()
        .zip(&var)
        .map(|(s, v)| s / (v + eps).sqrt())
        .collect();
    let b: Vec<f32> = bias
        .iter()
        .zip(&mean)
        .zip(&a)
        .map(|((b, m), a)| b - m * a)
        .collect();
    let plane = count(shape.get(2..).unwrap_or(&[])).unwrap_or(1).max(1);
    let kernel = Affine {
        scale: a,
        shift: b,
        plane,
    };
    Ok(vec![c.step(node, vec![x], shape, kernel)?])
}

/// LayerNormalization over the trailing `width` values of each row: mean and variance summed
/// in order in float64, `y = ((x − mean)·(1/√(var + ε))) as f32 · scale + bias`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LayerNorm {
    width: usize,
    epsilon: f64,
    has_bias: bool,
}

impl Kernel for LayerNorm {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let w = self.width;
        if w == 0 {
            return;
        }
        let (scale, bias) = (inputs[1], inputs.get(2).copied());
        for (xs, ys) in inputs[0].chunks_exact(w).zip(out.chunks_exact_mut(w)) {
            let (mean, var) = moments(xs);
            let inv = 1.0 / (var + self.epsilon).sqrt();
            for (i, (y, x)) in ys.iter_mut().zip(xs).enumerate() {
                let normal = ((f64::from(*x) - mean) * inv) as f32;
                let at = if scale.len() == 1 { 0 } else { i % scale.len() };
                let mut v = normal * scale[at];
                if let (Some(b), true) = (bias, self.has_bias) {
                    v += b[if b.len() == 1 { 0 } else { i % b.len() }];
                }
                *y = v;
            }
        }
    }
}

/// Compiles LayerNormalization (its first output; scale and bias broadcast over the
/// normalized dimensions).
pub(crate) fn layer_normalization(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (shape, x) = c.float_input(node, 0)?;
    let axis = node.axis(node.int("axis", -1), shape.len())?;
    let width = size(&shape[axis..]);
    let (scale_shape, scale) = c.float_input(node, 1)?;
    let mut inputs = vec![x, scale];
    let check = |s: &[usize], what: &str| -> Result<()> {
        let n = size(s);
        if n == 1 || (n == width && s.len() <= shape.len() - axis) {
            Ok(())
        } else {
            Err(node.unsupported(format!(
                "{what} of shape {s:?} for normalized dimensions {:?}",
                &shape[axis..]
            )))
        }
    };
    check(&scale_shape, "scale")?;
    let has_bias = c.input(node, 2)?.is_some();
    if has_bias {
        let (bias_shape, bias) = c.float_input(node, 2)?;
        check(&bias_shape, "bias")?;
        inputs.push(bias);
    }
    let epsilon = f64::from(node.float("epsilon", 1e-5));
    let kernel = LayerNorm {
        width,
        epsilon,
        has_bias,
    };
    let mut stat_shape = shape[..axis].to_vec();
    stat_shape.resize(shape.len(), 1);
    let y = c.step(node, inputs, shape, kernel)?;
    let mut outputs = vec![y];
    // Its mean and 1/σ, when used (the same float64 values, rounded once).
    for (i, inverse) in [(1, false), (2, true)] {
        if node.proto.output.get(i).is_some_and(|o| !o.is_empty()) {
            let stat = RowStat {
                width,
                epsilon,
                inverse,
            };
            outputs.push(c.step(node, vec![x], stat_shape.clone(), stat)?);
        } else {
            outputs.push(Value::ints(vec![0], Vec::new()));
        }
    }
    Ok(outputs)
}

/// The mean of each row of `width` values, or `1/√(var + ε)`, as LayerNorm computes them.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RowStat {
    width: usize,
    epsilon: f64,
    inverse: bool,
}

/// A row's mean and variance, summed in order in float64.
fn moments(xs: &[f32]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().fold(0.0f64, |s, v| s + f64::from(*v)) / n;
    let var = xs.iter().fold(0.0f64, |s, v| {
        let d = f64::from(*v) - mean;
        s + d * d
    }) / n;
    (mean, var)
}

impl Kernel for RowStat {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        if self.width == 0 {
            return;
        }
        for (xs, y) in inputs[0].chunks_exact(self.width).zip(out.iter_mut()) {
            let (mean, var) = moments(xs);
            *y = if self.inverse {
                (1.0 / (var + self.epsilon).sqrt()) as f32
            } else {
                mean as f32
            };
        }
    }
}

/// LRN across channels: `y = x / (bias + (alpha/size)·Σ x²)^beta`, the sum over the
/// channels `c − ⌊(size−1)/2⌋ … c + ⌈(size−1)/2⌉` in order.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Lrn {
    channels: usize,
    plane: usize,
    size: usize,
    alpha: f32,
    beta: f32,
    bias: f32,
}

impl Kernel for Lrn {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let (channels, plane) = (self.channels, self.plane);
        let image = channels * plane;
        if image == 0 {
            return;
        }
        let before = (self.size - 1) / 2;
        let after = self.size - 1 - before;
        let factor = self.alpha / self.size as f32;
        for (x, y) in inputs[0]
            .chunks_exact(image)
            .zip(out.chunks_exact_mut(image))
        {
            for ch in 0..channels {
                let lo = ch.saturating_sub(before);
                let hi = (ch + after).min(channels - 1);
                for p in 0..plane {
                    let mut sum = 0.0f32;
                    for j in lo..=hi {
                        let v = x[j * plane + p];
                        sum += v * v;
                    }
                    let v = x[ch * plane + p];
                    y[ch * plane + p] = v / libm::powf(self.bias + factor * sum, self.beta);
                }
            }
        }
    }
}

/// Compiles LRN.
pub(crate) fn lrn(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (shape, x) = c.float_input(node, 0)?;
    if shape.len() < 3 {
        return Err(node.invalid(format!("input of rank {}", shape.len())));
    }
    let kernel = Lrn {
        channels: shape[1],
        plane: size(&shape[2..]),
        size: node.positive(node.int("size", 0), "size")?,
        alpha: node.float("alpha", 1e-4),
        beta: node.float("beta", 0.75),
        bias: node.float("bias", 1.0),
    };
    Ok(vec![c.step(node, vec![x], shape, kernel)?])
}
