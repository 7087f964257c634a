//! Training the HST forecaster: the mixture NLL (or MultiPath's closest-mode loss) of
//! every tracked person's true future (`model::hst::mixture`), in
//! the shared loop (AdamW, warm-up and cosine decay, validation, resume, the NaN guard and
//! the loss log). It reads labels only, so no image is decoded. No augmentation: the
//! inputs are already in the robot's t0 frame, which fixes their orientation.

use super::fit::Task;
use crate::model::batch::{check_dataset_shapes, ModelBatch};
use crate::model::bundle::hst_metadata;
use crate::model::hst::mixture::{closest_mode_loss, mixture_nll};
use crate::model::hst::{Hst, HstConfig, HstInput, HstLoss};
use crate::model::loss::LossParts;
use crate::Result;
use humain_autograd::Var;
use humain_data::loader::Batch;
use humain_data::Dataset;
use humain_nn::Module;
use std::collections::BTreeMap;

pub struct HstTask {
    pub model: Hst,
}

impl HstTask {
    pub fn new(config: &HstConfig, seed: u64) -> Result<HstTask> {
        Ok(HstTask {
            model: Hst::new(config, &mut humain_nn::Init::f32(seed))?,
        })
    }
}

/// HST's loss on a batch, the forecast of every tracked human against its known future:
/// (the loss it trains on, `HstConfig::loss`; the mixture NLL it is also scored by).
pub fn hst_loss(model: &Hst, b: &ModelBatch) -> Result<(Var, Var)> {
    let c = &model.config;
    let x = HstInput::from_batch(b, c.position_unit_m)?;
    let f = model.forward(&x)?;
    let tracked = x.tracked.narrow(1, 1, c.shapes.max_humans)?.contiguous();
    let (y, mask) = (&b.human_future, &b.human_future_mask);
    let nll = mixture_nll(&f, y, mask, &tracked)?;
    let loss = match c.loss {
        HstLoss::MixtureNll => nll.clone(),
        HstLoss::ClosestMode => closest_mode_loss(&f, y, mask, &tracked)?,
    };
    Ok((loss, nll))
}

impl Task for HstTask {
    fn name(&self) -> String {
        "hst".into()
    }
    fn module(&self) -> &dyn Module {
        &self.model
    }
    fn prepare(&mut self, ds: &Dataset, _indices: &[usize], _batch_size: usize) -> Result<()> {
        check_dataset_shapes(ds, &self.model.config.shapes, false)
    }
    fn loss(&self, b: &ModelBatch) -> Result<(Var, LossParts)> {
        let (l, nll) = hst_loss(&self.model, b)?;
        let v = nll.value().item().unwrap_or(f64::NAN);
        Ok((l, vec![("mixture_nll", v)]))
    }
    fn metadata(&self) -> BTreeMap<String, String> {
        hst_metadata(&self.model.config)
    }
    fn convert(&self, b: &Batch) -> Result<ModelBatch> {
        ModelBatch::from_batch(b, &self.model.config.shapes)
    }
    fn reads_images(&self) -> bool {
        false
    }
}
