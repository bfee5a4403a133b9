//! ONNX inference whose results are the same bits on every CPU.
//!
//! ONNX Runtime picks its kernels by CPU feature (AVX-512, AVX2 + FMA, SSE), and each sums in
//! another order or fuses the multiply and the add, so one model gives estimates a few ULP apart
//! on two machines. This engine defines one sequence of IEEE-754 binary32 operations per output
//! value and runs it on every CPU: products and sums rounded separately (never fused), sums over
//! a kernel's taps in a fixed order (input channel, then kernel row, then kernel column), no
//! thread-dependent splitting, `exp`/`tanh` from the pure-Rust `libm`. The instruction set
//! ([`KernelPath`]: AVX2, SSE2, NEON…) changes how many of those independent sequences run side
//! by side, never their operations; so the output is a function of the model's bytes, the input's
//! bits and [`ARITHMETIC_VERSION`] alone.
//!
//! It runs the operators of convolutional regression networks (see [`SUPPORTED_OPERATORS`]) in
//! float32, one image at a time; anything else is refused when the model is compiled, naming the
//! operator, so nothing fails at the first frame.
//!
//! ```
//! # fn main() -> Result<(), exact_onnx::Error> {
//! # let bytes = exact_onnx::testing::tiny_model();
//! let model = exact_onnx::Model::decode(&bytes)?;
//! let mut network = model.compile(&[1, 3, 4, 4], exact_onnx::KernelPath::detect())?;
//! let outputs = network.run(&[0.5; 48])?;
//! assert_eq!(outputs.len(), 1);
//! # Ok(()) }
//! ```
#![deny(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use std::collections::{BTreeMap, HashMap};

use prost::Message;

pub mod kernels;
mod ops;
mod proto;
#[doc(hidden)]
pub mod testing;

pub use kernels::KernelPath;

use ops::{Binary, Broadcast, Conv, Dense, PoolKind, Unary, Window};
use proto::{AttributeProto, NodeProto, TensorProto, data_type};

/// The engine's name in provenance records.
pub const ENGINE_NAME: &str = "cbl-exact";

/// The version of the arithmetic: two runs with the same model bytes, input bits and arithmetic
/// version give the same output bits, on any CPU. It changes only when the order or the kind of
/// any operation changes.
pub const ARITHMETIC_VERSION: u32 = 1;

/// The ONNX operators (default domain) the engine runs.
pub const SUPPORTED_OPERATORS: &[&str] = &[
    "Add",
    "AveragePool",
    "BatchNormalization",
    "Clip",
    "Concat",
    "Constant",
    "Conv",
    "Div",
    "Dropout",
    "Flatten",
    "Gemm",
    "GlobalAveragePool",
    "GlobalMaxPool",
    "Identity",
    "LeakyRelu",
    "MatMul",
    "MaxPool",
    "Mul",
    "Relu",
    "Reshape",
    "Shape",
    "Sigmoid",
    "Squeeze",
    "Sub",
    "Tanh",
    "Unsqueeze",
];

/// Largest tensor the engine allocates, in values (1 GiB of float32).
const MAX_TENSOR_VALUES: usize = 1 << 28;
/// Largest sum of a network's activation buffers, in values (2 GiB of float32).
const MAX_NETWORK_VALUES: usize = 1 << 29;

/// What can go wrong reading, compiling or running a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The bytes are not an ONNX model.
    #[error("not an ONNX model: {0}")]
    Decode(String),
    /// A model that breaks the ONNX rules (shapes, missing values, bad attributes).
    #[error("{0}")]
    Invalid(String),
    /// Something valid the engine does not run.
    #[error("{0}; ONNX Runtime (--engine onnxruntime) may run it")]
    Unsupported(String),
    /// An input of the wrong length at run time.
    #[error("{0}")]
    Input(String),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A tensor of the graph's interface, as declared.
#[derive(Debug, Clone, PartialEq)]
pub struct Declared {
    /// Its name.
    pub name: String,
    /// Element type (`float32`, `int64`…), or `none` for a value that is not a tensor.
    pub element_type: &'static str,
    /// Dimensions; −1 where dynamic or not given.
    pub shape: Vec<i64>,
}

impl Declared {
    /// Whether it is a float32 tensor.
    pub fn is_float32(&self) -> bool {
        self.element_type == "float32"
    }
}

/// An ONNX model read from its bytes: interface and metadata. [`Model::compile`] makes it a
/// runnable [`Network`].
#[derive(Debug, Clone)]
pub struct Model {
    graph: proto::GraphProto,
    opset: i64,
    inputs: Vec<Declared>,
    outputs: Vec<Declared>,
    metadata: BTreeMap<String, String>,
}

fn declared(info: &proto::ValueInfoProto) -> Declared {
    let tensor = info.r#type.as_ref().and_then(|t| t.tensor_type.as_ref());
    Declared {
        name: info.name.clone(),
        element_type: tensor.map_or("none", |t| data_type::name(t.elem_type)),
        shape: tensor
            .and_then(|t| t.shape.as_ref())
            .map(|s| {
                s.dim
                    .iter()
                    .map(|d| d.dim_value.filter(|v| *v >= 0).unwrap_or(-1))
                    .collect()
            })
            .unwrap_or_default(),
    }
}

impl Model {
    /// Reads an ONNX model.
    pub fn decode(bytes: &[u8]) -> Result<Model> {
        let model = proto::ModelProto::decode(bytes).map_err(|e| Error::Decode(e.to_string()))?;
        let Some(graph) = model.graph else {
            return Err(Error::Decode("no graph".into()));
        };
        if let Some(f) = model.functions.first() {
            return Err(Error::Unsupported(format!(
                "the model defines functions ({:?})",
                f.name
            )));
        }
        let opset = model
            .opset_import
            .iter()
            .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
            .map(|o| o.version)
            .unwrap_or(if model.opset_import.is_empty() { 1 } else { 0 });
        let initialized: std::collections::HashSet<&str> =
            graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let inputs = graph
            .input
            .iter()
            .filter(|i| !initialized.contains(i.name.as_str()))
            .map(declared)
            .collect();
        let outputs = graph.output.iter().map(declared).collect();
        let metadata = model
            .metadata_props
            .iter()
            .map(|e| (e.key.clone(), e.value.clone()))
            .collect();
        Ok(Model {
            graph,
            opset,
            inputs,
            outputs,
            metadata,
        })
    }

    /// The graph's inputs (initializers excluded).
    pub fn inputs(&self) -> &[Declared] {
        &self.inputs
    }

    /// The graph's outputs.
    pub fn outputs(&self) -> &[Declared] {
        &self.outputs
    }

    /// Every `metadata_props` entry.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// The default domain's opset version.
    pub fn opset(&self) -> i64 {
        self.opset
    }

    /// Compiles the graph for one input of `input_shape` (the only input), run on `path`.
    /// Every shape is inferred and every operator checked here.
    pub fn compile(&self, input_shape: &[usize], path: KernelPath) -> Result<Network> {
        Compiler::new(self, path)?.compile(input_shape)
    }
}

/// Where a float tensor lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Const(usize),
    Buffer(usize),
}

#[derive(Debug, Clone)]
enum Data {
    Float(Slot),
    /// A constant integer tensor (shapes, axes).
    Ints(Vec<i64>),
}

#[derive(Debug, Clone)]
struct Value {
    shape: Vec<usize>,
    data: Data,
}

#[derive(Debug, Clone)]
enum Step {
    Conv {
        x: Slot,
        y: usize,
        conv: Conv,
    },
    Pool {
        x: Slot,
        y: usize,
        kind: PoolKind,
        window: Window,
    },
    GlobalPool {
        x: Slot,
        y: usize,
        max: bool,
        channels: usize,
        plane: usize,
    },
    Unary {
        x: Slot,
        y: usize,
        op: Unary,
    },
    Binary {
        a: Slot,
        b: Slot,
        y: usize,
        op: Broadcast,
    },
    Dense {
        x: Slot,
        b: Option<Slot>,
        c: Option<Slot>,
        y: usize,
        dense: Dense,
    },
    Concat {
        parts: Vec<(Slot, usize)>,
        outer: usize,
        y: usize,
    },
}

/// A compiled model: runs one input tensor to its outputs.
#[derive(Debug, Clone)]
pub struct Network {
    path: KernelPath,
    consts: Vec<Vec<f32>>,
    buffers: Vec<Vec<f32>>,
    steps: Vec<Step>,
    input_len: usize,
    outputs: Vec<(String, Slot, Vec<usize>)>,
    scratch: ops::Scratch,
}

fn data<'a>(consts: &'a [Vec<f32>], buffers: &'a [Vec<f32>], slot: Slot) -> &'a [f32] {
    match slot {
        Slot::Const(i) => consts.get(i),
        Slot::Buffer(i) => buffers.get(i),
    }
    .map_or(&[], Vec::as_slice)
}

impl Network {
    /// The kernel path it runs on.
    pub fn kernel_path(&self) -> KernelPath {
        self.path
    }

    /// Runs on another kernel path (the same bits; for tests and benchmarks). `None` when this
    /// CPU cannot run it.
    pub fn on_path(mut self, path: KernelPath) -> Option<Network> {
        path.available().then(|| {
            self.path = path;
            self
        })
    }

    /// The outputs' names and shapes, in the graph's order.
    pub fn outputs(&self) -> Vec<(&str, &[usize])> {
        self.outputs
            .iter()
            .map(|(n, _, s)| (n.as_str(), s.as_slice()))
            .collect()
    }

    /// Runs the network on `input` (row-major, the compiled input shape); returns each output's
    /// values in the graph's order.
    pub fn run(&mut self, input: &[f32]) -> Result<Vec<Vec<f32>>> {
        if input.len() != self.input_len {
            return Err(Error::Input(format!(
                "{} input values for a network compiled for {}",
                input.len(),
                self.input_len
            )));
        }
        if let Some(first) = self.buffers.first_mut() {
            first.clear();
            first.extend_from_slice(input);
        }
        let path = self.path;
        for step in &self.steps {
            let y = match step {
                Step::Conv { y, .. }
                | Step::Pool { y, .. }
                | Step::GlobalPool { y, .. }
                | Step::Unary { y, .. }
                | Step::Binary { y, .. }
                | Step::Dense { y, .. }
                | Step::Concat { y, .. } => *y,
            };
            let Some(out) = self.buffers.get_mut(y) else {
                continue;
            };
            let mut out = std::mem::take(out);
            let (consts, buffers) = (&self.consts, &self.buffers);
            let get = |slot: Slot| data(consts, buffers, slot);
            match step {
                Step::Conv { x, conv, .. } => conv.run(path, get(*x), &mut out, &mut self.scratch),
                Step::Pool {
                    x, kind, window, ..
                } => ops::pool(*kind, window, get(*x), &mut out),
                Step::GlobalPool {
                    x,
                    max,
                    channels,
                    plane,
                    ..
                } => ops::global_pool(*max, *channels, *plane, get(*x), &mut out),
                Step::Unary { x, op, .. } => op.run(get(*x), &mut out),
                Step::Binary { a, b, op, .. } => op.run(get(*a), get(*b), &mut out),
                Step::Dense { x, b, c, dense, .. } => dense.run(
                    path,
                    get(*x),
                    b.map(get),
                    c.map(get),
                    &mut out,
                    &mut self.scratch,
                ),
                Step::Concat { parts, outer, .. } => {
                    let parts: Vec<(&[f32], usize)> =
                        parts.iter().map(|(s, inner)| (get(*s), *inner)).collect();
                    ops::concat(&parts, *outer, &mut out)
                }
            }
            if let Some(slot) = self.buffers.get_mut(y) {
                *slot = out;
            }
        }
        Ok(self
            .outputs
            .iter()
            .map(|(_, slot, _)| data(&self.consts, &self.buffers, *slot).to_vec())
            .collect())
    }
}

fn count(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |n, d| n.checked_mul(*d))
}

/// Row-major strides of `shape` broadcast to `out` (rank-aligned on the right; 0 where
/// broadcast).
fn broadcast_strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let offset = out.len() - shape.len();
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

struct Compiler<'m> {
    model: &'m Model,
    path: KernelPath,
    values: HashMap<String, Value>,
    consts: Vec<Vec<f32>>,
    buffer_sizes: Vec<usize>,
    steps: Vec<Step>,
}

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
        data_type::INT64 | data_type::INT32 => {
            let width = if t.data_type == data_type::INT64 {
                8
            } else {
                4
            };
            let values: Vec<i64> = if !t.raw_data.is_empty() {
                if t.raw_data.len() != n * width {
                    return Err(mismatch(t.raw_data.len() / width));
                }
                t.raw_data
                    .chunks_exact(width)
                    .filter_map(|b| {
                        if let Ok(four) = <[u8; 4]>::try_from(b) {
                            Some(i64::from(i32::from_le_bytes(four)))
                        } else {
                            <[u8; 8]>::try_from(b).ok().map(i64::from_le_bytes)
                        }
                    })
                    .collect()
            } else if t.data_type == data_type::INT64 {
                t.int64_data.clone()
            } else {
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

struct Attributes<'n> {
    node: &'n NodeProto,
}

impl<'n> Attributes<'n> {
    fn get(&self, name: &str) -> Option<&'n AttributeProto> {
        self.node.attribute.iter().find(|a| a.name == name)
    }
    fn int(&self, name: &str, default: i64) -> i64 {
        self.get(name).map_or(default, |a| a.i)
    }
    fn float(&self, name: &str, default: f32) -> f32 {
        self.get(name).map_or(default, |a| a.f)
    }
    fn ints(&self, name: &str) -> Option<Vec<i64>> {
        self.get(name).map(|a| a.ints.clone())
    }
    fn string(&self, name: &str) -> Option<String> {
        self.get(name)
            .map(|a| String::from_utf8_lossy(&a.s).into_owned())
    }
}

fn describe(node: &NodeProto) -> String {
    if node.name.is_empty() {
        format!("{} node", node.op_type)
    } else {
        format!("{} node {:?}", node.op_type, node.name)
    }
}

fn positive(v: i64, what: &str, node: &NodeProto) -> Result<usize> {
    usize::try_from(v)
        .ok()
        .filter(|v| *v > 0)
        .ok_or_else(|| Error::Invalid(format!("{}: {what} {v}", describe(node))))
}

fn non_negative(v: i64, what: &str, node: &NodeProto) -> Result<usize> {
    usize::try_from(v).map_err(|_| Error::Invalid(format!("{}: {what} {v}", describe(node))))
}

/// An axis in `[-rank, rank)` as an index.
fn axis(v: i64, rank: usize, node: &NodeProto) -> Result<usize> {
    let r = rank as i64;
    let a = if v < 0 { v + r } else { v };
    if (0..r).contains(&a) {
        Ok(a as usize)
    } else {
        Err(Error::Invalid(format!(
            "{}: axis {v} outside a rank-{rank} tensor",
            describe(node)
        )))
    }
}

/// Spatial window of a Conv or pool node over input `x` (rank 4), kernel `kernel`.
fn window(
    attrs: &Attributes<'_>,
    x: &[usize],
    kernel: [usize; 2],
    dilated: bool,
    ceil_mode: bool,
) -> Result<Window> {
    let node = attrs.node;
    let [_, channels, height, width] = x else {
        return Err(Error::Unsupported(format!(
            "{}: input of rank {}; only 2-D windows (rank-4 NCHW input) are run",
            describe(node),
            x.len()
        )));
    };
    let pair = |name: &str| -> Result<[usize; 2]> {
        match attrs.ints(name).as_deref() {
            None => Ok([1, 1]),
            Some([a, b]) => Ok([positive(*a, name, node)?, positive(*b, name, node)?]),
            Some(other) => Err(Error::Invalid(format!(
                "{}: {name} {other:?}, two values expected",
                describe(node)
            ))),
        }
    };
    let stride = pair("strides")?;
    let dilation = if dilated { pair("dilations")? } else { [1, 1] };
    let extent = [
        (kernel[0] - 1) * dilation[0] + 1,
        (kernel[1] - 1) * dilation[1] + 1,
    ];
    let size = [*height, *width];
    let [sy, sx] = size;
    let [ky, kx] = extent;
    let [stride_y, stride_x] = stride;
    let auto_pad = attrs.string("auto_pad").unwrap_or_default();
    let (begin, end) = match auto_pad.as_str() {
        "" | "NOTSET" => match attrs.ints("pads").as_deref() {
            None => ([0, 0], [0, 0]),
            Some([t, l, b, r]) => (
                [
                    non_negative(*t, "pad", node)?,
                    non_negative(*l, "pad", node)?,
                ],
                [
                    non_negative(*b, "pad", node)?,
                    non_negative(*r, "pad", node)?,
                ],
            ),
            Some(other) => {
                return Err(Error::Invalid(format!(
                    "{}: pads {other:?}, four values expected",
                    describe(node)
                )));
            }
        },
        "VALID" => ([0, 0], [0, 0]),
        "SAME_UPPER" | "SAME_LOWER" => {
            let upper = auto_pad == "SAME_UPPER";
            let [(b0, e0), (b1, e1)] = [(sy, stride_y, ky), (sx, stride_x, kx)].map(|dim| {
                let (size, stride, extent) = dim;
                let out = size.div_ceil(stride);
                let total = (out.saturating_sub(1) * stride + extent).saturating_sub(size);
                let small = total / 2;
                if upper {
                    (small, total - small)
                } else {
                    (total - small, small)
                }
            });
            ([b0, b1], [e0, e1])
        }
        other => {
            return Err(Error::Invalid(format!(
                "{}: auto_pad {other:?}",
                describe(node)
            )));
        }
    };
    let out_size = |size: usize, begin: usize, end: usize, extent: usize, stride: usize| {
        let padded = size + begin + end;
        if padded < extent {
            return Err(Error::Invalid(format!(
                "{}: a window of {extent} does not fit an input of {padded} (padded)",
                describe(node),
            )));
        }
        let span = padded - extent;
        Ok(if ceil_mode {
            let mut o = span.div_ceil(stride) + 1;
            // The last window must start inside the input or its leading padding.
            if (o - 1) * stride >= size + begin {
                o -= 1;
            }
            o
        } else {
            span / stride + 1
        })
    };
    let out = [
        out_size(sy, begin[0], end[0], ky, stride_y)?,
        out_size(sx, begin[1], end[1], kx, stride_x)?,
    ];
    Ok(Window {
        channels: *channels,
        height: *height,
        width: *width,
        kernel,
        stride,
        dilation,
        pad_begin: begin,
        pad_end: end,
        out_height: out[0],
        out_width: out[1],
    })
}

impl<'m> Compiler<'m> {
    fn new(model: &'m Model, path: KernelPath) -> Result<Self> {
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

    fn constant(&mut self, t: &TensorProto) -> Result<Value> {
        let (shape, data, floats) = tensor_values(t)?;
        let data = match floats {
            Some(values) => {
                self.consts.push(values);
                Data::Float(Slot::Const(self.consts.len() - 1))
            }
            None => data,
        };
        Ok(Value { shape, data })
    }

    fn buffer(&mut self, shape: &[usize], node: &NodeProto) -> Result<usize> {
        let n = count(shape)
            .filter(|n| *n <= MAX_TENSOR_VALUES)
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "{}: an output of shape {shape:?} is too large",
                    describe(node)
                ))
            })?;
        let total: usize = self.buffer_sizes.iter().sum::<usize>() + n;
        if total > MAX_NETWORK_VALUES {
            return Err(Error::Invalid(format!(
                "{}: the network's activations would exceed {} MiB",
                describe(node),
                (MAX_NETWORK_VALUES * 4) >> 20
            )));
        }
        self.buffer_sizes.push(n);
        Ok(self.buffer_sizes.len() - 1)
    }

    fn compile(mut self, input_shape: &[usize]) -> Result<Network> {
        let inputs = self.model.inputs();
        if inputs.is_empty() && input_shape.is_empty() {
            // A graph of constants alone: nothing to feed.
            self.buffer_sizes.push(0);
            return self.finish(0);
        }
        let [input] = inputs else {
            return Err(Error::Unsupported(format!(
                "the graph has {} inputs; the exact engine runs graphs of one input",
                inputs.len()
            )));
        };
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
                    .zip(input_shape)
                    .any(|(d, s)| *d >= 0 && *d as usize != *s))
        {
            return Err(Error::Invalid(format!(
                "input {:?} is declared {:?}, not {input_shape:?}",
                input.name, input.shape
            )));
        }
        let input_len = count(input_shape)
            .filter(|n| *n <= MAX_TENSOR_VALUES)
            .ok_or_else(|| Error::Invalid(format!("input shape {input_shape:?} is too large")))?;
        self.buffer_sizes.push(input_len);
        self.values.insert(
            input.name.clone(),
            Value {
                shape: input_shape.to_vec(),
                data: Data::Float(Slot::Buffer(0)),
            },
        );
        self.finish(input_len)
    }

    /// Compiles every node, then gathers the outputs.
    fn finish(mut self, input_len: usize) -> Result<Network> {
        let graph = &self.model.graph;
        for node in &graph.node {
            if !(node.domain.is_empty() || node.domain == "ai.onnx") {
                return Err(Error::Unsupported(format!(
                    "{} is in domain {:?}",
                    describe(node),
                    node.domain
                )));
            }
            let outputs = self.node(node)?;
            for (name, value) in node.output.iter().zip(outputs) {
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
        Ok(Network {
            path: self.path,
            consts: self.consts,
            buffers: self.buffer_sizes.iter().map(|n| vec![0.0; *n]).collect(),
            steps: self.steps,
            input_len,
            outputs,
            scratch: ops::Scratch::default(),
        })
    }

    /// The `i`th input of `node`, `None` when absent or named "".
    fn input(&self, node: &NodeProto, i: usize) -> Result<Option<&Value>> {
        match node.input.get(i) {
            None => Ok(None),
            Some(name) if name.is_empty() => Ok(None),
            Some(name) => self.values.get(name).map(Some).ok_or_else(|| {
                Error::Invalid(format!(
                    "{}: input {name:?} is not defined before it",
                    describe(node)
                ))
            }),
        }
    }

    fn required(&self, node: &NodeProto, i: usize) -> Result<&Value> {
        self.input(node, i)?
            .ok_or_else(|| Error::Invalid(format!("{}: input {} missing", describe(node), i + 1)))
    }

    fn float_input(&self, node: &NodeProto, i: usize) -> Result<(Vec<usize>, Slot)> {
        let v = self.required(node, i)?;
        match v.data {
            Data::Float(slot) => Ok((v.shape.clone(), slot)),
            Data::Ints(_) => Err(Error::Unsupported(format!(
                "{}: input {} is an integer tensor; the exact engine computes in float32",
                describe(node),
                i + 1
            ))),
        }
    }

    fn const_floats(&self, node: &NodeProto, i: usize) -> Result<Option<(Vec<usize>, Vec<f32>)>> {
        let Some(v) = self.input(node, i)? else {
            return Ok(None);
        };
        match v.data {
            Data::Float(Slot::Const(c)) => Ok(Some((
                v.shape.clone(),
                self.consts.get(c).cloned().unwrap_or_default(),
            ))),
            _ => Err(Error::Unsupported(format!(
                "{}: input {} must be a constant float32 tensor (an initializer)",
                describe(node),
                i + 1
            ))),
        }
    }

    fn ints_input(&self, node: &NodeProto, i: usize) -> Result<Option<Vec<i64>>> {
        let Some(v) = self.input(node, i)? else {
            return Ok(None);
        };
        match &v.data {
            Data::Ints(values) => Ok(Some(values.clone())),
            Data::Float(_) => Err(Error::Unsupported(format!(
                "{}: input {} must be a constant integer tensor",
                describe(node),
                i + 1
            ))),
        }
    }

    fn float_out(&mut self, node: &NodeProto, shape: Vec<usize>) -> Result<(usize, Value)> {
        let y = self.buffer(&shape, node)?;
        Ok((
            y,
            Value {
                shape,
                data: Data::Float(Slot::Buffer(y)),
            },
        ))
    }

    fn one_output(node: &NodeProto) -> Result<()> {
        if node.output.iter().filter(|o| !o.is_empty()).count() > 1 {
            return Err(Error::Unsupported(format!(
                "{}: only its first output is computed, and {} are used",
                describe(node),
                node.output.len()
            )));
        }
        Ok(())
    }

    /// Compiles one node; returns its outputs' values.
    fn node(&mut self, node: &NodeProto) -> Result<Vec<Value>> {
        let attrs = Attributes { node };
        let op = node.op_type.as_str();
        if op != "Dropout" {
            Self::one_output(node)?;
        }
        let unary = |op: Unary, this: &mut Self| -> Result<Vec<Value>> {
            let (shape, x) = this.float_input(node, 0)?;
            let (y, value) = this.float_out(node, shape)?;
            this.steps.push(Step::Unary { x, y, op });
            Ok(vec![value])
        };
        let alias = |v: &Value, shape: Vec<usize>| Value {
            shape,
            data: v.data.clone(),
        };
        match op {
            "Conv" => self.conv(node, &attrs),
            "MaxPool" | "AveragePool" => {
                Self::one_output(node)?;
                let (shape, x) = self.float_input(node, 0)?;
                let kernel = match attrs.ints("kernel_shape").as_deref() {
                    Some([a, b]) => [
                        positive(*a, "kernel_shape", node)?,
                        positive(*b, "kernel_shape", node)?,
                    ],
                    other => {
                        return Err(Error::Unsupported(format!(
                            "{}: kernel_shape {other:?}; 2-D pooling only",
                            describe(node)
                        )));
                    }
                };
                let max = op == "MaxPool";
                let window = window(&attrs, &shape, kernel, max, attrs.int("ceil_mode", 0) != 0)?;
                let kind = if max {
                    PoolKind::Max
                } else {
                    PoolKind::Average {
                        count_include_pad: attrs.int("count_include_pad", 0) != 0,
                    }
                };
                let out_shape = vec![
                    shape.first().copied().unwrap_or(1),
                    window.channels,
                    window.out_height,
                    window.out_width,
                ];
                let (y, value) = self.float_out(node, out_shape)?;
                self.steps.push(Step::Pool { x, y, kind, window });
                Ok(vec![value])
            }
            "GlobalAveragePool" | "GlobalMaxPool" => {
                let (shape, x) = self.float_input(node, 0)?;
                if shape.len() < 3 {
                    return Err(Error::Invalid(format!(
                        "{}: input of rank {}",
                        describe(node),
                        shape.len()
                    )));
                }
                let channels = count(shape.get(..2).unwrap_or(&[])).unwrap_or(0);
                let plane = count(shape.get(2..).unwrap_or(&[])).unwrap_or(0).max(1);
                let mut out_shape = shape.clone();
                for d in out_shape.iter_mut().skip(2) {
                    *d = 1;
                }
                let (y, value) = self.float_out(node, out_shape)?;
                self.steps.push(Step::GlobalPool {
                    x,
                    y,
                    max: op == "GlobalMaxPool",
                    channels,
                    plane,
                });
                Ok(vec![value])
            }
            "Relu" => unary(Unary::Relu, self),
            "Sigmoid" => unary(Unary::Sigmoid, self),
            "Tanh" => unary(Unary::Tanh, self),
            "LeakyRelu" => unary(Unary::LeakyRelu(attrs.float("alpha", 0.01)), self),
            "Clip" => {
                let (lo, hi) = if self.model.opset < 11 {
                    (
                        attrs.float("min", f32::NEG_INFINITY),
                        attrs.float("max", f32::INFINITY),
                    )
                } else {
                    let scalar = |i: usize, default: f32| -> Result<f32> {
                        Ok(match self.const_floats(node, i)? {
                            None => default,
                            Some((_, v)) => v.first().copied().unwrap_or(default),
                        })
                    };
                    (scalar(1, f32::NEG_INFINITY)?, scalar(2, f32::INFINITY)?)
                };
                unary(Unary::Clip(lo, hi), self)
            }
            "BatchNormalization" => {
                if attrs.int("training_mode", 0) != 0 {
                    return Err(Error::Unsupported(format!(
                        "{}: training mode",
                        describe(node)
                    )));
                }
                let (shape, _) = self.float_input(node, 0)?;
                let channels = shape.get(1).copied().unwrap_or(1);
                let mut params = Vec::new();
                for i in 1..5 {
                    let (s, v) = self.const_floats(node, i)?.ok_or_else(|| {
                        Error::Invalid(format!("{}: input {} missing", describe(node), i + 1))
                    })?;
                    if v.len() != channels {
                        return Err(Error::Invalid(format!(
                            "{}: input {} of shape {s:?} for {channels} channels",
                            describe(node),
                            i + 1
                        )));
                    }
                    params.push(v);
                }
                let eps = attrs.float("epsilon", 1e-5);
                let Ok([scale, bias, mean, var]) = <[Vec<f32>; 4]>::try_from(params) else {
                    return Err(Error::Invalid(format!(
                        "{}: inputs missing",
                        describe(node)
                    )));
                };
                // y = x·a + b with a = scale / sqrt(var + ε), b = bias − mean·a (each rounded).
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
                unary(
                    Unary::Affine {
                        scale: a,
                        shift: b,
                        plane,
                    },
                    self,
                )
            }
            "Add" | "Sub" | "Mul" | "Div" => {
                let (sa, a) = self.float_input(node, 0)?;
                let (sb, b) = self.float_input(node, 1)?;
                let rank = sa.len().max(sb.len());
                let pad = |s: &[usize]| {
                    let mut p = vec![1usize; rank - s.len()];
                    p.extend_from_slice(s);
                    p
                };
                let (pa, pb) = (pad(&sa), pad(&sb));
                let mut out_shape = Vec::with_capacity(rank);
                for (x, y) in pa.iter().zip(&pb) {
                    out_shape.push(match (x, y) {
                        (x, y) if x == y => *x,
                        (1, y) => *y,
                        (x, 1) => *x,
                        _ => {
                            return Err(Error::Invalid(format!(
                                "{}: shapes {sa:?} and {sb:?} do not broadcast",
                                describe(node)
                            )));
                        }
                    });
                }
                let op = match op {
                    "Add" => Binary::Add,
                    "Sub" => Binary::Sub,
                    "Mul" => Binary::Mul,
                    _ => Binary::Div,
                };
                let broadcast = Broadcast {
                    op,
                    a_strides: broadcast_strides(&pa, &out_shape),
                    b_strides: broadcast_strides(&pb, &out_shape),
                    out_shape: out_shape.clone(),
                };
                let (y, value) = self.float_out(node, out_shape)?;
                self.steps.push(Step::Binary {
                    a,
                    b,
                    y,
                    op: broadcast,
                });
                Ok(vec![value])
            }
            "Concat" => {
                let first = self.required(node, 0)?.clone();
                let rank = first.shape.len();
                let ax = axis(attrs.int("axis", 0), rank, node)?;
                let mut out_shape = first.shape.clone();
                let mut along = 0usize;
                let mut parts = Vec::new();
                let mut ints = Vec::new();
                for i in 0..node.input.len() {
                    let v = self.required(node, i)?.clone();
                    if v.shape.len() != rank
                        || v.shape
                            .iter()
                            .enumerate()
                            .any(|(d, n)| d != ax && first.shape.get(d) != Some(n))
                    {
                        return Err(Error::Invalid(format!(
                            "{}: shapes {:?} and {:?} do not concatenate on axis {ax}",
                            describe(node),
                            first.shape,
                            v.shape
                        )));
                    }
                    along += v.shape.get(ax).copied().unwrap_or(0);
                    match &v.data {
                        Data::Float(slot) => parts
                            .push((*slot, count(v.shape.get(ax..).unwrap_or(&[])).unwrap_or(0))),
                        Data::Ints(values) if rank == 1 => ints.extend_from_slice(values),
                        Data::Ints(_) => {
                            return Err(Error::Unsupported(format!(
                                "{}: integer tensors of rank {rank}",
                                describe(node)
                            )));
                        }
                    }
                }
                if let Some(d) = out_shape.get_mut(ax) {
                    *d = along;
                }
                if !ints.is_empty() && parts.is_empty() {
                    return Ok(vec![Value {
                        shape: out_shape,
                        data: Data::Ints(ints),
                    }]);
                }
                if !ints.is_empty() {
                    return Err(Error::Unsupported(format!(
                        "{}: mixes integer and float tensors",
                        describe(node)
                    )));
                }
                let outer = count(first.shape.get(..ax).unwrap_or(&[])).unwrap_or(0);
                let (y, value) = self.float_out(node, out_shape)?;
                self.steps.push(Step::Concat { parts, outer, y });
                Ok(vec![value])
            }
            "Identity" | "Dropout" => {
                if op == "Dropout" && node.output.iter().skip(1).any(|o| !o.is_empty()) {
                    return Err(Error::Unsupported(format!(
                        "{}: its mask output is used",
                        describe(node)
                    )));
                }
                let v = self.required(node, 0)?;
                Ok(vec![v.clone()])
            }
            "Flatten" => {
                let v = self.required(node, 0)?;
                let rank = v.shape.len();
                let a = attrs.int("axis", 1);
                let a = if a == rank as i64 {
                    rank
                } else {
                    axis(a, rank, node)?
                };
                let shape = vec![
                    count(v.shape.get(..a).unwrap_or(&[])).unwrap_or(0),
                    count(v.shape.get(a..).unwrap_or(&[])).unwrap_or(0),
                ];
                Ok(vec![alias(v, shape)])
            }
            "Reshape" => {
                let v = self.required(node, 0)?.clone();
                let target = self
                    .ints_input(node, 1)?
                    .ok_or_else(|| Error::Invalid(format!("{}: no shape input", describe(node))))?;
                let allow_zero = attrs.int("allowzero", 0) != 0;
                let total = count(&v.shape).unwrap_or(0);
                let mut shape = Vec::with_capacity(target.len());
                let mut infer = None;
                for (i, d) in target.iter().enumerate() {
                    match *d {
                        -1 if infer.is_none() => {
                            infer = Some(i);
                            shape.push(1);
                        }
                        0 if !allow_zero => {
                            shape.push(v.shape.get(i).copied().ok_or_else(|| {
                                Error::Invalid(format!("{}: shape {target:?}", describe(node)))
                            })?)
                        }
                        d => shape.push(non_negative(d, "shape dimension", node)?),
                    }
                }
                if let Some(i) = infer {
                    let known = count(&shape).unwrap_or(0);
                    if known == 0 || !total.is_multiple_of(known) {
                        return Err(Error::Invalid(format!(
                            "{}: {:?} cannot become {target:?}",
                            describe(node),
                            v.shape
                        )));
                    }
                    if let Some(d) = shape.get_mut(i) {
                        *d = total / known;
                    }
                }
                if count(&shape) != Some(total) {
                    return Err(Error::Invalid(format!(
                        "{}: {:?} cannot become {target:?}",
                        describe(node),
                        v.shape
                    )));
                }
                Ok(vec![alias(&v, shape)])
            }
            "Squeeze" | "Unsqueeze" => {
                let v = self.required(node, 0)?.clone();
                let axes = if self.model.opset < 13 {
                    attrs.ints("axes")
                } else {
                    self.ints_input(node, 1)?
                };
                let shape = if op == "Squeeze" {
                    let rank = v.shape.len();
                    let axes = match axes {
                        Some(a) => a
                            .iter()
                            .map(|x| axis(*x, rank, node))
                            .collect::<Result<Vec<_>>>()?,
                        None => (0..rank).filter(|d| v.shape.get(*d) == Some(&1)).collect(),
                    };
                    if axes.iter().any(|a| v.shape.get(*a) != Some(&1)) {
                        return Err(Error::Invalid(format!(
                            "{}: squeezes a dimension that is not 1 in {:?}",
                            describe(node),
                            v.shape
                        )));
                    }
                    v.shape
                        .iter()
                        .enumerate()
                        .filter(|(d, _)| !axes.contains(d))
                        .map(|(_, n)| *n)
                        .collect()
                } else {
                    let axes =
                        axes.ok_or_else(|| Error::Invalid(format!("{}: no axes", describe(node))))?;
                    let rank = v.shape.len() + axes.len();
                    let axes = axes
                        .iter()
                        .map(|x| axis(*x, rank, node))
                        .collect::<Result<Vec<_>>>()?;
                    let mut rest = v.shape.iter();
                    (0..rank)
                        .map(|d| {
                            if axes.contains(&d) {
                                1
                            } else {
                                rest.next().copied().unwrap_or(1)
                            }
                        })
                        .collect()
                };
                Ok(vec![alias(&v, shape)])
            }
            "Shape" => {
                let v = self.required(node, 0)?;
                let rank = v.shape.len() as i64;
                let clamp = |x: i64| (if x < 0 { x + rank } else { x }).clamp(0, rank) as usize;
                let start = clamp(attrs.int("start", 0));
                let end = clamp(attrs.int("end", rank));
                let dims: Vec<i64> = v
                    .shape
                    .get(start..end.max(start))
                    .unwrap_or(&[])
                    .iter()
                    .map(|d| *d as i64)
                    .collect();
                Ok(vec![Value {
                    shape: vec![dims.len()],
                    data: Data::Ints(dims),
                }])
            }
            "Constant" => {
                let value = if let Some(t) = attrs.get("value").and_then(|a| a.t.as_ref()) {
                    self.constant(t)?
                } else if let Some(a) = attrs.get("value_float") {
                    self.consts.push(vec![a.f]);
                    Value {
                        shape: vec![],
                        data: Data::Float(Slot::Const(self.consts.len() - 1)),
                    }
                } else if let Some(a) = attrs.get("value_floats") {
                    self.consts.push(a.floats.clone());
                    Value {
                        shape: vec![a.floats.len()],
                        data: Data::Float(Slot::Const(self.consts.len() - 1)),
                    }
                } else if let Some(a) = attrs.get("value_int") {
                    Value {
                        shape: vec![],
                        data: Data::Ints(vec![a.i]),
                    }
                } else if let Some(a) = attrs.get("value_ints") {
                    Value {
                        shape: vec![a.ints.len()],
                        data: Data::Ints(a.ints.clone()),
                    }
                } else {
                    return Err(Error::Unsupported(format!(
                        "{}: a constant of a kind other than a tensor, float(s) or int(s)",
                        describe(node)
                    )));
                };
                Ok(vec![value])
            }
            "Gemm" | "MatMul" => self.dense(node, &attrs),
            other => Err(Error::Unsupported(format!(
                "{}: the exact engine does not implement {other} (it runs {})",
                describe(node),
                SUPPORTED_OPERATORS.join(", ")
            ))),
        }
    }

    fn conv(&mut self, node: &NodeProto, attrs: &Attributes<'_>) -> Result<Vec<Value>> {
        let (shape, x) = self.float_input(node, 0)?;
        let (w_shape, w) = self
            .const_floats(node, 1)?
            .ok_or_else(|| Error::Invalid(format!("{}: no weights", describe(node))))?;
        let [out_channels, in_per_group, kh, kw] = w_shape.as_slice() else {
            return Err(Error::Unsupported(format!(
                "{}: weights of shape {w_shape:?}; 2-D convolutions only",
                describe(node)
            )));
        };
        if let Some(declared) = attrs.ints("kernel_shape")
            && declared != [*kh as i64, *kw as i64]
        {
            return Err(Error::Invalid(format!(
                "{}: kernel_shape {declared:?} but weights {w_shape:?}",
                describe(node)
            )));
        }
        let groups = positive(attrs.int("group", 1), "group", node)?;
        let channels = shape.get(1).copied().unwrap_or(0);
        if *kh == 0 || *kw == 0 || channels != in_per_group * groups || out_channels % groups != 0 {
            return Err(Error::Invalid(format!(
                "{}: input {shape:?}, weights {w_shape:?} and {groups} groups do not agree",
                describe(node)
            )));
        }
        let window = window(attrs, &shape, [*kh, *kw], true, false)?;
        let bias = match self.const_floats(node, 2)? {
            None => None,
            Some((s, b)) if b.len() == *out_channels => {
                let _ = s;
                Some(b)
            }
            Some((s, _)) => {
                return Err(Error::Invalid(format!(
                    "{}: bias of shape {s:?} for {out_channels} output channels",
                    describe(node)
                )));
            }
        };
        let depth = in_per_group * kh * kw;
        let unfolded = depth.checked_mul(kernels::aligned(window.out_pixels()));
        if unfolded.is_none_or(|n| n > MAX_TENSOR_VALUES) {
            return Err(Error::Invalid(format!(
                "{}: its unfolded input ({depth} × {} values) is too large",
                describe(node),
                window.out_pixels()
            )));
        }
        let out_per_group = out_channels / groups;
        let weights = (0..groups)
            .map(|g| {
                let rows = w
                    .get(g * out_per_group * depth..(g + 1) * out_per_group * depth)
                    .unwrap_or(&[]);
                kernels::PackedA::pack(rows, out_per_group, depth, depth)
            })
            .collect();
        let out_shape = vec![
            shape.first().copied().unwrap_or(1),
            *out_channels,
            window.out_height,
            window.out_width,
        ];
        if shape.first() != Some(&1) {
            return Err(Error::Unsupported(format!(
                "{}: a batch of {:?}; the exact engine runs one image at a time",
                describe(node),
                shape.first()
            )));
        }
        let (y, value) = self.float_out(node, out_shape)?;
        self.steps.push(Step::Conv {
            x,
            y,
            conv: Conv {
                window,
                groups,
                out_channels: *out_channels,
                weights,
                bias,
            },
        });
        Ok(vec![value])
    }

    fn dense(&mut self, node: &NodeProto, attrs: &Attributes<'_>) -> Result<Vec<Value>> {
        let gemm = node.op_type == "Gemm";
        let (sa, a) = self.float_input(node, 0)?;
        let (sb, b) = self.float_input(node, 1)?;
        let (transpose_a, transpose_b) = if gemm {
            (attrs.int("transA", 0) != 0, attrs.int("transB", 0) != 0)
        } else {
            (false, false)
        };
        let (Ok([ra, ca]), Ok([rb, cb])) = (
            <[usize; 2]>::try_from(sa.as_slice()),
            <[usize; 2]>::try_from(sb.as_slice()),
        ) else {
            return Err(Error::Unsupported(format!(
                "{}: operands of shapes {sa:?} and {sb:?}; 2-D products only",
                describe(node)
            )));
        };
        let (m, k) = if transpose_a { (ca, ra) } else { (ra, ca) };
        let (kb, n) = if transpose_b { (cb, rb) } else { (rb, cb) };
        if k != kb {
            return Err(Error::Invalid(format!(
                "{}: {sa:?} × {sb:?} do not multiply",
                describe(node)
            )));
        }
        let weights = match b {
            Slot::Const(c) => {
                let w = self.consts.get(c).cloned().unwrap_or_default();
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
        let (c, bias) = match if gemm { self.input(node, 2)? } else { None } {
            None => (None, None),
            Some(v) => {
                let Data::Float(slot) = v.data else {
                    return Err(Error::Unsupported(format!(
                        "{}: an integer bias",
                        describe(node)
                    )));
                };
                let out = [m, n];
                if v.shape.len() > 2
                    || v.shape
                        .iter()
                        .rev()
                        .zip(out.iter().rev())
                        .any(|(s, o)| *s != 1 && s != o)
                {
                    return Err(Error::Invalid(format!(
                        "{}: bias of shape {:?} for an output of {out:?}",
                        describe(node),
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
            alpha: if gemm { attrs.float("alpha", 1.0) } else { 1.0 },
            beta: if gemm { attrs.float("beta", 1.0) } else { 1.0 },
            bias,
        };
        let (y, value) = self.float_out(node, vec![m, n])?;
        self.steps.push(Step::Dense {
            x: a,
            b: Some(b).filter(|_| dense.weights.is_none()),
            c,
            y,
            dense,
        });
        Ok(vec![value])
    }
}
