//! NoMaD's noise predictor: the 1-D conditional U-Net of Diffusion Policy (Chi et al.
//! 2023) over the waypoint sequence x [B, C, P], conditioned by FiLM on [the denoising
//! step's embedding, the observation context].
//!
//! - Conv1dBlock: conv (kernel k) - GroupNorm - Mish.
//! - CondResBlock: Conv1dBlock, then FiLM (a Linear of Mish(cond) gives a per-channel scale
//!   and bias), then a second Conv1dBlock, plus the input (1x1 conv when the width changes).
//! - Down: per level two CondResBlocks and a stride-2 conv (not after the last level); the
//!   middle, two CondResBlocks; up: the skip of the level concatenated along channels, two
//!   CondResBlocks and an upsampling (nearest, then a conv; see `humain_nn::conv1d`); a
//!   final Conv1dBlock and a 1x1 conv back to C channels.
//!
//! B batch, C action channels, P sequence length, Dc condition width.

use super::config::DiffusionSpec;
use humain_autograd::Var;
use humain_nn::{
    sinusoidal_embedding, upsample_nearest1d, Conv1d, GroupNorm, Init, Linear, Module, Visitor,
};
use humain_tensor::{Error, Result};

pub struct Conv1dBlock {
    pub conv: Conv1d,
    pub norm: GroupNorm,
}

impl Conv1dBlock {
    fn new(i: usize, o: usize, k: usize, groups: usize, init: &mut Init) -> Result<Conv1dBlock> {
        Ok(Conv1dBlock {
            conv: Conv1d::new(i, o, k, 1, k / 2, true, init),
            norm: GroupNorm::new(groups, o, init)?,
        })
    }
    fn forward(&self, x: &Var) -> Result<Var> {
        self.norm.forward(&self.conv.forward(x)?)?.mish()
    }
}

impl Module for Conv1dBlock {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("conv", &self.conv);
        v.child("norm", &self.norm);
    }
}

pub struct CondResBlock {
    pub block1: Conv1dBlock,
    pub block2: Conv1dBlock,
    /// cond [B, Dc] -> [B, 2 O]: scale then bias.
    pub film: Linear,
    pub residual: Option<Conv1d>,
}

impl CondResBlock {
    fn new(
        i: usize,
        o: usize,
        cond: usize,
        s: &DiffusionSpec,
        init: &mut Init,
    ) -> Result<CondResBlock> {
        Ok(CondResBlock {
            block1: Conv1dBlock::new(i, o, s.kernel, s.groups, init)?,
            block2: Conv1dBlock::new(o, o, s.kernel, s.groups, init)?,
            film: Linear::new(cond, 2 * o, true, init),
            residual: (i != o).then(|| Conv1d::new(i, o, 1, 1, 0, true, init)),
        })
    }
    /// x [B, I, L], cond [B, Dc] -> [B, O, L].
    fn forward(&self, x: &Var, cond: &Var) -> Result<Var> {
        let h = self.block1.forward(x)?;
        let (b, o) = (h.shape()[0], h.shape()[1]);
        let film = self.film.forward(&cond.mish()?)?.reshape(&[b, 2, o, 1])?;
        let scale = film.narrow(1, 0, 1)?.reshape(&[b, o, 1])?;
        let bias = film.narrow(1, 1, 1)?.reshape(&[b, o, 1])?;
        let h = self.block2.forward(&h.mul(&scale)?.add(&bias)?)?;
        let skip = match &self.residual {
            Some(c) => c.forward(x)?,
            None => x.clone(),
        };
        h.add(&skip)
    }
}

impl Module for CondResBlock {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("block1", &self.block1);
        v.child("block2", &self.block2);
        v.child("film", &self.film);
        if let Some(r) = &self.residual {
            v.child("residual", r);
        }
    }
}

/// One resolution: two blocks and the resampling conv after them (None at the end).
pub struct Level {
    pub first: CondResBlock,
    pub second: CondResBlock,
    pub resample: Option<Conv1d>,
}

impl Module for Level {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("first", &self.first);
        v.child("second", &self.second);
        if let Some(r) = &self.resample {
            v.child("resample", r);
        }
    }
}

pub struct ConditionalUnet1d {
    pub time_dim: usize,
    /// The step embedding's MLP: time_dim -> 4 time_dim -> Mish -> time_dim.
    pub time1: Linear,
    pub time2: Linear,
    pub down: Vec<Level>,
    pub mid: [CondResBlock; 2],
    pub up: Vec<Level>,
    pub final_block: Conv1dBlock,
    pub final_conv: Conv1d,
}

impl ConditionalUnet1d {
    /// `channels` in and out, conditioned on a context of `context_dim`.
    pub fn new(
        channels: usize,
        context_dim: usize,
        s: &DiffusionSpec,
        init: &mut Init,
    ) -> Result<Self> {
        let td = s.time_dim;
        let cond = td + context_dim;
        let w = &s.widths;
        let n = w.len();
        let mut down = Vec::new();
        let mut prev = channels;
        for (i, &o) in w.iter().enumerate() {
            down.push(Level {
                first: CondResBlock::new(prev, o, cond, s, init)?,
                second: CondResBlock::new(o, o, cond, s, init)?,
                resample: (i + 1 < n).then(|| Conv1d::new(o, o, 3, 2, 1, true, init)),
            });
            prev = o;
        }
        let last = w[n - 1];
        let mid = [
            CondResBlock::new(last, last, cond, s, init)?,
            CondResBlock::new(last, last, cond, s, init)?,
        ];
        // Levels n-1 .. 1, from the coarsest: [x, skip] of 2 w[i] channels to w[i - 1].
        let mut up = Vec::new();
        for i in (1..n).rev() {
            up.push(Level {
                first: CondResBlock::new(2 * w[i], w[i - 1], cond, s, init)?,
                second: CondResBlock::new(w[i - 1], w[i - 1], cond, s, init)?,
                resample: Some(Conv1d::new(w[i - 1], w[i - 1], 3, 1, 1, true, init)),
            });
        }
        Ok(ConditionalUnet1d {
            time_dim: td,
            time1: Linear::new(td, 4 * td, true, init),
            time2: Linear::new(4 * td, td, true, init),
            down,
            mid,
            up,
            final_block: Conv1dBlock::new(w[0], w[0], s.kernel, s.groups, init)?,
            final_conv: Conv1d::new(w[0], channels, 1, 1, 0, true, init),
        })
    }

    /// x [B, C, P], steps (one per sample), context [B, Dc - time_dim] -> the predicted
    /// noise [B, C, P].
    pub fn forward(&self, x: &Var, steps: &[f64], context: &Var) -> Result<Var> {
        let b = x.shape()[0];
        if steps.len() != b || context.shape().first() != Some(&b) {
            return Err(Error::other(
                "unet1d",
                format!(
                    "{b} sequences need {b} steps and contexts, got {} and {:?}",
                    steps.len(),
                    context.shape()
                ),
            ));
        }
        let t = Var::constant(sinusoidal_embedding(steps, self.time_dim, x.dtype())?);
        let t = self.time2.forward(&self.time1.forward(&t)?.mish()?)?;
        let cond = Var::concat(&[&t, context], 1)?;
        let mut h = x.clone();
        let mut skips = Vec::new();
        for l in &self.down {
            h = l.second.forward(&l.first.forward(&h, &cond)?, &cond)?;
            skips.push(h.clone());
            if let Some(r) = &l.resample {
                h = r.forward(&h)?;
            }
        }
        for m in &self.mid {
            h = m.forward(&h, &cond)?;
        }
        for l in &self.up {
            let skip = skips.pop().expect("one skip per level");
            h = Var::concat(&[&h, &skip], 1)?;
            h = l.second.forward(&l.first.forward(&h, &cond)?, &cond)?;
            if let Some(r) = &l.resample {
                h = r.forward(&upsample_nearest1d(&h, 2)?)?;
            }
        }
        self.final_conv.forward(&self.final_block.forward(&h)?)
    }
}

impl Module for ConditionalUnet1d {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("time_mlp.0", &self.time1);
        v.child("time_mlp.2", &self.time2);
        v.children("down", &self.down);
        v.children("mid", &self.mid);
        v.children("up", &self.up);
        v.child("final.block", &self.final_block);
        v.child("final.conv", &self.final_conv);
    }
}
