//! HST's configurations, `tiny` and `base` or a user's JSON file, and the MPC settings
//! that turn its forecasts into a plan (kept in the checkpoint with it, so an evaluation of
//! the pipeline repeats from the file alone).

use crate::model::config::{MAX_LAYERS, MAX_WIDTH};
use crate::model::ModelConfig;
use crate::mpc::MpcConfig;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// HST's training loss.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HstLoss {
    /// The mixture's negative log-likelihood (HST's).
    #[default]
    MixtureNll,
    /// MultiPath's: the closest mode's classification and likelihood.
    ClosestMode,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
// An unknown key, here or in a section, is a typo: refused naming it, never ignored. A
// checkpoint's metadata holds exactly these fields, so it still parses.
#[serde(deny_unknown_fields)]
pub struct HstConfig {
    pub name: String,
    /// The data's shapes: t_obs, t_pred, max_humans (images are not read).
    pub shapes: ModelConfig,
    /// Token width, attention heads, and layers (each a temporal and an across-agent
    /// self-attention block).
    pub dim: usize,
    pub heads: usize,
    pub layers: usize,
    /// K: modes of each human's forecast mixture. Both configurations use one: on the
    /// validation set (tiny, 20 epochs, lr 2e-3, 2,288 people) K = 3 spread the modes
    /// (minADE 0.50 m) but left the most likely one worse than constant velocity (ADE 0.78
    /// against 0.72 m; 0.74 with the closest-mode loss), where K = 1 gave 0.63 m
    /// (docs/hst_mpc.md).
    pub modes: usize,
    pub dropout: f64,
    /// Metres per model unit of positions and displacements (inputs and outputs).
    pub position_unit_m: f64,
    /// What training minimises (`model::hst::mixture`); files without it: the NLL.
    #[serde(default)]
    pub loss: HstLoss,
    /// The planner fed by the forecasts.
    pub mpc: MpcConfig,
}

impl HstConfig {
    /// Seconds per epoch at the quick scale.
    pub fn tiny() -> HstConfig {
        HstConfig {
            name: "tiny".into(),
            shapes: ModelConfig::tiny(),
            dim: 32,
            heads: 2,
            layers: 2,
            modes: 1,
            dropout: 0.0,
            position_unit_m: 2.0,
            loss: HstLoss::MixtureNll,
            mpc: MpcConfig::default(),
        }
    }

    /// HST's published model (alternating layers) thinned to our data size, one mode.
    pub fn base() -> HstConfig {
        HstConfig {
            name: "base".into(),
            shapes: ModelConfig::base(),
            dim: 96,
            heads: 4,
            layers: 3,
            modes: 1,
            dropout: 0.1,
            position_unit_m: 2.0,
            loss: HstLoss::MixtureNll,
            mpc: MpcConfig::default(),
        }
    }

    /// `tiny`, `base`, or a path to a JSON file of this struct.
    pub fn resolve(name_or_path: &str) -> Result<HstConfig> {
        let c = match name_or_path {
            "tiny" => Self::tiny(),
            "base" => Self::base(),
            p => {
                let text =
                    humain_data::files::read_text(Path::new(p), humain_data::files::MAX_TEXT_BYTES)
                        .map_err(|e| {
                            Error::invalid(format!(
                        "hst config '{p}' is neither 'tiny', 'base' nor a readable file: {e}"
                    ))
                        })?;
                serde_json::from_str(&text)
                    .map_err(|e| Error::invalid(format!("hst config file {p}: {e}")))?
            }
        };
        c.validate()?;
        Ok(c)
    }

    /// Checks the sizes fit together and are bounded, with a message saying which do not.
    pub fn validate(&self) -> Result<()> {
        let mut bad = Vec::new();
        if let Err(e) = self.shapes.validate() {
            bad.push(format!("shapes: {e}"));
        }
        if self.dim == 0 || self.dim > MAX_WIDTH || self.layers > MAX_LAYERS {
            bad.push(format!(
                "dim must be 1..={MAX_WIDTH} and layers at most {MAX_LAYERS}"
            ));
        }
        if self.heads == 0 || !self.dim.is_multiple_of(self.heads) {
            bad.push(format!(
                "width {} is not divisible by its {} heads",
                self.dim, self.heads
            ));
        }
        if self.modes == 0 || self.modes > 64 {
            bad.push(format!("modes {} is not in 1..=64", self.modes));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            bad.push("dropout must be in [0, 1)".into());
        }
        if !(self.position_unit_m.is_finite() && self.position_unit_m > 0.0) {
            bad.push("position_unit_m must be a positive number of metres".into());
        }
        if let Err(e) = self.mpc.validate() {
            bad.push(e.to_string());
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(Error::Invalid(format!("hst config: {}", bad.join("; "))))
        }
    }
}
