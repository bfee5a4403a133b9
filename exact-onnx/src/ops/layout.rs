//! Operators that move values without computing any: Identity and Dropout (inference),
//! Concat, Transpose, Slice, Gather, Pad, Expand. Except Concat, each is compiled to an index
//! map (`out[i] = in[map[i]]`, or a fill value); on integer constants it runs at compile time.

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use super::{Ctx, Kernel};
use crate::compile::{
    Compiler, Data, Node, Slot, Value, broadcast_shape, broadcast_strides, count, size,
};
use crate::{MAX_TENSOR_VALUES, Result};

/// Where an output value is not copied from the input (padding).
const FILL: u32 = u32::MAX;

/// `out[i] = x[map[i]]`, or `fill` where `map[i]` is [`FILL`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct IndexMap {
    map: Vec<u32>,
    fill: f32,
}

impl Kernel for IndexMap {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let x = inputs[0];
        for (o, i) in out.iter_mut().zip(&self.map) {
            *o = if *i == FILL {
                self.fill
            } else {
                x[*i as usize]
            };
        }
    }
}

/// Row-major strides of `shape`.
fn strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1usize; shape.len()];
    for d in (0..shape.len().saturating_sub(1)).rev() {
        s[d] = s[d + 1] * shape[d + 1];
    }
    s
}

/// The index map of `out_shape` where `source(coords)` names the input index of each output
/// coordinate (or `None` for the fill value).
fn index_map(
    node: Node<'_>,
    out_shape: &[usize],
    mut source: impl FnMut(&[usize]) -> Option<usize>,
) -> Result<Vec<u32>> {
    let n = count(out_shape)
        .filter(|n| *n <= MAX_TENSOR_VALUES)
        .ok_or_else(|| node.invalid(format!("an output of shape {out_shape:?} is too large")))?;
    let rank = out_shape.len();
    let mut coords = vec![0usize; rank];
    let mut map = Vec::with_capacity(n);
    for _ in 0..n {
        map.push(source(&coords).map_or(FILL, |i| i as u32));
        for d in (0..rank).rev() {
            coords[d] += 1;
            if coords[d] < out_shape[d] {
                break;
            }
            coords[d] = 0;
        }
    }
    Ok(map)
}

/// `v` moved by `map` into `out_shape`: a step for a float tensor, the values themselves for an
/// integer constant.
fn relayout(
    c: &mut Compiler<'_>,
    node: Node<'_>,
    v: &Value,
    out_shape: Vec<usize>,
    map: Vec<u32>,
    fill: f32,
) -> Result<Value> {
    match &v.data {
        Data::Ints(values) => {
            let moved = map
                .iter()
                .map(|i| {
                    if *i == FILL {
                        fill as i64
                    } else {
                        values.get(*i as usize).copied().unwrap_or(0)
                    }
                })
                .collect();
            Ok(Value::ints(out_shape, moved))
        }
        Data::Float(slot) => c.step(node, vec![*slot], out_shape, IndexMap { map, fill }),
    }
}

/// Compiles Identity and Dropout (inference: the input itself; Dropout's mask is refused).
/// Dropout's mask, in inference, is all true.
pub(crate) fn identity(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let x = c.required(node, 0)?;
    if node.op() != "Dropout" {
        return Ok(vec![x]);
    }
    let training = match c.input(node, 2)? {
        None => node.int("is_test", 1) == 0 && node.opset < 7,
        Some(Value {
            data: Data::Ints(v),
            ..
        }) => v.iter().any(|t| *t != 0),
        Some(_) => return Err(node.unsupported("a training_mode that is not constant")),
    };
    if training {
        return Err(node.unsupported("training mode"));
    }
    let mask = Value::ints(x.shape.clone(), vec![1; size(&x.shape)]);
    Ok(vec![x, mask])
}

/// Concatenation: each input is `outer` blocks of `inner` values, written side by side.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Concat {
    inners: Vec<usize>,
    outer: usize,
}

impl Kernel for Concat {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let mut at = 0;
        for o in 0..self.outer {
            for (data, inner) in inputs.iter().zip(&self.inners) {
                out[at..at + inner].copy_from_slice(&data[o * inner..(o + 1) * inner]);
                at += inner;
            }
        }
    }
}

/// Compiles Concat (float tensors, or integer constants of any rank).
pub(crate) fn concat(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let first = c.required(node, 0)?;
    let rank = first.shape.len();
    let ax = node.axis(node.int("axis", 0), rank)?;
    let mut out_shape = first.shape.clone();
    let mut along = 0usize;
    let mut parts = Vec::new();
    for i in 0..node.proto.input.len() {
        let v = c.required(node, i)?;
        if v.shape.len() != rank
            || v.shape
                .iter()
                .enumerate()
                .any(|(d, n)| d != ax && first.shape.get(d) != Some(n))
        {
            return Err(node.invalid(format!(
                "shapes {:?} and {:?} do not concatenate on axis {ax}",
                first.shape, v.shape
            )));
        }
        along += v.shape[ax];
        parts.push(v);
    }
    out_shape[ax] = along;
    let outer = size(&first.shape[..ax]);
    let inners: Vec<usize> = parts.iter().map(|v| size(&v.shape[ax..])).collect();
    if parts.iter().all(|v| matches!(v.data, Data::Ints(_))) {
        let mut values = Vec::with_capacity(size(&out_shape));
        for o in 0..outer {
            for (v, inner) in parts.iter().zip(&inners) {
                if let Data::Ints(x) = &v.data {
                    values.extend_from_slice(&x[o * inner..(o + 1) * inner]);
                }
            }
        }
        return Ok(vec![Value::ints(out_shape, values)]);
    }
    let mut slots = Vec::with_capacity(parts.len());
    for i in 0..parts.len() {
        let (_, s) = c.float_input(node, i)?;
        slots.push(s);
    }
    let kernel = Concat { inners, outer };
    Ok(vec![c.step(node, slots, out_shape, kernel)?])
}

/// Compiles Transpose (`perm`, reversed by default).
pub(crate) fn transpose(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let rank = v.shape.len();
    let perm: Vec<usize> = match node.ints("perm") {
        None => (0..rank).rev().collect(),
        Some(p) => p
            .iter()
            .map(|a| node.axis(*a, rank))
            .collect::<Result<_>>()?,
    };
    let mut sorted = perm.clone();
    sorted.sort_unstable();
    if sorted != (0..rank).collect::<Vec<_>>() {
        return Err(node.invalid(format!("perm {perm:?} of a rank-{rank} tensor")));
    }
    let out_shape: Vec<usize> = perm.iter().map(|a| v.shape[*a]).collect();
    let in_strides = strides(&v.shape);
    let map = index_map(node, &out_shape, |o| {
        Some(o.iter().zip(&perm).map(|(i, a)| i * in_strides[*a]).sum())
    })?;
    Ok(vec![relayout(c, node, &v, out_shape, map, 0.0)?])
}

/// Compiles Slice: `starts`, `ends`, `axes`, `steps` as inputs (opset 10) or attributes
/// (before), clamped as ONNX says.
pub(crate) fn slice(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let rank = v.shape.len();
    let (starts, ends, axes, steps) = if node.opset < 10 {
        (
            node.ints("starts"),
            node.ints("ends"),
            node.ints("axes"),
            None,
        )
    } else {
        (
            c.ints_input(node, 1)?,
            c.ints_input(node, 2)?,
            c.ints_input(node, 3)?,
            c.ints_input(node, 4)?,
        )
    };
    let starts = starts.ok_or_else(|| node.invalid("no starts"))?;
    let ends = ends.ok_or_else(|| node.invalid("no ends"))?;
    if ends.len() != starts.len() {
        return Err(node.invalid(format!("starts {starts:?} and ends {ends:?}")));
    }
    let axes: Vec<usize> = match axes {
        None => (0..starts.len()).collect(),
        Some(a) => a
            .iter()
            .map(|x| node.axis(*x, rank))
            .collect::<Result<_>>()?,
    };
    let steps = steps.unwrap_or_else(|| vec![1; starts.len()]);
    if axes.len() != starts.len() || steps.len() != starts.len() {
        return Err(node.invalid("starts, ends, axes and steps of different lengths"));
    }
    // Per dimension: first input index and step; the output's extent.
    let mut first = vec![0i64; rank];
    let mut step = vec![1i64; rank];
    let mut out_shape = v.shape.clone();
    for (((a, s), e), st) in axes.iter().zip(&starts).zip(&ends).zip(&steps) {
        let dim = v.shape[*a] as i64;
        if *st == 0 {
            return Err(node.invalid("a step of 0"));
        }
        let fix = |x: i64| if x < 0 { x.saturating_add(dim) } else { x };
        let (s, e) = if *st > 0 {
            (fix(*s).clamp(0, dim), fix(*e).clamp(0, dim))
        } else {
            (fix(*s).clamp(0, dim - 1), fix(*e).clamp(-1, dim - 1))
        };
        let n = if *st > 0 {
            (e - s).max(0).div_euclid(*st) + i64::from((e - s).max(0) % st != 0)
        } else {
            (s - e).max(0).div_euclid(-st) + i64::from((s - e).max(0) % (-st) != 0)
        };
        first[*a] = s;
        step[*a] = *st;
        out_shape[*a] = n.max(0) as usize;
    }
    let in_strides = strides(&v.shape);
    let map = index_map(node, &out_shape, |o| {
        let mut at = 0i64;
        for d in 0..rank {
            at += (first[d] + o[d] as i64 * step[d]) * in_strides[d] as i64;
        }
        Some(at as usize)
    })?;
    Ok(vec![relayout(c, node, &v, out_shape, map, 0.0)?])
}

/// Compiles Gather along `axis` with constant indices (negative ones from the end).
pub(crate) fn gather(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let indices = c.required(node, 1)?;
    let Data::Ints(idx) = &indices.data else {
        return Err(node.unsupported("indices that are not a constant integer tensor"));
    };
    let rank = v.shape.len();
    let axis = node.axis(node.int("axis", 0), rank)?;
    let dim = v.shape[axis] as i64;
    let idx = idx
        .iter()
        .map(|i| {
            let j = if *i < 0 { i + dim } else { *i };
            if (0..dim).contains(&j) {
                Ok(j as usize)
            } else {
                Err(node.invalid(format!("index {i} outside a dimension of {dim}")))
            }
        })
        .collect::<Result<Vec<_>>>()?;
    let mut out_shape = v.shape[..axis].to_vec();
    out_shape.extend_from_slice(&indices.shape);
    out_shape.extend_from_slice(&v.shape[axis + 1..]);
    let in_strides = strides(&v.shape);
    let q = indices.shape.len();
    let idx_strides = strides(&indices.shape);
    let map = index_map(node, &out_shape, |o| {
        let mut at = 0usize;
        for d in 0..axis {
            at += o[d] * in_strides[d];
        }
        let k: usize = (0..q).map(|j| o[axis + j] * idx_strides[j]).sum();
        at += idx[k] * in_strides[axis];
        for d in axis + 1..rank {
            at += o[d + q - 1] * in_strides[d];
        }
        Some(at)
    })?;
    Ok(vec![relayout(c, node, &v, out_shape, map, 0.0)?])
}

/// Compiles Pad: modes constant, reflect, edge and wrap; negative pads crop.
pub(crate) fn pad(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let rank = v.shape.len();
    let (pads, fill, axes) = if node.opset < 11 {
        (
            node.ints("pads").or_else(|| node.ints("paddings")),
            node.float("value", 0.0),
            None,
        )
    } else {
        let fill = match c.input(node, 2)?.cloned() {
            None => 0.0,
            Some(Value {
                data: Data::Float(Slot::Const(k)),
                ..
            }) => c.const_data(k).first().copied().unwrap_or(0.0),
            Some(Value {
                data: Data::Ints(i),
                ..
            }) => i.first().copied().unwrap_or(0) as f32,
            Some(_) => return Err(node.unsupported("a constant_value that is not constant")),
        };
        (c.ints_input(node, 1)?, fill, c.ints_input(node, 3)?)
    };
    let pads = pads.ok_or_else(|| node.invalid("no pads"))?;
    let axes: Vec<usize> = match axes {
        None => (0..rank).collect(),
        Some(a) => a
            .iter()
            .map(|x| node.axis(*x, rank))
            .collect::<Result<_>>()?,
    };
    if pads.len() != 2 * axes.len() {
        return Err(node.invalid(format!("{} pads for {} axes", pads.len(), axes.len())));
    }
    let mode = node.string("mode").unwrap_or_else(|| "constant".into());
    if !matches!(mode.as_str(), "constant" | "edge" | "wrap" | "reflect") {
        return Err(node.invalid(format!("mode {mode:?}")));
    }
    // Negative pads crop first; the rest pads the cropped input (as ONNX's reference does).
    let mut pad_begin = vec![0i64; rank];
    let mut crop_begin = vec![0i64; rank];
    let mut kept = v.shape.iter().map(|d| *d as i64).collect::<Vec<_>>();
    let mut out_shape = v.shape.clone();
    for (j, a) in axes.iter().enumerate() {
        let (b, e) = (pads[j], pads[j + axes.len()]);
        let dim = v.shape[*a] as i64;
        let n = dim + b + e;
        let crop = b.min(0).abs() + e.min(0).abs();
        if n < 0 || (crop > dim && mode != "constant") {
            return Err(node.invalid(format!("pads {pads:?} of a dimension of {dim}")));
        }
        pad_begin[*a] = b.max(0);
        crop_begin[*a] = (-b).max(0);
        kept[*a] = (dim - crop).max(0);
        out_shape[*a] = n as usize;
    }
    if mode != "constant" && kept.contains(&0) && out_shape.iter().any(|d| *d > 0) {
        return Err(node.invalid(format!("{mode} padding of an empty tensor")));
    }
    let in_strides = strides(&v.shape);
    let map = index_map(node, &out_shape, |o| {
        let mut at = 0usize;
        for d in 0..rank {
            let n = kept[d];
            let mut i = o[d] as i64 - pad_begin[d];
            if !(0..n).contains(&i) {
                i = match mode.as_str() {
                    "edge" => i.clamp(0, n - 1),
                    "wrap" => i.rem_euclid(n),
                    "reflect" if n > 1 => {
                        let period = 2 * (n - 1);
                        let r = i.rem_euclid(period);
                        if r < n { r } else { period - r }
                    }
                    "reflect" => 0,
                    _ => return None,
                };
            }
            at += (i + crop_begin[d]) as usize * in_strides[d];
        }
        Some(at)
    })?;
    Ok(vec![relayout(c, node, &v, out_shape, map, fill)?])
}

/// Compiles Expand: the input broadcast to a constant shape.
pub(crate) fn expand(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let dims = c
        .ints_input(node, 1)?
        .ok_or_else(|| node.invalid("no shape input"))?;
    let target = dims
        .iter()
        .map(|d| node.non_negative(*d, "dimension"))
        .collect::<Result<Vec<_>>>()?;
    let out_shape = broadcast_shape(&v.shape, &target)
        .ok_or_else(|| node.invalid(format!("{:?} does not broadcast to {target:?}", v.shape)))?;
    let s = broadcast_strides(&v.shape, &out_shape);
    let map = index_map(node, &out_shape, |o| {
        Some(o.iter().zip(&s).map(|(i, s)| i * s).sum())
    })?;
    Ok(vec![relayout(c, node, &v, out_shape, map, 0.0)?])
}
