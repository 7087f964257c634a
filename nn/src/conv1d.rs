//! 1-D convolution and nearest upsampling over sequences x [B, C, L], for NoMaD's 1-D
//! U-Net over the waypoint sequence.
//!
//! Conv1d is the 2-D convolution on [B, C, 1, L] with a [O, C, 1, K] kernel: the same
//! kernels, forward and backward, and PyTorch's `nn.Conv1d` parameter names and shapes
//! ([O, C/G, K]). The U-Net's upsampling is nearest-neighbour repetition followed by a
//! convolution, where NoMaD's reference uses a transposed convolution: the two are the
//! standard alternatives (Odena et al. 2016 prefer the first, free of checkerboard
//! artefacts), and repetition needs no new op.

use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Conv2dParams, Error, Result};

pub struct Conv1d {
    /// [O, C/G, K], as PyTorch stores it.
    pub weight: Var,
    pub bias: Option<Var>,
    pub stride: usize,
    pub padding: usize,
    pub groups: usize,
}

impl Conv1d {
    /// A kernel-`k` convolution, PyTorch's default initialisation.
    pub fn new(
        in_ch: usize,
        out_ch: usize,
        k: usize,
        stride: usize,
        padding: usize,
        bias: bool,
        init: &mut Init,
    ) -> Conv1d {
        let shape = [out_ch, in_ch, k];
        let fan_in = crate::init::fan_in(&shape);
        Conv1d {
            weight: Var::parameter(init.default_weight(&shape)),
            bias: bias.then(|| Var::parameter(init.default_bias(out_ch, fan_in))),
            stride,
            padding,
            groups: 1,
        }
    }
    /// x [B, C, L] -> [B, O, L'].
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let (s, w) = (x.shape().to_vec(), self.weight.shape().to_vec());
        if s.len() != 3 {
            return Err(Error::shape("conv1d", &[&s, &w], "input must be [B, C, L]"));
        }
        let p = Conv2dParams {
            stride: (1, self.stride),
            padding: (0, self.padding),
            dilation: (1, 1),
            groups: self.groups,
        };
        let y = x.reshape(&[s[0], s[1], 1, s[2]])?.conv2d(
            &self.weight.reshape(&[w[0], w[1], 1, w[2]])?,
            self.bias.as_ref(),
            &p,
        )?;
        let ys = y.shape().to_vec();
        y.reshape(&[ys[0], ys[1], ys[3]])
    }
}

impl Module for Conv1d {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("weight", &self.weight);
        if let Some(b) = &self.bias {
            v.param("bias", b);
        }
    }
}

/// x [B, C, L] -> [B, C, L * factor], each position repeated `factor` times.
pub fn upsample_nearest1d(x: &Var, factor: usize) -> Result<Var> {
    let s = x.shape().to_vec();
    if s.len() != 3 || factor == 0 {
        return Err(Error::shape(
            "upsample_nearest1d",
            &[&s],
            format!("input must be [B, C, L] and the factor >= 1, got {factor}"),
        ));
    }
    x.unsqueeze(-1)?
        .expand(&[s[0], s[1], s[2], factor])?
        .reshape(&[s[0], s[1], s[2] * factor])
}
