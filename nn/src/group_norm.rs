//! GroupNorm (Wu & He 2018): x [B, C, ...] normalised over each group of C/G channels and
//! all positions, then scaled and shifted per channel. NoMaD's 1-D U-Net uses it, where
//! BatchNorm's batch statistics would mix the noise levels of a diffusion batch.
//!
//! Computed as a layer norm over the rows of [B G, C/G * positions] (the fused rowwise
//! kernel, forward and backward), then the per-channel affine.

use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Error, Result};

pub struct GroupNorm {
    pub groups: usize,
    /// [C], ones at first.
    pub weight: Var,
    /// [C], zeros at first.
    pub bias: Var,
    pub eps: f64,
}

impl GroupNorm {
    /// PyTorch's `nn.GroupNorm(groups, channels)`: eps 1e-5, affine.
    pub fn new(groups: usize, channels: usize, init: &Init) -> Result<GroupNorm> {
        if groups == 0 || !channels.is_multiple_of(groups) {
            return Err(Error::other(
                "group_norm",
                format!("{channels} channels do not split into {groups} groups"),
            ));
        }
        Ok(GroupNorm {
            groups,
            weight: Var::parameter(init.ones(&[channels])),
            bias: Var::parameter(init.zeros(&[channels])),
            eps: 1e-5,
        })
    }
    /// x [B, C, ...] -> the same shape.
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let s = x.shape().to_vec();
        let c = self.weight.shape()[0];
        if s.len() < 2 || s[1] != c {
            return Err(Error::shape(
                "group_norm",
                &[&s],
                format!("wants [B, {c}, ...]"),
            ));
        }
        let rest: usize = s[2..].iter().product();
        let rows = x
            .reshape(&[s[0] * self.groups, c / self.groups * rest])?
            .layer_norm(None, None, self.eps)?
            .reshape(&s)?;
        // [C] -> [1, C, 1, ...] to broadcast over the batch and the positions.
        let mut per_channel = vec![1; s.len()];
        per_channel[1] = c;
        rows.mul(&self.weight.reshape(&per_channel)?)?
            .add(&self.bias.reshape(&per_channel)?)
    }
}

impl Module for GroupNorm {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("weight", &self.weight);
        v.param("bias", &self.bias);
    }
}
