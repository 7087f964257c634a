//! `humain eval`: ADE, FDE, AOE (mean and std) and the secondary measures per model, with
//! the constant-velocity baseline beside them (and straight ahead at the training set's
//! mean speed, given `--train-data`). A NoMaD checkpoint also gets a `(best of N)` row;
//! an HST checkpoint is evaluated as HST + MPC, with its forecasts' own scores beside.

use crate::eval::baselines::mean_future_speed;
use crate::eval::metrics::{ade, fde};
use crate::eval::run::{predict, predict_all, EvalReport, Method, Predictions};
use crate::model::bundle::{load_model, LoadedModel};
use crate::mpc::MpcConfig;
use crate::{Error, Result};
use clap::Args;
use humain_data::Dataset;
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
    /// Leave out the constant-velocity (and straight-ahead) baselines.
    #[arg(long)]
    pub no_baseline: bool,
    /// The training set: adds the "straight-ahead" baseline at its mean speed.
    #[arg(long)]
    pub train_data: Option<PathBuf>,
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// A JSON file of MPC settings to plan with instead of those an HST checkpoint
    /// carries (any field left out keeps its default; docs/hst_mpc.md).
    #[arg(long)]
    pub mpc_config: Option<PathBuf>,
    /// Also write every sample's scores and waypoints to this CSV file (one row per method
    /// and sample: method, sample, ade, fde, then the predicted and the true waypoints), for
    /// error analysis.
    #[arg(long)]
    pub per_sample: Option<PathBuf>,
    /// Write --per-sample over a file that is not a per-sample table.
    #[arg(long)]
    pub force: bool,
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("model")
        .to_string()
}

/// The baselines that need no training, beside the models.
#[derive(Clone, Copy, Debug, Default)]
pub struct Untrained {
    pub constant_velocity: bool,
    /// Straight ahead at this speed (m/s), the training set's mean.
    pub straight_ahead_mps: Option<f64>,
}

impl Untrained {
    /// Constant velocity, and straight ahead at the mean speed of `train` if given.
    pub fn with_train(train: Option<&Path>) -> Result<Untrained> {
        let straight_ahead_mps = match train {
            Some(t) => Some(mean_future_speed(&Dataset::open(t)?)?),
            None => None,
        };
        Ok(Untrained {
            constant_velocity: true,
            straight_ahead_mps,
        })
    }
}

/// Scores named models (and the untrained baselines) on one dataset.
pub fn evaluate(
    data: &Path,
    models: &[(String, PathBuf)],
    untrained: Untrained,
    batch_size: usize,
) -> Result<EvalReport> {
    Ok(evaluate_with_predictions(data, models, untrained, batch_size, None)?.0)
}

/// [`evaluate`], also returning every method's per-sample predictions. `mpc` replaces the
/// MPC settings an HST checkpoint carries (`--mpc-config`).
pub fn evaluate_with_predictions(
    data: &Path,
    models: &[(String, PathBuf)],
    untrained: Untrained,
    batch_size: usize,
    mpc: Option<&MpcConfig>,
) -> Result<(EvalReport, BTreeMap<String, Predictions>)> {
    check_names(models)?;
    let ds = Dataset::open(data)?;
    let rate = ds.manifest().rate_hz as f64;
    let mut methods = BTreeMap::new();
    let mut predictions = BTreeMap::new();
    let mut forecasts = BTreeMap::new();
    for (name, path) in models {
        let mut m = load_model(path)?;
        if let (LoadedModel::Hst(h), Some(mpc)) = (&mut m, mpc) {
            h.config.mpc = mpc.clone();
        }
        let run = predict_all(&Method::Model(&m), &ds, batch_size)?;
        methods.insert(name.clone(), run.pred.summary(rate));
        predictions.insert(name.clone(), run.pred);
        if let Some(f) = run.forecast {
            forecasts.insert(name.clone(), f);
        }
        if let Some((n, b)) = run.best {
            let name = format!("{name} (best of {n})");
            methods.insert(name.clone(), b.summary(rate));
            predictions.insert(name, b);
        }
    }
    if untrained.constant_velocity {
        let p = predict(&Method::ConstantVelocity, &ds, batch_size)?;
        methods.insert("constant-velocity".to_string(), p.summary(rate));
        predictions.insert("constant-velocity".to_string(), p);
    }
    if let Some(v) = untrained.straight_ahead_mps {
        let p = predict(&Method::StraightAhead(v), &ds, batch_size)?;
        methods.insert("straight-ahead".to_string(), p.summary(rate));
        predictions.insert("straight-ahead".to_string(), p);
    }
    let report = EvalReport {
        split: ds.manifest().split.clone(),
        samples: ds.len(),
        methods,
        forecasts,
    };
    Ok((report, predictions))
}

/// Names of rows the table makes itself, which no model may take.
const RESERVED: [&str; 2] = ["constant-velocity", "straight-ahead"];

/// Every model needs a row of its own: two with one name (two files of one stem) would
/// merge, and a model named like a row the table adds would be overwritten.
fn check_names(models: &[(String, PathBuf)]) -> Result<()> {
    let mut seen = BTreeMap::new();
    for (name, path) in models {
        if RESERVED.contains(&name.as_str()) || name.contains("(best of") {
            return Err(Error::invalid(format!(
                "{} would be named '{name}', a row of the table's own: rename the file",
                path.display()
            )));
        }
        if let Some(first) = seen.insert(name.clone(), path) {
            return Err(Error::invalid(format!(
                "{} and {} would both be named '{name}' (the file stem): rename one",
                first.display(),
                path.display()
            )));
        }
    }
    Ok(())
}

/// The per-sample CSV of `humain eval --per-sample`: a header, then one row per method and
/// sample with its ADE, FDE and the P predicted and P true waypoints (x, y in metres).
pub fn per_sample_csv(predictions: &BTreeMap<String, Predictions>) -> String {
    let p = predictions
        .values()
        .find_map(|m| m.truth.first().map(|t| t.len()))
        .unwrap_or(0);
    let mut s = String::from("method,sample,ade,fde");
    for which in ["pred", "true"] {
        for k in 0..p {
            s.push_str(&format!(",{which}_x{k},{which}_y{k}"));
        }
    }
    s.push('\n');
    for (name, m) in predictions {
        for (i, (pred, truth)) in m.pred.iter().zip(&m.truth).enumerate() {
            s.push_str(&format!(
                "{name},{i},{:.5},{:.5}",
                ade(pred, truth),
                fde(pred, truth)
            ));
            for w in pred.iter().chain(truth) {
                s.push_str(&format!(",{:.4},{:.4}", w[0], w[1]));
            }
            s.push('\n');
        }
    }
    s
}

pub fn run(a: EvalArgs) -> Result<()> {
    if a.batch_size == 0 {
        return Err(Error::invalid("--batch-size must be at least 1"));
    }
    if let Some(p) = &a.per_sample {
        super::overwrite::check_overwrite(
            p,
            super::overwrite::FileKind::ScoresCsv,
            a.force,
            "--per-sample",
        )?;
    }
    let models: Vec<(String, PathBuf)> = a.model.iter().map(|p| (stem(p), p.clone())).collect();
    let untrained = if a.no_baseline {
        Untrained::default()
    } else {
        Untrained::with_train(a.train_data.as_deref())?
    };
    let mpc = match &a.mpc_config {
        Some(p) => Some(MpcConfig::from_file(p)?),
        None => None,
    };
    let (r, predictions) =
        evaluate_with_predictions(&a.data, &models, untrained, a.batch_size, mpc.as_ref())?;
    if let Some(path) = &a.per_sample {
        std::fs::write(path, per_sample_csv(&predictions)).map_err(|e| Error::io(path, e))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", r.table());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_models_of_one_name_or_a_reserved_one_are_refused() {
        let m = |n: &str, p: &str| (n.to_string(), PathBuf::from(p));
        let e = check_names(&[m("gnm", "a/gnm.safetensors"), m("gnm", "b/gnm.safetensors")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("a/gnm.safetensors and b/gnm.safetensors"), "{e}");
        for bad in ["constant-velocity", "straight-ahead", "x (best of 8)"] {
            assert!(check_names(&[m(bad, "m.safetensors")]).is_err(), "{bad}");
        }
        check_names(&[m("gnm", "gnm.safetensors"), m("vint", "vint.safetensors")]).unwrap();
    }

    #[test]
    fn the_per_sample_csv_has_a_row_per_method_and_sample_with_its_scores_and_waypoints() {
        // Two samples of two waypoints; the prediction misses the truth by (0, 1) at every
        // step of sample 0 and by (3, 4) at the last step of sample 1.
        let p = Predictions {
            pred: vec![vec![[1.0, 1.0], [2.0, 1.0]], vec![[0.0, 0.0], [4.0, 4.0]]],
            truth: vec![vec![[1.0, 0.0], [2.0, 0.0]], vec![[0.0, 0.0], [1.0, 0.0]]],
            humans: vec![vec![], vec![]],
        };
        let mut m = BTreeMap::new();
        m.insert("a".to_string(), p);
        let csv = per_sample_csv(&m);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "method,sample,ade,fde,pred_x0,pred_y0,pred_x1,pred_y1,true_x0,true_y0,true_x1,true_y1"
        );
        assert_eq!(lines.len(), 3);
        let row1: Vec<f64> = lines[2]
            .split(',')
            .skip(2)
            .map(|x| x.parse().unwrap())
            .collect();
        assert!(lines[2].starts_with("a,1,"));
        // ADE of sample 1: (0 + 5) / 2; FDE 5; then its waypoints.
        assert_eq!(row1, vec![2.5, 5.0, 0.0, 0.0, 4.0, 4.0, 0.0, 0.0, 1.0, 0.0]);
        let row0: Vec<f64> = lines[1]
            .split(',')
            .skip(2)
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(&row0[..2], &[1.0, 1.0]);
    }
}
