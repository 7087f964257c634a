//! The baselines' configurations: `tiny` and `base` for each of GNM, ViNT and NoMaD, or a
//! user's JSON file. The data's shapes (T, P, M, image size) come from the `ModelConfig`
//! inside, so a baseline is checked against a dataset exactly as our models are.
//!
//! `base` is scaled to our 96 px frames the way the student is: each model within 2x the
//! base student's parameter count (the test `base_baselines_are_within_twice_the_student`
//! holds it). The published models are far larger (GNM 9M, ViNT 31M, NoMaD 19M
//! parameters) for 85-96 px inputs and datasets of millions of frames.

use crate::model::config::{MAX_LAYERS, MAX_WIDTH};
use crate::model::ModelConfig;
use crate::{Error, Result};
use humain_nn::{Activation, InvertedResidualConfig, MobileNetConfig};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which published model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BaselineKind {
    Gnm,
    Vint,
    Nomad,
}

impl BaselineKind {
    pub const ALL: [BaselineKind; 3] = [BaselineKind::Gnm, BaselineKind::Vint, BaselineKind::Nomad];
    pub fn parse(s: &str) -> Result<BaselineKind> {
        match s {
            "gnm" => Ok(BaselineKind::Gnm),
            "vint" => Ok(BaselineKind::Vint),
            "nomad" => Ok(BaselineKind::Nomad),
            _ => Err(Error::invalid(format!(
                "unknown baseline '{s}' (expected gnm, vint or nomad)"
            ))),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            BaselineKind::Gnm => "gnm",
            BaselineKind::Vint => "vint",
            BaselineKind::Nomad => "nomad",
        }
    }
}

/// One inverted residual block: output width, depthwise kernel, stride, expand ratio.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockSpec {
    pub out: usize,
    pub kernel: usize,
    pub stride: usize,
    pub expand: usize,
}

/// A MobileNetV2 (GNM) or EfficientNet (ViNT, NoMaD) encoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderSpec {
    pub stem: usize,
    pub blocks: Vec<BlockSpec>,
    /// The 1x1 head conv's width before pooling.
    pub head: usize,
}

impl EncoderSpec {
    /// The `humain_nn::MobileNet` this describes, for `in_channels` and an output Linear
    /// to `out_dim`: MobileNetV2 blocks (ReLU6) or MBConv (SiLU, squeeze-and-excitation).
    pub fn mobile_net(&self, in_channels: usize, out_dim: usize, mbconv: bool) -> MobileNetConfig {
        let mut c = self.stem;
        let blocks = self
            .blocks
            .iter()
            .map(|b| {
                let cfg = if mbconv {
                    InvertedResidualConfig::mbconv(c, b.out, b.kernel, b.stride, b.expand)
                } else {
                    let mut v2 = InvertedResidualConfig::mobilenet_v2(c, b.out, b.stride, b.expand);
                    v2.kernel = b.kernel;
                    v2
                };
                c = b.out;
                cfg
            })
            .collect();
        MobileNetConfig {
            in_channels,
            stem_channels: self.stem,
            activation: if mbconv {
                Activation::Silu
            } else {
                Activation::Relu6
            },
            blocks,
            head_channels: self.head,
            out_dim: Some(out_dim),
        }
    }
}

/// NoMaD's diffusion policy: the 1-D conditional U-Net and its DDPM schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffusionSpec {
    /// The U-Net's widths per resolution (the sequence halves after each but the last; P
    /// must divide by 2^(levels - 1)).
    pub widths: Vec<usize>,
    /// Width of the denoising step's sinusoidal embedding.
    pub time_dim: usize,
    /// The conv kernel of the U-Net's blocks (NoMaD: 5).
    pub kernel: usize,
    /// GroupNorm groups (NoMaD: 8); every width must divide by it.
    pub groups: usize,
    /// K: denoising steps, in training and at inference (NoMaD: 10).
    pub steps: usize,
    /// Samples drawn per plan; ADE is scored on their mean (and best-of-N reported beside).
    pub samples: usize,
    /// Share of training samples whose goal is masked (NoMaD: 0.5).
    pub goal_mask_prob: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
// An unknown key, here or in a section, is a typo: refused naming it, never ignored. A
// checkpoint's metadata holds exactly these fields, so it still parses.
#[serde(deny_unknown_fields)]
pub struct BaselineConfig {
    pub name: String,
    pub kind: BaselineKind,
    /// The data's shapes: t_obs, t_pred, max_humans, image_size (the rest is unused).
    pub shapes: ModelConfig,
    pub encoder: EncoderSpec,
    /// GNM: the encoder's output width; ViNT and NoMaD: the token width.
    pub dim: usize,
    /// ViNT and NoMaD: the transformer over [frame tokens, goal token].
    pub heads: usize,
    pub layers: usize,
    /// Hidden widths of the MLP to the waypoints and the distance (GNM, ViNT).
    pub head_hidden: Vec<usize>,
    /// NoMaD only.
    pub diffusion: Option<DiffusionSpec>,
    /// alpha: loss = alpha * distance loss + (1 - alpha) * waypoint loss (GNM and ViNT
    /// 0.05, NoMaD 1e-4: see `default_distance_weight`).
    pub distance_weight: f64,
    /// Metres per model unit of a waypoint step (x, y between consecutive waypoints): the
    /// models predict steps in these units and sum them into the path, as the published
    /// models do with normalised deltas. 0.5 m is a step of 2 m/s at 4 Hz.
    pub step_unit_m: f64,
    pub dropout: f64,
}

/// The largest convolution kernel a configuration may ask for (the published models use
/// 3 and 5): a kernel's square is allocated per channel pair.
pub const MAX_KERNEL: usize = 31;

const B: fn(usize, usize, usize, usize) -> BlockSpec = |out, kernel, stride, expand| BlockSpec {
    out,
    kernel,
    stride,
    expand,
};

impl BaselineConfig {
    /// The small configuration of `kind` (tests and the quick demo: seconds per epoch).
    pub fn tiny(kind: BaselineKind) -> BaselineConfig {
        let shapes = ModelConfig::tiny();
        BaselineConfig {
            name: "tiny".into(),
            kind,
            shapes,
            // Down to a quarter of the stem's resolution in the first block, which does not
            // expand (EfficientNet's MBConv1): the expanded widths at the early resolutions
            // are what a training step pays for (seven encoder passes per sample for ViNT
            // and NoMaD).
            encoder: EncoderSpec {
                stem: 8,
                blocks: vec![B(16, 3, 2, 1), B(24, 3, 2, 3), B(32, 3, 2, 3)],
                head: 64,
            },
            dim: 32,
            heads: 2,
            layers: 1,
            head_hidden: vec![64, 32],
            diffusion: (kind == BaselineKind::Nomad).then(|| DiffusionSpec {
                widths: vec![16, 32],
                time_dim: 16,
                kernel: 5,
                groups: 4,
                steps: 10,
                samples: 8,
                goal_mask_prob: 0.5,
            }),
            distance_weight: Self::default_distance_weight(kind),
            step_unit_m: 0.5,
            dropout: 0.0,
        }
    }

    /// The configuration for 96 px frames, sized near the base student.
    pub fn base(kind: BaselineKind) -> BaselineConfig {
        let encoder = match kind {
            // MobileNetV2's layout, thinned: stride 2 four times after the stem (96 -> 3).
            BaselineKind::Gnm => EncoderSpec {
                stem: 24,
                blocks: vec![
                    B(16, 3, 1, 1),
                    B(24, 3, 2, 6),
                    B(24, 3, 1, 6),
                    B(32, 3, 2, 6),
                    B(32, 3, 1, 6),
                    B(64, 3, 2, 6),
                    B(64, 3, 1, 6),
                    B(96, 3, 2, 6),
                ],
                head: 512,
            },
            // EfficientNet-B0's layout (3x3 and 5x5 MBConv), thinned; run once per frame.
            _ => EncoderSpec {
                stem: 16,
                blocks: vec![
                    B(16, 3, 1, 1),
                    B(24, 3, 2, 4),
                    B(40, 5, 2, 4),
                    B(64, 3, 2, 4),
                    B(80, 5, 1, 4),
                    B(112, 5, 2, 4),
                ],
                head: 256,
            },
        };
        BaselineConfig {
            name: "base".into(),
            kind,
            shapes: ModelConfig::base(),
            encoder,
            // GNM's one encoder carries the whole model: a wider feature than the tokens.
            dim: if kind == BaselineKind::Gnm { 256 } else { 128 },
            heads: 4,
            layers: 2,
            head_hidden: vec![256, 128],
            diffusion: (kind == BaselineKind::Nomad).then(|| DiffusionSpec {
                widths: vec![32, 64],
                time_dim: 32,
                kernel: 5,
                groups: 8,
                steps: 10,
                samples: 8,
                goal_mask_prob: 0.5,
            }),
            distance_weight: Self::default_distance_weight(kind),
            step_unit_m: 0.5,
            dropout: 0.1,
        }
    }

    /// alpha. NoMaD's published 1e-4. GNM and ViNT publish 0.5 for distances of at most 20
    /// frames; our goals are about 50 frames ahead (4 plan horizons), where the distance term
    /// took the shared encoder from the waypoints: 0.05 here, chosen on the validation set
    /// (docs/baselines.md).
    fn default_distance_weight(kind: BaselineKind) -> f64 {
        match kind {
            BaselineKind::Nomad => 1e-4,
            _ => 0.05,
        }
    }

    /// `tiny`, `base`, or a path to a JSON file of this struct (whose kind must be `kind`).
    pub fn resolve(kind: BaselineKind, name_or_path: &str) -> Result<BaselineConfig> {
        let c = match name_or_path {
            "tiny" => Self::tiny(kind),
            "base" => Self::base(kind),
            p => {
                // Bounded, and only a regular file (never /dev/zero or a pipe).
                let text =
                    humain_data::files::read_text(Path::new(p), humain_data::files::MAX_TEXT_BYTES)
                        .map_err(|e| {
                            Error::invalid(format!(
                        "baseline config '{p}' is neither 'tiny', 'base' nor a readable file: {e}"
                    ))
                        })?;
                let c: BaselineConfig = serde_json::from_str(&text)
                    .map_err(|e| Error::invalid(format!("baseline config file {p}: {e}")))?;
                if c.kind != kind {
                    return Err(Error::mismatch(format!(
                        "baseline config file {p} is for {}, not {}",
                        c.kind.name(),
                        kind.name()
                    )));
                }
                c
            }
        };
        c.validate()?;
        Ok(c)
    }

    /// Checks the sizes fit together, with a message saying which do not.
    pub fn validate(&self) -> Result<()> {
        let mut bad = Vec::new();
        let s = &self.shapes;
        if s.t_obs == 0 || s.t_pred == 0 || s.image_size < 8 {
            bad.push("the shapes need t_obs, t_pred >= 1 and image_size >= 8".to_string());
        }
        // Bounds on what a file may ask for, so a hostile config cannot allocate terabytes.
        let widths = std::iter::once(self.encoder.stem)
            .chain(
                self.encoder
                    .blocks
                    .iter()
                    .map(|b| b.out.saturating_mul(b.expand)),
            )
            .chain([self.encoder.head, self.dim])
            .chain(self.head_hidden.iter().copied());
        if let Err(e) = s.validate() {
            bad.push(format!("shapes: {e}"));
        }
        if widths.clone().any(|w| w == 0 || w > MAX_WIDTH)
            || self.layers > MAX_LAYERS
            || self.encoder.blocks.len() > MAX_LAYERS
            || self.head_hidden.len() > 8
        {
            bad.push(format!("a width is 0 or above {MAX_WIDTH}, layers or encoder blocks are above {MAX_LAYERS}, or head_hidden has more than 8 widths"));
        }
        if self.encoder.blocks.iter().any(|b| {
            b.kernel.is_multiple_of(2)
                || b.kernel > MAX_KERNEL
                || b.stride == 0
                || b.stride > 2
                || b.expand == 0
        }) {
            bad.push(format!(
                "every encoder block needs an odd kernel of at most {MAX_KERNEL}, stride 1 or 2, expand >= 1"
            ));
        }
        if self.kind != BaselineKind::Gnm
            && (self.heads == 0 || !self.dim.is_multiple_of(self.heads))
        {
            bad.push(format!(
                "width {} is not divisible by its {} heads",
                self.dim, self.heads
            ));
        }
        if !(0.0..=1.0).contains(&self.distance_weight) {
            bad.push("distance_weight must be in [0, 1]".into());
        }
        if !(self.step_unit_m.is_finite() && self.step_unit_m > 0.0) {
            bad.push("step_unit_m must be a positive number of metres".into());
        }
        match (&self.diffusion, self.kind) {
            (None, BaselineKind::Nomad) => bad.push("nomad needs its diffusion settings".into()),
            (Some(_), BaselineKind::Gnm | BaselineKind::Vint) => {
                bad.push(format!("{} takes no diffusion settings", self.kind.name()))
            }
            (Some(d), _) => {
                let levels = d.widths.len();
                if levels == 0 || levels > 6 || d.widths.iter().any(|&w| w == 0 || w > 4096) {
                    bad.push("diffusion.widths needs 1 to 6 widths in 1..=4096".into());
                } else if !s.t_pred.is_multiple_of(1 << (levels - 1)) {
                    bad.push(format!(
                        "t_pred {} does not halve {} times for the U-Net's {levels} levels",
                        s.t_pred,
                        levels - 1
                    ));
                }
                if d.groups == 0 || d.widths.iter().any(|w| !w.is_multiple_of(d.groups)) {
                    bad.push(format!(
                        "every U-Net width must divide into {} groups",
                        d.groups
                    ));
                }
                if d.time_dim < 4 || !d.time_dim.is_multiple_of(2) || d.time_dim > 4096 {
                    bad.push("diffusion.time_dim must be even, 4..=4096".into());
                }
                if d.kernel.is_multiple_of(2) || d.kernel > MAX_KERNEL {
                    bad.push(format!(
                        "diffusion.kernel must be odd, at most {MAX_KERNEL}"
                    ));
                }
                if d.steps == 0 || d.steps > 1000 || d.samples == 0 || d.samples > 256 {
                    bad.push("diffusion.steps must be 1..=1000 and samples 1..=256".into());
                }
                if !(0.0..1.0).contains(&d.goal_mask_prob) {
                    bad.push("diffusion.goal_mask_prob must be in [0, 1)".into());
                }
            }
            (None, _) => {}
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(Error::Invalid(bad.join("; ")))
        }
    }
}
