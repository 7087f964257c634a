//! Squeeze-and-excitation (Hu et al. 2018), as torchvision's `SqueezeExcitation`:
//! x [B, C, H, W] -> x * sigmoid(fc2(act(fc1(mean over H, W)))), fc1 and fc2 being 1x1
//! convolutions C -> R -> C. EfficientNet's MBConv (ViNT, NoMaD) gates its channels so.

use crate::activation::Activation;
use crate::conv::Conv2d;
use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Conv2dParams, Result};

pub struct SqueezeExcite {
    pub fc1: Conv2d,
    pub fc2: Conv2d,
    pub activation: Activation,
}

impl SqueezeExcite {
    /// `channels` squeezed to `reduced` (EfficientNet: a quarter of the block's input).
    pub fn new(channels: usize, reduced: usize, activation: Activation, init: &mut Init) -> Self {
        let p = Conv2dParams::default();
        SqueezeExcite {
            fc1: Conv2d::new(channels, reduced.max(1), 1, p, true, init),
            fc2: Conv2d::new(reduced.max(1), channels, 1, p, true, init),
            activation,
        }
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let s = x.shape().to_vec();
        let squeezed = x.global_avg_pool2d()?.reshape(&[s[0], s[1], 1, 1])?;
        let gate = self
            .fc2
            .forward(&self.activation.forward(&self.fc1.forward(&squeezed)?)?)?
            .sigmoid()?;
        x.mul(&gate)
    }
}

impl Module for SqueezeExcite {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("fc1", &self.fc1);
        v.child("fc2", &self.fc2);
    }
}
