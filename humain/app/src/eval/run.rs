//! Running models over a dataset and scoring them: the teacher, the student, and the
//! constant-velocity baseline, with every metric of `metrics.md`.

use super::baselines::constant_velocity;
use super::metrics::{summarise, MetricSummary, Scored};
use crate::model::batch::ModelBatch;
use crate::model::bundle::run_teacher;
use crate::model::bundle::LoadedModel;
use crate::{Error, Result};
use humain_autograd::{no_grad, Var};
use humain_data::Dataset;
use serde::Serialize;
use std::collections::BTreeMap;

/// Predictions and what they are scored against, per sample.
#[derive(Default)]
pub struct Predictions {
    pub pred: Vec<Vec<[f64; 2]>>,
    pub truth: Vec<Vec<[f64; 2]>>,
    /// Per sample, per human, per future step: the human's true position where known.
    pub humans: Vec<Vec<Vec<Option<[f64; 2]>>>>,
}

fn points(v: &[f64], p: usize) -> Vec<[f64; 2]> {
    (0..p).map(|k| [v[2 * k], v[2 * k + 1]]).collect()
}

impl Predictions {
    fn push_batch(&mut self, b: &ModelBatch, pred: &[f64]) {
        let p = b.future.shape()[1];
        let m = b.human_future.shape()[1];
        let (truth, hf, hm) = (
            b.future.to_vec_f64(),
            b.human_future.to_vec_f64(),
            b.human_future_mask.to_vec_f64(),
        );
        for i in 0..b.size {
            self.pred.push(points(&pred[i * 2 * p..(i + 1) * 2 * p], p));
            self.truth
                .push(points(&truth[i * 2 * p..(i + 1) * 2 * p], p));
            let humans = (0..m)
                .map(|h| {
                    (0..p)
                        .map(|k| {
                            let j = (i * m + h) * p + k;
                            (hm[j] != 0.0).then(|| [hf[2 * j], hf[2 * j + 1]])
                        })
                        .collect()
                })
                .collect();
            self.humans.push(humans);
        }
    }
    pub fn summary(&self, rate_hz: f64) -> MetricSummary {
        let s: Vec<Scored> = (0..self.pred.len())
            .map(|i| Scored {
                pred: &self.pred[i],
                truth: &self.truth[i],
                humans: &self.humans[i],
            })
            .collect();
        summarise(&s, rate_hz)
    }
}

/// What a method is: a trained model or the constant-velocity baseline.
pub enum Method<'a> {
    Model(&'a LoadedModel),
    ConstantVelocity,
}

/// Runs one method over every sample of `ds`.
pub fn predict(method: &Method, ds: &Dataset, batch_size: usize) -> Result<Predictions> {
    let mut out = Predictions::default();
    let cfg = match method {
        Method::Model(m) => m.config().clone(),
        Method::ConstantVelocity => {
            // Only the shapes matter to the baseline: take them from the dataset.
            let mf = ds.manifest();
            let mut c = crate::model::ModelConfig::tiny();
            c.t_obs = mf.t_obs;
            c.t_pred = mf.t_pred;
            c.max_humans = mf.max_humans;
            c.image_size = mf.image.width;
            c
        }
    };
    if let Method::Model(_) = method {
        crate::model::batch::check_dataset(ds, &cfg)?;
    }
    for b in ds.batches_in_order((0..ds.len()).collect(), batch_size, 2) {
        let b = b?;
        let mb = ModelBatch::from_batch(&b, &cfg)?;
        let pred: Vec<f64> = match method {
            Method::Model(LoadedModel::Teacher(t)) => {
                no_grad(|| run_teacher(t, &mb))?.traj.value().to_vec_f64()
            }
            Method::Model(LoadedModel::Student(s)) => no_grad(|| {
                s.forward(
                    &Var::constant(mb.images.clone()),
                    &Var::constant(mb.goal.clone()),
                    Some(&Var::constant(mb.robot.clone())),
                )
            })?
            .traj
            .value()
            .to_vec_f64(),
            Method::ConstantVelocity => {
                let h = mb.robot.to_vec_f64();
                let t = cfg.t_obs;
                (0..mb.size)
                    .flat_map(|i| {
                        let hist: Vec<[f64; 4]> = (0..t)
                            .map(|k| {
                                let o = (i * t + k) * 4;
                                [h[o], h[o + 1], h[o + 2], h[o + 3]]
                            })
                            .collect();
                        constant_velocity(&hist, cfg.t_pred)
                            .into_iter()
                            .flat_map(|p| p.into_iter())
                    })
                    .collect()
            }
        };
        if let Some(i) = pred.iter().position(|x| !x.is_finite()) {
            return Err(Error::NonFinite(format!(
                "the model predicted {} for sample {} (its weights may be corrupt): not scored",
                pred[i],
                mb.indices[i / (2 * cfg.t_pred).max(1)]
            )));
        }
        out.push_batch(&mb, &pred);
    }
    Ok(out)
}

/// The `humain eval --json` document.
#[derive(Serialize, Debug, Clone)]
pub struct EvalReport {
    pub split: String,
    pub samples: usize,
    pub methods: BTreeMap<String, MetricSummary>,
}

impl EvalReport {
    /// A fixed-width table, one method a row.
    pub fn table(&self) -> String {
        let mut s = format!("split {} ({} samples)\n", self.split, self.samples);
        s.push_str(&format!(
            "{:<20} {:>15} {:>15} {:>15} {:>9}\n",
            "method", "ADE (m)", "FDE (m)", "AOE (rad)", "near-miss"
        ));
        for (name, m) in &self.methods {
            s.push_str(&format!(
                "{:<20} {:>7.3} ± {:<5.3} {:>7.3} ± {:<5.3} {:>7.3} ± {:<5.3} {:>8.1}%\n",
                name,
                m.ade.mean,
                m.ade.std,
                m.fde.mean,
                m.fde.std,
                m.aoe.mean,
                m.aoe.std,
                100.0 * m.near_miss_rate
            ));
        }
        s
    }
}
