//! ONNX export (`humain export onnx`): our models as standard ONNX graphs (opset 17), for
//! ONNX Runtime on a CPU or TensorRT on a Jetson.
//!
//! - `proto`: the protobuf wire format and the ONNX messages;
//! - `graph`: a graph under construction (inputs, weights, nodes, outputs);
//! - `layers`: our layers as nodes, from each module's weights (BatchNorm folded);
//! - `student`: the student, whole or split for streaming;
//! - `teacher`: the teacher with its backbone, whole or split;
//! - `reference`: our own outputs on dataset samples, for checking a runtime against us.

pub mod graph;
pub mod layers;
pub mod proto;
pub mod reference;
pub mod student;
pub mod teacher;

use crate::model::bundle::TeacherModel;
use crate::model::{ModelConfig, Student};
use crate::Result;
use graph::Graph;

/// A model the export writes.
#[derive(Clone, Copy)]
pub enum Exportable<'a> {
    Student(&'a Student),
    Teacher(&'a TeacherModel),
}

impl<'a> Exportable<'a> {
    pub fn kind(self) -> &'static str {
        match self {
            Exportable::Student(_) => "student",
            Exportable::Teacher(_) => "teacher",
        }
    }
    pub fn config(self) -> &'a ModelConfig {
        match self {
            Exportable::Student(s) => &s.config,
            Exportable::Teacher(t) => &t.teacher.config,
        }
    }
}

/// The parts a model is exported as: the whole model, or the streaming pair (the per-frame
/// encoder, for the teacher its backbone; and the rest on the cached tokens).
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

/// The graphs of an export.
pub fn graphs(m: Exportable<'_>, streaming: bool) -> Result<Vec<(Part, Graph)>> {
    Ok(match (m, streaming) {
        (Exportable::Student(s), false) => vec![(Part::Whole, student::whole(s)?)],
        (Exportable::Student(s), true) => vec![
            (Part::Encoder, student::encoder(s)),
            (Part::Fusion, student::fusion(s)?),
        ],
        (Exportable::Teacher(t), false) => vec![(Part::Whole, teacher::whole(t)?)],
        (Exportable::Teacher(t), true) => vec![
            (Part::Encoder, teacher::encoder(t)?),
            (Part::Fusion, teacher::fusion(t)?),
        ],
    })
}
