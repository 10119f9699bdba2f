//! A small ONNX graph writer over tract's protobuf types (`tract_onnx::pb`,
//! encoded with prost): just what the actor's graph needs, with unique
//! tensor names handed out as nodes are added.
//!
//! It must not know the actor or check the graph: what goes in is `export`'s
//! (`actor_graph`), and whether a file is acceptable is the runtime's check
//! (`firmware_agent::policy`).

use prost::Message;
use tract_onnx::pb;
use tract_onnx::pb::attribute_proto::AttributeType;
use tract_onnx::pb::tensor_proto::DataType;

/// ONNX opset: 17 for `LayerNormalization` (and `ScatterElements` with
/// `reduction`, 16+).
pub const OPSET: i64 = 17;
/// ONNX IR version of opset 17 (ONNX 1.12).
pub const IR_VERSION: i64 = 8;

/// A graph under construction.
#[derive(Default)]
pub struct Graph {
    nodes: Vec<pb::NodeProto>,
    initializers: Vec<pb::TensorProto>,
    inputs: Vec<pb::ValueInfoProto>,
    outputs: Vec<pb::ValueInfoProto>,
    next: usize,
}

/// A dimension of a graph input or output: fixed, or named (dynamic).
#[derive(Clone, Copy, Debug)]
pub enum Dim {
    Fixed(usize),
    Named(&'static str),
}

/// An attribute of a node.
pub enum Attr {
    Int(&'static str, i64),
    Float(&'static str, f32),
    Str(&'static str, &'static str),
}

impl Graph {
    /// A new tensor name. Short on purpose (`w12`, `r13`): names are
    /// repeated at every use, and in the int8 file they would otherwise
    /// weigh a tenth of the weights.
    fn fresh(&mut self, prefix: &str) -> String {
        self.next += 1;
        let tag = prefix.chars().next().unwrap_or('t');
        format!("{tag}{}", self.next)
    }

    /// Declares a graph input.
    pub fn input(&mut self, name: &str, dtype: DataType, dims: &[Dim]) -> String {
        self.inputs.push(value_info(name, dtype, dims));
        name.to_string()
    }

    /// Declares `tensor` (a node's output) as a graph output named `name`.
    pub fn output(&mut self, tensor: &str, name: &str, dtype: DataType, dims: &[Dim]) {
        self.op_named("Identity", &[tensor], &[], name);
        self.outputs.push(value_info(name, dtype, dims));
    }

    fn initializer(
        &mut self,
        prefix: &str,
        dtype: DataType,
        dims: &[usize],
        raw: Vec<u8>,
    ) -> String {
        let name = self.fresh(prefix);
        self.initializers.push(pb::TensorProto {
            name: name.clone(),
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: dtype as i32,
            raw_data: raw,
            ..Default::default()
        });
        name
    }

    /// A constant f32 tensor (row-major `data`).
    pub fn f32s(&mut self, prefix: &str, dims: &[usize], data: &[f32]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let raw = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.initializer(prefix, DataType::Float, dims, raw)
    }

    pub fn i64s(&mut self, prefix: &str, dims: &[usize], data: &[i64]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let raw = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.initializer(prefix, DataType::Int64, dims, raw)
    }

    pub fn i8s(&mut self, prefix: &str, dims: &[usize], data: &[i8]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let raw = data.iter().map(|&x| x as u8).collect();
        self.initializer(prefix, DataType::Int8, dims, raw)
    }

    pub fn u8s(&mut self, prefix: &str, dims: &[usize], data: &[u8]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        self.initializer(prefix, DataType::Uint8, dims, data.to_vec())
    }

    /// Adds a node with one output and returns the output's name.
    pub fn op(&mut self, op_type: &str, inputs: &[&str], attrs: &[Attr]) -> String {
        let out = self.fresh(&op_type.to_lowercase());
        self.op_named(op_type, inputs, attrs, &out);
        out
    }

    fn op_named(&mut self, op_type: &str, inputs: &[&str], attrs: &[Attr], output: &str) {
        self.nodes.push(pb::NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.to_string()],
            op_type: op_type.to_string(),
            attribute: attrs.iter().map(attribute).collect(),
            ..Default::default()
        });
    }

    /// The finished model, with `metadata` as `metadata_props`.
    pub fn into_model(self, name: &str, metadata: &[(&str, String)]) -> pb::ModelProto {
        pb::ModelProto {
            ir_version: IR_VERSION,
            opset_import: vec![pb::OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            producer_name: "magec-rs model_export".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            graph: Some(pb::GraphProto {
                node: self.nodes,
                name: name.into(),
                initializer: self.initializers,
                input: self.inputs,
                output: self.outputs,
                ..Default::default()
            }),
            metadata_props: metadata
                .iter()
                .map(|(k, v)| pb::StringStringEntryProto {
                    key: k.to_string(),
                    value: v.clone(),
                })
                .collect(),
            ..Default::default()
        }
    }
}

/// The file's bytes.
pub fn encode(model: &pb::ModelProto) -> Vec<u8> {
    model.encode_to_vec()
}

fn value_info(name: &str, dtype: DataType, dims: &[Dim]) -> pb::ValueInfoProto {
    use pb::tensor_shape_proto::{Dimension, dimension::Value};
    let dim = dims
        .iter()
        .map(|d| Dimension {
            value: Some(match *d {
                Dim::Fixed(n) => Value::DimValue(n as i64),
                Dim::Named(s) => Value::DimParam(s.to_string()),
            }),
            ..Default::default()
        })
        .collect();
    pb::ValueInfoProto {
        name: name.into(),
        r#type: Some(pb::TypeProto {
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: dtype as i32,
                shape: Some(pb::TensorShapeProto { dim }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn attribute(a: &Attr) -> pb::AttributeProto {
    match *a {
        Attr::Int(name, i) => pb::AttributeProto {
            name: name.into(),
            r#type: AttributeType::Int as i32,
            i,
            ..Default::default()
        },
        Attr::Float(name, f) => pb::AttributeProto {
            name: name.into(),
            r#type: AttributeType::Float as i32,
            f,
            ..Default::default()
        },
        Attr::Str(name, s) => pb::AttributeProto {
            name: name.into(),
            r#type: AttributeType::String as i32,
            s: s.as_bytes().to_vec(),
            ..Default::default()
        },
    }
}
