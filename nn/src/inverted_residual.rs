//! The mobile inverted bottleneck, in its two published forms:
//!
//! - MobileNetV2's inverted residual (Sandler et al. 2018; GNM's encoder): 1x1 expand
//!   conv - BN - ReLU6, k x k depthwise conv - BN - ReLU6, 1x1 project conv - BN;
//! - EfficientNet's MBConv (Tan & Le 2019; ViNT's and NoMaD's encoder): the same with SiLU
//!   and a squeeze-and-excitation gate between the depthwise and the project conv.
//!
//! The input is added back when the block keeps the resolution and the width. With an
//! expand ratio of 1 there is no expand conv. x [B, C, H, W] -> [B, O, H / s, W / s].

use crate::activation::Activation;
use crate::batch_norm::BatchNorm2d;
use crate::conv::Conv2d;
use crate::module::{Init, Module, Visitor};
use crate::squeeze_excite::SqueezeExcite;
use humain_autograd::Var;
use humain_tensor::{Conv2dParams, Error, Result};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InvertedResidualConfig {
    pub in_channels: usize,
    pub out_channels: usize,
    /// Hidden width = in_channels * expand.
    pub expand: usize,
    /// The depthwise kernel (odd).
    pub kernel: usize,
    pub stride: usize,
    pub activation: Activation,
    /// The squeeze width as a fraction of `in_channels` (EfficientNet: 0.25), or none.
    pub se_ratio: Option<f64>,
}

impl InvertedResidualConfig {
    /// MobileNetV2's block: 3x3 depthwise, ReLU6, no squeeze-and-excitation.
    pub fn mobilenet_v2(
        in_channels: usize,
        out_channels: usize,
        stride: usize,
        expand: usize,
    ) -> Self {
        InvertedResidualConfig {
            in_channels,
            out_channels,
            expand,
            kernel: 3,
            stride,
            activation: Activation::Relu6,
            se_ratio: None,
        }
    }
    /// EfficientNet's MBConv: SiLU and squeeze-and-excitation at a quarter of the input.
    pub fn mbconv(
        in_channels: usize,
        out_channels: usize,
        kernel: usize,
        stride: usize,
        expand: usize,
    ) -> Self {
        InvertedResidualConfig {
            in_channels,
            out_channels,
            expand,
            kernel,
            stride,
            activation: Activation::Silu,
            se_ratio: Some(0.25),
        }
    }
    fn hidden(&self) -> usize {
        self.in_channels * self.expand
    }
}

pub struct InvertedResidual {
    pub config: InvertedResidualConfig,
    /// 1x1 expand conv and its BN (absent when expand = 1).
    pub expand: Option<(Conv2d, BatchNorm2d)>,
    pub depthwise: Conv2d,
    pub depthwise_bn: BatchNorm2d,
    pub se: Option<SqueezeExcite>,
    pub project: Conv2d,
    pub project_bn: BatchNorm2d,
}

impl InvertedResidual {
    pub fn new(c: &InvertedResidualConfig, init: &mut Init) -> Result<InvertedResidual> {
        if c.expand == 0 || c.kernel.is_multiple_of(2) || c.stride == 0 || c.in_channels == 0 {
            return Err(Error::other(
                "inverted_residual",
                format!("needs expand >= 1, an odd kernel and stride >= 1, got {c:?}"),
            ));
        }
        let h = c.hidden();
        let one = Conv2dParams::default();
        let expand = (c.expand != 1).then(|| {
            (
                Conv2d::new(c.in_channels, h, 1, one, false, init),
                BatchNorm2d::new(h, init),
            )
        });
        let dw = Conv2dParams {
            groups: h,
            ..Conv2dParams::stride(c.stride).with_padding(c.kernel / 2)
        };
        let depthwise = Conv2d::new(h, h, c.kernel, dw, false, init);
        let depthwise_bn = BatchNorm2d::new(h, init);
        let se = c.se_ratio.map(|r| {
            let reduced = ((c.in_channels as f64 * r).round() as usize).max(1);
            SqueezeExcite::new(h, reduced, c.activation, init)
        });
        Ok(InvertedResidual {
            config: *c,
            expand,
            depthwise,
            depthwise_bn,
            se,
            project: Conv2d::new(h, c.out_channels, 1, one, false, init),
            project_bn: BatchNorm2d::new(c.out_channels, init),
        })
    }
    /// Whether the input is added back (same resolution and width).
    pub fn has_residual(&self) -> bool {
        self.config.stride == 1 && self.config.in_channels == self.config.out_channels
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let act = self.config.activation;
        let mut h = x.clone();
        if let Some((conv, bn)) = &self.expand {
            h = act.forward(&bn.forward(&conv.forward(&h)?)?)?;
        }
        h = act.forward(&self.depthwise_bn.forward(&self.depthwise.forward(&h)?)?)?;
        if let Some(se) = &self.se {
            h = se.forward(&h)?;
        }
        let y = self.project_bn.forward(&self.project.forward(&h)?)?;
        if self.has_residual() {
            y.add(x)
        } else {
            Ok(y)
        }
    }
}

impl Module for InvertedResidual {
    fn visit(&self, v: &mut Visitor<'_>) {
        if let Some((conv, bn)) = &self.expand {
            v.child("expand.conv", conv);
            v.child("expand.bn", bn);
        }
        v.child("depthwise.conv", &self.depthwise);
        v.child("depthwise.bn", &self.depthwise_bn);
        if let Some(se) = &self.se {
            v.child("se", se);
        }
        v.child("project.conv", &self.project);
        v.child("project.bn", &self.project_bn);
    }
}
