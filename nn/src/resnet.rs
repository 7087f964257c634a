//! ResNet with BasicBlocks (torchvision names: conv1, bn1, layer1.0.conv1, ...,
//! layer1.0.downsample.{0,1}, fc): a stem Conv3x3 (stride `stem_stride`) + BN + ReLU (no
//! max-pool), stages of BasicBlocks, global average pool, an optional Linear. The
//! application picks the stages (the student's CNN: `humain::model::Student::cnn_config`).
//!
//! Shapes: x [B, 3, H, W] -> [B, out].

use crate::batch_norm::BatchNorm2d;
use crate::conv::Conv2d;
use crate::linear::Linear;
use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Conv2dParams, Error, Result};

/// conv3x3 - BN - ReLU - conv3x3 - BN, plus the input (or its 1x1 conv + BN projection
/// when the stride or width changes), then ReLU.
pub struct BasicBlock {
    pub conv1: Conv2d,
    pub bn1: BatchNorm2d,
    pub conv2: Conv2d,
    pub bn2: BatchNorm2d,
    pub downsample: Option<(Conv2d, BatchNorm2d)>,
}

impl BasicBlock {
    pub fn new(in_ch: usize, out_ch: usize, stride: usize, init: &mut Init) -> BasicBlock {
        let c3 = |s| Conv2dParams::stride(s).with_padding(1);
        let conv1 = Conv2d::new(in_ch, out_ch, 3, c3(stride), false, init);
        let bn1 = BatchNorm2d::new(out_ch, init);
        let conv2 = Conv2d::new(out_ch, out_ch, 3, c3(1), false, init);
        let bn2 = BatchNorm2d::new(out_ch, init);
        let downsample = (stride != 1 || in_ch != out_ch).then(|| {
            (
                Conv2d::new(in_ch, out_ch, 1, Conv2dParams::stride(stride), false, init),
                BatchNorm2d::new(out_ch, init),
            )
        });
        BasicBlock {
            conv1,
            bn1,
            conv2,
            bn2,
            downsample,
        }
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        // At inference each BatchNorm (with the ReLU and the residual) is applied as its
        // convolution writes the output; in training, the ops composed.
        let h = self.bn1.conv_then(&self.conv1, x, None, true)?;
        let skip = match &self.downsample {
            Some((c, bn)) => bn.conv_then(c, x, None, false)?,
            None => x.clone(),
        };
        // relu(bn2(conv2(h)) + skip)
        self.bn2.conv_then(&self.conv2, &h, Some(&skip), true)
    }
}

impl Module for BasicBlock {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("conv1", &self.conv1);
        v.child("bn1", &self.bn1);
        v.child("conv2", &self.conv2);
        v.child("bn2", &self.bn2);
        if let Some((c, bn)) = &self.downsample {
            v.child("downsample.0", c);
            v.child("downsample.1", bn);
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct ResNetConfig {
    pub in_channels: usize,
    pub stem_channels: usize,
    pub stem_stride: usize,
    /// Width, stride and number of blocks of each stage.
    pub stages: Vec<(usize, usize, usize)>,
    /// Width of the final Linear (None: stop after global pooling).
    pub out_dim: Option<usize>,
}

pub struct ResNet {
    pub conv1: Conv2d,
    pub bn1: BatchNorm2d,
    /// layers[s][i]: block i of stage s (named layer{s+1}.{i}).
    pub layers: Vec<Vec<BasicBlock>>,
    pub fc: Option<Linear>,
}

impl ResNet {
    pub fn new(cfg: &ResNetConfig, init: &mut Init) -> Result<ResNet> {
        if cfg.stages.is_empty() || cfg.stages.iter().any(|s| s.0 == 0 || s.1 == 0 || s.2 == 0) {
            return Err(Error::other(
                "resnet",
                "every stage needs a width, stride and blocks > 0",
            ));
        }
        let conv1 = Conv2d::new(
            cfg.in_channels,
            cfg.stem_channels,
            3,
            Conv2dParams::stride(cfg.stem_stride).with_padding(1),
            false,
            init,
        );
        let bn1 = BatchNorm2d::new(cfg.stem_channels, init);
        let mut c = cfg.stem_channels;
        let mut layers = Vec::new();
        for &(width, stride, blocks) in &cfg.stages {
            let mut stage = Vec::new();
            for i in 0..blocks {
                stage.push(BasicBlock::new(
                    c,
                    width,
                    if i == 0 { stride } else { 1 },
                    init,
                ));
                c = width;
            }
            layers.push(stage);
        }
        let fc = cfg.out_dim.map(|o| Linear::new(c, o, true, init));
        Ok(ResNet {
            conv1,
            bn1,
            layers,
            fc,
        })
    }
    /// [B, C, H, W] -> [B, out_dim] (or [B, last width] without fc).
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let mut h = self.bn1.conv_then(&self.conv1, x, None, true)?;
        for stage in &self.layers {
            for b in stage {
                h = b.forward(&h)?;
            }
        }
        let h = h.global_avg_pool2d()?;
        match &self.fc {
            Some(fc) => fc.forward(&h),
            None => Ok(h),
        }
    }
}

impl Module for ResNet {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("conv1", &self.conv1);
        v.child("bn1", &self.bn1);
        for (s, stage) in self.layers.iter().enumerate() {
            v.children(&format!("layer{}", s + 1), stage);
        }
        if let Some(fc) = &self.fc {
            v.child("fc", fc);
        }
    }
}
