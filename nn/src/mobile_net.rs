//! A mobile image encoder: the stem of MobileNetV2 and EfficientNet (a stride-2 3x3 conv,
//! BN, the activation), a chain of inverted residual blocks, a 1x1 head conv with BN and
//! the activation, global average pooling and an optional Linear. With
//! `InvertedResidualConfig::mobilenet_v2` blocks it is GNM's encoder; with `mbconv`
//! blocks, the EfficientNet of ViNT and NoMaD. The application picks the blocks (sized for
//! 96 px frames, `humain::model::baselines`).
//!
//! Shapes: x [B, C, H, W] -> [B, out] (or [B, head] without the Linear).

use crate::activation::Activation;
use crate::batch_norm::BatchNorm2d;
use crate::conv::Conv2d;
use crate::inverted_residual::{InvertedResidual, InvertedResidualConfig};
use crate::linear::Linear;
use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Conv2dParams, Error, Result};

#[derive(Clone, Debug, PartialEq)]
pub struct MobileNetConfig {
    pub in_channels: usize,
    pub stem_channels: usize,
    pub activation: Activation,
    /// The blocks in order; the first takes `stem_channels`, each the previous one's output.
    pub blocks: Vec<InvertedResidualConfig>,
    /// Width of the 1x1 head conv before pooling.
    pub head_channels: usize,
    /// Width of the final Linear (None: stop after pooling).
    pub out_dim: Option<usize>,
}

pub struct MobileNet {
    pub stem: Conv2d,
    pub stem_bn: BatchNorm2d,
    pub blocks: Vec<InvertedResidual>,
    pub head: Conv2d,
    pub head_bn: BatchNorm2d,
    pub fc: Option<Linear>,
    pub activation: Activation,
}

impl MobileNet {
    pub fn new(cfg: &MobileNetConfig, init: &mut Init) -> Result<MobileNet> {
        let mut c = cfg.stem_channels;
        for (i, b) in cfg.blocks.iter().enumerate() {
            if b.in_channels != c {
                return Err(Error::other(
                    "mobile_net",
                    format!(
                        "block {i} takes {} channels, but the layer before gives {c}",
                        b.in_channels
                    ),
                ));
            }
            c = b.out_channels;
        }
        if cfg.in_channels == 0 || cfg.stem_channels == 0 || cfg.head_channels == 0 {
            return Err(Error::other(
                "mobile_net",
                "the input, stem and head need at least one channel",
            ));
        }
        let stem = Conv2d::new(
            cfg.in_channels,
            cfg.stem_channels,
            3,
            Conv2dParams::stride(2).with_padding(1),
            false,
            init,
        );
        let stem_bn = BatchNorm2d::new(cfg.stem_channels, init);
        let blocks = cfg
            .blocks
            .iter()
            .map(|b| InvertedResidual::new(b, init))
            .collect::<Result<_>>()?;
        let head = Conv2d::new(
            c,
            cfg.head_channels,
            1,
            Conv2dParams::default(),
            false,
            init,
        );
        let head_bn = BatchNorm2d::new(cfg.head_channels, init);
        let fc = cfg
            .out_dim
            .map(|o| Linear::new(cfg.head_channels, o, true, init));
        Ok(MobileNet {
            stem,
            stem_bn,
            blocks,
            head,
            head_bn,
            fc,
            activation: cfg.activation,
        })
    }

    /// [B, C, H, W] -> [B, out_dim] (or [B, head_channels] without the Linear).
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let act = self.activation;
        let mut h = act.forward(&self.stem_bn.forward(&self.stem.forward(x)?)?)?;
        for b in &self.blocks {
            h = b.forward(&h)?;
        }
        let h = act.forward(&self.head_bn.forward(&self.head.forward(&h)?)?)?;
        let h = h.global_avg_pool2d()?;
        match &self.fc {
            Some(fc) => fc.forward(&h),
            None => Ok(h),
        }
    }
}

impl Module for MobileNet {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("stem.conv", &self.stem);
        v.child("stem.bn", &self.stem_bn);
        v.children("blocks", &self.blocks);
        v.child("head.conv", &self.head);
        v.child("head.bn", &self.head_bn);
        if let Some(fc) = &self.fc {
            v.child("fc", fc);
        }
    }
}
