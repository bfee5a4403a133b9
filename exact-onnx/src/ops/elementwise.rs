//! Element-wise operators: functions of one value (Relu, Sigmoid, Erf, HardSwish…), of two
//! broadcast values (Add, Sub, Mul, Div, Pow) and of any number (Sum, Mean, Max, Min). Integer
//! constants (shape arithmetic) are computed at compile time.
//!
//! Each output is one fixed expression of its inputs, in float32, with every transcendental
//! function from the pinned pure-Rust `libm` (the same bits on every platform).

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use super::{Ctx, Kernel};
use crate::Result;
use crate::compile::{Compiler, Data, Node, Value, broadcast_shape, broadcast_strides, size};

/// A function of one value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Unary {
    Abs,
    Clip(f32, f32),
    Elu(f32),
    Erf,
    Exp,
    /// Gelu; `true`: the tanh approximation.
    Gelu(bool),
    HardSigmoid(f32, f32),
    HardSwish,
    LeakyRelu(f32),
    Log,
    Neg,
    Reciprocal,
    Relu,
    Sigmoid,
    Softplus,
    Sqrt,
    Tanh,
}

impl Unary {
    /// The value of the function at `v`: the reference every kernel of it equals.
    #[inline(always)]
    pub fn apply(self, v: f32) -> f32 {
        match self {
            Unary::Abs => v.abs(),
            // max(x, lo), then min(·, hi): `hi` where lo > hi, as numpy's clip.
            Unary::Clip(lo, hi) => {
                let v = if v < lo { lo } else { v };
                if v > hi { hi } else { v }
            }
            Unary::Elu(alpha) => {
                if v < 0.0 {
                    alpha * (libm::expf(v) - 1.0)
                } else {
                    v
                }
            }
            Unary::Erf => libm::erff(v),
            Unary::Exp => libm::expf(v),
            Unary::Gelu(false) => 0.5 * v * (1.0 + libm::erff(v * std::f32::consts::FRAC_1_SQRT_2)),
            Unary::Gelu(true) => {
                // sqrt(2/π)·(x + 0.044715·x³)
                let inner = 0.797_884_6 * (v + 0.044715 * (v * v * v));
                0.5 * v * (1.0 + libm::tanhf(inner))
            }
            Unary::HardSigmoid(alpha, beta) => (alpha * v + beta).clamp(0.0, 1.0),
            Unary::HardSwish => v * (v * (1.0 / 6.0) + 0.5).clamp(0.0, 1.0),
            Unary::LeakyRelu(alpha) => {
                if v < 0.0 {
                    v * alpha
                } else {
                    v
                }
            }
            Unary::Log => libm::logf(v),
            Unary::Neg => -v,
            Unary::Reciprocal => 1.0 / v,
            Unary::Relu => {
                if v < 0.0 {
                    0.0
                } else {
                    v
                }
            }
            Unary::Sigmoid => 1.0 / (1.0 + libm::expf(-v)),
            Unary::Softplus => libm::log1pf(libm::expf(v)),
            Unary::Sqrt => v.sqrt(),
            Unary::Tanh => libm::tanhf(v),
        }
    }
}

/// `out[i] = f(x[i])`.
#[inline(always)]
fn map(x: &[f32], out: &mut [f32], f: impl Fn(f32) -> f32) {
    for (o, v) in out.iter_mut().zip(x) {
        *o = f(*v);
    }
}

impl Kernel for Unary {
    fn run(&self, ctx: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let x = inputs[0];
        // One loop per function, so that each is compiled (and vectorized) for it alone;
        // `expf` many values at a time, with libm's bits (`vmath`).
        match *self {
            Unary::Relu => map(x, out, |v| Unary::Relu.apply(v)),
            Unary::Sigmoid => crate::vmath::sigmoid(ctx.path, x, out),
            Unary::Tanh => map(x, out, |v| Unary::Tanh.apply(v)),
            Unary::HardSwish => map(x, out, |v| Unary::HardSwish.apply(v)),
            Unary::Erf => map(x, out, |v| Unary::Erf.apply(v)),
            Unary::Exp => crate::vmath::exp(ctx.path, x, out),
            Unary::Abs => map(x, out, |v| Unary::Abs.apply(v)),
            Unary::Neg => map(x, out, |v| Unary::Neg.apply(v)),
            Unary::Sqrt => map(x, out, |v| Unary::Sqrt.apply(v)),
            Unary::Reciprocal => map(x, out, |v| Unary::Reciprocal.apply(v)),
            Unary::Log => map(x, out, |v| Unary::Log.apply(v)),
            Unary::Softplus => map(x, out, |v| Unary::Softplus.apply(v)),
            Unary::Clip(lo, hi) => map(x, out, |v| Unary::Clip(lo, hi).apply(v)),
            Unary::LeakyRelu(a) => map(x, out, |v| Unary::LeakyRelu(a).apply(v)),
            Unary::Elu(a) => map(x, out, |v| Unary::Elu(a).apply(v)),
            Unary::HardSigmoid(a, b) => map(x, out, |v| Unary::HardSigmoid(a, b).apply(v)),
            Unary::Gelu(t) => map(x, out, |v| Unary::Gelu(t).apply(v)),
        }
    }

    fn as_unary(&self) -> Option<Unary> {
        Some(*self)
    }
}

/// Compiles a one-input element-wise operator.
pub(crate) fn unary(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let f = match node.op() {
        "Abs" => Unary::Abs,
        "Elu" => Unary::Elu(node.float("alpha", 1.0)),
        "Erf" => Unary::Erf,
        "Exp" => Unary::Exp,
        "Gelu" => match node.string("approximate").as_deref() {
            None | Some("none") => Unary::Gelu(false),
            Some("tanh") => Unary::Gelu(true),
            Some(other) => return Err(node.invalid(format!("approximate {other:?}"))),
        },
        "HardSigmoid" => Unary::HardSigmoid(node.float("alpha", 0.2), node.float("beta", 0.5)),
        "HardSwish" => Unary::HardSwish,
        "LeakyRelu" => Unary::LeakyRelu(node.float("alpha", 0.01)),
        "Log" => Unary::Log,
        "Neg" => Unary::Neg,
        "Reciprocal" => Unary::Reciprocal,
        "Relu" => Unary::Relu,
        "Sigmoid" => Unary::Sigmoid,
        "Softplus" => Unary::Softplus,
        "Sqrt" => Unary::Sqrt,
        "Tanh" => Unary::Tanh,
        other => return Err(node.unsupported(format!("{other} is not element-wise"))),
    };
    if let Data::Ints(values) = &c.required(node, 0)?.data
        && matches!(f, Unary::Abs | Unary::Neg | Unary::Relu)
    {
        let shape = c.required(node, 0)?.shape;
        let folded = values
            .iter()
            .map(|v| match f {
                Unary::Abs => v.wrapping_abs(),
                Unary::Neg => v.wrapping_neg(),
                _ => (*v).max(0),
            })
            .collect();
        return Ok(vec![Value::ints(shape, folded)]);
    }
    let (shape, x) = c.float_input(node, 0)?;
    Ok(vec![c.step(node, vec![x], shape, f)?])
}

/// Clip: its bounds are attributes before opset 11, constant inputs from it.
pub(crate) fn clip(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (lo, hi) = if node.opset < 11 {
        (
            node.float("min", f32::NEG_INFINITY),
            node.float("max", f32::INFINITY),
        )
    } else {
        let scalar = |i: usize, default: f32| -> Result<f32> {
            Ok(match c.const_floats(node, i)? {
                None => default,
                Some((_, v)) => v.first().copied().unwrap_or(default),
            })
        };
        (scalar(1, f32::NEG_INFINITY)?, scalar(2, f32::INFINITY)?)
    };
    let (shape, x) = c.float_input(node, 0)?;
    Ok(vec![c.step(node, vec![x], shape, Unary::Clip(lo, hi))?])
}

/// A function of two values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Max,
    Min,
}

impl Binary {
    #[inline(always)]
    pub fn apply(self, a: f32, b: f32) -> f32 {
        match self {
            Binary::Add => a + b,
            Binary::Sub => a - b,
            Binary::Mul => a * b,
            Binary::Div => a / b,
            Binary::Pow => libm::powf(a, b),
            // NaN wins, as in numpy's maximum and minimum.
            Binary::Max => {
                if a.is_nan() || a > b {
                    a
                } else {
                    b
                }
            }
            Binary::Min => {
                if a.is_nan() || a < b {
                    a
                } else {
                    b
                }
            }
        }
    }

    fn ints(self, a: i64, b: i64) -> Option<i64> {
        match self {
            Binary::Add => a.checked_add(b),
            Binary::Sub => a.checked_sub(b),
            Binary::Mul => a.checked_mul(b),
            Binary::Div => a.checked_div(b),
            Binary::Pow => u32::try_from(b).ok().and_then(|b| a.checked_pow(b)),
            Binary::Max => Some(a.max(b)),
            Binary::Min => Some(a.min(b)),
        }
    }
}

/// A broadcast element-wise operation: `out_shape`, and the strides of each operand over it
/// (0 where the operand is broadcast).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Broadcast {
    pub op: Binary,
    pub out_shape: Vec<usize>,
    pub a_strides: Vec<usize>,
    pub b_strides: Vec<usize>,
}

impl Broadcast {
    pub fn new(op: Binary, a: &[usize], b: &[usize], out: &[usize]) -> Broadcast {
        Broadcast {
            op,
            out_shape: out.to_vec(),
            a_strides: broadcast_strides(a, out),
            b_strides: broadcast_strides(b, out),
        }
    }

    pub fn apply(&self, a: &[f32], b: &[f32], y: &mut [f32]) {
        // One loop per operation, so that each is compiled (and vectorized) for it alone.
        match self.op {
            Binary::Add => self.each(a, b, y, |x, z| Binary::Add.apply(x, z)),
            Binary::Sub => self.each(a, b, y, |x, z| Binary::Sub.apply(x, z)),
            Binary::Mul => self.each(a, b, y, |x, z| Binary::Mul.apply(x, z)),
            Binary::Div => self.each(a, b, y, |x, z| Binary::Div.apply(x, z)),
            Binary::Pow => self.each(a, b, y, |x, z| Binary::Pow.apply(x, z)),
            Binary::Max => self.each(a, b, y, |x, z| Binary::Max.apply(x, z)),
            Binary::Min => self.each(a, b, y, |x, z| Binary::Min.apply(x, z)),
        }
    }

    /// Row by row of the last dimension (each operand contiguous or one value along it), the
    /// rows in order, odometer style.
    #[inline(always)]
    fn each(&self, a: &[f32], b: &[f32], y: &mut [f32], f: impl Fn(f32, f32) -> f32) {
        let rank = self.out_shape.len();
        let Some(&last) = self.out_shape.last() else {
            if let (Some(o), Some(x), Some(z)) = (y.first_mut(), a.first(), b.first()) {
                *o = f(*x, *z);
            }
            return;
        };
        if last == 0 {
            return;
        }
        let (sa, sb) = (self.a_strides[rank - 1], self.b_strides[rank - 1]);
        let mut index = vec![0usize; rank - 1];
        let (mut ia, mut ib) = (0usize, 0usize);
        for row in y.chunks_exact_mut(last) {
            match (sa, sb) {
                (1, 1) => {
                    for ((o, x), z) in row.iter_mut().zip(&a[ia..ia + last]).zip(&b[ib..ib + last])
                    {
                        *o = f(*x, *z);
                    }
                }
                (1, 0) => {
                    let z = b[ib];
                    for (o, x) in row.iter_mut().zip(&a[ia..ia + last]) {
                        *o = f(*x, z);
                    }
                }
                (0, 1) => {
                    let x = a[ia];
                    for (o, z) in row.iter_mut().zip(&b[ib..ib + last]) {
                        *o = f(x, *z);
                    }
                }
                _ => {
                    for (i, o) in row.iter_mut().enumerate() {
                        *o = f(a[ia + i * sa], b[ib + i * sb]);
                    }
                }
            }
            // The next row, odometer style, keeping the operands' offsets.
            for d in (0..rank - 1).rev() {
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

impl Kernel for Broadcast {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        self.apply(inputs[0], inputs[1], out);
    }
}

fn binary_op(op: &str) -> Option<Binary> {
    Some(match op {
        "Add" | "Sum" | "Mean" => Binary::Add,
        "Sub" => Binary::Sub,
        "Mul" => Binary::Mul,
        "Div" => Binary::Div,
        "Pow" => Binary::Pow,
        "Max" => Binary::Max,
        "Min" => Binary::Min,
        _ => return None,
    })
}

/// Integer tensors broadcast through `op`, at compile time.
fn fold_ints(node: Node<'_>, op: Binary, a: &Value, b: &Value) -> Result<Value> {
    let (Data::Ints(va), Data::Ints(vb)) = (&a.data, &b.data) else {
        return Err(node.unsupported("mixes integer and float tensors"));
    };
    let out = broadcast_shape(&a.shape, &b.shape).ok_or_else(|| {
        node.invalid(format!(
            "shapes {:?} and {:?} do not broadcast",
            a.shape, b.shape
        ))
    })?;
    let rank = out.len();
    let (sa, sb) = (
        broadcast_strides(&a.shape, &out),
        broadcast_strides(&b.shape, &out),
    );
    let mut values = Vec::with_capacity(size(&out));
    for flat in 0..size(&out) {
        let (mut rest, mut ia, mut ib) = (flat, 0usize, 0usize);
        for d in (0..rank).rev() {
            let i = rest % out[d];
            rest /= out[d];
            ia += i * sa[d];
            ib += i * sb[d];
        }
        let (x, y) = (
            va.get(ia).copied().unwrap_or(0),
            vb.get(ib).copied().unwrap_or(0),
        );
        values.push(
            op.ints(x, y)
                .ok_or_else(|| node.invalid(format!("{x} and {y} overflow or divide by zero")))?,
        );
    }
    Ok(Value::ints(out, values))
}

/// Compiles Add, Sub, Mul, Div, Pow.
pub(crate) fn binary(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let op = binary_op(node.op())
        .ok_or_else(|| node.unsupported(format!("{} is not element-wise", node.op())))?;
    let (a, b) = (c.required(node, 0)?, c.required(node, 1)?);
    if matches!(a.data, Data::Ints(_)) || matches!(b.data, Data::Ints(_)) {
        return Ok(vec![fold_ints(node, op, &a, &b)?]);
    }
    let (sa, xa) = c.float_input(node, 0)?;
    let (sb, xb) = c.float_input(node, 1)?;
    let out = broadcast_shape(&sa, &sb)
        .ok_or_else(|| node.invalid(format!("shapes {sa:?} and {sb:?} do not broadcast")))?;
    let kernel = Broadcast::new(op, &sa, &sb, &out);
    Ok(vec![c.step(node, vec![xa, xb], out, kernel)?])
}

/// Sum, Mean, Max, Min of any number of broadcast inputs: folded left to right in input order
/// (`((x0 ∘ x1) ∘ x2) ∘ …`), the mean then divided by the count.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Variadic {
    op: Binary,
    mean: bool,
    out_shape: Vec<usize>,
    strides: Vec<Vec<usize>>,
}

impl Kernel for Variadic {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let rank = self.out_shape.len();
        let mut index = vec![0usize; rank];
        let mut at = vec![0usize; inputs.len()];
        let n = inputs.len() as f32;
        for o in out.iter_mut() {
            let mut acc = inputs[0][at[0]];
            for (x, i) in inputs.iter().zip(&at).skip(1) {
                acc = self.op.apply(acc, x[*i]);
            }
            *o = if self.mean { acc / n } else { acc };
            for d in (0..rank).rev() {
                index[d] += 1;
                for (a, s) in at.iter_mut().zip(&self.strides) {
                    *a += s[d];
                }
                if index[d] < self.out_shape[d] {
                    break;
                }
                for (a, s) in at.iter_mut().zip(&self.strides) {
                    *a -= s[d] * index[d];
                }
                index[d] = 0;
            }
        }
    }
}

/// Compiles Sum, Mean, Max, Min.
pub(crate) fn variadic(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let op = binary_op(node.op())
        .ok_or_else(|| node.unsupported(format!("{} is not element-wise", node.op())))?;
    let n = node.proto.input.len();
    if n == 0 {
        return Err(node.invalid("no inputs"));
    }
    let first = c.required(node, 0)?;
    if let Data::Ints(_) = first.data
        && matches!(op, Binary::Max | Binary::Min | Binary::Add)
        && node.op() != "Mean"
    {
        let mut acc = first;
        for i in 1..n {
            let next = c.required(node, i)?;
            acc = fold_ints(node, op, &acc, &next)?;
        }
        return Ok(vec![acc]);
    }
    let mut shapes = Vec::with_capacity(n);
    let mut slots = Vec::with_capacity(n);
    for i in 0..n {
        let (s, x) = c.float_input(node, i)?;
        shapes.push(s);
        slots.push(x);
    }
    let mut out = shapes[0].clone();
    for s in &shapes[1..] {
        out = broadcast_shape(&out, s)
            .ok_or_else(|| node.invalid(format!("shapes {shapes:?} do not broadcast")))?;
    }
    let kernel = Variadic {
        op,
        mean: node.op() == "Mean",
        strides: shapes.iter().map(|s| broadcast_strides(s, &out)).collect(),
        out_shape: out.clone(),
    };
    Ok(vec![c.step(node, slots, out, kernel)?])
}
