//! Distilling the teacher into the student: L = MSE(plan, truth) + lambda MSE(phi(z_s),
//! Z_teacher). The frozen teacher's latents are computed once per sample and cached in a
//! scratch file (`train::cache`).
//! lambda = 0 trains the same student without distillation (the teacher is not needed).

use super::augment::{camera_jitter, photometric_jitter};
use super::cache::{RowDtype, SampleCache};
use super::fit::Task;
use crate::model::batch::{check_dataset, ModelBatch};
use crate::model::bundle::run_teacher;
use crate::model::bundle::{student_metadata, TeacherModel};
use crate::model::loss::distillation;
use crate::model::loss::LossParts;
use crate::model::{ModelConfig, Student};
use crate::{Error, Result};
use humain_autograd::{no_grad, Var};
use humain_data::loader::Batch;
use humain_data::Dataset;
use humain_nn::Module;
use humain_tensor::Tensor;
use std::collections::BTreeMap;
use std::time::Instant;

pub struct StudentTask {
    pub student: Student,
    pub teacher: Option<TeacherModel>,
    pub lambda: f64,
    /// The teacher's latents ([D] rows) of the samples `prepare` was given.
    pub latents: Option<SampleCache>,
    /// Where their scratch file goes (the CLI: beside `--out`).
    pub scratch_dir: std::path::PathBuf,
    /// Per-dimension mean and 1 / std of the cached teacher latents, [1, D] each (see
    /// `latent_standardiser`).
    pub latent_norm: Option<(Tensor, Tensor)>,
    pub verbose: bool,
    /// Augmentation of the training images: `camera_jitter` then `photometric_jitter`.
    pub augment: bool,
    pub seed: u64,
}

/// The distillation target is the teacher's latent standardised per dimension: (Z - mu) /
/// sigma, with mu and sigma over the teacher's latents of the training samples (sigma
/// floored at 1e-3 of the largest). A fixed affine map of Z, so the student still learns
/// the teacher's latent, dimension by dimension; but L_feat no longer depends on the
/// teacher's scale, which follows its inputs' units (a tiny teacher on positions in metres
/// has latents of mean square about 10, and lambda = 1 then let L_feat drown the plan's
/// loss: distilled student ADE test/OOD 0.599/0.619 m against 0.550/0.596 undistilled in
/// the same quick demo), and a dimension with a large range no longer outweighs the rest.
pub fn latent_standardiser(latents: &SampleCache) -> Result<(Tensor, Tensor)> {
    if latents.is_empty() {
        return Err(Error::invalid("no teacher latents to standardise"));
    }
    let d: usize = latents.shape().iter().product();
    let n = latents.len() as f64;
    let mut sum = vec![0.0f64; d];
    let mut sq = vec![0.0f64; d];
    for i in latents.indices() {
        let t = latents.get(i)?.expect("an index with a row");
        for (j, v) in t.to_vec_f32().iter().enumerate() {
            sum[j] += *v as f64;
            sq[j] += (*v as f64) * (*v as f64);
        }
    }
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std: Vec<f64> = sq
        .iter()
        .zip(&mean)
        .map(|(q, m)| (q / n - m * m).max(0.0).sqrt())
        .collect();
    let floor = 1e-3 * std.iter().cloned().fold(0.0, f64::max).max(1e-12);
    let inv: Vec<f32> = std.iter().map(|s| (1.0 / s.max(floor)) as f32).collect();
    let mean: Vec<f32> = mean.iter().map(|m| *m as f32).collect();
    let t = |v: Vec<f32>| Tensor::from_vec(v, &[1, d]).map_err(Error::from);
    Ok((t(mean)?, t(inv)?))
}

impl StudentTask {
    pub fn new(
        config: &ModelConfig,
        teacher: Option<TeacherModel>,
        lambda: f64,
        seed: u64,
    ) -> Result<StudentTask> {
        if lambda < 0.0 || !lambda.is_finite() {
            return Err(Error::invalid(format!(
                "--lambda must be a finite value >= 0, got {lambda}"
            )));
        }
        if lambda > 0.0 && teacher.is_none() {
            return Err(Error::invalid(
                "distillation (lambda > 0) needs a teacher (--teacher FILE)",
            ));
        }
        if let Some(t) = &teacher {
            let tc = &t.teacher.config;
            if tc.teacher.dim != config.teacher.dim
                || tc.t_obs != config.t_obs
                || tc.t_pred != config.t_pred
                || tc.image_size != config.image_size
            {
                return Err(Error::mismatch(format!("the teacher's configuration '{}' does not match the student's '{}' (latent width, frames or image size)", tc.name, config.name)));
            }
        }
        let student = Student::new(config, &mut humain_nn::Init::f32(seed))?;
        Ok(StudentTask {
            student,
            teacher,
            lambda,
            latents: None,
            scratch_dir: std::env::temp_dir(),
            latent_norm: None,
            verbose: true,
            augment: true,
            seed,
        })
    }
}

impl Task for StudentTask {
    fn name(&self) -> String {
        let odometry = if self.student.takes_odometry() {
            "-odometry"
        } else {
            ""
        };
        let distill = if self.lambda == 0.0 { "-nodistill" } else { "" };
        format!("student{odometry}{distill}")
    }
    fn module(&self) -> &dyn Module {
        &self.student
    }
    fn prepare(&mut self, ds: &Dataset, indices: &[usize], batch_size: usize) -> Result<()> {
        check_dataset(ds, &self.student.config)?;
        let Some(t) = &self.teacher else {
            return Ok(());
        };
        if self.lambda == 0.0 {
            return Ok(());
        }
        let start = Instant::now();
        let mut latents: Option<SampleCache> = None;
        for b in ds.batches_in_order(indices.to_vec(), batch_size, 2) {
            let b = self.convert(&b?)?;
            let z = no_grad(|| run_teacher(t, &b))?.latent.value();
            let c = match &mut latents {
                Some(c) => c,
                // Its rows' shape is the first batch's latent's: [B, D] -> [D].
                None => latents.insert(SampleCache::scratch(
                    &self.scratch_dir,
                    &z.shape()[1..],
                    RowDtype::F32,
                    ds.len(),
                )?),
            };
            c.insert_batch(&b, &z)?;
        }
        let latents =
            latents.ok_or_else(|| Error::invalid("no samples to cache teacher latents of"))?;
        self.latent_norm = Some(latent_standardiser(&latents)?);
        let cached = latents.len();
        self.latents = Some(latents);
        if self.verbose {
            eprintln!(
                "student: cached teacher latents of {} samples in {:.1}s",
                cached,
                start.elapsed().as_secs_f64()
            );
        }
        Ok(())
    }
    fn loss(&self, b: &ModelBatch) -> Result<(Var, LossParts)> {
        let out = self.student.forward(
            &Var::constant(b.images.clone()),
            &Var::constant(b.goal.clone()),
            Some(&Var::constant(b.robot.clone())),
        )?;
        let latent = if self.lambda == 0.0 {
            out.projected.value().zeros_like()
        } else if let Some(c) = self.latents.as_ref().filter(|c| c.contains(&b.indices)) {
            c.gather(&b.indices)?
        } else {
            let t = self.teacher.as_ref().expect("checked in new");
            no_grad(|| run_teacher(t, b))?.latent.value()
        };
        let latent = match &self.latent_norm {
            // Set by `prepare` only when distilling (lambda > 0).
            Some((mean, inv_std)) => latent.sub(mean).and_then(|z| z.mul(inv_std))?,
            None => latent,
        };
        let (total, traj, feat) = distillation(
            &out.traj,
            &Var::constant(b.future.clone()),
            &out.projected,
            &latent,
            self.lambda,
        )?;
        let parts = vec![
            ("traj", traj.value().item().unwrap_or(f64::NAN)),
            ("feat", feat.value().item().unwrap_or(f64::NAN)),
        ];
        Ok((total, parts))
    }
    fn metadata(&self) -> BTreeMap<String, String> {
        student_metadata(&self.student.config, self.lambda)
    }
    fn convert(&self, b: &Batch) -> Result<ModelBatch> {
        ModelBatch::from_batch(b, &self.student.config)
    }
    fn augment(&self, mut b: ModelBatch, step: u64) -> Result<ModelBatch> {
        if self.augment {
            let seed = self.seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xA116;
            b.images = camera_jitter(&b.images, seed ^ 0xCA3E)?;
            b.images = photometric_jitter(&b.images, seed)?;
        }
        Ok(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standardised_latents_have_zero_mean_and_unit_std_per_dimension() {
        let dir = std::env::temp_dir();
        let mut c = SampleCache::scratch(&dir, &[2], RowDtype::F32, 5).unwrap();
        assert!(latent_standardiser(&c).is_err());
        // Dimension 0 around 10 with spread 2, dimension 1 constant (floored, not NaN).
        for (i, v) in [8.0f32, 12.0, 10.0, 10.0].iter().enumerate() {
            c.insert(i, &Tensor::from_vec(vec![*v, 3.0], &[2]).unwrap())
                .unwrap();
        }
        let (mean, inv) = latent_standardiser(&c).unwrap();
        assert_eq!(mean.to_vec_f32(), vec![10.0, 3.0]);
        let inv = inv.to_vec_f32();
        // Population std of (8, 12, 10, 10) is sqrt(2).
        assert!((inv[0] - 1.0 / 2f32.sqrt()).abs() < 1e-6, "{inv:?}");
        assert!(inv[1].is_finite() && inv[1] > 0.0);
    }
}
