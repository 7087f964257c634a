//! One episode of the world: a layout, a crowd, the expert's drive, everything sampled at
//! the data rate, and the windows (samples) that pass the paper's filter.

use crate::camera::Camera;
use crate::config::{GenConfig, LookConfig, Split};
use crate::expert::{self, RobotState};
use crate::gait::{self, Pose};
use crate::layout::Layout;
use crate::pedestrians::{self, CrowdTrack};
use crate::render::{self, Figure, Frame, Outfit};
use humain_schema::geom::{wrap, V2};
use humain_schema::labels::{goal_frame, heading_change, reaches};
use humain_schema::rng::{derive_seed, Rng};
use humain_schema::skeleton::{kp, J};

/// A simulated episode at the data rate (F frames, K people), in world coordinates.
pub struct Episode {
    pub layout: Layout,
    /// Colours and textures of this episode (the config's look with per-episode jitter).
    pub look: LookConfig,
    pub frames: usize,
    /// F x (x, y, yaw)
    pub robot: Vec<[f32; 3]>,
    /// F, m/s
    pub robot_speed: Vec<f32>,
    /// F x K poses.
    pub poses: Vec<Vec<Pose>>,
    /// K: clothing bits for the renderer.
    pub looks: Vec<u32>,
    /// F x K, 1 when the person is in the scene.
    pub present: Vec<Vec<u8>>,
    /// Candidate windows kept by the filter: (t0, goal frame).
    pub samples: Vec<(usize, usize)>,
}

impl Episode {
    pub fn humans(&self) -> usize {
        self.looks.len()
    }

    /// Number of present humans within `range` of the robot at frame f.
    pub fn humans_within(&self, f: usize, range: f32) -> usize {
        let r = self.robot[f];
        (0..self.humans())
            .filter(|&k| {
                let p = self.poses[f][k].kp[kp::PELVIS];
                self.present[f][k] == 1
                    && ((p.x - r[0]).powi(2) + (p.y - r[1]).powi(2)).sqrt() <= range
            })
            .count()
    }

    /// The camera at frame f.
    pub fn camera(&self, cfg: &GenConfig, f: usize) -> Camera {
        let r = self.robot[f];
        Camera::new(&cfg.camera, r[0], r[1], r[2])
    }

    /// Renders frame f.
    pub fn render(&self, cfg: &GenConfig, f: usize) -> Frame {
        let cam = self.camera(cfg, f);
        let figures: Vec<Figure> = (0..self.humans())
            .filter(|&k| self.present[f][k] == 1)
            .map(|k| Figure {
                id: k as u16,
                pose: &self.poses[f][k],
                outfit: Outfit::from_look(self.looks[k], &self.look.palette),
            })
            .collect();
        render::render(&cam, &self.layout, &self.look, &figures)
    }
}

/// The seed of episode `index` of a split: splits never share an episode seed.
pub fn episode_seed(seed: u64, split: Split, index: usize) -> u64 {
    derive_seed(seed, &[split.tag(), index as u64])
}

/// Simulates one episode; None when the layout gives no usable route.
pub fn simulate(cfg: &GenConfig, seed: u64) -> Option<Episode> {
    simulate_keeping(cfg, seed, false).map(|(ep, _)| ep)
}

/// What the simulation knows beyond the episode's labels, for replays of the expert
/// (`people_matter.rs`).
pub struct Inside {
    pub route: expert::Route,
    /// The expert and its random stream before the first simulation step of each frame.
    pub expert: Vec<(expert::Expert, Rng)>,
    /// The people as they moved (the second pass), at every simulation step.
    pub crowd: CrowdTrack,
    /// The futures the expert planned on (the first pass: the people without the robot).
    pub intended: CrowdTrack,
    /// Their path headings and gait state at every simulation step.
    pub headings: Vec<Vec<f32>>,
    pub gait: gait::Gait,
}

/// [`simulate`], also returning [`Inside`] when `keep` is set. The episode is the same.
pub fn simulate_keeping(
    cfg: &GenConfig,
    seed: u64,
    keep: bool,
) -> Option<(Episode, Option<Inside>)> {
    let mut rng = Rng::new(seed);
    let kind = cfg.layouts[rng.below(cfg.layouts.len())];
    let layout = Layout::build(kind, &cfg.layout, &mut rng);
    let look = cfg.look.jittered(&mut rng);
    let spf = cfg.steps_per_frame();
    let frames_max = (cfg.episode_seconds * cfg.rate_hz) as usize;
    let g = &cfg.gait;
    let lead_steps = ((g
        .head_lead_s
        .max(g.torso_lead_s)
        .max(g.start_lead_s)
        .max(g.stop_lead_s)
        + cfg.robot.horizon_s
        + 1.0)
        / cfg.sim_dt)
        .ceil() as usize;
    let sim_steps = frames_max * spf + lead_steps;
    let people = pedestrians::spawn(&layout, cfg, &mut rng);
    let route = expert::plan_route(&layout, cfg.robot.max_speed * cfg.episode_seconds, &mut rng)?;
    // Two passes: the expert plans on the futures people intend (their motion without the
    // robot: the operator's anticipation), then people move again, also giving way to the
    // robot's actual path. Labels come from the second pass.
    let intended: CrowdTrack = pedestrians::simulate(&layout, people.clone(), cfg, sim_steps, None);
    let (drive, kept): (Vec<RobotState>, _) = expert::drive_keeping(
        &layout,
        &route,
        &intended,
        &cfg.robot,
        cfg.sim_dt,
        frames_max * spf,
        if keep { spf } else { 0 },
        &mut rng,
    );
    let robot_path: Vec<V2> = (0..sim_steps)
        .map(|s| drive[s.min(drive.len() - 1)].pos)
        .collect();
    let crowd = pedestrians::simulate(&layout, people, cfg, sim_steps, Some(&robot_path));
    let frames = drive.len().div_ceil(spf);
    if frames < cfg.t_obs + cfg.t_pred + 1 {
        return None;
    }
    let headings = gait::path_headings(&crowd);
    let gait = gait::integrate_gait(&crowd, g);
    let k_n = crowd.people.len();
    // Head glances unrelated to intent: a slow sinusoid per person.
    let glance_params: Vec<(f32, f32)> = crowd
        .people
        .iter()
        .map(|p| {
            let period = 4.0 + ((p.look >> 20) % 50) as f32 / 10.0;
            let phase = ((p.look >> 8) % 628) as f32 / 100.0;
            (period, phase)
        })
        .collect();
    let mut robot = Vec::with_capacity(frames);
    let mut robot_speed = Vec::with_capacity(frames);
    let mut poses = Vec::with_capacity(frames);
    for f in 0..frames {
        let s = f * spf;
        let st = drive[s];
        robot.push([st.pos.x, st.pos.y, st.yaw]);
        robot_speed.push(st.v);
        let t = s as f32 * cfg.sim_dt;
        poses.push(
            (0..k_n)
                .map(|i| {
                    let (per, ph) = glance_params[i];
                    let glance = g.glance_rad * (std::f32::consts::TAU * t / per + ph).sin();
                    gait::pose(&crowd, &headings, &gait, g, glance, s, i)
                })
                .collect::<Vec<_>>(),
        );
    }
    let present = vec![vec![1u8; k_n]; frames];
    let mut ep = Episode {
        layout,
        look,
        frames,
        robot,
        robot_speed,
        poses,
        looks: crowd.people.iter().map(|p| p.look).collect(),
        present,
        samples: Vec::new(),
    };
    let mut t0 = cfg.t_obs - 1;
    while t0 + cfg.t_pred < frames {
        let first = t0 + 1 - cfg.t_obs;
        let near = ep.humans_within(t0, cfg.filter.human_range_m) > 0;
        let turn = heading_change(&ep.robot, first, t0 + cfg.t_pred);
        let goal = goal_frame(&ep.robot, t0, cfg.goal_distance_m);
        let full_goal = reaches(&ep.robot, t0, goal, cfg.goal_distance_m);
        if near
            && turn > cfg.filter.min_heading_change_rad
            && (full_goal || !cfg.filter.require_full_goal)
        {
            ep.samples.push((t0, goal));
        }
        t0 += cfg.window_stride;
    }
    let inside = keep.then_some(Inside {
        route,
        expert: kept,
        crowd,
        intended,
        headings,
        gait,
    });
    Some((ep, inside))
}

/// Whether person k is visible at frame f: the pixel under their projected pelvis shows them.
pub fn visible_in(frame: &Frame, cam: &Camera, pose: &Pose, k: usize) -> bool {
    match cam.project(pose.kp[kp::PELVIS]) {
        Some((u, v, _)) => frame.id_at(u, v) == Some(k as u16 + 1),
        None => false,
    }
}

/// Flattens the poses of frame range into (F x K x J x 3) keypoints, (F x K x 2) positions and
/// (F x K) facings.
pub fn label_arrays(ep: &Episode) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let k_n = ep.humans();
    let mut kpts = Vec::with_capacity(ep.frames * k_n * J * 3);
    let mut pos = Vec::with_capacity(ep.frames * k_n * 2);
    let mut facing = Vec::with_capacity(ep.frames * k_n);
    for f in 0..ep.frames {
        for k in 0..k_n {
            let p = &ep.poses[f][k];
            for j in 0..J {
                kpts.extend_from_slice(&[p.kp[j].x, p.kp[j].y, p.kp[j].z]);
            }
            pos.extend_from_slice(&[p.kp[kp::PELVIS].x, p.kp[kp::PELVIS].y]);
            facing.push(wrap(p.torso_yaw));
        }
    }
    (kpts, pos, facing)
}
