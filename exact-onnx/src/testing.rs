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
