//! Generator parameters. Every number the world uses is here, with its default; a user's
//! `--config FILE` is a JSON object of any subset of these fields (missing fields keep the
//! defaults of the split's preset).

use serde::{Deserialize, Serialize};

/// Which dataset split to generate. `train` and `test` share one distribution and draw
/// disjoint episode seeds; `ood` uses the shifted preset [`GenConfig::ood`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Test,
    Ood,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
            Split::Ood => "ood",
        }
    }
    pub fn parse(s: &str) -> Option<Split> {
        match s {
            "train" => Some(Split::Train),
            "test" => Some(Split::Test),
            "ood" => Some(Split::Ood),
            _ => None,
        }
    }
    /// Tag mixed into every episode seed so that splits never share an episode.
    pub fn tag(self) -> u64 {
        match self {
            Split::Train => 1,
            Split::Test => 2,
            Split::Ood => 3,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LayoutKind {
    Plaza,
    Corridor,
    Intersection,
    Doorway,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GenConfig {
    /// Simulation step, seconds (social force, gait, planner).
    pub sim_dt: f32,
    /// Data rate, Hz (frames and labels are sampled at this rate).
    pub rate_hz: f32,
    pub t_obs: usize,
    pub t_pred: usize,
    /// Max humans per frame in a sample (M); the loader keeps the M nearest at t0.
    pub max_humans: usize,
    /// Episode length, seconds (an episode also ends when the robot finishes its route).
    pub episode_seconds: f32,
    /// Frames between the t0 of consecutive candidate windows in an episode.
    pub window_stride: usize,
    /// The goal is this far ahead along the robot's future path (path length, metres).
    pub goal_distance_m: f32,
    pub filter: FilterConfig,
    pub layouts: Vec<LayoutKind>,
    pub layout: LayoutConfig,
    pub crowd: CrowdConfig,
    pub gait: GaitConfig,
    pub robot: RobotConfig,
    pub camera: CameraConfig,
    pub look: LookConfig,
}

/// The paper's sample filter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FilterConfig {
    /// Keep a window only if some human is within this distance of the robot at t0.
    pub human_range_m: f32,
    /// Keep a window only if the robot's heading changes by more than this (radians) over
    /// the window (largest |yaw(t) - yaw(t0 - T_obs + 1)| over the T_obs + T_pred frames).
    pub min_heading_change_rad: f32,
    /// Keep a window only if the robot travels the full goal distance before the episode
    /// ends (otherwise the goal would be the episode's end, closer than 15 m).
    pub require_full_goal: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LayoutConfig {
    /// Plaza side lengths, metres (uniform in the range).
    pub plaza_size_m: [f32; 2],
    /// Corridor width, metres.
    pub corridor_width_m: [f32; 2],
    /// Corridor leg length, metres.
    pub corridor_length_m: [f32; 2],
    /// Intersection arm width, metres.
    pub intersection_width_m: [f32; 2],
    /// Doorway room side, metres, and door width.
    pub room_size_m: [f32; 2],
    pub door_width_m: [f32; 2],
    /// Number of boxes (planters, kiosks) in open areas.
    pub boxes: [usize; 2],
    pub wall_height_m: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CrowdConfig {
    /// Pedestrians per 100 m^2 of floor.
    pub density_per_100m2: f32,
    /// Bounds on pedestrians per episode.
    pub min_people: usize,
    pub max_people: usize,
    /// Probability that a walker belongs to a group of 2-3 walking together.
    pub group_prob: f32,
    /// Probability of a stop at each route waypoint, and stop duration range (s).
    pub stop_prob: f32,
    pub stop_seconds: [f32; 2],
    /// Share of people who start the episode standing (talking in groups), then walk off.
    pub standing_share: f32,
    /// Desired walking speed: mean and standard deviation, m/s.
    pub speed_mean: f32,
    pub speed_std: f32,
    /// Social force: relaxation time (s), person repulsion strength (m/s^2) and range (m),
    /// wall repulsion strength and range, and the anisotropy weight for people behind.
    pub tau: f32,
    pub person_a: f32,
    pub person_b: f32,
    pub wall_a: f32,
    pub wall_b: f32,
    pub anisotropy: f32,
}

/// Body language that reveals intent before motion. All leads zero = the control world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GaitConfig {
    /// The head turns toward the heading the path will have this many seconds later.
    pub head_lead_s: f32,
    /// Fraction of that future turn the head shows (1 = all of it).
    pub head_gain: f32,
    /// The torso leads the path by this many seconds.
    pub torso_lead_s: f32,
    pub torso_gain: f32,
    /// Before starting to walk the body leans forward this long ahead (s), by this angle (rad).
    pub start_lead_s: f32,
    pub start_lean_rad: f32,
    /// Before stopping the steps shorten, starting this long ahead (s), by up to this share.
    pub stop_lead_s: f32,
    pub stop_shortening: f32,
    /// Random glances of the head unrelated to intent (rad, amplitude of a slow sway with a
    /// period of 4-9 s per person).
    pub glance_rad: f32,
    /// People differ: each person's lead times are scaled by a factor uniform in
    /// [1 - spread, 1 + spread].
    pub lead_spread: f32,
}

impl GaitConfig {
    /// The control setting: every lead and amplitude zero, so pose carries no information
    /// about the future beyond what position and velocity already show.
    pub fn control() -> GaitConfig {
        GaitConfig {
            head_lead_s: 0.0,
            head_gain: 0.0,
            torso_lead_s: 0.0,
            torso_gain: 0.0,
            start_lead_s: 0.0,
            start_lean_rad: 0.0,
            stop_lead_s: 0.0,
            stop_shortening: 0.0,
            glance_rad: GaitConfig::default().glance_rad,
            lead_spread: GaitConfig::default().lead_spread,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RobotConfig {
    pub max_speed: f32,
    pub max_turn_rate: f32,
    pub max_accel: f32,
    pub max_turn_accel: f32,
    /// Planner horizon (s) and candidate counts over speed and turn rate.
    pub horizon_s: f32,
    /// How far (s) the expert foresees each person's true path; beyond it, it extrapolates
    /// their velocity at that point. A human operator anticipates what a person's body
    /// shows, not their whole future: with this at the head's lead (`gait.head_lead_s`,
    /// about 1 s), what moves the expert can be read from pose and path at the time.
    /// The whole horizon (3 s) makes the expert know what nobody could see coming, which
    /// no model can learn (docs/dataset.md, "Do the people matter?"). A robot setting, not
    /// a gait one: the control world, whose leads are zero, keeps the same paths.
    #[serde(default = "foresight_before_it_existed")]
    pub foresight_s: f32,
    pub speed_samples: usize,
    pub turn_samples: usize,
    /// Personal space (Gaussian sigma, m) in front of, behind and beside a person; the
    /// front grows with the person's speed by `front_per_speed` m per m/s.
    pub space_front: f32,
    pub space_back: f32,
    pub space_side: f32,
    pub front_per_speed: f32,
    /// Cost weights.
    pub w_progress: f32,
    pub w_track: f32,
    pub w_social: f32,
    pub w_smooth: f32,
    pub w_wall: f32,
    /// Operator noise on the turn rate (rad/s) and speed (m/s), Ornstein-Uhlenbeck, 1 s.
    pub noise_turn: f32,
    pub noise_speed: f32,
    /// Robot body radius (m).
    pub radius: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CameraConfig {
    /// Height of the optical centre above the ground (m).
    pub height_m: f32,
    /// Pitch (rad, negative looks down).
    pub pitch_rad: f32,
    /// Horizontal field of view (degrees).
    pub hfov_deg: f32,
    pub width: usize,
    pub height: usize,
}

/// Colours and textures of the rendered world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LookConfig {
    /// Ground tile colours (two alternating RGB colours) and tile size (m).
    pub ground_a: [u8; 3],
    pub ground_b: [u8; 3],
    pub tile_m: f32,
    pub wall: [u8; 3],
    pub box_color: [u8; 3],
    pub sky_top: [u8; 3],
    pub sky_horizon: [u8; 3],
    /// Clothing palette name: "base" or "ood".
    pub palette: String,
    /// Render people with 2x2 supersampling (smoother edges; the static scene is shaded
    /// once per pixel either way).
    pub supersample: bool,
    /// Per-episode variation: every colour is scaled per channel by a factor in
    /// [1 - jitter, 1 + jitter] and the tile size by one in the same range.
    pub jitter: f32,
}

impl Default for GenConfig {
    fn default() -> Self {
        GenConfig {
            sim_dt: 0.05,
            rate_hz: 4.0,
            t_obs: 6,
            t_pred: 12,
            max_humans: 10,
            episode_seconds: 60.0,
            window_stride: 3,
            goal_distance_m: 15.0,
            filter: FilterConfig::default(),
            layouts: vec![
                LayoutKind::Plaza,
                LayoutKind::Corridor,
                LayoutKind::Intersection,
                LayoutKind::Doorway,
            ],
            layout: LayoutConfig::default(),
            crowd: CrowdConfig::default(),
            gait: GaitConfig::default(),
            robot: RobotConfig::default(),
            camera: CameraConfig::default(),
            look: LookConfig::default(),
        }
    }
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            human_range_m: 15.0,
            min_heading_change_rad: 0.10,
            require_full_goal: true,
        }
    }
}

impl Default for LayoutConfig {
    fn default() -> Self {
        LayoutConfig {
            plaza_size_m: [22.0, 32.0],
            corridor_width_m: [3.5, 5.5],
            corridor_length_m: [22.0, 32.0],
            intersection_width_m: [4.0, 7.0],
            room_size_m: [11.0, 15.0],
            door_width_m: [1.6, 2.6],
            boxes: [2, 6],
            wall_height_m: 2.6,
        }
    }
}

impl Default for CrowdConfig {
    fn default() -> Self {
        CrowdConfig {
            // A crowded campus (SCAND), set with the stops and standing groups below so
            // that people move the expert in half of the samples and their pose leads
            // their path in most of those (docs/dataset.md, "Do the people matter?").
            density_per_100m2: 4.5,
            min_people: 6,
            max_people: 40,
            group_prob: 0.3,
            stop_prob: 0.4,
            stop_seconds: [1.5, 5.0],
            standing_share: 0.25,
            speed_mean: 1.3,
            speed_std: 0.2,
            tau: 0.5,
            person_a: 2.1,
            person_b: 0.3,
            wall_a: 10.0,
            wall_b: 0.2,
            anisotropy: 0.4,
        }
    }
}

impl Default for GaitConfig {
    fn default() -> Self {
        GaitConfig {
            head_lead_s: 1.0,
            head_gain: 1.0,
            torso_lead_s: 0.5,
            torso_gain: 0.8,
            start_lead_s: 0.6,
            start_lean_rad: 0.22,
            stop_lead_s: 1.0,
            stop_shortening: 0.6,
            glance_rad: 0.2,
            lead_spread: 0.4,
        }
    }
}

/// A manifest written before `foresight_s` existed: the expert foresaw its whole horizon.
fn foresight_before_it_existed() -> f32 {
    RobotConfig::default().horizon_s
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            max_speed: humain_schema::robot::MAX_SPEED,
            max_turn_rate: humain_schema::robot::MAX_TURN_RATE,
            max_accel: humain_schema::robot::MAX_ACCEL,
            max_turn_accel: humain_schema::robot::MAX_TURN_ACCEL,
            horizon_s: 3.0,
            foresight_s: 1.0,
            speed_samples: 7,
            turn_samples: 11,
            space_front: 1.0,
            space_back: 0.6,
            space_side: 0.55,
            front_per_speed: 0.6,
            w_progress: 1.0,
            w_track: 0.6,
            w_social: 4.0,
            w_smooth: 0.4,
            w_wall: 8.0,
            noise_turn: 0.06,
            noise_speed: 0.04,
            radius: 0.3,
        }
    }
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            height_m: 0.6,
            pitch_rad: -0.05,
            hfov_deg: 90.0,
            width: 96,
            height: 96,
        }
    }
}

impl Default for LookConfig {
    fn default() -> Self {
        LookConfig {
            ground_a: [150, 146, 138],
            ground_b: [118, 114, 108],
            tile_m: 1.0,
            wall: [196, 186, 170],
            box_color: [96, 122, 88],
            sky_top: [110, 160, 220],
            sky_horizon: [200, 220, 235],
            palette: "base".into(),
            supersample: true,
            jitter: 0.12,
        }
    }
}

impl LookConfig {
    /// This look with per-episode colour and texture variation drawn from `rng`.
    pub fn jittered(&self, rng: &mut humain_schema::rng::Rng) -> LookConfig {
        let j = self.jitter.clamp(0.0, 0.9);
        let mut c = self.clone();
        for col in [
            &mut c.ground_a,
            &mut c.ground_b,
            &mut c.wall,
            &mut c.box_color,
            &mut c.sky_top,
            &mut c.sky_horizon,
        ] {
            for ch in col.iter_mut() {
                *ch = (*ch as f32 * rng.range(1.0 - j, 1.0 + j))
                    .round()
                    .clamp(0.0, 255.0) as u8;
            }
        }
        c.tile_m *= rng.range(1.0 - j, 1.0 + j);
        c
    }
}

impl GenConfig {
    /// The preset of a split: `train` and `test` use the default, `ood` the shifted one.
    pub fn for_split(split: Split) -> GenConfig {
        match split {
            Split::Ood => GenConfig::ood(),
            _ => GenConfig::default(),
        }
    }

    /// The shifted distribution (like the paper's Scout Mini set): a lower camera with a
    /// narrower field of view, other colours and textures, denser crowds, layouts in other
    /// proportions.
    pub fn ood() -> GenConfig {
        let mut c = GenConfig::default();
        c.camera.height_m = 0.35;
        c.camera.hfov_deg = 70.0;
        c.camera.pitch_rad = 0.0;
        c.crowd.density_per_100m2 = 6.0;
        c.crowd.max_people = 60;
        c.layout.plaza_size_m = [34.0, 44.0];
        c.layout.corridor_width_m = [2.6, 3.4];
        c.layout.corridor_length_m = [30.0, 40.0];
        c.layout.intersection_width_m = [3.0, 4.0];
        c.layout.room_size_m = [8.0, 10.0];
        c.layout.door_width_m = [1.2, 1.6];
        c.look = LookConfig {
            ground_a: [92, 104, 84],
            ground_b: [70, 80, 66],
            tile_m: 0.6,
            wall: [150, 160, 180],
            box_color: [160, 96, 70],
            sky_top: [150, 150, 160],
            sky_horizon: [210, 205, 200],
            palette: "ood".into(),
            supersample: true,
            jitter: 0.12,
        };
        c
    }

    /// Simulation steps per data frame.
    pub fn steps_per_frame(&self) -> usize {
        ((1.0 / self.rate_hz) / self.sim_dt).round().max(1.0) as usize
    }

    /// Checks the parameters: an `Invalid` error whose message names the field.
    pub fn validate(&self) -> humain_schema::Result<()> {
        self.check().map_err(humain_schema::Error::Invalid)
    }

    fn check(&self) -> Result<(), String> {
        let pos = |v: f32, n: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("config: `{n}` must be a positive number, got {v}"))
            }
        };
        pos(self.sim_dt, "sim_dt")?;
        pos(self.rate_hz, "rate_hz")?;
        if self.sim_dt > 0.05 + 1e-6 {
            return Err(format!(
                "config: `sim_dt` must be 0.05 s or finer, got {}",
                self.sim_dt
            ));
        }
        use humain_schema::limits as lim;
        // The episode is simulated step by step: a tiny step is an endless (and, for the
        // arrays of every step, unbounded) simulation.
        if self.sim_dt < lim::MIN_SIM_DT {
            return Err(format!(
                "config: `sim_dt` must be in [{}, 0.05] s, got {}",
                lim::MIN_SIM_DT,
                self.sim_dt
            ));
        }
        // The expert rolls out every (speed, turn) pair: none is no expert, and each count
        // multiplies its time.
        for (n, v) in [
            ("robot.speed_samples", self.robot.speed_samples),
            ("robot.turn_samples", self.robot.turn_samples),
        ] {
            if !(1..=lim::MAX_EXPERT_SAMPLES).contains(&v) {
                return Err(format!(
                    "config: `{n}` must be in 1..={}, got {v}",
                    lim::MAX_EXPERT_SAMPLES
                ));
            }
        }
        // The goal is the point this far along the robot's path: a negative distance is no
        // goal, and one beyond the coordinate limit is never reached.
        if !(self.goal_distance_m > 0.0 && self.goal_distance_m <= lim::MAX_COORDINATE) {
            return Err(format!(
                "config: `goal_distance_m` must be in (0, {}] m, got {}",
                lim::MAX_COORDINATE,
                self.goal_distance_m
            ));
        }
        if self.t_obs < 1 || self.t_pred < 1 || self.max_humans < 1 {
            return Err("config: `t_obs`, `t_pred` and `max_humans` must be at least 1".into());
        }
        for (n, v, max) in [
            ("t_obs", self.t_obs, lim::MAX_FRAMES),
            ("t_pred", self.t_pred, lim::MAX_HORIZON),
            ("max_humans", self.max_humans, lim::MAX_HUMANS),
            ("camera.width", self.camera.width, lim::MAX_IMAGE),
            ("camera.height", self.camera.height, lim::MAX_IMAGE),
            ("crowd.max_people", self.crowd.max_people, lim::MAX_PEOPLE),
        ] {
            if v > max {
                return Err(format!("config: `{n}` {v} is above its limit {max}"));
            }
        }
        if self.crowd.min_people > self.crowd.max_people {
            return Err(format!(
                "config: `crowd.min_people` {} is above `crowd.max_people` {}",
                self.crowd.min_people, self.crowd.max_people
            ));
        }
        if !(self.episode_seconds.is_finite()
            && self.episode_seconds > 0.0
            && self.episode_seconds <= lim::MAX_EPISODE_SECONDS)
        {
            return Err(format!(
                "config: `episode_seconds` must be in (0, {}], got {}",
                lim::MAX_EPISODE_SECONDS,
                self.episode_seconds
            ));
        }
        if self.rate_hz > lim::MAX_RATE_HZ {
            return Err(format!(
                "config: `rate_hz` {} is above its limit {}",
                self.rate_hz,
                lim::MAX_RATE_HZ
            ));
        }
        if self.window_stride < 1 {
            return Err("config: `window_stride` must be at least 1".into());
        }
        if self.layouts.is_empty() {
            return Err("config: `layouts` must name at least one layout".into());
        }
        pos(self.camera.hfov_deg, "camera.hfov_deg")?;
        if self.camera.hfov_deg >= 170.0 {
            return Err("config: `camera.hfov_deg` must be below 170".into());
        }
        if self.camera.width < 8 || self.camera.height < 8 {
            return Err("config: camera image must be at least 8x8".into());
        }
        pos(self.camera.height_m, "camera.height_m")?;
        pos(self.robot.max_speed, "robot.max_speed")?;
        // The expert's horizon sizes the crowd's simulation (it must run that far past the
        // last frame) and its speed the route: bounded, like every size from a file.
        if !(self.robot.horizon_s > 0.0 && self.robot.horizon_s <= 10.0) {
            return Err(format!(
                "config: `robot.horizon_s` must be in (0, 10] s, got {}",
                self.robot.horizon_s
            ));
        }
        if self.robot.max_speed > 10.0 {
            return Err(format!(
                "config: `robot.max_speed` must be at most 10 m/s, got {}",
                self.robot.max_speed
            ));
        }
        pos(self.crowd.tau, "crowd.tau")?;
        let frames = (self.episode_seconds * self.rate_hz) as usize;
        if frames < self.t_obs + self.t_pred + 1 {
            return Err(format!(
                "config: `episode_seconds` too short for t_obs + t_pred = {} frames",
                self.t_obs + self.t_pred
            ));
        }
        for (n, v) in [
            ("gait.head_lead_s", self.gait.head_lead_s),
            ("gait.torso_lead_s", self.gait.torso_lead_s),
            ("gait.start_lead_s", self.gait.start_lead_s),
            ("gait.stop_lead_s", self.gait.stop_lead_s),
            ("robot.foresight_s", self.robot.foresight_s),
        ] {
            if !(v.is_finite() && (0.0..=5.0).contains(&v)) {
                return Err(format!("config: `{n}` must be in [0, 5] s, got {v}"));
            }
        }
        // Every other number: a value beyond f32 (1e308) reads as infinity, which the
        // dataset's manifest would store as null, a config nothing reads back.
        let all = serde_json::to_value(self).map_err(|e| e.to_string())?;
        if let Some(key) = non_finite(&all, "") {
            return Err(format!("config: `{key}` must be a finite number"));
        }
        Ok(())
    }
}

/// The dotted path of the first number of `v` that JSON cannot hold (serde_json writes a
/// non-finite float as null; the config has no null of its own).
fn non_finite(v: &serde_json::Value, at: &str) -> Option<String> {
    match v {
        serde_json::Value::Null => Some(at.to_string()),
        serde_json::Value::Object(m) => m.iter().find_map(|(k, c)| {
            let path = if at.is_empty() {
                k.clone()
            } else {
                format!("{at}.{k}")
            };
            non_finite(c, &path)
        }),
        serde_json::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, c)| non_finite(c, &format!("{at}.{i}"))),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_past_their_limits_and_min_above_max_are_refused_by_name() {
        let ok = GenConfig::default();
        ok.validate().unwrap();
        type Edit = fn(&mut GenConfig);
        let cases: [(&str, Edit); 17] = [
            ("`t_obs` 18446744073709551615 is above", |c| {
                c.t_obs = usize::MAX
            }),
            ("`crowd.max_people` 1000000000 is above", |c| {
                c.crowd.max_people = 1_000_000_000
            }),
            ("`crowd.min_people` 9 is above `crowd.max_people` 3", |c| {
                c.crowd.min_people = 9;
                c.crowd.max_people = 3;
            }),
            ("`episode_seconds` must be in", |c| c.episode_seconds = 1e30),
            ("`episode_seconds` must be in", |c| {
                c.episode_seconds = f32::NAN
            }),
            ("`camera.width` 100000 is above", |c| {
                c.camera.width = 100_000
            }),
            // 2.4e10 simulation steps of a 12 s episode.
            ("`sim_dt` must be in [0.001, 0.05] s", |c| c.sim_dt = 1e-9),
            // No candidate for the expert; a trillion of them.
            ("`robot.speed_samples` must be in 1..=64, got 0", |c| {
                c.robot.speed_samples = 0
            }),
            ("`robot.speed_samples` must be in 1..=64", |c| {
                c.robot.speed_samples = 1_000_000_000_000
            }),
            ("`robot.turn_samples` must be in 1..=64", |c| {
                c.robot.turn_samples = 1 << 32
            }),
            ("`goal_distance_m` must be in (0, 100000] m, got -1", |c| {
                c.goal_distance_m = -1.0
            }),
            ("`goal_distance_m` must be in", |c| {
                c.goal_distance_m = f32::NAN
            }),
            // 1e308 in a file reads as infinity.
            ("`crowd.density_per_100m2` must be a finite number", |c| {
                c.crowd.density_per_100m2 = f32::INFINITY
            }),
            // 2^32 s: a crowd simulation of 2e12 bytes.
            (
                "`robot.horizon_s` must be in (0, 10] s, got 4294967300",
                |c| c.robot.horizon_s = 4294967296.0,
            ),
            ("`robot.max_speed` must be at most 10 m/s", |c| {
                c.robot.max_speed = 1e9
            }),
            ("`robot.foresight_s` must be in [0, 5] s, got 9", |c| {
                c.robot.foresight_s = 9.0
            }),
            ("`robot.foresight_s` must be in [0, 5] s, got NaN", |c| {
                c.robot.foresight_s = f32::NAN
            }),
        ];
        for (want, edit) in cases {
            let mut c = ok.clone();
            edit(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(want), "{want} not in: {e}");
        }
    }

    /// A manifest written before the foresight existed reads as what made it: an expert
    /// that foresaw the people over its whole horizon.
    #[test]
    fn a_config_without_a_foresight_is_the_old_whole_horizon_one() {
        let mut v = serde_json::to_value(GenConfig::default()).unwrap();
        v["robot"].as_object_mut().unwrap().remove("foresight_s");
        let old: GenConfig = serde_json::from_value(v).unwrap();
        assert_eq!(old.robot.foresight_s, old.robot.horizon_s);
        assert_eq!(GenConfig::default().robot.foresight_s, 1.0);
    }
}
