//! Writes ONNX models from Rust, without Python: the tiny random-weight stand-ins that
//! tests generate for user-supplied model backends (ViNT, GroundingDINO, SAM, VPR),
//! and small hand-built graphs.
//!
//! Only the subset of `onnx.proto` needed to describe a graph of standard operators
//! with float/int64 tensors is modelled here (field numbers as in the ONNX spec). It
//! must never be used to load or interpret models: ONNX Runtime does that.

use prost::Message;

pub mod stand_ins;

pub mod proto {
    //! The subset of the ONNX protobuf schema this crate writes.

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct ModelProto {
        #[prost(int64, tag = "1")]
        pub ir_version: i64,
        #[prost(string, tag = "2")]
        pub producer_name: String,
        #[prost(message, optional, tag = "7")]
        pub graph: Option<GraphProto>,
        #[prost(message, repeated, tag = "8")]
        pub opset_import: Vec<OperatorSetIdProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct OperatorSetIdProto {
        #[prost(string, tag = "1")]
        pub domain: String,
        #[prost(int64, tag = "2")]
        pub version: i64,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct GraphProto {
        #[prost(message, repeated, tag = "1")]
        pub node: Vec<NodeProto>,
        #[prost(string, tag = "2")]
        pub name: String,
        #[prost(message, repeated, tag = "5")]
        pub initializer: Vec<TensorProto>,
        #[prost(message, repeated, tag = "11")]
        pub input: Vec<ValueInfoProto>,
        #[prost(message, repeated, tag = "12")]
        pub output: Vec<ValueInfoProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct NodeProto {
        #[prost(string, repeated, tag = "1")]
        pub input: Vec<String>,
        #[prost(string, repeated, tag = "2")]
        pub output: Vec<String>,
        #[prost(string, tag = "3")]
        pub name: String,
        #[prost(string, tag = "4")]
        pub op_type: String,
        #[prost(message, repeated, tag = "5")]
        pub attribute: Vec<AttributeProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct AttributeProto {
        #[prost(string, tag = "1")]
        pub name: String,
        #[prost(float, tag = "2")]
        pub f: f32,
        #[prost(int64, tag = "3")]
        pub i: i64,
        #[prost(bytes = "vec", tag = "4")]
        pub s: Vec<u8>,
        #[prost(message, optional, tag = "5")]
        pub t: Option<TensorProto>,
        #[prost(float, repeated, tag = "7")]
        pub floats: Vec<f32>,
        #[prost(int64, repeated, tag = "8")]
        pub ints: Vec<i64>,
        /// AttributeType: FLOAT 1, INT 2, STRING 3, TENSOR 4, FLOATS 6, INTS 7.
        #[prost(int32, tag = "20")]
        pub r#type: i32,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorProto {
        #[prost(int64, repeated, tag = "1")]
        pub dims: Vec<i64>,
        #[prost(int32, tag = "2")]
        pub data_type: i32,
        #[prost(float, repeated, tag = "4")]
        pub float_data: Vec<f32>,
        #[prost(int64, repeated, tag = "7")]
        pub int64_data: Vec<i64>,
        #[prost(string, tag = "8")]
        pub name: String,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct ValueInfoProto {
        #[prost(string, tag = "1")]
        pub name: String,
        #[prost(message, optional, tag = "2")]
        pub r#type: Option<TypeProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TypeProto {
        #[prost(message, optional, tag = "1")]
        pub tensor_type: Option<TensorTypeProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorTypeProto {
        #[prost(int32, tag = "1")]
        pub elem_type: i32,
        #[prost(message, optional, tag = "2")]
        pub shape: Option<TensorShapeProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorShapeProto {
        #[prost(message, repeated, tag = "1")]
        pub dim: Vec<Dimension>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Dimension {
        #[prost(oneof = "dimension::Value", tags = "1, 2")]
        pub value: Option<dimension::Value>,
    }

    pub mod dimension {
        #[derive(Clone, PartialEq, prost::Oneof)]
        pub enum Value {
            #[prost(int64, tag = "1")]
            DimValue(i64),
            #[prost(string, tag = "2")]
            DimParam(String),
        }
    }
}

use proto::*;

/// Element types (ONNX TensorProto.DataType).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ElemType {
    F32 = 1,
    U8 = 2,
    I32 = 6,
    I64 = 7,
    Bool = 9,
}

/// A dimension: fixed, or symbolic (e.g. the batch).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dim {
    Fixed(i64),
    Symbolic(&'static str),
}

impl From<i64> for Dim {
    fn from(v: i64) -> Self {
        Dim::Fixed(v)
    }
}

/// An attribute value of a node.
#[derive(Debug, Clone, PartialEq)]
pub enum Attr {
    Int(i64),
    Float(f32),
    Ints(Vec<i64>),
    Floats(Vec<f32>),
    /// A string attribute (e.g. Resize's `mode`).
    Str(String),
}

/// Builds one graph, then the model bytes.
#[derive(Debug, Default, Clone)]
pub struct GraphBuilder {
    graph: GraphProto,
    opset: i64,
}

fn value_info(name: &str, elem: ElemType, shape: &[Dim]) -> ValueInfoProto {
    ValueInfoProto {
        name: name.to_string(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: elem as i32,
                shape: Some(TensorShapeProto {
                    dim: shape
                        .iter()
                        .map(|d| Dimension {
                            value: Some(match d {
                                Dim::Fixed(v) => dimension::Value::DimValue(*v),
                                Dim::Symbolic(s) => dimension::Value::DimParam((*s).to_string()),
                            }),
                        })
                        .collect(),
                }),
            }),
        }),
    }
}

impl GraphBuilder {
    /// A graph for the default ONNX domain at `opset` (17 is widely supported).
    pub fn new(name: &str, opset: i64) -> Self {
        GraphBuilder {
            graph: GraphProto {
                name: name.to_string(),
                ..GraphProto::default()
            },
            opset,
        }
    }

    pub fn input(mut self, name: &str, elem: ElemType, shape: &[Dim]) -> Self {
        self.graph.input.push(value_info(name, elem, shape));
        self
    }

    pub fn output(mut self, name: &str, elem: ElemType, shape: &[Dim]) -> Self {
        self.graph.output.push(value_info(name, elem, shape));
        self
    }

    /// A constant float tensor.
    pub fn weights_f32(mut self, name: &str, dims: &[i64], data: Vec<f32>) -> Self {
        self.graph.initializer.push(TensorProto {
            dims: dims.to_vec(),
            data_type: ElemType::F32 as i32,
            float_data: data,
            name: name.to_string(),
            ..TensorProto::default()
        });
        self
    }

    /// A constant int64 tensor (shapes, indices).
    pub fn weights_i64(mut self, name: &str, dims: &[i64], data: Vec<i64>) -> Self {
        self.graph.initializer.push(TensorProto {
            dims: dims.to_vec(),
            data_type: ElemType::I64 as i32,
            int64_data: data,
            name: name.to_string(),
            ..TensorProto::default()
        });
        self
    }

    pub fn node(
        mut self,
        op: &str,
        inputs: &[&str],
        outputs: &[&str],
        attrs: &[(&str, Attr)],
    ) -> Self {
        let n = self.graph.node.len();
        self.graph.node.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: outputs.iter().map(|s| s.to_string()).collect(),
            name: format!("{op}_{n}"),
            op_type: op.to_string(),
            attribute: attrs
                .iter()
                .map(|(name, a)| {
                    let mut p = AttributeProto {
                        name: (*name).to_string(),
                        ..AttributeProto::default()
                    };
                    match a {
                        Attr::Float(f) => {
                            p.f = *f;
                            p.r#type = 1;
                        }
                        Attr::Int(i) => {
                            p.i = *i;
                            p.r#type = 2;
                        }
                        Attr::Floats(v) => {
                            p.floats = v.clone();
                            p.r#type = 6;
                        }
                        Attr::Ints(v) => {
                            p.ints = v.clone();
                            p.r#type = 7;
                        }
                        Attr::Str(v) => {
                            p.s = v.as_bytes().to_vec();
                            p.r#type = 3;
                        }
                    }
                    p
                })
                .collect(),
        });
        self
    }

    /// The serialised model.
    pub fn build(self) -> Vec<u8> {
        ModelProto {
            // IR version 8 pairs with opsets up to 18.
            ir_version: 8,
            producer_name: "navi-onnx-build".into(),
            graph: Some(self.graph),
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: self.opset,
            }],
        }
        .encode_to_vec()
    }
}

/// Deterministic pseudo-random weights in [-scale, scale] (xorshift), for stand-ins.
pub fn random_weights(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_decodable_model() {
        let bytes = GraphBuilder::new("g", 17)
            .input("x", ElemType::F32, &[Dim::Symbolic("n"), 2.into()])
            .weights_f32("w", &[2, 1], vec![1.0, 2.0])
            .node("MatMul", &["x", "w"], &["y"], &[])
            .output("y", ElemType::F32, &[Dim::Symbolic("n"), 1.into()])
            .build();
        let m = ModelProto::decode(bytes.as_slice()).expect("decodes");
        let g = m.graph.expect("graph");
        assert_eq!(g.node[0].op_type, "MatMul");
        assert_eq!(g.initializer[0].float_data, vec![1.0, 2.0]);
    }

    #[test]
    fn random_weights_are_bounded_and_deterministic() {
        let a = random_weights(1000, 7, 0.5);
        assert_eq!(a, random_weights(1000, 7, 0.5));
        assert!(a.iter().all(|v| v.abs() <= 0.5));
        assert!(a.iter().any(|v| *v > 0.1) && a.iter().any(|v| *v < -0.1));
    }
}
