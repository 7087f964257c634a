//! The teacher's frozen visual backbone: a DINOv2-layout ViT. It never trains, so it runs
//! under `no_grad`, once per frame, and its tokens can be cached.
//!
//! Weights: from a safetensors file with Hugging Face `Dinov2Model` names when given; the
//! documented default otherwise is a randomly initialised, frozen ViT from a fixed seed
//! (random features are a known, reproducible baseline; see docs/models.md).

use super::config::ModelConfig;
use humain_autograd::{no_grad, Var};
use humain_nn::{Init, Module, ModuleExt, Visitor, Vit, VitConfig};
use humain_tensor::{DType, Result, Tensor};

/// The seed of the default backbone's initialisation.
pub const DEFAULT_BACKBONE_SEED: u64 = 0xD1_0002;

pub struct Backbone {
    pub vit: Vit,
}

impl Backbone {
    pub fn vit_config(c: &ModelConfig) -> VitConfig {
        let b = &c.backbone;
        VitConfig {
            image_size: c.image_size,
            patch_size: b.patch,
            in_channels: 3,
            dim: b.width,
            depth: b.depth,
            heads: b.heads,
            mlp_ratio: 4,
            num_register_tokens: b.registers,
            layerscale_init: 1.0,
            eps: 1e-6,
        }
    }

    /// The default frozen backbone for a configuration.
    pub fn new_default(c: &ModelConfig, dtype: DType) -> Result<Backbone> {
        let mut init = Init::new(DEFAULT_BACKBONE_SEED, dtype);
        let vit = Vit::new(&Self::vit_config(c), &mut init)?;
        let b = Backbone { vit };
        b.freeze()?;
        Ok(b)
    }

    fn freeze(&self) -> Result<()> {
        for p in self.vit.parameters() {
            p.set_requires_grad(false)?;
        }
        self.vit.eval();
        Ok(())
    }

    /// frames [F, 3, H, W] -> tokens [F, N, Dv], with no graph.
    pub fn tokens(&self, frames: &Tensor) -> Result<Tensor> {
        no_grad(|| Ok(self.vit.forward(&Var::constant(frames.clone()))?.value()))
    }
}

impl Module for Backbone {
    fn visit(&self, v: &mut Visitor<'_>) {
        self.vit.visit(v)
    }
}
