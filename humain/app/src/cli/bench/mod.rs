//! `humain bench ...`: benchmarks that print machine-readable JSON and compare against a
//! peer in the same run. Behind the `bench` cargo feature (on by default), so an edge
//! build of the planner links neither these commands nor faer, the GEMM peer.

pub mod gemm;
pub mod layers;
pub mod model;
pub mod ort_peer;

use crate::Result;
use clap::Subcommand;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Our f32 GEMM against faer, GFLOP/s per shape and thread count.
    Gemm(gemm::GemmArgs),
    /// Forward + backward time of a teacher-sized attention block and the student ResNet.
    Layers(layers::LayersArgs),
    /// One training step (forward, backward, AdamW) of the base teacher and student.
    TrainStep(model::ModelBenchArgs),
    /// Batch-1 inference of the base student and teacher, and one streamed frame (with
    /// `--onnx-runtime PYTHON`, ONNX Runtime on the exported student beside ours).
    Infer(model::ModelBenchArgs),
}

pub fn run(b: BenchCommand) -> Result<()> {
    match b {
        BenchCommand::Gemm(args) => gemm::run(args),
        BenchCommand::Layers(a) => layers::run(&a),
        BenchCommand::TrainStep(a) => model::run_train_step(&a),
        BenchCommand::Infer(a) => model::run_infer(&a),
    }
}
