//! The `humain` command line: one file per subcommand; `main.rs` only dispatches.

pub mod data;
pub mod demo;
pub mod eval;
pub mod gen;
pub mod import;
pub mod infer;
pub mod train;

use clap::{Parser, Subcommand};

pub mod bench_gemm;
pub mod bench_layers;
pub mod bench_model;

#[derive(Parser, Debug)]
#[command(
    name = "humain",
    version,
    about = "HumAIN: human-aware implicit social robot navigation on a pure-Rust CPU engine"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// Precision of f32 matrix products and convolutions: `f32` (exact, the default) or
    /// `bf16` (inputs rounded to bfloat16, sums in f32, on CPUs with AMX tiles; like
    /// PyTorch's `set_float32_matmul_precision("medium")`). Also `HUMAIN_MATMUL_PRECISION`.
    #[arg(long, global = true, value_name = "f32|bf16")]
    pub matmul_precision: Option<String>,
}

/// Applies `--matmul-precision`: bf16 on a CPU without AMX is an error, not a silent f32.
fn apply_precision(p: Option<&str>) -> Result<(), String> {
    use humain_kernels::precision::{bf16_matmul_supported, set_matmul_precision, MatmulPrecision};
    let Some(p) = p else { return Ok(()) };
    let p = MatmulPrecision::parse(p).map_err(|e| format!("--matmul-precision: {e}"))?;
    if p == MatmulPrecision::Bf16 && !bf16_matmul_supported() {
        return Err("--matmul-precision bf16 needs a CPU with AMX-BF16 tiles (and a Linux kernel that grants them); this one has none. Use f32.".into());
    }
    set_matmul_precision(p);
    Ok(())
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// The whole pipeline on embedded defaults: data, teacher, student, evaluation, report.
    Demo(demo::DemoArgs),
    /// Train the teacher or the student.
    #[command(subcommand)]
    Train(train::TrainCommand),
    /// Evaluate models (ADE, FDE, AOE and more) on a dataset.
    Eval(eval::EvalArgs),
    /// Plan with a trained student from six frames and a goal.
    Infer(infer::InferArgs),
    /// Generate a dataset split from the synthetic social-navigation world.
    Gen(gen::GenArgs),
    /// Convert real recordings (ViNT layout, SCAND bags) into datasets.
    #[command(subcommand)]
    Import(import::ImportCommand),
    /// Validate and inspect datasets.
    #[command(subcommand)]
    Data(data::DataCommand),
    /// Benchmarks that print machine-readable JSON.
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Our f32 GEMM against faer, GFLOP/s per shape and thread count.
    Gemm(bench_gemm::GemmArgs),
    /// Forward + backward time of a teacher-sized attention block and the student ResNet.
    Layers(bench_layers::LayersArgs),
    /// One training step (forward, backward, AdamW) of the base teacher and student.
    TrainStep(bench_model::ModelBenchArgs),
    /// Batch-1 inference of the base student and teacher, and one streamed frame.
    Infer(bench_model::ModelBenchArgs),
}

/// Runs a parsed command; errors are reported by `main` with a non-zero exit.
pub fn run(cli: Cli) -> Result<(), String> {
    apply_precision(cli.matmul_precision.as_deref())?;
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Train(t) => train::run(t),
        Command::Eval(a) => eval::run(a),
        Command::Infer(a) => infer::run(a),
        Command::Gen(a) => gen::run(a),
        Command::Data(d) => data::run(d),
        Command::Import(c) => import::run(c),
        Command::Bench(b) => match b {
            BenchCommand::Gemm(args) => bench_gemm::run(args),
            BenchCommand::Layers(a) => bench_layers::run(&a),
            BenchCommand::TrainStep(a) => bench_model::run_train_step(&a),
            BenchCommand::Infer(a) => bench_model::run_infer(&a),
        },
    }
}
