//! Gemm and MatMul: matrix products through `kernels::gemm`, every output value one sum over
//! the shared dimension in order. MatMul of more than two dimensions runs one product per
//! (broadcast) batch matrix.

// Indices are bounded by shapes checked when the network was compiled.
#![allow(clippy::indexing_slicing)]

use super::elementwise::{Binary, Broadcast};
use super::{Ctx, Kernel, Scratch};
use crate::Result;
use crate::compile::{Compiler, Data, Node, Slot, Value, broadcast_shape, broadcast_strides, size};
use crate::kernels::{self, KernelPath, PackedA, PackedB};

/// A fully connected product: `y[r][m] = alpha·(Σ_k x[r][k]·w[k][m]) + beta·c` with `w` given
/// as a `k × ldw` row-major matrix (columns past `m` zero).
#[derive(Debug, Clone)]
pub(crate) struct Dense {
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
    pub fn apply(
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

impl Kernel for Dense {
    fn run(&self, ctx: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let mut rest = inputs[1..].iter();
        let b = if self.weights.is_none() {
            rest.next().copied()
        } else {
            None
        };
        let c = if self.bias.is_some() {
            rest.next().copied()
        } else {
            None
        };
        self.apply(ctx.path, inputs[0], b, c, out, &mut ctx.scratch);
    }
}

/// Compiles Gemm (2-D, the bias broadcast).
pub(crate) fn gemm(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    dense(c, node)
}

/// Compiles MatMul: 2-D as Gemm; 1-D operands promoted as numpy does; higher ranks as a batch
/// of products over the broadcast leading dimensions.
pub(crate) fn matmul(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let (sa, a) = c.float_input(node, 0)?;
    let (sb, b) = c.float_input(node, 1)?;
    if sa.len() == 2 && sb.len() == 2 {
        return dense(c, node);
    }
    if sa.is_empty() || sb.is_empty() {
        return Err(node.invalid(format!("a scalar operand ({sa:?} × {sb:?})")));
    }
    // Promote 1-D operands: [k] as [1, k] on the left, [k, 1] on the right; the added
    // dimension is dropped from the output.
    let pa = if sa.len() == 1 {
        vec![1, sa[0]]
    } else {
        sa.clone()
    };
    let pb = if sb.len() == 1 {
        vec![sb[0], 1]
    } else {
        sb.clone()
    };
    let (m, k) = (pa[pa.len() - 2], pa[pa.len() - 1]);
    let (kb, n) = (pb[pb.len() - 2], pb[pb.len() - 1]);
    if k != kb {
        return Err(node.invalid(format!("{sa:?} × {sb:?} do not multiply")));
    }
    let batch = broadcast_shape(&pa[..pa.len() - 2], &pb[..pb.len() - 2]).ok_or_else(|| {
        node.invalid(format!(
            "the batch dimensions of {sa:?} and {sb:?} do not broadcast"
        ))
    })?;
    let a_strides = broadcast_strides(&pa[..pa.len() - 2], &batch);
    let b_strides = broadcast_strides(&pb[..pb.len() - 2], &batch);
    let mut out_shape = batch.clone();
    if sa.len() > 1 {
        out_shape.push(m);
    }
    if sb.len() > 1 {
        out_shape.push(n);
    }
    // Constant right-hand matrices packed once.
    let packed = match b {
        Slot::Const(i) => {
            let w = c.const_data(i);
            let matrices = size(&pb[..pb.len() - 2]);
            Some(
                (0..matrices)
                    .map(|j| PackedB::pack(&w[j * k * n..(j + 1) * k * n], k, n, n))
                    .collect(),
            )
        }
        Slot::Buffer(_) => None,
    };
    let kernel = BatchedMatMul {
        m,
        k,
        n,
        batch,
        a_strides,
        b_strides,
        packed,
    };
    let inputs = if kernel.packed.is_some() {
        vec![a]
    } else {
        vec![a, b]
    };
    Ok(vec![c.step(node, inputs, out_shape, kernel)?])
}

/// A batch of `m × k` by `k × n` products; the operands' batch strides count matrices (0 where
/// broadcast).
#[derive(Debug, Clone)]
pub(crate) struct BatchedMatMul {
    m: usize,
    k: usize,
    n: usize,
    batch: Vec<usize>,
    a_strides: Vec<usize>,
    b_strides: Vec<usize>,
    /// The right-hand matrices packed, when constant.
    packed: Option<Vec<PackedB>>,
}

impl Kernel for BatchedMatMul {
    fn run(&self, ctx: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]) {
        let (m, k, n) = (self.m, self.k, self.n);
        let rank = self.batch.len();
        for flat in 0..size(&self.batch) {
            let (mut rest, mut ia, mut ib) = (flat, 0usize, 0usize);
            for d in (0..rank).rev() {
                let i = rest % self.batch[d];
                rest /= self.batch[d];
                ia += i * self.a_strides[d];
                ib += i * self.b_strides[d];
            }
            let a = PackedA::pack(&inputs[0][ia * m * k..(ia + 1) * m * k], m, k, k);
            let y = &mut out[flat * m * n..(flat + 1) * m * n];
            match &self.packed {
                Some(packed) => kernels::gemm(ctx.path, &a, &packed[ib], None, y, n),
                None => {
                    let b = &inputs[1][ib * k * n..(ib + 1) * k * n];
                    let Scratch { b: packed, .. } = &mut ctx.scratch;
                    packed.reset(k, n);
                    for kk in 0..k {
                        packed.set_row(kk, &b[kk * n..(kk + 1) * n]);
                    }
                    kernels::gemm(ctx.path, &a, packed, None, y, n);
                }
            }
        }
    }
}
fn dense(c: &mut Compiler<'_>, node: Node<'_>) -> Result<Vec<Value>> {
    let gemm = node.op() == "Gemm";
    let (sa, a) = c.float_input(node, 0)?;
    let (sb, b) = c.float_input(node, 1)?;
    let (transpose_a, transpose_b) = if gemm {
        (node.int("transA", 0) != 0, node.int("transB", 0) != 0)
    } else {
        (false, false)
    };
    let (Ok([ra, ca]), Ok([rb, cb])) = (
        <[usize; 2]>::try_from(sa.as_slice()),
        <[usize; 2]>::try_from(sb.as_slice()),
    ) else {
        return Err(node.unsupported(format!(
            "operands of shapes {sa:?} and {sb:?}; 2-D products only"
        )));
    };
    let (m, k) = if transpose_a { (ca, ra) } else { (ra, ca) };
    let (kb, n) = if transpose_b { (cb, rb) } else { (rb, cb) };
    if k != kb {
        return Err(node.invalid(format!("{sa:?} × {sb:?} do not multiply")));
    }
    let weights = match b {
        Slot::Const(ci) => {
            let w = c.const_data(ci).to_vec();
            let laid = if transpose_b {
                // w is n × k: column `col` of B is row `col` of w.
                let mut t = vec![0.0f32; k * n];
                for (col, row) in w.chunks(k.max(1)).enumerate() {
                    for (kk, v) in row.iter().enumerate() {
                        if let Some(x) = t.get_mut(kk * n + col) {
                            *x = *v;
                        }
                    }
                }
                kernels::PackedB::pack(&t, k, n, n)
            } else {
                kernels::PackedB::pack(&w, k, n, n)
            };
            Some(laid)
        }
        Slot::Buffer(_) => None,
    };
    let (bias_slot, bias) = match if gemm {
        c.input(node, 2)?.cloned()
    } else {
        None
    } {
        None => (None, None),
        Some(v) => {
            let Data::Float(slot) = v.data else {
                return Err(node.unsupported("an integer bias"));
            };
            let out = [m, n];
            if v.shape.len() > 2
                || v.shape
                    .iter()
                    .rev()
                    .zip(out.iter().rev())
                    .any(|(s, o)| *s != 1 && s != o)
            {
                return Err(node.invalid(format!(
                    "bias of shape {:?} for an output of {out:?}",
                    v.shape
                )));
            }
            let mut padded = vec![1usize; 2 - v.shape.len()];
            padded.extend_from_slice(&v.shape);
            (
                Some(slot),
                Some(Broadcast {
                    op: Binary::Add,
                    out_shape: out.to_vec(),
                    a_strides: vec![0, 0],
                    b_strides: broadcast_strides(&padded, &out),
                }),
            )
        }
    };
    let dense = Dense {
        rows: m,
        depth: k,
        columns: n,
        weights,
        transpose_a,
        transpose_b,
        alpha: if gemm { node.float("alpha", 1.0) } else { 1.0 },
        beta: if gemm { node.float("beta", 1.0) } else { 1.0 },
        bias,
    };
    let mut inputs = vec![a];
    if dense.weights.is_none() {
        inputs.push(b);
    }
    if let Some(bias) = bias_slot {
        inputs.push(bias);
    }
    Ok(vec![c.step(node, inputs, vec![m, n], dense)?])
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::ops::test_values as values;

    #[test]
    fn batched_matmul_on_every_path_gives_the_bits_of_the_plain_loop() {
        // [2, 3, m, k] × [3, k, n] (B broadcast over the first dimension), B at run time and
        // constant.
        let (m, k, n) = (5, 37, 19);
        let a = values(6 * m * k, 1);
        let b = values(3 * k * n, 2);
        let mut want = vec![0.0f32; 6 * m * n];
        for batch in 0..6 {
            let bb = batch % 3;
            for i in 0..m {
                for p in 0..n {
                    let mut acc = 0.0f32;
                    for kk in 0..k {
                        acc += a[(batch * m + i) * k + kk] * b[(bb * k + kk) * n + p];
                    }
                    want[(batch * m + i) * n + p] = acc;
                }
            }
        }
        let packed: Vec<PackedB> = (0..3)
            .map(|j| PackedB::pack(&b[j * k * n..(j + 1) * k * n], k, n, n))
            .collect();
        for constant in [false, true] {
            let kernel = BatchedMatMul {
                m,
                k,
                n,
                batch: vec![2, 3],
                a_strides: vec![3, 1],
                b_strides: vec![0, 1],
                packed: constant.then(|| packed.clone()),
            };
            for path in KernelPath::all_available() {
                let mut y = vec![f32::NAN; want.len()];
                let mut ctx = Ctx::new(path);
                let inputs: Vec<&[f32]> = if constant { vec![&a] } else { vec![&a, &b] };
                kernel.run(&mut ctx, &inputs, &mut y);
                let same = y.iter().zip(&want).all(|(x, w)| x.to_bits() == w.to_bits());
                assert!(same, "constant {constant} on {}", path.name());
            }
        }
    }
}
