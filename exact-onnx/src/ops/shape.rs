//! Shapes and constants, computed at compile time: Shape, Constant, ConstantOfShape, Cast,
//! CastLike, Range, and the views that change a tensor's shape but not its data (Reshape,
//! Flatten, Squeeze, Unsqueeze). The arithmetic an exporter writes for `x.view(x.size(0), -1)`
//! (Shape → Gather → Unsqueeze → Concat → Reshape) folds to a constant shape here.

use crate::Result;
use crate::compile::{Compiler, Data, Node, Slot, Value, count};
use crate::proto::data_type;

/// Compiles Shape (with `start`/`end`): the input's dimensions as a constant.
pub(crate) fn shape(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let rank = v.shape.len() as i64;
    let clamp = |x: i64| (if x < 0 { x + rank } else { x }).clamp(0, rank) as usize;
    let start = clamp(node.int("start", 0));
    let end = clamp(node.int("end", rank));
    let dims: Vec<i64> = v
        .shape
        .get(start..end.max(start))
        .unwrap_or(&[])
        .iter()
        .map(|d| *d as i64)
        .collect();
    Ok(vec![Value::ints(vec![dims.len()], dims)])
}

/// Compiles Constant (a tensor, float(s) or int(s)).
pub(crate) fn constant(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let value = if let Some(t) = node.get("value").and_then(|a| a.t.as_ref()) {
        c.constant(t)?
    } else if let Some(a) = node.get("value_float") {
        c.const_value(vec![], vec![a.f])
    } else if let Some(a) = node.get("value_floats") {
        c.const_value(vec![a.floats.len()], a.floats.clone())
    } else if let Some(a) = node.get("value_int") {
        Value::ints(vec![], vec![a.i])
    } else if let Some(a) = node.get("value_ints") {
        Value::ints(vec![a.ints.len()], a.ints.clone())
    } else {
        return Err(
            node.unsupported("a constant of a kind other than a tensor, float(s) or int(s)")
        );
    };
    Ok(vec![value])
}

/// Compiles ConstantOfShape: a constant of the (constant) shape, filled with `value` (float32
/// 0 by default).
pub(crate) fn constant_of_shape(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let dims = c
        .ints_input(node, 0)?
        .ok_or_else(|| node.invalid("no shape input"))?;
    let shape = dims
        .iter()
        .map(|d| node.non_negative(*d, "dimension"))
        .collect::<Result<Vec<_>>>()?;
    let n = count(&shape)
        .filter(|n| *n <= crate::MAX_TENSOR_VALUES)
        .ok_or_else(|| node.invalid(format!("shape {shape:?} is too large")))?;
    let fill = match node.get("value").and_then(|a| a.t.as_ref()) {
        None => c.const_value(vec![1], vec![0.0]),
        Some(t) => c.constant(t)?,
    };
    Ok(vec![match fill.data {
        Data::Float(Slot::Const(k)) => {
            let v = c.const_data(k).first().copied().unwrap_or(0.0);
            c.const_value(shape, vec![v; n])
        }
        Data::Ints(values) => Value::ints(shape, vec![values.first().copied().unwrap_or(0); n]),
        Data::Float(Slot::Buffer(_)) => return Err(node.invalid("a value that is not constant")),
    }])
}

/// What a Cast converts to.
#[derive(Clone, Copy)]
enum Target {
    Float,
    Int,
    Bool,
}

fn target(node: Node<'_>, to: i64) -> Result<Target> {
    Ok(match to as i32 {
        data_type::FLOAT => Target::Float,
        data_type::INT64 | data_type::INT32 => Target::Int,
        data_type::BOOL => Target::Bool,
        other => {
            return Err(node.unsupported(format!(
                "a cast to {}; the exact engine computes in float32",
                data_type::name(other)
            )));
        }
    })
}

fn convert(c: &mut Compiler<'_>, node: Node<'_>, v: Value, to: Target) -> Result<Value> {
    Ok(match (v.data, to) {
        (Data::Float(slot), Target::Float) => Value {
            shape: v.shape,
            data: Data::Float(slot),
        },
        (Data::Ints(values), Target::Float) => {
            // Exact for every integer a shape or an index holds (|v| < 2²⁴).
            let floats = values.iter().map(|v| *v as f32).collect();
            c.const_value(v.shape, floats)
        }
        (Data::Ints(values), Target::Int) => Value::ints(v.shape, values),
        (Data::Ints(values), Target::Bool) => {
            Value::ints(v.shape, values.iter().map(|v| i64::from(*v != 0)).collect())
        }
        (Data::Float(Slot::Const(k)), Target::Int | Target::Bool) => {
            let bool = matches!(to, Target::Bool);
            let values = c
                .const_data(k)
                .iter()
                .map(|f| {
                    if bool {
                        i64::from(*f != 0.0)
                    } else {
                        *f as i64
                    }
                })
                .collect();
            Value::ints(v.shape, values)
        }
        (Data::Float(Slot::Buffer(_)), _) => {
            return Err(node.unsupported(
                "a cast of a computed float tensor to integers; the exact engine computes in float32",
            ));
        }
    })
}

/// Compiles Cast: between float32 and integers (folded when constant); float32 to float32 is
/// the identity.
pub(crate) fn cast(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let to = target(node, node.int("to", 0))?;
    Ok(vec![convert(c, node, v, to)?])
}

/// Compiles CastLike: a cast to the type of the second input.
pub(crate) fn cast_like(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let like = c.required(node, 1)?;
    let to = match like.data {
        Data::Float(_) => Target::Float,
        Data::Ints(_) => Target::Int,
    };
    Ok(vec![convert(c, node, v, to)?])
}

/// Compiles Range of constant scalars: integers, or float32 (`start + i·delta`).
pub(crate) fn range(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let parts = [0, 1, 2].map(|i| c.required(node, i));
    let [start, limit, delta] = parts;
    let (start, limit, delta) = (start?, limit?, delta?);
    if let (Data::Ints(s), Data::Ints(l), Data::Ints(d)) = (&start.data, &limit.data, &delta.data) {
        let (Some(s), Some(l), Some(d)) = (s.first(), l.first(), d.first()) else {
            return Err(node.invalid("empty operands"));
        };
        if *d == 0 {
            return Err(node.invalid("delta 0"));
        }
        let n = ((l - s) as f64 / *d as f64).ceil().max(0.0) as usize;
        if n > crate::MAX_TENSOR_VALUES {
            return Err(node.invalid(format!("{n} values")));
        }
        let values = (0..n as i64).map(|i| s + i * d).collect();
        return Ok(vec![Value::ints(vec![n], values)]);
    }
    let scalar = |v: &Value| -> Result<f32> {
        match v.data {
            Data::Float(Slot::Const(k)) => c
                .const_data(k)
                .first()
                .copied()
                .ok_or_else(|| node.invalid("an empty operand")),
            _ => Err(node.unsupported("operands that are not constants")),
        }
    };
    let (s, l, d) = (scalar(&start)?, scalar(&limit)?, scalar(&delta)?);
    let n = ((l - s) / d).ceil();
    if !(n.is_finite()) || d == 0.0 {
        return Err(node.invalid(format!("range({s}, {l}, {d})")));
    }
    let n = n.max(0.0) as usize;
    if n > crate::MAX_TENSOR_VALUES {
        return Err(node.invalid(format!("{n} values")));
    }
    let values = (0..n).map(|i| s + i as f32 * d).collect();
    Ok(vec![c.const_value(vec![n], values)])
}

/// Compiles Flatten: `[d0…d(a−1), da…]` → `[Π d<a, Π d≥a]`.
pub(crate) fn flatten(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let rank = v.shape.len();
    let a = node.int("axis", 1);
    let a = if a == rank as i64 {
        rank
    } else {
        node.axis(a, rank)?
    };
    let shape = vec![
        count(v.shape.get(..a).unwrap_or(&[])).unwrap_or(0),
        count(v.shape.get(a..).unwrap_or(&[])).unwrap_or(0),
    ];
    Ok(vec![v.alias(shape)])
}

/// Compiles Reshape (a constant target shape; `-1` inferred, `0` copied unless `allowzero`).
pub(crate) fn reshape(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let target = if node.opset < 5 {
        node.ints("shape")
    } else {
        c.ints_input(node, 1)?
    }
    .ok_or_else(|| node.invalid("no shape input"))?;
    let allow_zero = node.int("allowzero", 0) != 0;
    let total = count(&v.shape).unwrap_or(0);
    let mut shape = Vec::with_capacity(target.len());
    let mut infer = None;
    for (i, d) in target.iter().enumerate() {
        match *d {
            -1 if infer.is_none() => {
                infer = Some(i);
                shape.push(1);
            }
            0 if !allow_zero => shape.push(
                v.shape
                    .get(i)
                    .copied()
                    .ok_or_else(|| node.invalid(format!("shape {target:?}")))?,
            ),
            d => shape.push(node.non_negative(d, "shape dimension")?),
        }
    }
    let cannot = || node.invalid(format!("{:?} cannot become {target:?}", v.shape));
    if let Some(i) = infer {
        let known = count(&shape).unwrap_or(0);
        if known == 0 || !total.is_multiple_of(known) {
            return Err(cannot());
        }
        if let Some(d) = shape.get_mut(i) {
            *d = total / known;
        }
    }
    if count(&shape) != Some(total) {
        return Err(cannot());
    }
    Ok(vec![v.alias(shape)])
}

/// The axes of Squeeze/Unsqueeze: an attribute before opset 13, a constant input from it.
fn axes(c: &Compiler<'_>, node: Node<'_>) -> Result<Option<Vec<i64>>> {
    if node.opset < 13 {
        Ok(node.ints("axes"))
    } else {
        c.ints_input(node, 1)
    }
}

/// Compiles Squeeze (the given axes, or every dimension of 1).
pub(crate) fn squeeze(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let rank = v.shape.len();
    let axes = match axes(c, node)? {
        Some(a) => a
            .iter()
            .map(|x| node.axis(*x, rank))
            .collect::<Result<Vec<_>>>()?,
        None => (0..rank).filter(|d| v.shape.get(*d) == Some(&1)).collect(),
    };
    if axes.iter().any(|a| v.shape.get(*a) != Some(&1)) {
        return Err(node.invalid(format!(
            "squeezes a dimension that is not 1 in {:?}",
            v.shape
        )));
    }
    let shape = v
        .shape
        .iter()
        .enumerate()
        .filter(|(d, _)| !axes.contains(d))
        .map(|(_, n)| *n)
        .collect();
    Ok(vec![v.alias(shape)])
}

/// Compiles Unsqueeze.
pub(crate) fn unsqueeze(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let axes = axes(c, node)?.ok_or_else(|| node.invalid("no axes"))?;
    let rank = v.shape.len() + axes.len();
    let axes = axes
        .iter()
        .map(|x| node.axis(*x, rank))
        .collect::<Result<Vec<_>>>()?;
    let mut rest = v.shape.iter();
    let shape = (0..rank)
        .map(|d| {
            if axes.contains(&d) {
                1
            } else {
                rest.next().copied().unwrap_or(1)
            }
        })
        .collect();
    Ok(vec![v.alias(shape)])
}
