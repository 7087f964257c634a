//! The teacher's frozen visual backbone: a DINOv2-layout ViT. It never trains, so it runs
//! under `no_grad`, once per frame, and its tokens can be cached.
//!
//! Weights: from a safetensors file with Hugging Face `Dinov2Model` names when given; the
//! documented default otherwise is a randomly initialised, frozen ViT from a fixed seed
//! (random features are a known, reproducible baseline; see docs/models.md).

use super::config::ModelConfig;
use humain_autograd::{no_grad, Var};
use humain_nn::{Init, LoadOptions, Module, ModuleExt, StateDict, Visitor, Vit, VitConfig};
use humain_tensor::{DType, Error, Result, Tensor};
use std::path::Path;

/// The FNV-1a 64-bit offset basis: the start of a hash.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// Continues a 64-bit FNV-1a hash over `bytes` (stable across platforms and Rust versions,
/// unlike `std`'s hasher).
pub fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Name prefixes stripped from a weights file: a teacher checkpoint's `backbone.`, and
/// `dinov2.` of Hugging Face task models that wrap a `Dinov2Model`.
pub const WEIGHT_PREFIXES: [&str; 2] = ["backbone.", "dinov2."];

/// Hugging Face `Dinov2Model` tensors this backbone has no use for: the masked-image
/// token of self-supervised training and a pooler if any.
fn unused(name: &str) -> bool {
    name == "embeddings.mask_token" || name.starts_with("pooler.")
}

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

    /// The backbone with weights from a safetensors file in the Hugging Face `Dinov2Model`
    /// layout (`embeddings.cls_token`, `embeddings.register_tokens`,
    /// `embeddings.position_embeddings`, `embeddings.patch_embeddings.projection.weight`,
    /// `encoder.layer.{i}.norm1.weight`, `encoder.layer.{i}.attention.attention.query.weight`,
    /// ..., `layernorm.weight`), with or without a `backbone.` or `dinov2.` prefix.
    /// `embeddings.mask_token` and `pooler.*` are ignored; every other tensor of the model
    /// must be present with the configuration's shape (so the position embeddings must be
    /// for this image size: they are not interpolated), else the error names them.
    pub fn from_safetensors(c: &ModelConfig, path: &Path, dtype: DType) -> Result<Backbone> {
        let (sd, _) = StateDict::load(path).map_err(|e| {
            Error::other(
                "backbone",
                format!("cannot read backbone weights {}: {e}", path.display()),
            )
        })?;
        let mut entries = Vec::new();
        for (name, t) in sd.iter() {
            let mut n = name.as_str();
            for p in WEIGHT_PREFIXES {
                if let Some(rest) = n.strip_prefix(p) {
                    n = rest;
                }
            }
            if !unused(n) {
                entries.push((n.to_string(), t.clone()));
            }
        }
        let sd = StateDict::from_entries(entries);
        let mut init = Init::new(DEFAULT_BACKBONE_SEED, dtype);
        let vit = Vit::new(&Self::vit_config(c), &mut init)?;
        vit.load_state_dict(&sd, LoadOptions::default()).map_err(|e| {
            Error::other(
                "backbone",
                format!(
                    "{} does not fit the '{}' configuration's backbone (Hugging Face Dinov2Model names, width {}, depth {}, patch {}, {} registers, {}x{} images): {e}",
                    path.display(), c.name, c.backbone.width, c.backbone.depth, c.backbone.patch,
                    c.backbone.registers, c.image_size, c.image_size
                ),
            )
        })?;
        let b = Backbone { vit };
        b.freeze()?;
        Ok(b)
    }

    /// A 64-bit FNV-1a hash of every weight (names, shapes and f32 values) and of the
    /// configuration: what keys the on-disk token cache, so other weights miss it.
    pub fn weights_hash(&self) -> u64 {
        let mut h: u64 = FNV_OFFSET;
        let mut eat = |bytes: &[u8]| h = fnv1a(h, bytes);
        eat(format!("{:?}", self.vit.config).as_bytes());
        for (name, t) in self.vit.state_dict().iter() {
            eat(name.as_bytes());
            for d in t.shape() {
                eat(&(*d as u64).to_le_bytes());
            }
            for v in t.to_vec_f32() {
                eat(&v.to_le_bytes());
            }
        }
        h
    }

    fn freeze(&self) -> Result<()> {
        for p in self.vit.parameters() {
            p.set_requires_grad(false)?;
        }
        // Frozen: its weights do not change while the teacher trains, so it keeps their
        // packings (`ModuleExt::prepare`).
        self.vit.prepare();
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
