//! The protobuf wire format, as far as ONNX needs it, and the ONNX messages we write.
//!
//! Why our own encoder and not a crate: writing protobuf is about 60 lines (varints,
//! length-delimited fields, packed repeats), and ONNX uses a dozen messages of which we
//! set a few fields each. `prost` would bring a build script, `protoc` or a vendored
//! copy of onnx.proto, and its derive macros into the edge build, to save those lines.
//! The field numbers are onnx.proto's (IR version 8); `onnx.checker` and ONNX Runtime
//! read what this writes, in CI (.ci/run, tools/onnx_check.py).

/// One message being written: fields in the order they are added.
#[derive(Default)]
pub struct Message {
    bytes: Vec<u8>,
}

/// Wire types of the protobuf encoding.
const VARINT: u64 = 0;
const LEN: u64 = 2;
const FIXED32: u64 = 5;

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

impl Message {
    pub fn new() -> Message {
        Message::default()
    }
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }
    fn key(&mut self, field: u64, wire: u64) {
        varint(&mut self.bytes, (field << 3) | wire);
    }
    /// int32, int64 and enums: negative numbers as 10-byte two's complement, as protobuf
    /// encodes them.
    pub fn int(&mut self, field: u64, v: i64) -> &mut Self {
        self.key(field, VARINT);
        varint(&mut self.bytes, v as u64);
        self
    }
    pub fn float(&mut self, field: u64, v: f32) -> &mut Self {
        self.key(field, FIXED32);
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn bytes(&mut self, field: u64, b: &[u8]) -> &mut Self {
        self.key(field, LEN);
        varint(&mut self.bytes, b.len() as u64);
        self.bytes.extend_from_slice(b);
        self
    }
    pub fn string(&mut self, field: u64, s: &str) -> &mut Self {
        self.bytes(field, s.as_bytes())
    }
    pub fn message(&mut self, field: u64, m: Message) -> &mut Self {
        self.bytes(field, &m.bytes)
    }
    /// A packed repeated int64 (proto3's default for repeated scalars).
    pub fn packed_ints(&mut self, field: u64, vs: &[i64]) -> &mut Self {
        let mut body = Vec::new();
        for &v in vs {
            varint(&mut body, v as u64);
        }
        self.bytes(field, &body)
    }
}

/// ONNX's element types (TensorProto.DataType).
pub const FLOAT: i64 = 1;
pub const INT64: i64 = 7;
pub const BOOL: i64 = 9;

/// A tensor: an initializer or an attribute's value, little-endian raw data.
pub fn tensor(name: &str, dims: &[usize], elem_type: i64, raw: &[u8]) -> Message {
    let mut m = Message::new();
    let dims: Vec<i64> = dims.iter().map(|&d| d as i64).collect();
    m.packed_ints(1, &dims) // dims
        .int(2, elem_type) // data_type
        .string(8, name) // name
        .bytes(9, raw); // raw_data
    m
}

pub fn f32_tensor(name: &str, dims: &[usize], values: &[f32]) -> Message {
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    tensor(name, dims, FLOAT, &raw)
}

pub fn i64_tensor(name: &str, values: &[i64]) -> Message {
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    tensor(name, &[values.len()], INT64, &raw)
}

/// A node attribute (AttributeProto; `type` is its AttributeType).
pub enum Attr {
    Float(f32),
    Int(i64),
    Ints(Vec<i64>),
}

fn attribute(name: &str, a: &Attr) -> Message {
    let mut m = Message::new();
    m.string(1, name);
    match a {
        Attr::Float(f) => m.float(2, *f).int(20, 1),
        Attr::Int(i) => m.int(3, *i).int(20, 2),
        Attr::Ints(is) => m.packed_ints(8, is).int(20, 7),
    };
    m
}

/// A node: `op_type` from the default domain, its inputs, outputs and attributes.
pub fn node(
    name: &str,
    op_type: &str,
    inputs: &[String],
    outputs: &[String],
    attrs: &[(&str, Attr)],
) -> Message {
    let mut m = Message::new();
    for i in inputs {
        m.string(1, i);
    }
    for o in outputs {
        m.string(2, o);
    }
    m.string(3, name).string(4, op_type);
    for (n, a) in attrs {
        m.message(5, attribute(n, a));
    }
    m
}

/// A dimension of a graph input or output: fixed, or named and set at run time.
#[derive(Clone, Debug, PartialEq)]
pub enum Dim {
    Fixed(usize),
    Named(&'static str),
}

/// The dynamic batch axis of every graph we write.
pub const BATCH: Dim = Dim::Named("batch");

/// A graph input or output (ValueInfoProto) of float elements.
pub fn value_info(name: &str, dims: &[Dim], doc: &str) -> Message {
    let mut shape = Message::new();
    for d in dims {
        let mut dim = Message::new();
        match d {
            Dim::Fixed(n) => dim.int(1, *n as i64),
            Dim::Named(s) => dim.string(2, s),
        };
        shape.message(1, dim);
    }
    let mut tensor_type = Message::new();
    tensor_type.int(1, FLOAT).message(2, shape);
    let mut ty = Message::new();
    ty.message(1, tensor_type);
    let mut m = Message::new();
    m.string(1, name).message(2, ty).string(3, doc);
    m
}

/// The ONNX IR version and default-domain opset we write: IR 8 is the one opset 17
/// shipped with, read by every ONNX Runtime since 1.12.
pub const IR_VERSION: i64 = 8;
pub const OPSET: i64 = 17;

/// A model around a graph, with `metadata_props` (our config, kind and variant).
pub fn model(graph: Message, doc: &str, metadata: &[(String, String)]) -> Message {
    let mut opset = Message::new();
    opset.string(1, "").int(2, OPSET);
    let mut m = Message::new();
    m.int(1, IR_VERSION)
        .string(2, "humain-rs")
        .string(3, env!("CARGO_PKG_VERSION"))
        .string(6, doc)
        .message(7, graph)
        .message(8, opset);
    for (k, v) in metadata {
        let mut e = Message::new();
        e.string(1, k).string(2, v);
        m.message(14, e);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_match_the_protobuf_spec() {
        // protobuf's documentation: 150 is 96 01, 1 is 01, and -1 takes ten bytes.
        let mut m = Message::new();
        m.int(1, 150);
        assert_eq!(m.into_bytes(), [0x08, 0x96, 0x01]);
        let mut m = Message::new();
        m.int(2, -1);
        let b = m.into_bytes();
        assert_eq!(b.len(), 11);
        assert_eq!(b[0], 0x10);
        assert_eq!(&b[1..10], &[0xff; 9]);
        assert_eq!(b[10], 0x01);
    }

    #[test]
    fn strings_floats_and_packed_repeats() {
        let mut m = Message::new();
        m.string(2, "testing");
        assert_eq!(m.into_bytes(), b"\x12\x07testing");
        let mut m = Message::new();
        m.float(2, 1.0);
        assert_eq!(m.into_bytes(), [0x15, 0x00, 0x00, 0x80, 0x3f]);
        // The spec's packed example: field 4, [3, 270, 86942] -> 22 06 03 8E 02 9E A7 05.
        let mut m = Message::new();
        m.packed_ints(4, &[3, 270, 86942]);
        assert_eq!(
            m.into_bytes(),
            [0x22, 0x06, 0x03, 0x8e, 0x02, 0x9e, 0xa7, 0x05]
        );
    }
}
