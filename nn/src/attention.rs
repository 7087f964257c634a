//! Multi-head attention, self or cross, with key-padding masks.
//!
//! Shape letters: B batch, Tq query tokens, Tk key tokens, D width, h heads, dh = D / h.
//!
//! q = x Wq^T [B, Tq, D] -> [B, h, Tq, dh]; k, v from the context likewise [B, h, Tk, dh];
//! scores = q k^T [B, h, Tq, Tk]; p = masked_softmax(scores / sqrt(dh)); out = p v, heads
//! merged back to [B, Tq, D], then the output projection.
//!
//! A key-padding mask is [B, Tk], nonzero where a key is padding (PyTorch's convention:
//! true = ignore). A query row whose keys are all masked gets p = 0 (an all-zero row, not
//! NaN) and so the output projection's bias; its gradient is zero.

use crate::linear::Linear;
use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::ops::rowwise::backward as rowwise_bw;
use humain_tensor::{Error, Result, Tensor};

/// softmax(scale * x + mask) along the last axis, as one op: masked entries are -inf before
/// the softmax (so exactly 0 after), a row with every entry masked is all zeros. Backward:
/// dx = scale * y * (dy - sum(dy * y)), which is 0 on masked entries since y is.
/// `mask` broadcasts to x (nonzero = masked). Tested against the composed ops.
pub fn masked_softmax(x: &Var, scale: f64, mask: Option<&Tensor>) -> Result<Var> {
    let mut s = x.value().mul_scalar(scale)?;
    if let Some(m) = mask {
        s = s.masked_fill(m, f64::NEG_INFINITY)?;
    }
    let y = s.softmax(-1)?;
    let y_saved = y.clone();
    Ok(Var::from_op("masked_softmax", y, &[x], move |g, _| {
        Ok(vec![Some(
            rowwise_bw::softmax_last(&y_saved, g)?.mul_scalar(scale)?,
        )])
    }))
}

/// The PyTorch-named sublayers; the ViT uses Hugging Face's names instead.
#[derive(Clone, Copy, Debug)]
pub struct AttentionNames {
    pub q: &'static str,
    pub k: &'static str,
    pub v: &'static str,
    pub o: &'static str,
}

impl Default for AttentionNames {
    fn default() -> Self {
        AttentionNames {
            q: "q",
            k: "k",
            v: "v",
            o: "o",
        }
    }
}

pub struct MultiHeadAttention {
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    pub o: Linear,
    pub heads: usize,
    pub names: AttentionNames,
}

impl MultiHeadAttention {
    /// Self-attention of width `dim` (or cross-attention from a context of width `kv_dim`).
    pub fn new(dim: usize, kv_dim: usize, heads: usize, init: &mut Init) -> Result<Self> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            return Err(Error::other(
                "attention",
                format!("width {dim} is not divisible into {heads} heads"),
            ));
        }
        Ok(MultiHeadAttention {
            q: Linear::new(dim, dim, true, init),
            k: Linear::new(kv_dim, dim, true, init),
            v: Linear::new(kv_dim, dim, true, init),
            o: Linear::new(dim, dim, true, init),
            heads,
            names: AttentionNames::default(),
        })
    }
    pub fn dim(&self) -> usize {
        self.q.out_features()
    }

    /// [B, T, D] -> [B, h, T, dh] (a view; the permute is a stride change).
    fn split_heads(&self, x: &Var) -> Result<Var> {
        let (b, t) = (x.shape()[0], x.shape()[1]);
        let dh = self.dim() / self.heads;
        x.reshape(&[b, t, self.heads, dh])?.permute(&[0, 2, 1, 3])
    }

    /// x: [B, Tq, D] queries; `ctx`: [B, Tk, kv_dim] keys and values (None: x itself);
    /// `key_padding_mask`: [B, Tk], nonzero = ignore that key.
    pub fn forward(
        &self,
        x: &Var,
        ctx: Option<&Var>,
        key_padding_mask: Option<&Tensor>,
    ) -> Result<Var> {
        let c = ctx.unwrap_or(x);
        if x.rank() != 3 || c.rank() != 3 || x.shape()[0] != c.shape()[0] {
            return Err(Error::shape(
                "attention",
                &[x.shape(), c.shape()],
                "queries [B, Tq, D] and context [B, Tk, Dkv] with the same B",
            ));
        }
        let (b, tq, tk) = (x.shape()[0], x.shape()[1], c.shape()[1]);
        let mask = match key_padding_mask {
            Some(m) if m.shape() != [b, tk] => {
                return Err(Error::shape(
                    "attention",
                    &[m.shape(), c.shape()],
                    "the key-padding mask must be [B, Tk]",
                ))
            }
            Some(m) => Some(m.reshape(&[b, 1, 1, tk])?),
            None => None,
        };
        let dh = self.dim() / self.heads;
        let q = self.split_heads(&self.q.forward(x)?)?; // [B, h, Tq, dh]
        let k = self.split_heads(&self.k.forward(c)?)?; // [B, h, Tk, dh]
        let v = self.split_heads(&self.v.forward(c)?)?;
        let scores = q.matmul(&k.transpose(-1, -2)?)?; // [B, h, Tq, Tk]
        let p = masked_softmax(&scores, 1.0 / (dh as f64).sqrt(), mask.as_ref())?;
        let out = p.matmul(&v)?; // [B, h, Tq, dh]
        let merged = out.permute(&[0, 2, 1, 3])?.reshape(&[b, tq, self.dim()])?;
        self.o.forward(&merged)
    }
}

impl Module for MultiHeadAttention {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child(self.names.q, &self.q);
        v.child(self.names.k, &self.k);
        v.child(self.names.v, &self.v);
        v.child(self.names.o, &self.o);
    }
}
