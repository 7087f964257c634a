//! Distilling the teacher into the student: L = MSE(plan, truth) + lambda MSE(phi(z_s),
//! Z_teacher). The frozen teacher's latents are computed once per sample and cached.
//! lambda = 0 trains the same student without distillation (the teacher is not needed).

use super::augment::{camera_jitter, photometric_jitter};
use super::batch::{check_dataset, ModelBatch};
use super::cache::SampleCache;
use super::fit::Task;
use super::teacher::run_teacher;
use crate::data::loader::Batch;
use crate::data::Dataset;
use crate::model::bundle::{student_metadata, TeacherModel};
use crate::model::loss::distillation;
use crate::model::{ModelConfig, Student};
use humain_autograd::{no_grad, Var};
use humain_nn::Module;
use std::collections::BTreeMap;
use std::time::Instant;

pub struct StudentTask {
    pub student: Student,
    pub teacher: Option<TeacherModel>,
    pub lambda: f64,
    pub latents: SampleCache,
    pub verbose: bool,
    /// Augmentation of the training images: `camera_jitter` then `photometric_jitter`.
    pub augment: bool,
    pub seed: u64,
}

impl StudentTask {
    pub fn new(
        config: &ModelConfig,
        teacher: Option<TeacherModel>,
        lambda: f64,
        seed: u64,
    ) -> Result<StudentTask, String> {
        if lambda < 0.0 || !lambda.is_finite() {
            return Err(format!(
                "--lambda must be a finite value >= 0, got {lambda}"
            ));
        }
        if lambda > 0.0 && teacher.is_none() {
            return Err("distillation (lambda > 0) needs a teacher (--teacher FILE)".into());
        }
        if let Some(t) = &teacher {
            let tc = &t.teacher.config;
            if tc.teacher.dim != config.teacher.dim
                || tc.t_obs != config.t_obs
                || tc.t_pred != config.t_pred
                || tc.image_size != config.image_size
            {
                return Err(format!("the teacher's configuration '{}' does not match the student's '{}' (latent width, frames or image size)", tc.name, config.name));
            }
        }
        let student =
            Student::new(config, &mut humain_nn::Init::f32(seed)).map_err(|e| e.to_string())?;
        Ok(StudentTask {
            student,
            teacher,
            lambda,
            latents: SampleCache::default(),
            verbose: true,
            augment: true,
            seed,
        })
    }
}

impl Task for StudentTask {
    fn name(&self) -> String {
        if self.lambda == 0.0 {
            "student-nodistill".into()
        } else {
            "student".into()
        }
    }
    fn module(&self) -> &dyn Module {
        &self.student
    }
    fn prepare(
        &mut self,
        ds: &Dataset,
        indices: &[usize],
        batch_size: usize,
    ) -> Result<(), String> {
        check_dataset(ds, &self.student.config)?;
        let Some(t) = &self.teacher else {
            return Ok(());
        };
        if self.lambda == 0.0 {
            return Ok(());
        }
        let start = Instant::now();
        for b in ds.batches_in_order(indices.to_vec(), batch_size, 2) {
            let b = self.convert(&b.map_err(|e| e.to_string())?)?;
            let out = no_grad(|| run_teacher(t, &b))?;
            self.latents
                .insert_batch(&b, &out.latent.value())
                .map_err(|e| e.to_string())?;
        }
        if self.verbose {
            eprintln!(
                "student: cached teacher latents of {} samples in {:.1}s",
                self.latents.len(),
                start.elapsed().as_secs_f64()
            );
        }
        Ok(())
    }
    fn loss(&self, b: &ModelBatch) -> Result<(Var, Vec<(&'static str, f64)>), String> {
        let out = self
            .student
            .forward(
                &Var::constant(b.images.clone()),
                &Var::constant(b.goal.clone()),
            )
            .map_err(|e| e.to_string())?;
        let latent = if self.lambda == 0.0 {
            out.projected.value().zeros_like()
        } else if self.latents.contains(b) {
            self.latents.gather(b).map_err(|e| e.to_string())?
        } else {
            let t = self.teacher.as_ref().expect("checked in new");
            no_grad(|| run_teacher(t, b))?.latent.value()
        };
        let (total, traj, feat) = distillation(
            &out.traj,
            &Var::constant(b.future.clone()),
            &out.projected,
            &latent,
            self.lambda,
        )
        .map_err(|e| e.to_string())?;
        let parts = vec![
            ("traj", traj.value().item().unwrap_or(f64::NAN)),
            ("feat", feat.value().item().unwrap_or(f64::NAN)),
        ];
        Ok((total, parts))
    }
    fn metadata(&self) -> BTreeMap<String, String> {
        student_metadata(&self.student.config, self.lambda)
    }
    fn convert(&self, b: &Batch) -> Result<ModelBatch, String> {
        ModelBatch::from_batch(b, &self.student.config)
    }
    fn augment(&self, mut b: ModelBatch, step: u64) -> Result<ModelBatch, String> {
        if self.augment {
            let seed = self.seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xA116;
            b.images = camera_jitter(&b.images, seed ^ 0xCA3E)?;
            b.images = photometric_jitter(&b.images, seed)?;
        }
        Ok(b)
    }
}
