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
//! It runs the operators of the networks people export from PyTorch and Keras for a regression
//! head on a camera frame (ResNet, DenseNet, MobileNet, EfficientNet, SqueezeNet, ShuffleNet,
//! Inception, VGG, small vision transformers: see [`SUPPORTED_OPERATORS`]) in float32, with a
//! batch of any size (each item's values as if it were alone); integer tensors (the shape
//! arithmetic an exporter writes) and every step whose inputs are constants are computed when
//! the model is compiled. Anything else is refused then, naming the operator, so nothing fails
//! at the first frame. ONNX's own backend test suite holds it (`CONFORMANCE.md`).
//!
//! Layout: `compile` walks the graph and asks the registry in `ops` for each operator's
//! compile function; each module of `ops` holds one operator family's shape rule and kernel;
//! `kernels` the matrix product they share.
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

use std::collections::BTreeMap;

use prost::Message;

mod compile;
mod fpenv;
pub mod kernels;
mod ops;
mod proto;
#[doc(hidden)]
pub mod testing;
mod vmath;

pub use kernels::KernelPath;
pub use ops::SUPPORTED_OPERATORS;

use compile::{Compiler, Slot};
use proto::data_type;

/// The engine's name in provenance records.
pub const ENGINE_NAME: &str = "cbl-exact";

/// The version of the arithmetic: two runs with the same model bytes, input bits and arithmetic
/// version give the same output bits, on any CPU. It changes only when the order or the kind of
/// any operation changes.
pub const ARITHMETIC_VERSION: u32 = 1;

/// Largest tensor the engine allocates, in values (1 GiB of float32).
pub(crate) const MAX_TENSOR_VALUES: usize = 1 << 28;
/// Largest sum of a network's activation buffers, in values (2 GiB of float32).
pub(crate) const MAX_NETWORK_VALUES: usize = 1 << 29;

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
    /// The thread's floating-point environment is not IEEE's default (something else in the
    /// process changed it), so the engine would not compute its bits.
    #[error(
        "the floating-point environment is not IEEE's default: {0}; the exact engine refuses to run in it (something in this process changed it)"
    )]
    Environment(String),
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
        Compiler::new(self, path)?.compile(&[input_shape])
    }

    /// Compiles the graph for its inputs of `input_shapes`, in the graph's order (none for a
    /// graph of constants alone). A batch (the first dimension) above 1 computes each item's
    /// values as if it were alone.
    pub fn compile_inputs(&self, input_shapes: &[&[usize]], path: KernelPath) -> Result<Network> {
        Compiler::new(self, path)?.compile(input_shapes)
    }
}

/// A compiled model: runs its input tensors to its outputs.
#[derive(Debug, Clone)]
pub struct Network {
    ctx: ops::Ctx,
    consts: Vec<Vec<f32>>,
    buffers: Vec<Vec<f32>>,
    steps: Vec<ops::Step>,
    /// The inputs' lengths; input `i` is buffer `i`.
    input_lens: Vec<usize>,
    outputs: Vec<(String, Slot, Vec<usize>)>,
}

fn data<'a>(consts: &'a [Vec<f32>], buffers: &'a [Vec<f32>], slot: Slot) -> &'a [f32] {
    match slot {
        Slot::Const(i) => consts.get(i),
        Slot::Buffer(i) => buffers.get(i),
    }
    .map_or(&[], Vec::as_slice)
}

/// Runs one step: its output buffer from its inputs.
fn execute(step: &ops::Step, ctx: &mut ops::Ctx, consts: &[Vec<f32>], buffers: &mut [Vec<f32>]) {
    let Some(out) = buffers.get_mut(step.output) else {
        return;
    };
    let mut out = std::mem::take(out);
    {
        let ins: Vec<&[f32]> = step
            .inputs
            .iter()
            .map(|s| data(consts, buffers, *s))
            .collect();
        step.kernel.run(ctx, &ins, &mut out);
    }
    if let Some(slot) = buffers.get_mut(step.output) {
        *slot = out;
    }
}

impl Network {
    /// The kernel path it runs on.
    pub fn kernel_path(&self) -> KernelPath {
        self.ctx.path
    }

    /// Runs on another kernel path (the same bits; for tests and benchmarks). `None` when this
    /// CPU cannot run it.
    pub fn on_path(mut self, path: KernelPath) -> Option<Network> {
        path.available().then(|| {
            self.ctx.path = path;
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
        self.run_inputs(&[input])
    }

    /// Runs the network `rounds` times on `inputs` and returns, per step in order, the kind of
    /// its kernel (`Conv`, `IndexMap`…), its output's length and its least time in seconds:
    /// where the time goes (`examples/exact_run.rs`).
    #[doc(hidden)]
    pub fn profile(
        &mut self,
        inputs: &[&[f32]],
        rounds: usize,
    ) -> Result<Vec<(String, usize, f64)>> {
        self.run_inputs(inputs)?;
        let mut times = vec![Vec::with_capacity(rounds); self.steps.len()];
        for _ in 0..rounds {
            for (step, t) in self.steps.iter().zip(times.iter_mut()) {
                let start = std::time::Instant::now();
                execute(step, &mut self.ctx, &self.consts, &mut self.buffers);
                t.push(start.elapsed().as_secs_f64());
            }
        }
        Ok(self
            .steps
            .iter()
            .zip(times)
            .map(|(step, mut t)| {
                t.sort_by(f64::total_cmp);
                let kind = format!("{:?}", step.kernel);
                let kind = kind
                    .split(|c: char| !c.is_alphanumeric())
                    .next()
                    .unwrap_or_default()
                    .to_string();
                let len = self.buffers.get(step.output).map_or(0, Vec::len);
                (kind, len, t.first().copied().unwrap_or(0.0))
            })
            .collect())
    }

    /// Runs the network on its inputs, in the graph's order.
    pub fn run_inputs(&mut self, inputs: &[&[f32]]) -> Result<Vec<Vec<f32>>> {
        fpenv::check()?;
        if inputs.len() != self.input_lens.len() {
            return Err(Error::Input(format!(
                "{} inputs for a network of {}",
                inputs.len(),
                self.input_lens.len()
            )));
        }
        for (i, (input, want)) in inputs.iter().zip(&self.input_lens).enumerate() {
            if input.len() != *want {
                return Err(Error::Input(format!(
                    "{} input values for a network compiled for {want}",
                    input.len(),
                )));
            }
            if let Some(buffer) = self.buffers.get_mut(i) {
                buffer.clear();
                buffer.extend_from_slice(input);
            }
        }
        for step in &self.steps {
            execute(step, &mut self.ctx, &self.consts, &mut self.buffers);
        }
        Ok(self
            .outputs
            .iter()
            .map(|(_, slot, _)| data(&self.consts, &self.buffers, *slot).to_vec())
            .collect())
    }
}
