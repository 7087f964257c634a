//! Pre-LayerNorm transformer block, self- or cross-attention:
//!   x = x + drop(attn(norm1(x), norm_ctx(ctx)))
//!   x = x + drop(mlp(norm2(x)))
//! Shapes: x [B, T, D], ctx [B, Tk, Dkv], key-padding mask [B, T or Tk].

use crate::activation::Activation;
use crate::attention::MultiHeadAttention;
use crate::dropout::Dropout;
use crate::layer_norm::LayerNorm;
use crate::mlp::Mlp;
use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Error, Result, Tensor};

#[derive(Clone, Debug)]
pub struct BlockConfig {
    pub dim: usize,
    pub heads: usize,
    /// FFN width = mlp_ratio * dim.
    pub mlp_ratio: usize,
    pub dropout: f64,
    pub act: Activation,
    pub eps: f64,
    /// Some(width of the context) for a cross-attention block.
    pub cross_dim: Option<usize>,
}

impl BlockConfig {
    pub fn new(dim: usize, heads: usize) -> Self {
        BlockConfig {
            dim,
            heads,
            mlp_ratio: 4,
            dropout: 0.0,
            act: Activation::Gelu,
            eps: 1e-5,
            cross_dim: None,
        }
    }
    pub fn cross(mut self, ctx_dim: usize) -> Self {
        self.cross_dim = Some(ctx_dim);
        self
    }
    pub fn dropout(mut self, p: f64) -> Self {
        self.dropout = p;
        self
    }
}

pub struct TransformerBlock {
    pub norm1: LayerNorm,
    /// Normalises the context of a cross-attention block.
    pub norm_ctx: Option<LayerNorm>,
    pub attn: MultiHeadAttention,
    pub norm2: LayerNorm,
    pub mlp: Mlp,
    pub drop1: Dropout,
    pub drop2: Dropout,
}

impl TransformerBlock {
    pub fn new(cfg: &BlockConfig, init: &mut Init) -> Result<Self> {
        let d = cfg.dim;
        let kv = cfg.cross_dim.unwrap_or(d);
        let seed = init.rng.next_u64();
        Ok(TransformerBlock {
            norm1: LayerNorm::new(d, cfg.eps, init),
            norm_ctx: cfg.cross_dim.map(|c| LayerNorm::new(c, cfg.eps, init)),
            attn: MultiHeadAttention::new(d, kv, cfg.heads, init)?,
            norm2: LayerNorm::new(d, cfg.eps, init),
            mlp: Mlp::new(&[d, cfg.mlp_ratio * d, d], cfg.act, init),
            drop1: Dropout::new(cfg.dropout, seed),
            drop2: Dropout::new(cfg.dropout, seed ^ 0x9e37_79b9),
        })
    }
    /// Self-attention block: x [B, T, D], mask [B, T].
    pub fn forward(&self, x: &Var, mask: Option<&Tensor>) -> Result<Var> {
        if self.norm_ctx.is_some() {
            return Err(Error::other(
                "transformer_block",
                "a cross-attention block needs a context: call forward_cross",
            ));
        }
        let h = self.norm1.forward(x)?;
        let x = x.add(&self.drop1.forward(&self.attn.forward(&h, None, mask)?)?)?;
        self.ffn(&x)
    }
    /// Cross-attention block: x [B, T, D] queries, ctx [B, Tk, Dkv], mask [B, Tk].
    pub fn forward_cross(&self, x: &Var, ctx: &Var, mask: Option<&Tensor>) -> Result<Var> {
        let Some(nc) = &self.norm_ctx else {
            return Err(Error::other(
                "transformer_block",
                "a self-attention block takes no context: call forward",
            ));
        };
        let h = self.norm1.forward(x)?;
        let c = nc.forward(ctx)?;
        let x = x.add(
            &self
                .drop1
                .forward(&self.attn.forward(&h, Some(&c), mask)?)?,
        )?;
        self.ffn(&x)
    }
    fn ffn(&self, x: &Var) -> Result<Var> {
        let h = self.mlp.forward(&self.norm2.forward(x)?)?;
        x.add(&self.drop2.forward(&h)?)
    }
}

impl Module for TransformerBlock {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("norm1", &self.norm1);
        if let Some(n) = &self.norm_ctx {
            v.child("norm_ctx", n);
        }
        v.child("attn", &self.attn);
        v.child("norm2", &self.norm2);
        v.child("mlp", &self.mlp);
        v.child("drop1", &self.drop1);
        v.child("drop2", &self.drop2);
    }
}
