//! Training GNM, ViNT and NoMaD on our data, in the loop our models use (`fit`): AdamW with
//! warm-up and cosine decay, the validation split and best checkpoint, resume, the NaN
//! guard and the loss log. The student's augmentation (a random camera and colour response
//! per sample) is applied to the goal image with the sample's frames alike: the goal image
//! is a frame of the same camera.

use super::augment::{camera_jitter, photometric_jitter};
use super::fit::Task;
use crate::model::baselines::{Baseline, BaselineConfig, BaselineTargets};
use crate::model::batch::{check_dataset, ModelBatch};
use crate::model::bundle::baseline_metadata;
use crate::model::loss::LossParts;
use crate::{Error, Result};
use humain_autograd::Var;
use humain_data::loader::Batch;
use humain_data::Dataset;
use humain_nn::Module;
use humain_tensor::{Rng, Tensor};
use std::cell::Cell;
use std::collections::BTreeMap;

pub struct BaselineTask {
    pub model: Baseline,
    pub augment: bool,
    pub seed: u64,
    /// The optimiser step of the batch `augment` last prepared: NoMaD's draws (goal masks,
    /// denoising steps, noise) for a training batch come from it, and a batch that was not
    /// augmented (validation) draws from its sample indices alone, the same every epoch.
    step: Cell<Option<u64>>,
}

impl BaselineTask {
    pub fn new(config: &BaselineConfig, seed: u64) -> Result<BaselineTask> {
        Ok(BaselineTask {
            model: Baseline::new(config, &mut humain_nn::Init::f32(seed))?,
            augment: true,
            seed,
            step: Cell::new(None),
        })
    }

    fn draws(&self, b: &ModelBatch) -> Rng {
        let mut h = self.seed ^ 0xBA5E_11AE;
        for &i in &b.indices {
            h = (h ^ i as u64).wrapping_mul(0x0100_0000_01b3);
        }
        match self.step.take() {
            Some(step) => Rng::new(h ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
            None => Rng::new(h),
        }
    }
}

impl Task for BaselineTask {
    fn name(&self) -> String {
        self.model.config().kind.name().to_string()
    }
    fn module(&self) -> &dyn Module {
        &self.model
    }
    fn prepare(&mut self, ds: &Dataset, _indices: &[usize], _batch_size: usize) -> Result<()> {
        check_dataset(ds, &self.model.config().shapes)
    }
    fn loss(&self, b: &ModelBatch) -> Result<(Var, LossParts)> {
        let y = BaselineTargets {
            future: &b.future,
            heading: &b.future_heading,
            goal_steps: &b.goal_steps,
        };
        self.model
            .loss(
                &Var::constant(b.images.clone()),
                &Var::constant(b.goal_image.clone()),
                &y,
                &mut self.draws(b),
            )
            .map_err(Error::from)
    }
    fn metadata(&self) -> BTreeMap<String, String> {
        baseline_metadata(self.model.config())
    }
    fn convert(&self, b: &Batch) -> Result<ModelBatch> {
        ModelBatch::from_batch(b, &self.model.config().shapes)
    }
    fn augment(&self, mut b: ModelBatch, step: u64) -> Result<ModelBatch> {
        self.step.set(Some(step));
        if self.augment {
            // The goal image as frame T + 1 of its sample, so both get the same camera and
            // colours, then split again.
            let s = b.images.shape().to_vec();
            let goal = b.goal_image.unsqueeze(1)?;
            let all = Tensor::concat(&[&b.images, &goal], 1)?;
            let seed = self.seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xA116;
            let all = photometric_jitter(&camera_jitter(&all, seed ^ 0xCA3E)?, seed)?;
            b.images = all.narrow(1, 0, s[1])?.contiguous();
            b.goal_image = all
                .narrow(1, s[1], 1)?
                .contiguous()
                .reshape(&[s[0], 3, s[3], s[4]])?;
        }
        Ok(b)
    }
}
