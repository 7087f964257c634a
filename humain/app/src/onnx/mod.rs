//! ONNX export (`humain export onnx`): our models as standard ONNX graphs (opset 17), for
//! ONNX Runtime on a CPU or TensorRT on a Jetson.
//!
//! - `proto`: the protobuf wire format and the ONNX messages;
//! - `graph`: a graph under construction (inputs, weights, nodes, outputs);
//! - `layers`: our layers as nodes, from each module's weights (BatchNorm folded);
//! - `student`: the student, whole or split for streaming;
//! - `reference`: our own outputs on dataset samples, for checking a runtime against us.

pub mod graph;
pub mod layers;
pub mod proto;
pub mod reference;
pub mod student;

use crate::model::Student;
use crate::Result;
use graph::Graph;

/// The parts a student is exported as: the whole model, or the streaming pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    Whole,
    Encoder,
    Fusion,
}

impl Part {
    pub fn name(self) -> &'static str {
        match self {
            Part::Whole => "whole",
            Part::Encoder => "encoder",
            Part::Fusion => "fusion",
        }
    }
}

/// The graphs of a student export.
pub fn student_graphs(s: &Student, streaming: bool) -> Result<Vec<(Part, Graph)>> {
    Ok(if streaming {
        vec![
            (Part::Encoder, student::encoder(s)),
            (Part::Fusion, student::fusion(s)?),
        ]
    } else {
        vec![(Part::Whole, student::whole(s)?)]
    })
}
