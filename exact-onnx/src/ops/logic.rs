//! Comparisons, logic and selection — Equal, Less, Greater, LessOrEqual, GreaterOrEqual, Not,
//! And, Or, Xor, Where, Mod, Size — as exporters write them for shapes and masks: computed at
//! compile time on constants (booleans as the integers 0 and 1), and Where also at run time
//! between float tensors under a constant condition.

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use super::{Ctx, Kernel};
use crate::Result;
use crate::compile::{Compiler, Data, Node, Slot, Value, broadcast_shape, broadcast_strides, size};

/// A constant's values as f64 (integers exactly), `None` for a computed tensor.
fn constant(c: &Compiler<'_>, v: &Value) -> Option<Vec<f64>> {
    match &v.data {
        Data::Ints(values) => Some(values.iter().map(|x| *x as f64).collect()),
        Data::Float(Slot::Const(k)) => {
            Some(c.const_data(*k).iter().map(|x| f64::from(*x)).collect())
        }
        Data::Float(Slot::Buffer(_)) => None,
    }
}

/// The offsets into each of `shapes` of every element of their broadcast shape.
fn broadcast_offsets(node: Node<'_>, shapes: &[&[usize]]) -> Result<(Vec<usize>, Vec<Vec<usize>>)> {
    let mut out = Vec::new();
    for s in shapes {
        out = broadcast_shape(&out, s)
            .ok_or_else(|| node.invalid(format!("shapes {shapes:?} do not broadcast")))?;
    }
    let strides: Vec<Vec<usize>> = shapes.iter().map(|s| broadcast_strides(s, &out)).collect();
    let rank = out.len();
    let n = size(&out);
    if n > crate::MAX_TENSOR_VALUES {
        return Err(node.invalid(format!("an output of shape {out:?} is too large")));
    }
    let mut offsets = vec![Vec::with_capacity(n); shapes.len()];
    for flat in 0..n {
        let mut rest = flat;
        let mut at = vec![0usize; shapes.len()];
        for d in (0..rank).rev() {
            let i = rest % out[d];
            rest /= out[d];
            for (a, s) in at.iter_mut().zip(&strides) {
                *a += i * s[d];
            }
        }
        for (o, a) in offsets.iter_mut().zip(at) {
            o.push(a);
        }
    }
    Ok((out, offsets))
}

/// Compiles the comparisons and the two-input logic operators (constants only).
pub(crate) fn compare(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (a, b) = (c.required(node, 0)?, c.required(node, 1)?);
    let (Some(va), Some(vb)) = (constant(c, &a), constant(c, &b)) else {
        return Err(node.unsupported(
            "a comparison of computed tensors (the exact engine compares constants only)",
        ));
    };
    let (out, offsets) = broadcast_offsets(node, &[&a.shape, &b.shape])?;
    let op = node.op();
    let values = offsets[0]
        .iter()
        .zip(&offsets[1])
        .map(|(i, j)| {
            let (x, y) = (va[*i], vb[*j]);
            i64::from(match op {
                "Equal" => x == y,
                "Less" => x < y,
                "LessOrEqual" => x <= y,
                "Greater" => x > y,
                "GreaterOrEqual" => x >= y,
                "And" => x != 0.0 && y != 0.0,
                "Or" => x != 0.0 || y != 0.0,
                _ => (x != 0.0) != (y != 0.0),
            })
        })
        .collect();
    Ok(vec![Value::ints(out, values)])
}

/// Compiles Not (constants only).
pub(crate) fn not(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    let Data::Ints(values) = &v.data else {
        return Err(node.unsupported("a computed or float tensor"));
    };
    let values = values.iter().map(|x| i64::from(*x == 0)).collect();
    Ok(vec![Value::ints(v.shape.clone(), values)])
}

/// Compiles Size: the input's number of values.
pub(crate) fn size_of(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let v = c.required(node, 0)?;
    Ok(vec![Value::ints(vec![], vec![size(&v.shape) as i64])])
}

/// Compiles Mod of integer constants (`fmod` 0: the divisor's sign, as Python; 1: the
/// dividend's, as C).
pub(crate) fn modulo(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (a, b) = (c.required(node, 0)?, c.required(node, 1)?);
    let (Data::Ints(va), Data::Ints(vb)) = (&a.data, &b.data) else {
        return Err(node.unsupported("Mod of tensors that are not integer constants"));
    };
    let fmod = node.int("fmod", 0) != 0;
    let (out, offsets) = broadcast_offsets(node, &[&a.shape, &b.shape])?;
    let mut values = Vec::with_capacity(offsets[0].len());
    for (i, j) in offsets[0].iter().zip(&offsets[1]) {
        let (x, y) = (va[*i], vb[*j]);
        if y == 0 {
            return Err(node.invalid("a division by zero"));
        }
        values.push(if fmod {
            x.wrapping_rem(y)
        } else {
            let r = x.wrapping_rem(y);
            if r != 0 && ((r < 0) != (y < 0)) {
                r + y
            } else {
                r
            }
        });
    }
    Ok(vec![Value::ints(out, values)])
}

/// `out[i] = cond[i] ? x[xi[i]] : y[yi[i]]` over the broadcast shape, the condition constant.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Select {
    pick: Vec<(bool, u32)>,
}

impl Kernel for Select {
    fn run(&self, _: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let (x, y) = (inputs[0], inputs[1]);
        for (o, (first, at)) in out.iter_mut().zip(&self.pick) {
            *o = if *first {
                x[*at as usize]
            } else {
                y[*at as usize]
            };
        }
    }
}

/// Compiles Where: the condition a constant; integer branches folded, float ones selected at
/// run time.
pub(crate) fn select(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let cond = c.required(node, 0)?;
    let Data::Ints(mask) = &cond.data else {
        return Err(node.unsupported("a condition that is not a constant"));
    };
    let (x, y) = (c.required(node, 1)?, c.required(node, 2)?);
    let (out, offsets) = broadcast_offsets(node, &[&cond.shape, &x.shape, &y.shape])?;
    if let (Data::Ints(vx), Data::Ints(vy)) = (&x.data, &y.data) {
        let values = (0..offsets[0].len())
            .map(|i| {
                if mask[offsets[0][i]] != 0 {
                    vx[offsets[1][i]]
                } else {
                    vy[offsets[2][i]]
                }
            })
            .collect();
        return Ok(vec![Value::ints(out, values)]);
    }
    let (_, sx) = c.float_input(node, 1)?;
    let (_, sy) = c.float_input(node, 2)?;
    let pick = (0..offsets[0].len())
        .map(|i| {
            if mask[offsets[0][i]] != 0 {
                (true, offsets[1][i] as u32)
            } else {
                (false, offsets[2][i] as u32)
            }
        })
        .collect();
    Ok(vec![c.step(node, vec![sx, sy], out, Select { pick })?])
}
