//! The `humain` command line: one file per subcommand; `main.rs` only dispatches.

use clap::{Parser, Subcommand};

pub mod bench_gemm;
pub mod bench_layers;

#[derive(Parser, Debug)]
#[command(
    name = "humain",
    version,
    about = "HumAIN: human-aware implicit social robot navigation on a pure-Rust CPU engine"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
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
}

/// Runs a parsed command; errors are reported by `main` with a non-zero exit.
pub fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Bench(b) => match b {
            BenchCommand::Gemm(args) => bench_gemm::run(args),
            BenchCommand::Layers(a) => bench_layers::run(&a),
        },
    }
}
