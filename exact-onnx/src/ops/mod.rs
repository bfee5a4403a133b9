//! The operators: one module per operator or family, each holding its shape rule (the
//! `compile` functions the registry below names), its plain reference loop and its kernels.
//! Adding an operator is one new module and one line of [`registry!`].
//!
//! Every kernel computes each output value by one fixed sequence of IEEE-754 binary32 (or, for
//! long sums, binary64) operations, whatever the CPU; see the crate's documentation.

use std::fmt::Debug;
use std::sync::Arc;

use crate::Result;
use crate::compile::{Compiler, Node, Slot, Value};
use crate::kernels::{KernelPath, PackedA, PackedB};

pub(crate) mod conv;
pub(crate) mod dense;
pub(crate) mod elementwise;
pub(crate) mod layout;
pub(crate) mod logic;
pub(crate) mod norm;
pub(crate) mod pool;
pub(crate) mod reduce;
pub(crate) mod shape;
pub(crate) mod softmax;

/// Memory reused from run to run: one unfolded row, and a packed right-hand matrix.
#[derive(Debug, Clone, Default)]
pub(crate) struct Scratch {
    pub row: Vec<f32>,
    pub a: PackedA,
    pub b: PackedB,
    pub out: Vec<f32>,
}

/// What a kernel runs with: the kernel path (speed only) and scratch memory.
#[derive(Debug, Clone)]
pub(crate) struct Ctx {
    pub path: KernelPath,
    pub scratch: Scratch,
}

impl Ctx {
    pub fn new(path: KernelPath) -> Ctx {
        Ctx {
            path,
            scratch: Scratch::default(),
        }
    }
}

/// A compiled operator: computes its output from its inputs (in the step's order; each the
/// full tensor, row-major, of the shape compiled for).
pub(crate) trait Kernel: Debug + Send + Sync {
    fn run(&self, ctx: &mut Ctx, inputs: &[&[f32]], out: &mut [f32]);

    /// This kernel with `activation` applied to each output as it is stored, when it can
    /// (the same values as the activation run afterwards).
    fn fuse(&self, _activation: elementwise::Unary) -> Option<Arc<dyn Kernel>> {
        None
    }

    /// The function, when this is an element-wise function of one value.
    fn as_unary(&self) -> Option<elementwise::Unary> {
        None
    }
}

/// One step of a network: `output` buffer ← `kernel(inputs)`.
#[derive(Debug, Clone)]
pub(crate) struct Step {
    pub inputs: Vec<Slot>,
    pub output: usize,
    pub kernel: Arc<dyn Kernel>,
}

/// Compiles one node: infers its outputs' shapes, adds its steps, returns its outputs' values.
pub(crate) type CompileFn = fn(&mut Compiler<'_>, Node<'_>) -> Result<Vec<Value>>;

macro_rules! registry {
    ($($name:literal => $compile:path),* $(,)?) => {
        /// The ONNX operators (default domain) the engine runs.
        pub const SUPPORTED_OPERATORS: &[&str] = &[$($name),*];

        /// The compile function of an operator type.
        pub(crate) fn lookup(op: &str) -> Option<CompileFn> {
            match op {
                $($name => Some($compile),)*
                _ => None,
            }
        }
    };
}

registry! {
    "Abs" => elementwise::unary,
    "Add" => elementwise::binary,
    "And" => logic::compare,
    "AveragePool" => pool::window_pool,
    "BatchNormalization" => norm::batch_normalization,
    "Cast" => shape::cast,
    "CastLike" => shape::cast_like,
    "Clip" => elementwise::clip,
    "Concat" => layout::concat,
    "Constant" => shape::constant,
    "ConstantOfShape" => shape::constant_of_shape,
    "Conv" => conv::compile,
    "Div" => elementwise::binary,
    "Dropout" => layout::identity,
    "Elu" => elementwise::unary,
    "Equal" => logic::compare,
    "Erf" => elementwise::unary,
    "Exp" => elementwise::unary,
    "Expand" => layout::expand,
    "Flatten" => shape::flatten,
    "Gather" => layout::gather,
    "Gelu" => elementwise::unary,
    "Gemm" => dense::gemm,
    "GlobalAveragePool" => pool::global_pool,
    "GlobalMaxPool" => pool::global_pool,
    "Greater" => logic::compare,
    "GreaterOrEqual" => logic::compare,
    "HardSigmoid" => elementwise::unary,
    "HardSwish" => elementwise::unary,
    "Identity" => layout::identity,
    "LayerNormalization" => norm::layer_normalization,
    "LeakyRelu" => elementwise::unary,
    "Less" => logic::compare,
    "LessOrEqual" => logic::compare,
    "Log" => elementwise::unary,
    "LogSoftmax" => softmax::compile,
    "LRN" => norm::lrn,
    "MatMul" => dense::matmul,
    "Max" => elementwise::variadic,
    "MaxPool" => pool::window_pool,
    "Mean" => elementwise::variadic,
    "Min" => elementwise::variadic,
    "Mod" => logic::modulo,
    "Mul" => elementwise::binary,
    "Neg" => elementwise::unary,
    "Not" => logic::not,
    "Or" => logic::compare,
    "Pad" => layout::pad,
    "Pow" => elementwise::binary,
    "Range" => shape::range,
    "Reciprocal" => elementwise::unary,
    "ReduceL2" => reduce::compile,
    "ReduceMax" => reduce::compile,
    "ReduceMean" => reduce::compile,
    "ReduceMin" => reduce::compile,
    "ReduceSum" => reduce::compile,
    "Relu" => elementwise::unary,
    "Reshape" => shape::reshape,
    "Shape" => shape::shape,
    "Sigmoid" => elementwise::unary,
    "Size" => logic::size_of,
    "Slice" => layout::slice,
    "Softmax" => softmax::compile,
    "Softplus" => elementwise::unary,
    "Sqrt" => elementwise::unary,
    "Squeeze" => shape::squeeze,
    "Sub" => elementwise::binary,
    "Sum" => elementwise::variadic,
    "Tanh" => elementwise::unary,
    "Transpose" => layout::transpose,
    "Unsqueeze" => shape::unsqueeze,
    "Where" => logic::select,
    "Xor" => logic::compare,
}

/// Deterministic values with many significant bits (any change of order or of operation would
/// show in their sums), for the kernels' tests.
#[cfg(test)]
pub(crate) fn test_values(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
        })
        .collect()
}
