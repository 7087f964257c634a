//! Every knob of the MPC planner. The robot's limits default to the world's expert robot
//! (`humain_schema::robot`, the defaults of `humain_world::RobotConfig`), the cost weights and keep-out sizes to the values chosen
//! on a validation split of the training world (docs/hst_mpc.md), never on test or OOD.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcConfig {
    /// Speed in [0, max_speed] m/s, turn rate in [-max_turn_rate, max_turn_rate] rad/s, and
    /// their changes per second at most max_accel (m/s^2) and max_turn_accel (rad/s^2).
    pub max_speed: f64,
    pub max_turn_rate: f64,
    pub max_accel: f64,
    pub max_turn_accel: f64,
    /// The speed the robot would keep with nothing in its way (m/s).
    pub preferred_speed: f64,
    /// Cost weights: mean distance to the goal over the plan (m); squared speed error
    /// against the preferred speed; squared changes of speed and turn rate (smoothness);
    /// squared turn rate (effort); squared penetration of the keep-out discs.
    pub w_goal: f64,
    pub w_speed: f64,
    pub w_smooth: f64,
    pub w_effort: f64,
    pub w_keep_out: f64,
    /// A forecast position's disc has radius r0 + k_sigma * sigma (m): the robot's and the
    /// person's bodies plus a margin, grown with the forecast's uncertainty.
    pub r0: f64,
    pub k_sigma: f64,
    /// Keep-out as a hard constraint: any penetration also costs `HARD_PENALTY` per metre
    /// (an exact penalty: a plan outside every disc, where one exists, beats any inside).
    pub hard_keep_out: bool,
    /// Forecast modes below this probability make no disc.
    pub min_mode_prob: f64,
    /// CEM: control sequences drawn per iteration, the best `elites` refit the sampling
    /// Gaussian, for `iterations` rounds; the first round's spread (m/s, rad/s).
    pub population: usize,
    pub elites: usize,
    pub iterations: usize,
    pub init_std_speed: f64,
    pub init_std_turn: f64,
}

impl Default for MpcConfig {
    fn default() -> Self {
        use humain_schema::robot;
        MpcConfig {
            max_speed: robot::MAX_SPEED as f64,
            max_turn_rate: robot::MAX_TURN_RATE as f64,
            max_accel: robot::MAX_ACCEL as f64,
            max_turn_accel: robot::MAX_TURN_ACCEL as f64,
            // Chosen by the search of docs/hst_mpc.md on a validation set of the training
            // world (HST tiny, quick scale): the last of three grids (148 settings), ADE 0.369-0.49 m.
            preferred_speed: 0.8,
            w_goal: 0.3,
            w_speed: 0.3,
            w_smooth: 2.0,
            w_effort: 0.5,
            w_keep_out: 5.0,
            // Not below the robot's 0.3 m body plus a person's 0.2 m (the search's best,
            // 0.3 m, was 0.008 m of ADE better: bodies would touch).
            r0: 0.5,
            // The search's choice: 0.5 cost 0.02-0.03 m of ADE (3 s forecasts spread
            // about a metre, and discs that wide push the robot off the expert's line).
            k_sigma: 0.0,
            hard_keep_out: false,
            min_mode_prob: 0.1,
            population: 96,
            elites: 12,
            iterations: 6,
            init_std_speed: 0.4,
            init_std_turn: 0.5,
        }
    }
}

impl MpcConfig {
    /// Reads a JSON file of these settings (fields left out keep their defaults).
    pub fn from_file(path: &std::path::Path) -> Result<MpcConfig> {
        let text = humain_data::files::read_text(path, humain_data::files::MAX_TEXT_BYTES)
            .map_err(|e| Error::io(path, e))?;
        let c: MpcConfig = serde_json::from_str(&text)
            .map_err(|e| Error::invalid(format!("mpc config {}: {e}", path.display())))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every value is usable and bounded (a file cannot ask for a billion samples).
    pub fn validate(&self) -> Result<()> {
        let mut bad = Vec::new();
        let positive = [
            ("max_speed", self.max_speed),
            ("max_turn_rate", self.max_turn_rate),
            ("max_accel", self.max_accel),
            ("max_turn_accel", self.max_turn_accel),
            ("init_std_speed", self.init_std_speed),
            ("init_std_turn", self.init_std_turn),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0 && v <= 1e3) {
                bad.push(format!("{name} {v} is not in (0, 1000]"));
            }
        }
        let non_negative = [
            ("preferred_speed", self.preferred_speed),
            ("w_goal", self.w_goal),
            ("w_speed", self.w_speed),
            ("w_smooth", self.w_smooth),
            ("w_effort", self.w_effort),
            ("w_keep_out", self.w_keep_out),
            ("r0", self.r0),
            ("k_sigma", self.k_sigma),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && (0.0..=1e6).contains(&v)) {
                bad.push(format!("{name} {v} is not in [0, 1e6]"));
            }
        }
        if self.preferred_speed > self.max_speed {
            bad.push(format!(
                "preferred_speed {} is above max_speed {}",
                self.preferred_speed, self.max_speed
            ));
        }
        if !(0.0..=1.0).contains(&self.min_mode_prob) {
            bad.push("min_mode_prob must be in [0, 1]".into());
        }
        if self.population == 0 || self.population > 65_536 || self.iterations > 1000 {
            bad.push("population must be 1..=65536 and iterations at most 1000".into());
        }
        if self.elites == 0 || self.elites > self.population {
            bad.push(format!(
                "elites {} must be 1..=population ({})",
                self.elites, self.population
            ));
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(Error::invalid(format!("mpc config: {}", bad.join("; "))))
        }
    }
}
