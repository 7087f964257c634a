//! Running models over a dataset and scoring them: the teacher, the student, the
//! navigation baselines (GNM, ViNT, NoMaD), HST + MPC, constant velocity and straight
//! ahead, with every metric of `metrics.md`.

use super::baselines::{constant_velocity, straight_ahead};
use super::forecast::{ForecastScores, ForecastSummary};
use super::hst_mpc::plan_batch;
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

/// What a method is: a trained model or a baseline that needs no training.
pub enum Method<'a> {
    Model(&'a LoadedModel),
    ConstantVelocity,
    /// Straight ahead at this speed (m/s): the training set's mean (`mean_future_speed`).
    StraightAhead(f64),
}

use crate::model::baselines::SAMPLING_SEED;

/// Runs one method over every sample of `ds`.
pub fn predict(method: &Method, ds: &Dataset, batch_size: usize) -> Result<Predictions> {
    Ok(predict_all(method, ds, batch_size)?.pred)
}

/// Everything one method's run over a dataset gives.
pub struct MethodRun {
    pub pred: Predictions,
    /// For a model that samples several plans (NoMaD): the per-sample best of them by ADE
    /// against the truth (the oracle best-of-N), with N.
    pub best: Option<(usize, Predictions)>,
    /// For HST + MPC: the forecaster's own scores on the people.
    pub forecast: Option<ForecastSummary>,
}

/// [`predict`], with the best-of-N and the forecast scores where the method has them.
pub fn predict_all(method: &Method, ds: &Dataset, batch_size: usize) -> Result<MethodRun> {
    let mut out = Predictions::default();
    let mut forecast: Option<ForecastScores> = None;
    let mut best = Predictions::default();
    let mut best_n = None;
    let cfg = match method {
        Method::Model(m) => m.config().clone(),
        Method::ConstantVelocity | Method::StraightAhead(_) => {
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
    // HST reads labels alone: no image is decoded for it.
    let images = !matches!(method, Method::Model(LoadedModel::Hst(_)));
    if let Method::Model(_) = method {
        crate::model::batch::check_dataset_shapes(ds, &cfg, images)?;
    }
    let order = (0..ds.len()).collect();
    let batches = if images {
        ds.batches_in_order(order, batch_size, 2)
    } else {
        ds.label_batches_in_order(order, batch_size, 2)
    };
    for b in batches {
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
            Method::Model(LoadedModel::Baseline(m)) => {
                let plan = m.plan(
                    &Var::constant(mb.images.clone()),
                    &Var::constant(mb.goal_image.clone()),
                    SAMPLING_SEED ^ mb.indices[0] as u64,
                )?;
                if let Some(samples) = &plan.samples {
                    let n = samples.shape()[0];
                    best_n = Some(n);
                    best.push_batch(&mb, &best_by_ade(samples, &mb.future));
                }
                plan.traj.to_vec_f64()
            }
            Method::Model(LoadedModel::Hst(h)) => {
                let rate = ds.manifest().rate_hz as f64;
                let scores = forecast.get_or_insert_with(ForecastScores::default);
                plan_batch(h, &h.config.mpc, &mb, rate, scores)?
            }
            Method::StraightAhead(speed) => {
                let rate = ds.manifest().rate_hz as f64;
                let path = straight_ahead(*speed, rate, cfg.t_pred);
                (0..mb.size)
                    .flat_map(|_| path.iter().flat_map(|p| p.iter().copied()))
                    .collect()
            }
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
    Ok(MethodRun {
        pred: out,
        best: best_n.map(|n| (n, best)),
        forecast: forecast.map(|f| f.summary()),
    })
}

/// Per input, the sample closest to the truth by ADE: samples [S, B, P, 2], truth
/// [B, P, 2] -> [B P 2] values.
fn best_by_ade(samples: &humain_tensor::Tensor, truth: &humain_tensor::Tensor) -> Vec<f64> {
    let s = samples.shape().to_vec();
    let (n, b, p) = (s[0], s[1], s[2]);
    let (v, t) = (samples.to_vec_f64(), truth.to_vec_f64());
    let mut out = Vec::with_capacity(b * p * 2);
    for i in 0..b {
        let truth = &t[i * p * 2..(i + 1) * p * 2];
        let ade = |k: usize| -> f64 {
            let w = &v[(k * b + i) * p * 2..(k * b + i + 1) * p * 2];
            (0..p)
                .map(|j| (w[2 * j] - truth[2 * j]).hypot(w[2 * j + 1] - truth[2 * j + 1]))
                .sum::<f64>()
        };
        let k = (0..n)
            .min_by(|&a, &c| ade(a).total_cmp(&ade(c)))
            .unwrap_or(0);
        out.extend_from_slice(&v[(k * b + i) * p * 2..(k * b + i + 1) * p * 2]);
    }
    out
}

/// The `humain eval --json` document.
#[derive(Serialize, Debug, Clone)]
pub struct EvalReport {
    pub split: String,
    pub samples: usize,
    pub methods: BTreeMap<String, MetricSummary>,
    /// The human forecasters' own scores (HST of HST + MPC), by method name.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub forecasts: BTreeMap<String, ForecastSummary>,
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
        if !self.forecasts.is_empty() {
            s.push_str(&format!("human forecasts: {:<8}", "humans"));
            for c in ForecastSummary::COLUMNS {
                s.push_str(&format!(" {c:>7}"));
            }
            s.push('\n');
            for (name, f) in &self.forecasts {
                s.push_str(&format!("{name:<16} {:<8}", f.humans));
                for v in f.values() {
                    s.push_str(&format!(" {v:>7.3}"));
                }
                s.push('\n');
            }
        }
        s
    }
}
