//! An ONNX graph under construction: named inputs, weights (initializers), nodes and named
//! outputs. Values are referred to by name, as ONNX does; `op` returns the name of a node's
//! output. Node and value names carry the module path (`cnn.layer2.0.conv1/Conv`), so a
//! viewer such as Netron shows the model as our `Module` tree names it.

use super::proto::{self, Attr, Dim, Message};
use humain_tensor::Tensor;

#[derive(Default)]
pub struct Graph {
    nodes: Vec<Message>,
    initializers: Vec<Message>,
    inputs: Vec<Message>,
    outputs: Vec<Message>,
    /// Names given so far, to keep every value name unique.
    names: std::collections::HashSet<String>,
    /// Count of weight values written, for the model's doc string.
    weight_values: usize,
}

impl Graph {
    pub fn new() -> Graph {
        Graph::default()
    }

    /// `name`, or `name_2`, `name_3`, ... if it is taken.
    fn unique(&mut self, name: &str) -> String {
        let mut n = name.to_string();
        let mut k = 1;
        while self.names.contains(&n) {
            k += 1;
            n = format!("{name}_{k}");
        }
        self.names.insert(n.clone());
        n
    }

    /// A float graph input.
    pub fn input(&mut self, name: &str, dims: &[Dim], doc: &str) -> String {
        let n = self.unique(name);
        self.inputs.push(proto::value_info(&n, dims, doc));
        n
    }

    /// Names `value` as a graph output (through an Identity node, so that any value can
    /// be an output under the name a deployment reads).
    pub fn output(&mut self, value: &str, name: &str, dims: &[Dim], doc: &str) {
        let n = self.unique(name);
        self.nodes.push(proto::node(
            &format!("{n}/Identity"),
            "Identity",
            &[value.to_string()],
            std::slice::from_ref(&n),
            &[],
        ));
        self.outputs.push(proto::value_info(&n, dims, doc));
    }

    /// A float weight of the given shape.
    pub fn weight(&mut self, name: &str, dims: &[usize], values: &[f32]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), values.len());
        let n = self.unique(name);
        self.weight_values += values.len();
        self.initializers.push(proto::f32_tensor(&n, dims, values));
        n
    }

    /// A model tensor as a weight, its shape kept.
    pub fn tensor(&mut self, name: &str, t: &Tensor) -> String {
        self.weight(name, t.shape(), &t.to_vec_f32())
    }

    /// A float scalar constant.
    pub fn scalar(&mut self, name: &str, v: f32) -> String {
        self.weight(name, &[], &[v])
    }

    /// An int64 vector constant (shapes, axes, indices).
    pub fn ints(&mut self, name: &str, values: &[i64]) -> String {
        let n = self.unique(name);
        self.initializers.push(proto::i64_tensor(&n, values));
        n
    }

    /// An int64 scalar constant (a `Gather` index that drops its axis).
    pub fn int_scalar(&mut self, name: &str, v: i64) -> String {
        let n = self.unique(name);
        self.initializers
            .push(proto::tensor(&n, &[], proto::INT64, &v.to_le_bytes()));
        n
    }

    /// One node with one output, named `scope/op_type`; returns the output's name.
    pub fn op(
        &mut self,
        scope: &str,
        op_type: &str,
        inputs: &[&str],
        attrs: &[(&str, Attr)],
    ) -> String {
        let out = self.unique(&format!("{scope}/{op_type}"));
        let inputs: Vec<String> = inputs.iter().map(|s| s.to_string()).collect();
        self.nodes.push(proto::node(
            &out,
            op_type,
            &inputs,
            std::slice::from_ref(&out),
            attrs,
        ));
        out
    }

    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }
    pub fn weight_count(&self) -> usize {
        self.weight_values
    }

    /// The serialised ModelProto.
    pub fn into_model(self, name: &str, doc: &str, metadata: &[(String, String)]) -> Vec<u8> {
        let mut g = Message::new();
        for n in self.nodes {
            g.message(1, n);
        }
        g.string(2, name);
        for t in self.initializers {
            g.message(5, t);
        }
        for i in self.inputs {
            g.message(11, i);
        }
        for o in self.outputs {
            g.message(12, o);
        }
        proto::model(g, doc, metadata).into_bytes()
    }
}
