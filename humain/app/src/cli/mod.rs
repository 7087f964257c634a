//! The `humain` command line: one file per subcommand; `main.rs` only dispatches.

// The planner's commands, in every build.
pub mod export;
pub mod export_onnx;
pub mod infer;
pub mod overwrite;

// The workbench's (the `workbench` feature, on by default).
#[cfg(feature = "workbench")]
pub mod data;
#[cfg(feature = "workbench")]
pub mod demo;
#[cfg(feature = "workbench")]
pub mod eval;
#[cfg(feature = "workbench")]
pub mod gen;
#[cfg(feature = "workbench")]
pub mod import;
#[cfg(feature = "workbench")]
pub mod lanes;
#[cfg(feature = "workbench")]
pub mod paper;
#[cfg(feature = "workbench")]
pub mod train;

#[cfg(feature = "bench")]
pub mod bench;

use crate::{Error, Result};
use clap::{Parser, Subcommand};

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

/// A clap parser of a whole number in `range` (one of `humain_schema::limits`): clap's
/// error names the flag, the value and the range, before any work starts.
#[cfg(feature = "workbench")]
pub(crate) fn count_in(
    range: std::ops::RangeInclusive<usize>,
) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new()
        .range(*range.start() as u64..=*range.end() as u64)
}

/// A clap parser of a step rate in Hz, finite in `limits::MIN_STEP_RATE_HZ ..=
/// limits::MAX_STEP_RATE_HZ`: a tiny rate is a huge step, which a command would fill.
pub(crate) fn step_rate_hz(s: &str) -> std::result::Result<f64, String> {
    use humain_schema::limits::{MAX_STEP_RATE_HZ, MIN_STEP_RATE_HZ};
    let v: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() && (MIN_STEP_RATE_HZ..=MAX_STEP_RATE_HZ).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{s} Hz is not in [{MIN_STEP_RATE_HZ}, {MAX_STEP_RATE_HZ}]"
        ))
    }
}

/// Applies `--matmul-precision`: bf16 on a CPU without AMX is an error, not a silent f32.
fn apply_precision(p: Option<&str>) -> Result<()> {
    use humain_kernels::precision::{bf16_matmul_supported, set_matmul_precision, MatmulPrecision};
    let Some(p) = p else { return Ok(()) };
    let p = MatmulPrecision::parse(p)
        .map_err(|e| Error::invalid(format!("--matmul-precision: {e}")))?;
    if p == MatmulPrecision::Bf16 && !bf16_matmul_supported() {
        return Err(Error::invalid("--matmul-precision bf16 needs a CPU with AMX-BF16 tiles (and a Linux kernel that grants them); this one has none. Use f32."));
    }
    set_matmul_precision(p);
    Ok(())
}

#[derive(Subcommand, Debug)]
pub enum Command {
    #[cfg(feature = "workbench")]
    /// The whole pipeline on embedded defaults: data, teacher, student, evaluation, report.
    Demo(demo::DemoArgs),
    #[cfg(feature = "workbench")]
    /// The paper's Tables I and II and its figure, in the cue world and its control.
    Paper(paper::PaperArgs),
    #[cfg(feature = "workbench")]
    /// Train the teacher or the student.
    #[command(subcommand)]
    Train(train::TrainCommand),
    #[cfg(feature = "workbench")]
    /// Evaluate models (ADE, FDE, AOE and more) on a dataset.
    Eval(eval::EvalArgs),
    /// Plan with a trained student from six frames and a goal.
    Infer(infer::InferArgs),
    /// Write a model with its weights in half precision (f16 or bf16), for edge robots,
    /// or (`export onnx`) a student as an ONNX model.
    Export(export::ExportArgs),
    #[cfg(feature = "workbench")]
    /// Generate a dataset split from the synthetic social-navigation world.
    Gen(gen::GenArgs),
    #[cfg(feature = "workbench")]
    /// Convert real recordings (ViNT layout, SCAND bags) into datasets.
    #[command(subcommand)]
    Import(import::ImportCommand),
    #[cfg(feature = "workbench")]
    /// Validate and inspect datasets.
    #[command(subcommand)]
    Data(data::DataCommand),
    /// Benchmarks that print machine-readable JSON (against faer for GEMM; the
    /// `bench` cargo feature, on by default).
    #[cfg(feature = "bench")]
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Runs a parsed command; errors are reported by `main` with a non-zero exit.
pub fn run(cli: Cli) -> Result<()> {
    // A malformed HUMAIN_* switch is refused before any work (`humain_kernels::config`).
    humain_kernels::config::check().map_err(Error::Invalid)?;
    apply_precision(cli.matmul_precision.as_deref())?;
    match cli.command {
        Command::Infer(a) => infer::run(a),
        Command::Export(a) => export::run(a),
        #[cfg(feature = "workbench")]
        Command::Demo(a) => demo::run(a),
        #[cfg(feature = "workbench")]
        Command::Paper(a) => paper::run(a),
        #[cfg(feature = "workbench")]
        Command::Train(t) => train::run(t),
        #[cfg(feature = "workbench")]
        Command::Eval(a) => eval::run(a),
        #[cfg(feature = "workbench")]
        Command::Gen(a) => gen::run(a),
        #[cfg(feature = "workbench")]
        Command::Data(d) => data::run(d),
        #[cfg(feature = "workbench")]
        Command::Import(c) => import::run(c),
        #[cfg(feature = "bench")]
        Command::Bench(b) => bench::run(b),
    }
}
