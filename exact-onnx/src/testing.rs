//! Models built in code, for this crate's doc tests and the tests of its users.

use prost::Message;

use crate::proto::*;

fn tensor(name: &str, dims: &[i64], values: &[f32]) -> TensorProto {
    TensorProto {
        dims: dims.to_vec(),
        data_type: data_type::FLOAT,
        float_data: values.to_vec(),
        name: name.into(),
        ..Default::default()
    }
}

fn value_info(name: &str, dims: &[Option<i64>]) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TypeProtoTensor {
                elem_type: data_type::FLOAT,
                shape: Some(TensorShapeProto {
                    dim: dims
                        .iter()
                        .map(|d| Dimension {
                            dim_value: *d,
                            dim_param: d.is_none().then(|| "N".to_string()),
                        })
                        .collect(),
                }),
            }),
            ..Default::default()
        }),
    }
}

fn node(op: &str, inputs: &[&str], output: &str) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        op_type: op.into(),
        ..Default::default()
    }
}

/// A model `image [N, 3, H, W] → GlobalAveragePool → Flatten → Gemm → angle [N, 1]`, with
/// `target=angle` metadata.
pub fn tiny_model() -> Vec<u8> {
    let graph = GraphProto {
        node: vec![
            node("GlobalAveragePool", &["image"], "pooled"),
            node("Flatten", &["pooled"], "flat"),
            node("Gemm", &["flat", "w", "b"], "angle"),
        ],
        name: "tiny".into(),
        initializer: vec![
            tensor("w", &[3, 1], &[0.25, -0.5, 1.0]),
            tensor("b", &[1], &[1.5]),
        ],
        input: vec![value_info("image", &[None, Some(3), None, None])],
        output: vec![value_info("angle", &[None, Some(1)])],
        ..Default::default()
    };
    ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: 17,
        }],
        producer_name: "exact-onnx tests".into(),
        graph: Some(graph),
        metadata_props: vec![StringStringEntryProto {
            key: "target".into(),
            value: "angle".into(),
        }],
        ..Default::default()
    }
    .encode_to_vec()
}

/// A tensor read from a serialized `TensorProto` (an ONNX test data file).
#[derive(Debug, Clone)]
pub struct TestTensor {
    /// Its name (may be empty).
    pub name: String,
    /// Its dimensions.
    pub dims: Vec<usize>,
    /// Its element type's name (`float32`, `int64`, `float64`…).
    pub element_type: &'static str,
    /// Its values, when float32.
    pub floats: Option<Vec<f32>>,
}

/// Reads a serialized `TensorProto`.
pub fn decode_tensor(bytes: &[u8]) -> crate::Result<TestTensor> {
    let t = TensorProto::decode(bytes).map_err(|e| crate::Error::Decode(e.to_string()))?;
    let dims = t
        .dims
        .iter()
        .map(|d| usize::try_from(*d))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|_| crate::Error::Invalid(format!("dimensions {:?}", t.dims)))?;
    let floats = if t.data_type == data_type::FLOAT {
        let n: usize = dims.iter().product();
        let values: Vec<f32> = if t.raw_data.is_empty() {
            t.float_data.clone()
        } else {
            t.raw_data
                .chunks_exact(4)
                .filter_map(|b| <[u8; 4]>::try_from(b).ok())
                .map(f32::from_le_bytes)
                .collect()
        };
        if values.len() != n {
            return Err(crate::Error::Invalid(format!(
                "tensor {:?} of shape {dims:?} holds {} values",
                t.name,
                values.len()
            )));
        }
        Some(values)
    } else {
        None
    };
    Ok(TestTensor {
        name: t.name,
        element_type: data_type::name(t.data_type),
        dims,
        floats,
    })
}

/// `model` with some of its graph inputs made initializers: `frozen` pairs an input's index
/// (among the inputs that are not initializers) with a serialized `TensorProto` of its value.
/// The engine folds integer inputs (shapes, axes, indices) at compile time and takes a
/// convolution's weights as constants, so ONNX's node tests, which feed them as inputs, are run
/// with them frozen.
pub fn freeze_inputs(model: &[u8], frozen: &[(usize, &[u8])]) -> crate::Result<Vec<u8>> {
    let mut model = ModelProto::decode(model).map_err(|e| crate::Error::Decode(e.to_string()))?;
    let Some(graph) = model.graph.as_mut() else {
        return Err(crate::Error::Decode("no graph".into()));
    };
    let initialized: std::collections::HashSet<String> =
        graph.initializer.iter().map(|t| t.name.clone()).collect();
    let inputs: Vec<String> = graph
        .input
        .iter()
        .filter(|i| !initialized.contains(&i.name))
        .map(|i| i.name.clone())
        .collect();
    for (index, bytes) in frozen {
        let name = inputs
            .get(*index)
            .ok_or_else(|| crate::Error::Invalid(format!("the graph has no input {index}")))?;
        let mut t = TensorProto::decode(*bytes).map_err(|e| crate::Error::Decode(e.to_string()))?;
        t.name = name.clone();
        graph.initializer.push(t);
    }
    Ok(model.encode_to_vec())
}

/// The operator types of a serialized model's graph, sorted, each once (`domain.Op` outside
/// the default domain).
pub fn operator_types(model: &[u8]) -> crate::Result<Vec<String>> {
    let model = ModelProto::decode(model).map_err(|e| crate::Error::Decode(e.to_string()))?;
    let mut ops: Vec<String> = model
        .graph
        .iter()
        .flat_map(|g| &g.node)
        .map(|n| {
            if n.domain.is_empty() || n.domain == "ai.onnx" {
                n.op_type.clone()
            } else {
                format!("{}.{}", n.domain, n.op_type)
            }
        })
        .collect();
    ops.sort();
    ops.dedup();
    Ok(ops)
}

/// Times a `kernel × kernel` convolution of a `channels × height × width` input in each of the
/// engine's forms (the same bits; speed only), interleaved, median of `rounds`.
#[allow(clippy::too_many_arguments)]
pub fn time_conv_forms(
    path: crate::KernelPath,
    input: (usize, usize, usize),
    out_channels: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
    rounds: usize,
) -> Vec<(String, f64)> {
    crate::ops::conv::time_forms(path, input, out_channels, kernel, stride, pad, rounds)
}

/// `libm::expf` of every value, by the engine's vector code on `path` (for
/// `examples/expf_exhaustive.rs`).
pub fn exp_values(path: crate::KernelPath, x: &[f32], out: &mut [f32]) {
    crate::vmath::exp(path, x, out)
}
