//! From a decoded graph to a [`Network`]: every value's shape inferred, integer tensors (shapes,
//! axes, indices) and every step whose inputs are all constants computed here, each node
//! compiled by its operator's module (the registry in [`crate::ops`]).

use std::collections::HashMap;
use std::sync::Arc;

use crate::kernels::KernelPath;
use crate::ops::{self, Ctx, Kernel, Step};
use crate::proto::{AttributeProto, NodeProto, TensorProto, data_type};
use crate::{Error, MAX_NETWORK_VALUES, MAX_TENSOR_VALUES, Model, Network, Result};

/// Where a float tensor lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Slot {
    /// A constant (initializer, `Constant` node or folded step).
    Const(usize),
    /// An activation buffer, written by one step at run time.
    Buffer(usize),
}

/// What a value holds.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Data {
    /// A float32 tensor.
    Float(Slot),
    /// A constant integer tensor (shapes, axes, indices), row-major.
    Ints(Vec<i64>),
}

/// A value of the graph as compiled: its shape and where its data is.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Value {
    pub shape: Vec<usize>,
    pub data: Data,
}

impl Value {
    /// The same data seen with another shape (Reshape, Flatten, Squeeze…: no copy).
    pub fn alias(&self, shape: Vec<usize>) -> Value {
        Value {
            shape,
            data: self.data.clone(),
        }
    }

    /// A constant integer tensor.
    pub fn ints(shape: Vec<usize>, values: Vec<i64>) -> Value {
        Value {
            shape,
            data: Data::Ints(values),
        }
    }
}

/// A node being compiled: its proto and attribute readers.
#[derive(Clone, Copy)]
pub(crate) struct Node<'n> {
    pub proto: &'n NodeProto,
    pub opset: i64,
}

impl<'n> Node<'n> {
    pub fn op(&self) -> &'n str {
        &self.proto.op_type
    }
    pub fn get(&self, name: &str) -> Option<&'n AttributeProto> {
        self.proto.attribute.iter().find(|a| a.name == name)
    }
    pub fn int(&self, name: &str, default: i64) -> i64 {
        self.get(name).map_or(default, |a| a.i)
    }
    pub fn float(&self, name: &str, default: f32) -> f32 {
        self.get(name).map_or(default, |a| a.f)
    }
    pub fn ints(&self, name: &str) -> Option<Vec<i64>> {
        self.get(name).map(|a| a.ints.clone())
    }
    pub fn string(&self, name: &str) -> Option<String> {
        self.get(name)
            .map(|a| String::from_utf8_lossy(&a.s).into_owned())
    }

    /// "Conv node "name"" for messages.
    pub fn describe(&self) -> String {
        describe(self.proto)
    }

    /// An [`Error::Invalid`] about this node.
    pub fn invalid(&self, what: impl std::fmt::Display) -> Error {
        Error::Invalid(format!("{}: {what}", self.describe()))
    }

    /// An [`Error::Unsupported`] about this node.
    pub fn unsupported(&self, what: impl std::fmt::Display) -> Error {
        Error::Unsupported(format!("{}: {what}", self.describe()))
    }

    /// `v` as a count > 0.
    pub fn positive(&self, v: i64, what: &str) -> Result<usize> {
        usize::try_from(v)
            .ok()
            .filter(|v| *v > 0)
            .ok_or_else(|| self.invalid(format!("{what} {v}")))
    }

    /// `v` as a count ≥ 0.
    pub fn non_negative(&self, v: i64, what: &str) -> Result<usize> {
        usize::try_from(v).map_err(|_| self.invalid(format!("{what} {v}")))
    }

    /// An axis in `[-rank, rank)` as an index.
    pub fn axis(&self, v: i64, rank: usize) -> Result<usize> {
        let r = rank as i64;
        let a = if v < 0 { v + r } else { v };
        if (0..r).contains(&a) {
            Ok(a as usize)
        } else {
            Err(self.invalid(format!("axis {v} outside a rank-{rank} tensor")))
        }
    }
}

pub(crate) fn describe(node: &NodeProto) -> String {
    if node.name.is_empty() {
        format!("{} node", node.op_type)
    } else {
        format!("{} node {:?}", node.op_type, node.name)
    }
}

/// The number of values of `shape`, `None` on overflow.
pub(crate) fn count(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |n, d| n.checked_mul(*d))
}

/// The number of values of `shape` (0 on overflow; shapes are checked when made).
pub(crate) fn size(shape: &[usize]) -> usize {
    count(shape).unwrap_or(0)
}

/// Row-major strides of `shape` broadcast to `out` (rank-aligned on the right; 0 where
/// broadcast).
pub(crate) fn broadcast_strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let offset = out.len().saturating_sub(shape.len());
    let mut strides = vec![0usize; out.len()];
    let mut stride = 1usize;
    for d in (0..shape.len()).rev() {
        let dim = shape.get(d).copied().unwrap_or(1);
        if let Some(s) = strides.get_mut(d + offset) {
            *s = if dim == 1 { 0 } else { stride };
        }
        stride *= dim;
    }
    strides
}

/// The shape two shapes broadcast to (numpy's rule), `None` when they do not.
pub(crate) fn broadcast_shape(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let rank = a.len().max(b.len());
    let at = |s: &[usize], d: usize| {
        (d + s.len())
            .checked_sub(rank)
            .and_then(|i| s.get(i))
            .copied()
            .unwrap_or(1)
    };
    (0..rank)
        .map(|d| match (at(a, d), at(b, d)) {
            (x, y) if x == y => Some(x),
            (1, y) => Some(y),
            (x, 1) => Some(x),
            _ => None,
        })
        .collect()
}

pub(crate) struct Compiler<'m> {
    model: &'m Model,
    path: KernelPath,
    values: HashMap<String, Value>,
    consts: Vec<Vec<f32>>,
    buffer_sizes: Vec<usize>,
    steps: Vec<Step>,
}

/// A tensor's values: float32 ones as `Some`, integer ones in `Data::Ints`.
fn tensor_values(t: &TensorProto) -> Result<(Vec<usize>, Data, Option<Vec<f32>>)> {
    let name = &t.name;
    if t.data_location == 1 || !t.external_data.is_empty() {
        return Err(Error::Unsupported(format!(
            "tensor {name:?} keeps its data in an external file"
        )));
    }
    let mut shape = Vec::with_capacity(t.dims.len());
    for d in &t.dims {
        let d = usize::try_from(*d)
            .map_err(|_| Error::Invalid(format!("tensor {name:?} has dimension {d}")))?;
        shape.push(d);
    }
    let n = count(&shape)
        .filter(|n| *n <= MAX_TENSOR_VALUES)
        .ok_or_else(|| {
            Error::Invalid(format!("tensor {name:?} of shape {shape:?} is too large"))
        })?;
    let mismatch = |got: usize| {
        Error::Invalid(format!(
            "tensor {name:?} of shape {shape:?} holds {got} values, {n} expected"
        ))
    };
    match t.data_type {
        data_type::FLOAT => {
            let values: Vec<f32> = if !t.raw_data.is_empty() {
                if t.raw_data.len() != n * 4 {
                    return Err(mismatch(t.raw_data.len() / 4));
                }
                t.raw_data
                    .chunks_exact(4)
                    .filter_map(|b| <[u8; 4]>::try_from(b).ok())
                    .map(f32::from_le_bytes)
                    .collect()
            } else {
                if t.float_data.len() != n {
                    return Err(mismatch(t.float_data.len()));
                }
                t.float_data.clone()
            };
            Ok((shape, Data::Float(Slot::Const(0)), Some(values)))
        }
        data_type::INT64 | data_type::INT32 | data_type::BOOL => {
            let width = match t.data_type {
                data_type::INT64 => 8,
                data_type::INT32 => 4,
                _ => 1,
            };
            let values: Vec<i64> = if !t.raw_data.is_empty() {
                if t.raw_data.len() != n * width {
                    return Err(mismatch(t.raw_data.len() / width));
                }
                t.raw_data
                    .chunks_exact(width)
                    .map(|b| match b {
                        [x] => i64::from(*x != 0),
                        _ => {
                            if let Ok(four) = <[u8; 4]>::try_from(b) {
                                i64::from(i32::from_le_bytes(four))
                            } else {
                                <[u8; 8]>::try_from(b).map_or(0, i64::from_le_bytes)
                            }
                        }
                    })
                    .collect()
            } else if t.data_type == data_type::INT64 {
                t.int64_data.clone()
            } else {
                // int32 and bool are both stored in int32_data.
                t.int32_data.iter().map(|v| i64::from(*v)).collect()
            };
            if values.len() != n {
                return Err(mismatch(values.len()));
            }
            Ok((shape, Data::Ints(values), None))
        }
        other => Err(Error::Unsupported(format!(
            "tensor {name:?} is {}; the exact engine runs float32 models",
            data_type::name(other)
        ))),
    }
}

impl<'m> Compiler<'m> {
    pub fn new(model: &'m Model, path: KernelPath) -> Result<Self> {
        let mut compiler = Compiler {
            model,
            path,
            values: HashMap::new(),
            consts: Vec::new(),
            buffer_sizes: Vec::new(),
            steps: Vec::new(),
        };
        if let Some(sparse) = model.graph.sparse_initializer.first() {
            return Err(Error::Unsupported(format!(
                "the graph has sparse initializers (dims {:?})",
                sparse.dims
            )));
        }
        for t in &model.graph.initializer {
            let value = compiler.constant(t)?;
            compiler.values.insert(t.name.clone(), value);
        }
        Ok(compiler)
    }

    /// A tensor as a constant value.
    pub fn constant(&mut self, t: &TensorProto) -> Result<Value> {
        let (shape, data, floats) = tensor_values(t)?;
        let data = match floats {
            Some(values) => Data::Float(Slot::Const(self.push_const(values))),
            None => data,
        };
        Ok(Value { shape, data })
    }

    /// Stores constant float values; returns their index.
    pub fn push_const(&mut self, values: Vec<f32>) -> usize {
        self.consts.push(values);
        self.consts.len() - 1
    }

    /// A float constant value.
    pub fn const_value(&mut self, shape: Vec<usize>, values: Vec<f32>) -> Value {
        let c = self.push_const(values);
        Value {
            shape,
            data: Data::Float(Slot::Const(c)),
        }
    }

    /// The values of a constant slot.
    pub fn const_data(&self, c: usize) -> &[f32] {
        self.consts.get(c).map_or(&[], Vec::as_slice)
    }

    fn buffer(&mut self, shape: &[usize], node: Node<'_>) -> Result<usize> {
        let n = count(shape)
            .filter(|n| *n <= MAX_TENSOR_VALUES)
            .ok_or_else(|| node.invalid(format!("an output of shape {shape:?} is too large")))?;
        let total: usize = self.buffer_sizes.iter().sum::<usize>() + n;
        if total > MAX_NETWORK_VALUES {
            return Err(node.invalid(format!(
                "the network's activations would exceed {} MiB",
                (MAX_NETWORK_VALUES * 4) >> 20
            )));
        }
        self.buffer_sizes.push(n);
        Ok(self.buffer_sizes.len() - 1)
    }

    /// Adds a step computing a float tensor of `shape` from `inputs` with `kernel`; when every
    /// input is a constant the step runs here, once, and its output is a constant.
    pub fn step(
        &mut self,
        node: Node<'_>,
        inputs: Vec<Slot>,
        shape: Vec<usize>,
        kernel: impl Kernel + 'static,
    ) -> Result<Value> {
        if count(&shape) == Some(0) {
            // Nothing to compute.
            return Ok(self.const_value(shape, Vec::new()));
        }
        if inputs.iter().all(|s| matches!(s, Slot::Const(_))) {
            let n = count(&shape)
                .filter(|n| *n <= MAX_TENSOR_VALUES)
                .ok_or_else(|| {
                    node.invalid(format!("an output of shape {shape:?} is too large"))
                })?;
            let mut out = vec![0.0f32; n];
            {
                let ins: Vec<&[f32]> = inputs
                    .iter()
                    .map(|s| match s {
                        Slot::Const(c) => self.const_data(*c),
                        Slot::Buffer(_) => &[],
                    })
                    .collect();
                let mut ctx = Ctx::new(self.path);
                kernel.run(&mut ctx, &ins, &mut out);
            }
            return Ok(self.const_value(shape, out));
        }
        let y = self.buffer(&shape, node)?;
        self.steps.push(Step {
            inputs,
            output: y,
            kernel: Arc::new(kernel),
        });
        Ok(Value {
            shape,
            data: Data::Float(Slot::Buffer(y)),
        })
    }

    /// Compiles the graph for its float inputs of `input_shapes`, in the graph's order (an
    /// empty list for a graph of constants alone).
    pub fn compile(mut self, input_shapes: &[&[usize]]) -> Result<Network> {
        let inputs = self.model.inputs();
        if inputs.len() != input_shapes.len() {
            return Err(Error::Unsupported(format!(
                "the graph has {} inputs and {} shapes were given",
                inputs.len(),
                input_shapes.len()
            )));
        }
        let mut input_lens = Vec::new();
        for (input, input_shape) in inputs.iter().zip(input_shapes) {
            if !input.is_float32() {
                return Err(Error::Unsupported(format!(
                    "input {:?} is {}; float32 expected",
                    input.name, input.element_type
                )));
            }
            if !input.shape.is_empty()
                && (input.shape.len() != input_shape.len()
                    || input
                        .shape
                        .iter()
                        .zip(input_shape.iter())
                        .any(|(d, s)| *d >= 0 && *d as usize != *s))
            {
                return Err(Error::Invalid(format!(
                    "input {:?} is declared {:?}, not {input_shape:?}",
                    input.name, input.shape
                )));
            }
            let input_len = count(input_shape)
                .filter(|n| *n <= MAX_TENSOR_VALUES)
                .ok_or_else(|| {
                    Error::Invalid(format!("input shape {input_shape:?} is too large"))
                })?;
            self.buffer_sizes.push(input_len);
            input_lens.push(input_len);
            self.values.insert(
                input.name.clone(),
                Value {
                    shape: input_shape.to_vec(),
                    data: Data::Float(Slot::Buffer(self.buffer_sizes.len() - 1)),
                },
            );
        }
        let graph = &self.model.graph;
        for proto in &graph.node {
            if !(proto.domain.is_empty() || proto.domain == "ai.onnx") {
                return Err(Error::Unsupported(format!(
                    "{} is in domain {:?}",
                    describe(proto),
                    proto.domain
                )));
            }
            let node = Node {
                proto,
                opset: self.model.opset,
            };
            let Some(compile) = ops::lookup(node.op()) else {
                return Err(node.unsupported(format!(
                    "the exact engine does not implement {} (it runs {})",
                    node.op(),
                    crate::SUPPORTED_OPERATORS.join(", ")
                )));
            };
            let used = proto.output.iter().filter(|o| !o.is_empty()).count();
            let outputs = compile(&mut self, node)?;
            if used > outputs.len()
                && proto
                    .output
                    .iter()
                    .skip(outputs.len())
                    .any(|o| !o.is_empty())
            {
                return Err(node.unsupported(format!(
                    "only its first {} output(s) are computed, and {used} are used",
                    outputs.len()
                )));
            }
            for (name, value) in proto.output.iter().zip(outputs) {
                if !name.is_empty() {
                    self.values.insert(name.clone(), value);
                }
            }
        }
        let mut outputs = Vec::new();
        for declared in self.model.outputs() {
            let value = self.values.get(&declared.name).ok_or_else(|| {
                Error::Invalid(format!(
                    "output {:?} is not computed by any node",
                    declared.name
                ))
            })?;
            let Data::Float(slot) = value.data else {
                return Err(Error::Unsupported(format!(
                    "output {:?} is an integer tensor; float32 expected",
                    declared.name
                )));
            };
            outputs.push((declared.name.clone(), slot, value.shape.clone()));
        }
        let steps = fuse_activations(self.steps, &outputs);
        Ok(Network {
            ctx: Ctx::new(self.path),
            consts: self.consts,
            buffers: self.buffer_sizes.iter().map(|n| vec![0.0; *n]).collect(),
            steps,
            input_lens,
            outputs,
        })
    }

    /// The `i`th input of `node`, `None` when absent or named "".
    pub fn input(&self, node: Node<'_>, i: usize) -> Result<Option<&Value>> {
        match node.proto.input.get(i) {
            None => Ok(None),
            Some(name) if name.is_empty() => Ok(None),
            Some(name) => self
                .values
                .get(name)
                .map(Some)
                .ok_or_else(|| node.invalid(format!("input {name:?} is not defined before it"))),
        }
    }

    /// The `i`th input, which must be there.
    pub fn required(&self, node: Node<'_>, i: usize) -> Result<Value> {
        self.input(node, i)?
            .cloned()
            .ok_or_else(|| node.invalid(format!("input {} missing", i + 1)))
    }

    /// The `i`th input as a float tensor: its shape and slot (an integer tensor is refused).
    pub fn float_input(&self, node: Node<'_>, i: usize) -> Result<(Vec<usize>, Slot)> {
        let v = self.required(node, i)?;
        match v.data {
            Data::Float(slot) => Ok((v.shape, slot)),
            Data::Ints(values) => Err(node.unsupported(format!(
                "input {} is an integer tensor ({} values); the exact engine computes in float32",
                i + 1,
                values.len()
            ))),
        }
    }

    /// The `i`th input's values when it is a float constant, `None` when absent.
    pub fn const_floats(&self, node: Node<'_>, i: usize) -> Result<Option<(Vec<usize>, Vec<f32>)>> {
        let Some(v) = self.input(node, i)? else {
            return Ok(None);
        };
        match v.data {
            Data::Float(Slot::Const(c)) => Ok(Some((v.shape.clone(), self.const_data(c).to_vec()))),
            _ => Err(node.unsupported(format!(
                "input {} must be a constant float32 tensor (an initializer)",
                i + 1
            ))),
        }
    }

    /// The `i`th input's values when it is a constant integer tensor, `None` when absent.
    pub fn ints_input(&self, node: Node<'_>, i: usize) -> Result<Option<Vec<i64>>> {
        let Some(v) = self.input(node, i)? else {
            return Ok(None);
        };
        match &v.data {
            Data::Ints(values) => Ok(Some(values.clone())),
            Data::Float(_) => {
                Err(node.unsupported(format!("input {} must be a constant integer tensor", i + 1)))
            }
        }
    }
}

/// An element-wise function of one value that reads the output of the step just before it, and
/// that output nothing else: merged into that step when its kernel can apply it as it stores
/// (Conv + Relu, Conv + Clip…; the same values, one pass over memory fewer).
fn fuse_activations(steps: Vec<Step>, outputs: &[(String, Slot, Vec<usize>)]) -> Vec<Step> {
    let mut reads: HashMap<usize, usize> = HashMap::new();
    for step in &steps {
        for s in &step.inputs {
            if let Slot::Buffer(b) = s {
                *reads.entry(*b).or_default() += 1;
            }
        }
    }
    for (_, s, _) in outputs {
        if let Slot::Buffer(b) = s {
            *reads.entry(*b).or_default() += 1;
        }
    }
    let mut fused: Vec<Step> = Vec::with_capacity(steps.len());
    for step in steps {
        let merged = match (fused.last(), step.kernel.as_unary(), step.inputs.as_slice()) {
            (Some(last), Some(f), [Slot::Buffer(b)])
                if last.output == *b && reads.get(b) == Some(&1) =>
            {
                last.kernel.fuse(f)
            }
            _ => None,
        };
        match (merged, fused.last_mut()) {
            (Some(kernel), Some(last)) => {
                last.kernel = kernel;
                last.output = step.output;
            }
            _ => fused.push(step),
        }
    }
    fused
}
