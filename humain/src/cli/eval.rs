//! `humain eval`: ADE, FDE, AOE (mean and std) and the secondary measures per model, with
//! the constant-velocity baseline beside them.

use crate::data::Dataset;
use crate::eval::run::{predict, EvalReport, Method};
use crate::model::bundle::load_model;
use clap::Args;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Dataset directory.
    #[arg(long)]
    pub data: PathBuf,
    /// One or more model checkpoints; each is named by its file stem.
    #[arg(long, num_args = 1.., required = true)]
    pub model: Vec<PathBuf>,
    /// Print JSON: {"split", "samples", "methods": {name: {"ade": {"mean", "std"}, ...}}}.
    #[arg(long)]
    pub json: bool,
    /// Leave out the constant-velocity baseline.
    #[arg(long)]
    pub no_baseline: bool,
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("model")
        .to_string()
}

/// Scores named models (and the baseline) on one dataset.
pub fn evaluate(
    data: &Path,
    models: &[(String, PathBuf)],
    baseline: bool,
    batch_size: usize,
) -> Result<EvalReport, String> {
    let ds = Dataset::open(data).map_err(|e| e.to_string())?;
    let rate = ds.manifest().rate_hz as f64;
    let mut methods = BTreeMap::new();
    for (name, path) in models {
        let m = load_model(path)?;
        let p = predict(&Method::Model(&m), &ds, batch_size)?;
        methods.insert(name.clone(), p.summary(rate));
    }
    if baseline {
        methods.insert(
            "constant-velocity".to_string(),
            predict(&Method::ConstantVelocity, &ds, batch_size)?.summary(rate),
        );
    }
    Ok(EvalReport {
        split: ds.manifest().split.clone(),
        samples: ds.len(),
        methods,
    })
}

pub fn run(a: EvalArgs) -> Result<(), String> {
    let models: Vec<(String, PathBuf)> = a.model.iter().map(|p| (stem(p), p.clone())).collect();
    let r = evaluate(&a.data, &models, !a.no_baseline, a.batch_size)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", r.table());
    }
    Ok(())
}
