//! Whether the people change what the expert does, and whether their pose shows it first
//! (`shared/spec/world.md`, item 8). Without both, the paper's question ("is body language
//! useful?") has nothing to find in the data.
//!
//! For each sample (a window ending at t0):
//! - **People move the expert** when the expert, replayed from its state at t0 with the
//!   same operator noise but with nobody in the world, ends up more than [`MOVED_M`] from
//!   its real future at some frame of the horizon (a counterfactual).
//! - **Pose leads path** (asked of the samples the people move) when some person near the
//!   robot (within [`NEAR_M`] of its real or its people-free future) shows at t0, in the
//!   pose, a change of motion that their path shows only [`POSE_LEAD_S`] or more later:
//!   a head or torso already turned toward a heading the path takes later, a lean and
//!   first step before walking off, or shortened steps before stopping.
//! - **Intent moves the expert** (asked of the same samples) when the expert, replayed
//!   from t0 foreseeing each person only by their constant-velocity extrapolation from t0
//!   (all that their last velocity tells), ends up more than [`MOVED_M`] from its real
//!   future. Only there can anything beyond the path, body language included, change the
//!   plan.
//! - **What is at stake**, as ADEs from the real future to replays that foresee the people
//!   less well (nobody, constant velocity, along their heads' heading, their true path as
//!   far as their heads lead): what ignoring them, reading their velocity, or reading
//!   their heads crudely or perfectly would cost a planner.
//!
//! In the control world (every lead zero) the pose shows nothing ahead, so the pose share
//! is zero there by construction.

use crate::config::{GenConfig, Split};
use crate::episode::{self, Episode, Inside};
use crate::expert;
use crate::gait::lead_factor;
use crate::pedestrians::CrowdTrack;
use humain_schema::geom::{wrap, V2};
use humain_schema::Result;
use rayon::prelude::*;
use serde::Serialize;

/// A future that moves by more than this (m) without the people was moved by them.
pub const MOVED_M: f32 = 0.3;
/// The pose must show a change at least this long (s) before the path does.
pub const POSE_LEAD_S: f32 = 0.5;
/// People within this distance (m) of the robot's future are the ones it deals with.
pub const NEAR_M: f32 = 3.0;
/// A turn shows once the heading is this far (rad, 10 degrees) from where it was.
const TURN_RAD: f32 = 0.175;
/// Walking means faster than this (m/s), as in the gait model.
const WALKING_MPS: f32 = 0.3;

/// The counts and ADE sums over a set of samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PeopleMatter {
    /// Samples measured.
    pub samples: usize,
    /// Of those, samples whose future the people moved.
    pub moved: usize,
    /// Of those moved, samples where a nearby person's pose led their path.
    pub pose_leads: usize,
    /// Of those moved, samples whose future also moves when the expert foresees the people
    /// only at constant velocity from t0.
    pub intent_moves: usize,
    /// Sums over the samples of [`SampleAnswer::people_ade_m`], `intent_ade_m`,
    /// `pose_ade_m` and `lead_known_ade_m`.
    pub people_ade_sum: f64,
    pub intent_ade_sum: f64,
    pub pose_ade_sum: f64,
    pub lead_known_ade_sum: f64,
}

impl PeopleMatter {
    /// Share of samples whose future the people move.
    pub fn moved_share(&self) -> f64 {
        self.moved as f64 / self.samples.max(1) as f64
    }
    /// Share of the moved samples where pose leads path.
    pub fn pose_lead_share(&self) -> f64 {
        self.pose_leads as f64 / self.moved.max(1) as f64
    }
    /// Share of the moved samples where the people's intent beyond constant velocity moves
    /// the expert.
    pub fn intent_share(&self) -> f64 {
        self.intent_moves as f64 / self.moved.max(1) as f64
    }
    /// Mean of [`SampleAnswer::people_ade_m`]: the ADE (m) lost by ignoring the people.
    pub fn people_ade_m(&self) -> f64 {
        self.people_ade_sum / self.samples.max(1) as f64
    }
    /// Mean of [`SampleAnswer::intent_ade_m`]: the ADE (m) lost by foreseeing the people
    /// at constant velocity.
    pub fn intent_ade_m(&self) -> f64 {
        self.intent_ade_sum / self.samples.max(1) as f64
    }
    /// Mean of [`SampleAnswer::pose_ade_m`].
    pub fn pose_ade_m(&self) -> f64 {
        self.pose_ade_sum / self.samples.max(1) as f64
    }
    /// Mean of [`SampleAnswer::lead_known_ade_m`].
    pub fn lead_known_ade_m(&self) -> f64 {
        self.lead_known_ade_sum / self.samples.max(1) as f64
    }
    fn add(self, o: PeopleMatter) -> PeopleMatter {
        PeopleMatter {
            samples: self.samples + o.samples,
            moved: self.moved + o.moved,
            pose_leads: self.pose_leads + o.pose_leads,
            intent_moves: self.intent_moves + o.intent_moves,
            people_ade_sum: self.people_ade_sum + o.people_ade_sum,
            intent_ade_sum: self.intent_ade_sum + o.intent_ade_sum,
            pose_ade_sum: self.pose_ade_sum + o.pose_ade_sum,
            lead_known_ade_sum: self.lead_known_ade_sum + o.lead_known_ade_sum,
        }
    }
}

/// One sample's answers.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SampleAnswer {
    /// The people moved the expert's future.
    pub moved: bool,
    /// A nearby person's pose led their path (only asked when moved).
    pub pose_leads: bool,
    /// Foreseeing the people at constant velocity also moved it (only asked when moved).
    pub intent_moves: bool,
    /// Mean distance (m) over the horizon from the real future to the people-free one,
    /// and to the one foreseeing the people at constant velocity: the ADE a planner would
    /// lose by ignoring the people, and by reading nothing of them but their paths' last
    /// velocity.
    pub people_ade_m: f32,
    pub intent_ade_m: f32,
    /// The same to the future that foresees the walking people along their head's
    /// heading (what their pose tells of their turns): below `intent_ade_m` by what
    /// reading the pose could gain over constant velocity.
    pub pose_ade_m: f32,
    /// The same to the future that knows each person's true path for as long as their
    /// head leads it: below `intent_ade_m` by the most any reading of the head could gain.
    pub lead_known_ade_m: f32,
}

/// The people as a reader of their paths alone would foresee them: from step `s0` on, each
/// keeps their position and velocity of `s0`.
fn constant_velocity_from(track: &CrowdTrack, s0: usize, len: usize) -> CrowdTrack {
    let s = s0.min(track.pos.len() - 1);
    extrapolated(track, s0, len, |i| (s, track.vel[s][i]))
}

/// The people as the best reader of their heads could foresee them: each person's true
/// path for as long as their head leads it (`head_lead_s`, scaled by their lead factor;
/// none where the head shows nothing), then constant velocity from there. An upper bound
/// on what the head tells of the future, whatever the reader.
fn head_lead_known_from(cfg: &GenConfig, inside: &Inside, s0: usize, len: usize) -> CrowdTrack {
    let (track, g) = (&inside.crowd, &cfg.gait);
    let last = track.pos.len() - 1;
    extrapolated(track, s0, len, |i| {
        let lead = if g.head_gain > 0.0 {
            g.head_lead_s * lead_factor(track.people[i].look, g)
        } else {
            0.0
        };
        let from = (s0 + (lead / track.dt).round() as usize).min(last);
        (from, track.vel[from][i])
    })
}

/// The people as a reader of their bodies would foresee them: walking at their speed of
/// `s0` toward where their head points (its turn toward the heading the path takes later,
/// as the gait model makes it, without the glances); standing people stay.
fn pose_heading_from(cfg: &GenConfig, inside: &Inside, s0: usize, len: usize) -> CrowdTrack {
    let (track, h, g) = (&inside.crowd, &inside.headings, &cfg.gait);
    let steps = track.pos.len();
    let s0c = s0.min(steps - 1);
    extrapolated(track, s0, len, |i| {
        let v = track.vel[s0c][i];
        if v.norm() <= WALKING_MPS {
            return (s0c, v);
        }
        let factor = lead_factor(track.people[i].look, g);
        let ahead =
            h[(s0c + (g.head_lead_s * factor / track.dt).round() as usize).min(steps - 1)][i];
        // The head's turn away from the path heading, applied to the velocity.
        let turn = g.head_gain * wrap(ahead - h[s0c][i]);
        if turn == 0.0 {
            return (s0c, v);
        }
        let (sin, cos) = turn.sin_cos();
        let turned = V2 {
            x: cos * v.x - sin * v.y,
            y: sin * v.x + cos * v.y,
        };
        (s0c, turned)
    })
}

/// Steps `s0 ..= s0 + len` of `track` (fewer at its end; step `s0` is the window's 0),
/// except that each person i, with `(from, v) = plan(i)` (`from` >= `s0`, in the track's
/// steps), moves after step `from` from their position there at the constant velocity v.
/// A replay reads only that far ahead, so it copies no more of the track than that.
fn extrapolated(
    track: &CrowdTrack,
    s0: usize,
    len: usize,
    plan: impl Fn(usize) -> (usize, V2),
) -> CrowdTrack {
    let last = track.pos.len() - 1;
    let window = s0.min(last)..=(s0 + len).min(last);
    let mut cv = CrowdTrack {
        people: track.people.clone(),
        pos: track.pos[window.clone()].to_vec(),
        vel: track.vel[window.clone()].to_vec(),
        stand_facing: track.stand_facing[window].to_vec(),
        dt: track.dt,
    };
    let first = s0.min(last);
    for i in 0..track.people.len() {
        let (from, v) = plan(i);
        for w in (from + 1).saturating_sub(first)..cv.pos.len() {
            let t = (w + first - from) as f32 * track.dt;
            cv.pos[w][i] = track.pos[from][i] + v * t;
            cv.vel[w][i] = v;
            cv.stand_facing[w][i] = track.stand_facing[from][i];
        }
    }
    cv
}

/// One sample's answers.
pub fn sample(cfg: &GenConfig, ep: &Episode, inside: &Inside, t0: usize) -> SampleAnswer {
    let spf = cfg.steps_per_frame();
    let s0 = t0 * spf;
    let nobody = CrowdTrack::empty(cfg.sim_dt);
    let (e, rng) = &inside.expert[t0];
    let steps = cfg.t_pred * spf;
    // The foreseen crowds are windows from s0 (their step 0) as far as the replay reads.
    let len = steps + expert::crowd_lookahead(&cfg.robot, cfg.sim_dt);
    let replay = |crowd: &CrowdTrack| {
        expert::replay(
            &ep.layout,
            &inside.route,
            crowd,
            &cfg.robot,
            cfg.sim_dt,
            e.clone(),
            0,
            steps,
            &mut rng.clone(),
        )
    };
    let alone = replay(&nobody);
    // The people-free robot at frame t0 + j (j = 1..=t_pred).
    let alone_at = |j: usize| alone[j * spf - 1].pos;
    let real_at = |j: usize| {
        let r = ep.robot[t0 + j];
        V2 { x: r[0], y: r[1] }
    };
    // Foreseen from what can be observed at t0: the people as they moved (the expert itself
    // planned on their intended futures, which differ from these only near the robot).
    let foreseen = replay(&constant_velocity_from(&inside.crowd, s0, len));
    let foreseen_at = |j: usize| foreseen[j * spf - 1].pos;
    let read = replay(&pose_heading_from(cfg, inside, s0, len));
    let read_at = |j: usize| read[j * spf - 1].pos;
    let known = replay(&head_lead_known_from(cfg, inside, s0, len));
    let known_at = |j: usize| known[j * spf - 1].pos;
    let ade = |at: &dyn Fn(usize) -> V2| {
        (1..=cfg.t_pred)
            .map(|j| (at(j) - real_at(j)).norm())
            .sum::<f32>()
            / cfg.t_pred as f32
    };
    let (people_ade_m, intent_ade_m) = (ade(&alone_at), ade(&foreseen_at));
    let (pose_ade_m, lead_known_ade_m) = (ade(&read_at), ade(&known_at));
    let moved = (1..=cfg.t_pred).any(|j| (alone_at(j) - real_at(j)).norm() > MOVED_M);
    if !moved {
        return SampleAnswer {
            people_ade_m,
            intent_ade_m,
            pose_ade_m,
            lead_known_ade_m,
            ..SampleAnswer::default()
        };
    }
    let intent_moves = (1..=cfg.t_pred).any(|j| (foreseen_at(j) - real_at(j)).norm() > MOVED_M);
    let crowd = &inside.crowd;
    let near = |i: usize| {
        (1..=cfg.t_pred).any(|j| {
            let p = crowd.pos[((t0 + j) * spf).min(crowd.pos.len() - 1)][i];
            (p - alone_at(j)).norm() < NEAR_M || (p - real_at(j)).norm() < NEAR_M
        })
    };
    let leads = (0..crowd.people.len()).any(|i| near(i) && pose_leads(cfg, inside, s0, i));
    SampleAnswer {
        moved: true,
        pose_leads: leads,
        intent_moves,
        people_ade_m,
        intent_ade_m,
        pose_ade_m,
        lead_known_ade_m,
    }
}

/// Whether person `i`'s pose at step `s0` shows a change their path shows only
/// [`POSE_LEAD_S`] or more later.
fn pose_leads(cfg: &GenConfig, inside: &Inside, s0: usize, i: usize) -> bool {
    let (crowd, h, gait, g) = (&inside.crowd, &inside.headings, &inside.gait, &cfg.gait);
    let steps = crowd.pos.len();
    let dt = crowd.dt;
    let lead_steps = (POSE_LEAD_S / dt).round() as usize;
    let speed = |s: usize| crowd.vel[s.min(steps - 1)][i].norm();
    // The first step after s0 at which `shows` holds, if any within the leads' reach.
    let reach = ((g
        .head_lead_s
        .max(g.torso_lead_s)
        .max(g.start_lead_s)
        .max(g.stop_lead_s)
        * (1.0 + g.lead_spread.clamp(0.0, 1.0)))
        / dt)
        .ceil() as usize
        + 1;
    let first =
        |shows: &dyn Fn(usize) -> bool| (s0 + 1..(s0 + reach).min(steps)).find(|&s| shows(s));
    let late_enough = |s: Option<usize>| s.is_none_or(|s| s >= s0 + lead_steps);
    // A turn: the head or torso points where the path heads later, as the gait model
    // turns them (`gait::pose`, without the glances, which carry no intent).
    let factor = lead_factor(crowd.people[i].look, g);
    let ahead = |lead: f32| h[(s0 + (lead * factor / dt).round() as usize).min(steps - 1)][i];
    let now = h[s0][i];
    let head = g.head_gain * wrap(ahead(g.head_lead_s) - now).abs();
    let torso = g.torso_gain * wrap(ahead(g.torso_lead_s) - now).abs();
    if head.max(torso) > TURN_RAD && late_enough(first(&|s| wrap(h[s][i] - now).abs() > TURN_RAD)) {
        return true;
    }
    // Walking off: the lean and first step of a standing person.
    if speed(s0) <= WALKING_MPS
        && gait.prestep[s0][i] > 0.3
        && late_enough(first(&|s| speed(s) > WALKING_MPS))
    {
        return true;
    }
    // Stopping: steps shortened by over a third of what a full stop shortens them, before
    // the speed has dropped by 30%.
    let v0 = speed(s0);
    v0 > WALKING_MPS
        && g.stop_shortening > 0.0
        && 1.0 - gait.amp[s0][i] > g.stop_shortening / 3.0
        && late_enough(first(&|s| speed(s) < 0.7 * v0))
}

/// The shares over the first `max_samples` samples of the split that [`crate::generate`]
/// makes from `cfg` and `seed` (the same episodes, in the same order), measured on the
/// pool's threads. `progress` gets (samples measured, samples wanted).
pub fn measure(
    cfg: &GenConfig,
    split: Split,
    seed: u64,
    max_samples: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<PeopleMatter> {
    cfg.validate()?;
    let threads = rayon::current_num_threads().max(1);
    let max_attempts = 50 + max_samples * 4;
    let (mut total, mut next) = (PeopleMatter::default(), 0usize);
    while total.samples < max_samples && next < max_attempts {
        let seeds: Vec<usize> = (next..next + 2 * threads).collect();
        next += seeds.len();
        let found: Vec<Option<(Episode, Option<Inside>)>> = seeds
            .par_iter()
            .map(|&i| episode::simulate_keeping(cfg, episode::episode_seed(seed, split, i), true))
            .collect();
        // In seed order, as `generate` keeps them; each episode's samples in parallel.
        for (ep, inside) in found.into_iter().flatten() {
            let (Some(inside), false) = (inside, ep.samples.is_empty()) else {
                continue;
            };
            let take = ep.samples.len().min(max_samples - total.samples);
            let part = ep.samples[..take]
                .par_iter()
                .map(|&(t0, _)| {
                    let a = sample(cfg, &ep, &inside, t0);
                    PeopleMatter {
                        samples: 1,
                        moved: a.moved as usize,
                        pose_leads: a.pose_leads as usize,
                        intent_moves: a.intent_moves as usize,
                        people_ade_sum: a.people_ade_m as f64,
                        intent_ade_sum: a.intent_ade_m as f64,
                        pose_ade_sum: a.pose_ade_m as f64,
                        lead_known_ade_sum: a.lead_known_ade_m as f64,
                    }
                })
                .reduce(PeopleMatter::default, PeopleMatter::add);
            total = total.add(part);
            progress(total.samples, max_samples);
            if total.samples >= max_samples {
                break;
            }
        }
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::GaitConfig;

    fn small() -> GenConfig {
        GenConfig {
            episode_seconds: 40.0,
            ..GenConfig::default()
        }
    }

    /// The episode `simulate_keeping` returns is `simulate`'s, and its kept expert
    /// replays its drive among the people it planned on.
    #[test]
    fn keeping_the_inside_changes_no_episode() {
        let cfg = small();
        let seed = episode::episode_seed(7, Split::Train, 0);
        let plain = episode::simulate(&cfg, seed).expect("an episode");
        let (kept, inside) = episode::simulate_keeping(&cfg, seed, true).unwrap();
        assert_eq!(plain.robot, kept.robot);
        assert_eq!(plain.samples, kept.samples);
        let inside = inside.unwrap();
        assert_eq!(inside.expert.len(), plain.frames);
        // Replayed from any sample's t0 among the people it planned on, the expert drives
        // its real future to the bit: the counterfactuals differ from it only by the people.
        let spf = cfg.steps_per_frame();
        assert!(!kept.samples.is_empty());
        for &(t0, _) in &kept.samples {
            let (e, rng) = &inside.expert[t0];
            let again = expert::replay(
                &kept.layout,
                &inside.route,
                &inside.intended,
                &cfg.robot,
                cfg.sim_dt,
                e.clone(),
                t0 * spf,
                cfg.t_pred * spf,
                &mut rng.clone(),
            );
            for j in 1..=cfg.t_pred {
                let (p, r) = (again[j * spf - 1], kept.robot[t0 + j]);
                assert_eq!(
                    [p.pos.x, p.pos.y, p.yaw],
                    r,
                    "sample at t0 {t0}, frame +{j}"
                );
            }
        }
        assert!(episode::simulate_keeping(&cfg, seed, false)
            .unwrap()
            .1
            .is_none());
    }

    /// People move the expert in both worlds (the control keeps the same paths), but only
    /// the cue world's poses lead their paths.
    #[test]
    fn pose_leads_path_in_the_cue_world_and_never_in_the_control() {
        let cue = small();
        let mut control = small();
        control.gait = GaitConfig::control();
        let mut ticks = 0;
        let a = measure(&cue, Split::Train, 11, 60, &mut |_, _| ticks += 1).unwrap();
        let b = measure(&control, Split::Train, 11, 60, &mut |_, _| {}).unwrap();
        assert!(ticks > 0);
        assert_eq!((a.samples, b.samples), (60, 60));
        assert_eq!(
            a.moved, b.moved,
            "the control world's expert drove elsewhere"
        );
        assert!(a.moved > 0, "the people never moved the expert: {a:?}");
        assert_eq!(
            a.intent_moves, b.intent_moves,
            "the control world's people moved elsewhere"
        );
        assert!(a.intent_moves <= a.moved);
        // Without a head turn to read, the pose reader foresees what constant velocity does.
        assert_eq!(
            b.pose_ade_sum, b.intent_ade_sum,
            "the control's poses told something"
        );
        assert_eq!(
            b.lead_known_ade_sum, b.intent_ade_sum,
            "the control's heads led something"
        );
        assert_ne!(
            a.lead_known_ade_sum, a.intent_ade_sum,
            "the cue world's heads led nothing"
        );
        assert_ne!(
            a.pose_ade_sum, a.intent_ade_sum,
            "the cue world's poses told nothing"
        );
        assert!(
            a.pose_leads > 0,
            "no pose ever led its path in the cue world: {a:?}"
        );
        assert_eq!(
            b.pose_leads, 0,
            "a pose led its path in the control world: {b:?}"
        );
        assert!(a.pose_lead_share() <= 1.0 && a.moved_share() <= 1.0);
    }
}
