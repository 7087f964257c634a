//! `humain bench layers`: forward + backward time of one teacher-sized attention block and
//! one student-sized ResNet, median over a few runs after warm-up, f32.
//!
//! Shapes (spec `base`): attention block B = 32 x 11 sequences (32 samples x (1 robot + 10
//! humans) agents, the temporal self-attention of stage 5a) of T = 6 tokens, D = 128,
//! 4 heads, FFN 4D, dropout 0.1 in train mode; ResNet: the student CNN on 32 x 6 frames of
//! 3 x 96 x 96, BatchNorm in train mode. Loss = mean(y^2), so backward covers every layer.
//!
//! Reproduce: `cargo run --release -p humain -- bench layers --json`.

use crate::{Error, Result};
use humain_autograd::Var;
use humain_nn::{BlockConfig, Init, ModuleExt, ResNet, TransformerBlock};
use humain_schema::limits::{MAX_BENCH_BATCH, MAX_BENCH_RUNS};
use humain_tensor::{DType, Rng};
use serde_json::json;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct LayersArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Timed runs per case (the median is reported).
    #[arg(long, default_value_t = 3, value_parser = crate::cli::count_in(1..=MAX_BENCH_RUNS))]
    pub runs: usize,
    /// Untimed warm-up runs per case.
    #[arg(long, default_value_t = 1, value_parser = crate::cli::count_in(0..=MAX_BENCH_RUNS))]
    pub warmup: usize,
    /// Samples per batch (the spec's batch 32); sequences = samples x 11, images = samples x 6.
    #[arg(long, default_value_t = 32, value_parser = crate::cli::count_in(1..=MAX_BENCH_BATCH))]
    pub batch: usize,
    /// Run only "attention" or "resnet".
    #[arg(long)]
    pub only: Option<String>,
}

struct Timing {
    forward: Vec<f64>,
    backward: Vec<f64>,
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Times `forward` (returning a scalar loss) and its backward.
fn time_case(warmup: usize, runs: usize, forward: impl Fn() -> Result<Var>) -> Result<Timing> {
    let mut t = Timing {
        forward: Vec::new(),
        backward: Vec::new(),
    };
    for i in 0..warmup + runs {
        let t0 = Instant::now();
        let loss = forward()?;
        let t1 = Instant::now();
        let grads = loss.backward()?;
        let t2 = Instant::now();
        if grads.is_empty() {
            return Err(Error::invalid("backward produced no gradients"));
        }
        if i >= warmup {
            t.forward.push((t1 - t0).as_secs_f64() * 1e3);
            t.backward.push((t2 - t1).as_secs_f64() * 1e3);
        }
    }
    Ok(t)
}

fn report(name: &str, shape: serde_json::Value, params: usize, t: &Timing) -> serde_json::Value {
    let total: Vec<f64> = t
        .forward
        .iter()
        .zip(&t.backward)
        .map(|(a, b)| a + b)
        .collect();
    json!({
        "name": name,
        "shape": shape,
        "parameters": params,
        "forward_ms": median(&t.forward),
        "backward_ms": median(&t.backward),
        "total_ms": median(&total),
        "runs_total_ms": total,
    })
}

pub fn run(a: &LayersArgs) -> Result<()> {
    if a.runs == 0 || a.batch == 0 {
        return Err(Error::invalid("--runs and --batch must be positive"));
    }
    let mut results = Vec::new();
    let want = |n: &str| a.only.as_deref().is_none_or(|o| o == n);
    if let Some(o) = &a.only {
        if o != "attention" && o != "resnet" {
            return Err(Error::invalid(format!(
                "--only takes attention or resnet, not {o}"
            )));
        }
    }

    if want("attention") {
        let (agents, t, d, heads) = (11, 6, 128, 4);
        let b = a.batch * agents;
        let cfg = BlockConfig::new(d, heads).dropout(0.1);
        let block = TransformerBlock::new(&cfg, &mut Init::f32(1))?;
        let x = Var::constant(Rng::new(2).normal_tensor(&[b, t, d], 0.0, 1.0, DType::F32));
        let timing = time_case(a.warmup, a.runs, || {
            Ok(block
                .forward(&x, None)
                .and_then(|y| y.square()?.mean_all())?)
        })?;
        let shape = json!({
            "input": [b, t, d],
            "sequences": [a.batch, agents],
            "tokens": t, "dim": d, "heads": heads, "ffn": cfg.mlp_ratio * d, "dropout": cfg.dropout,
        });
        results.push(report(
            "attention_block",
            shape,
            block.num_parameters(),
            &timing,
        ));
    }

    if want("resnet") {
        let (frames, hw) = (6, 96);
        let b = a.batch * frames;
        let cnn = crate::model::Student::cnn_config(&crate::model::ModelConfig::base());
        let net = ResNet::new(&cnn, &mut Init::f32(1))?;
        let x = Var::constant(Rng::new(3).normal_tensor(&[b, 3, hw, hw], 0.0, 1.0, DType::F32));
        let timing = time_case(a.warmup, a.runs, || {
            Ok(net.forward(&x).and_then(|y| y.square()?.mean_all())?)
        })?;
        let shape = json!({
            "input": [b, 3, hw, hw],
            "images": [a.batch, frames],
            "widths": [16, 32, 64, 128], "strides": [1, 2, 2, 2], "out": 128,
        });
        results.push(report(
            "resnet_student",
            shape,
            net.num_parameters(),
            &timing,
        ));
    }

    let out = json!({
        "bench": "layers",
        "dtype": "f32",
        "mode": "train (forward + backward)",
        "threads": rayon::current_num_threads(),
        "warmup": a.warmup,
        "runs": a.runs,
        "statistic": "median",
        "results": results,
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "bench layers (f32, {} threads, median of {} after {} warm-up)",
            out["threads"], a.runs, a.warmup
        );
        for r in &results {
            println!(
                "  {:<16} input {:<18} forward {:>9.1} ms  backward {:>9.1} ms  total {:>9.1} ms",
                r["name"].as_str().unwrap_or(""),
                r["shape"]["input"].to_string(),
                r["forward_ms"].as_f64().unwrap_or(f64::NAN),
                r["backward_ms"].as_f64().unwrap_or(f64::NAN),
                r["total_ms"].as_f64().unwrap_or(f64::NAN),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::cli::{run, Cli};
    use clap::Parser;

    #[test]
    fn bench_layers_runs_at_batch_one() {
        let cli = Cli::try_parse_from([
            "humain", "bench", "layers", "--json", "--batch", "1", "--runs", "1", "--warmup", "0",
        ])
        .unwrap();
        run(cli).unwrap();
        let bad = Cli::try_parse_from(["humain", "bench", "layers", "--only", "gemm"]).unwrap();
        assert!(run(bad).is_err());
    }
}
