//! Vision transformer in the DINOv2 layout, with the Hugging Face `Dinov2Model` names
//! (`embeddings.cls_token`, `embeddings.register_tokens`, `embeddings.position_embeddings`,
//! `embeddings.patch_embeddings.projection`, `encoder.layer.{i}.{norm1, attention.attention.
//! {query,key,value}, attention.output.dense, layer_scale1.lambda1, norm2, mlp.{fc1,fc2},
//! layer_scale2.lambda1}`, `layernorm`).
//!
//! Shapes: image [B, C, H, W]; patch p; N = (H / p) (W / p) patch tokens; R registers;
//! D width. Tokens: [cls, registers, patches] = 1 + R + N; the learned position embedding
//! covers [cls, patches] only (registers get none), as DINOv2.
//!
//! Differences from Hugging Face: no `mask_token` (it is unused at inference; a Hugging
//! Face checkpoint loads non-strictly with it reported as unexpected) and no interpolation
//! of position embeddings: the image size must be the configured one.

use crate::activation::Activation;
use crate::attention::{AttentionNames, MultiHeadAttention};
use crate::conv::Conv2d;
use crate::layer_norm::LayerNorm;
use crate::mlp::Mlp;
use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Conv2dParams, Error, Result};

#[derive(Clone, Debug, PartialEq)]
pub struct VitConfig {
    pub image_size: usize,
    pub patch_size: usize,
    pub in_channels: usize,
    pub dim: usize,
    pub depth: usize,
    pub heads: usize,
    pub mlp_ratio: usize,
    pub num_register_tokens: usize,
    /// Initial LayerScale value (Hugging Face's `layerscale_value`, default 1.0).
    pub layerscale_init: f64,
    pub eps: f64,
}

impl VitConfig {
    pub fn num_patches(&self) -> usize {
        let g = self.image_size / self.patch_size.max(1);
        g * g
    }
    /// 1 + R + N.
    pub fn num_tokens(&self) -> usize {
        1 + self.num_register_tokens + self.num_patches()
    }
}

/// Per-channel scale of a residual branch: x * lambda1.
pub struct LayerScale {
    pub lambda1: Var,
}

impl LayerScale {
    pub fn new(dim: usize, value: f64, init: &Init) -> Self {
        LayerScale {
            lambda1: Var::parameter(init.ones(&[dim]).mul_scalar(value).expect("f32/f64")),
        }
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        x.mul(&self.lambda1)
    }
}

impl Module for LayerScale {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("lambda1", &self.lambda1);
    }
}

pub struct VitEmbeddings {
    pub cls_token: Var,
    pub register_tokens: Option<Var>,
    pub position_embeddings: Var,
    pub projection: Conv2d,
    image_size: usize,
}

impl VitEmbeddings {
    /// [B, C, H, W] -> [B, 1 + R + N, D].
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let s = x.shape();
        if s.len() != 4 || s[2] != self.image_size || s[3] != self.image_size {
            return Err(Error::shape(
                "vit_embeddings",
                &[s],
                format!("expects [B, C, {0}, {0}] images", self.image_size),
            ));
        }
        let b = s[0];
        let d = self.cls_token.shape()[2];
        let p = self.projection.forward(x)?; // [B, D, h, w]
        let p = p.flatten(2, 3)?.transpose(1, 2)?; // [B, N, D]
        let cls = self.cls_token.expand(&[b, 1, d])?;
        let t = Var::concat(&[&cls, &p], 1)?.add(&self.position_embeddings)?;
        match &self.register_tokens {
            None => Ok(t),
            Some(r) => {
                let n = t.shape()[1];
                let regs = r.expand(&[b, r.shape()[1], d])?;
                Var::concat(&[&t.narrow(1, 0, 1)?, &regs, &t.narrow(1, 1, n - 1)?], 1)
            }
        }
    }
}

impl Module for VitEmbeddings {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("cls_token", &self.cls_token);
        if let Some(r) = &self.register_tokens {
            v.param("register_tokens", r);
        }
        v.param("position_embeddings", &self.position_embeddings);
        v.child("patch_embeddings.projection", &self.projection);
    }
}

/// One pre-LN block with LayerScale: x += ls1(attn(norm1 x)); x += ls2(mlp(norm2 x)).
pub struct VitLayer {
    pub norm1: LayerNorm,
    pub attention: MultiHeadAttention,
    pub layer_scale1: LayerScale,
    pub norm2: LayerNorm,
    pub mlp: Mlp,
    pub layer_scale2: LayerScale,
}

impl VitLayer {
    pub fn new(cfg: &VitConfig, init: &mut Init) -> Result<Self> {
        let d = cfg.dim;
        let mut attention = MultiHeadAttention::new(d, d, cfg.heads, init)?;
        attention.names = AttentionNames {
            q: "attention.query",
            k: "attention.key",
            v: "attention.value",
            o: "output.dense",
        };
        Ok(VitLayer {
            norm1: LayerNorm::new(d, cfg.eps, init),
            attention,
            layer_scale1: LayerScale::new(d, cfg.layerscale_init, init),
            norm2: LayerNorm::new(d, cfg.eps, init),
            mlp: Mlp::new(&[d, cfg.mlp_ratio * d, d], Activation::Gelu, init),
            layer_scale2: LayerScale::new(d, cfg.layerscale_init, init),
        })
    }
    /// [B, T, D] -> [B, T, D].
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let a = self
            .attention
            .forward(&self.norm1.forward(x)?, None, None)?;
        let x = x.add(&self.layer_scale1.forward(&a)?)?;
        let m = self.mlp.forward(&self.norm2.forward(&x)?)?;
        x.add(&self.layer_scale2.forward(&m)?)
    }
}

impl Module for VitLayer {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("norm1", &self.norm1);
        v.child("attention", &self.attention);
        v.child("layer_scale1", &self.layer_scale1);
        v.child("norm2", &self.norm2);
        v.child("mlp", &self.mlp);
        v.child("layer_scale2", &self.layer_scale2);
    }
}

pub struct Vit {
    pub config: VitConfig,
    pub embeddings: VitEmbeddings,
    pub layers: Vec<VitLayer>,
    pub layernorm: LayerNorm,
}

impl Vit {
    /// Tokens trunc-normal(0.02), patch projection PyTorch's conv default, norms ones/zeros.
    pub fn new(cfg: &VitConfig, init: &mut Init) -> Result<Vit> {
        if cfg.patch_size == 0 || !cfg.image_size.is_multiple_of(cfg.patch_size) {
            return Err(Error::other(
                "vit",
                format!(
                    "image size {} is not a multiple of patch {}",
                    cfg.image_size, cfg.patch_size
                ),
            ));
        }
        let d = cfg.dim;
        let p = cfg.patch_size;
        let projection = Conv2d::new(cfg.in_channels, d, p, Conv2dParams::stride(p), true, init);
        let tn = |shape: &[usize], init: &mut Init| {
            Var::parameter(init.trunc_normal(shape, 0.0, 0.02, -2.0, 2.0))
        };
        let cls_token = tn(&[1, 1, d], init);
        let register_tokens =
            (cfg.num_register_tokens > 0).then(|| tn(&[1, cfg.num_register_tokens, d], init));
        let position_embeddings = tn(&[1, 1 + cfg.num_patches(), d], init);
        let embeddings = VitEmbeddings {
            cls_token,
            register_tokens,
            position_embeddings,
            projection,
            image_size: cfg.image_size,
        };
        let layers = (0..cfg.depth)
            .map(|_| VitLayer::new(cfg, init))
            .collect::<Result<_>>()?;
        Ok(Vit {
            config: cfg.clone(),
            embeddings,
            layers,
            layernorm: LayerNorm::new(d, cfg.eps, init),
        })
    }
    /// [B, C, H, W] -> the final normalised tokens [B, 1 + R + N, D]
    /// (Hugging Face's `last_hidden_state`).
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let mut h = self.embeddings.forward(x)?;
        for l in &self.layers {
            h = l.forward(&h)?;
        }
        self.layernorm.forward(&h)
    }
}

impl Module for Vit {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("embeddings", &self.embeddings);
        v.children("encoder.layer", &self.layers);
        v.child("layernorm", &self.layernorm);
    }
}
