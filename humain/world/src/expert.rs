//! The expert robot: the teleoperator whose paths are the ground truth.
//!
//! A unicycle (speed up to `max_speed`, bounded turn rate and accelerations) follows a route
//! through the layout. At every simulation step a sampling planner rolls out a grid of
//! (speed, turn rate) commands over the horizon and scores each against the pedestrians'
//! TRUE future positions (the expert's privilege, like an operator's anticipation):
//! - goal progress along the route, and staying near it;
//! - personal space: an asymmetric Gaussian around each person, longer in front (and longer
//!   the faster they walk) than behind, so the cheapest way past a crossing person is
//!   behind them, and the side that interferes least is chosen for yielding;
//! - wall clearance; smoothness (change of command).
//!
//! Small Ornstein-Uhlenbeck operator noise perturbs the executed command.

use crate::config::RobotConfig;
use crate::layout::Layout;
use crate::pedestrians::CrowdTrack;
use humain_schema::geom::{closest_on_segment, v2, wrap, V2};
use humain_schema::rng::Rng;

/// A polyline route with cumulative arc length.
#[derive(Clone, Debug)]
pub struct Route {
    pub pts: Vec<V2>,
    pub cum: Vec<f32>,
}

impl Route {
    pub fn new(pts: Vec<V2>) -> Route {
        let mut cum = vec![0.0];
        for i in 1..pts.len() {
            cum.push(cum[i - 1] + (pts[i] - pts[i - 1]).norm());
        }
        Route { pts, cum }
    }
    pub fn length(&self) -> f32 {
        *self.cum.last().unwrap_or(&0.0)
    }
    /// Projects p onto the route, searching arc lengths in [s_lo, s_hi]; returns
    /// (arc length, distance, tangent).
    pub fn project(&self, p: V2, s_lo: f32, s_hi: f32) -> (f32, f32, V2) {
        let mut best = (0.0, f32::INFINITY, v2(1.0, 0.0));
        for i in 0..self.pts.len().saturating_sub(1) {
            if self.cum[i + 1] < s_lo || self.cum[i] > s_hi {
                continue;
            }
            let (a, b) = (self.pts[i], self.pts[i + 1]);
            let c = closest_on_segment(p, a, b);
            let d = (p - c).norm();
            if d < best.1 {
                best = (self.cum[i] + (c - a).norm(), d, (b - a).normalized());
            }
        }
        best
    }
    pub fn point_at(&self, s: f32) -> V2 {
        for i in 0..self.pts.len().saturating_sub(1) {
            if s <= self.cum[i + 1] {
                let t = (s - self.cum[i]) / (self.cum[i + 1] - self.cum[i]).max(1e-6);
                return self.pts[i] + (self.pts[i + 1] - self.pts[i]) * t.clamp(0.0, 1.0);
            }
        }
        *self.pts.last().unwrap()
    }
}

/// Picks a long route for the robot: legs between far-apart graph nodes, chained until the
/// route is at least `min_len` metres, corners kept where walls require them.
pub fn plan_route(layout: &Layout, min_len: f32, rng: &mut Rng) -> Option<Route> {
    let n = layout.nodes.len();
    if n < 2 {
        return None;
    }
    let mut cur = rng.below(n);
    let mut pts: Vec<V2> = vec![layout.nodes[cur]];
    let mut total = 0.0;
    for _leg in 0..16 {
        let last_dir = if pts.len() >= 2 {
            (pts[pts.len() - 1] - pts[pts.len() - 2]).normalized()
        } else {
            V2::default()
        };
        // The farthest of a few random candidates, for long legs; legs that double straight
        // back count for less.
        let mut best = None;
        let mut best_d = 0.0;
        for _ in 0..8 {
            let c = rng.below(n);
            let to_c = layout.nodes[c] - layout.nodes[cur];
            let back = to_c.normalized().dot(last_dir) < -0.5;
            let d = to_c.norm() * if back { 0.3 } else { 1.0 };
            if d > best_d {
                best_d = d;
                best = Some(c);
            }
        }
        let Some(to) = best else { continue };
        let path = layout.shortest_path(cur, to, rng);
        if path.len() < 2 {
            continue;
        }
        let leg: Vec<V2> = path.iter().map(|&i| layout.nodes[i]).collect();
        let leg = layout.simplify(&leg, 0.7);
        pts.extend_from_slice(&leg[1..]);
        cur = to;
        remove_reversals(layout, &mut pts);
        total = pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f32>();
        if total >= min_len {
            break;
        }
    }
    if total < 10.0 || pts.len() < 2 {
        return None;
    }
    // Round corners a little: replace each interior corner by two points 1 m either side.
    let mut smooth = vec![pts[0]];
    for i in 1..pts.len() - 1 {
        let a = pts[i]
            + (pts[i - 1] - pts[i]).normalized() * 0.8f32.min((pts[i - 1] - pts[i]).norm() * 0.4);
        let b = pts[i]
            + (pts[i + 1] - pts[i]).normalized() * 0.8f32.min((pts[i + 1] - pts[i]).norm() * 0.4);
        smooth.push(a);
        smooth.push(b);
    }
    smooth.push(*pts.last().unwrap());
    Some(Route::new(smooth))
}

/// Removes duplicate points and reversals (a leg that runs into a dead end and comes back):
/// an operator does not drive to the end of an arm to turn around.
fn remove_reversals(layout: &Layout, pts: &mut Vec<V2>) {
    let mut changed = true;
    while changed {
        changed = false;
        pts.dedup_by(|b, a| (*a - *b).norm() < 0.3);
        for i in 1..pts.len().saturating_sub(1) {
            let (a, b, c) = (pts[i - 1], pts[i], pts[i + 1]);
            if (b - a).normalized().dot((c - b).normalized()) < -0.7 && layout.clear_line(a, c, 0.5)
            {
                pts.remove(i);
                changed = true;
                break;
            }
        }
    }
}

/// The robot's state at one simulation step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotState {
    pub pos: V2,
    pub yaw: f32,
    pub v: f32,
    pub w: f32,
}

/// Points of the planner's rollout over its horizon.
const HORIZON_STEPS: usize = 12;

/// How far past its current step (in crowd steps) the planner reads the crowd: the end
/// of its horizon, as `rollout_cost` samples it. A replay of `steps` steps from `from`
/// reads the crowd up to step `from + steps - 1 + crowd_lookahead(..)` and no further.
pub fn crowd_lookahead(cfg: &RobotConfig, dt: f32) -> usize {
    let h_dt = cfg.horizon_s / HORIZON_STEPS as f32;
    HORIZON_STEPS * ((h_dt / dt).round() as usize).max(1)
}

/// What the expert carries from one step to the next: its body, its progress along the
/// route, its last command and its operator noise. Cloned (with the random stream) at a
/// step, it replays the drive from there, for example without the people
/// (`people_matter.rs`).
#[derive(Clone, Debug)]
pub struct Expert {
    pub st: RobotState,
    /// Arc length reached along the route.
    s_now: f32,
    cmd_v: f32,
    cmd_w: f32,
    noise_w: f32,
    noise_v: f32,
}

impl Expert {
    /// At the route's start, facing along it, already rolling.
    pub fn start(route: &Route) -> Expert {
        let start_dir = (route.point_at(1.0) - route.pts[0]).normalized();
        let st = RobotState {
            pos: route.pts[0],
            yaw: start_dir.angle(),
            v: 0.8,
            w: 0.0,
        };
        Expert {
            st,
            s_now: 0.0,
            cmd_v: st.v,
            cmd_w: 0.0,
            noise_w: 0.0,
            noise_v: 0.0,
        }
    }

    /// Updates the progress along the route; true once the route's end is reached.
    fn progress(&mut self, route: &Route) -> bool {
        // A small forward window, so that corners and routes that pass near themselves
        // never make the arc length jump ahead.
        let (s, _, _) = route.project(self.st.pos, self.s_now - 0.5, self.s_now + 3.0);
        self.s_now = self.s_now.max(s);
        self.s_now >= route.length() - 0.5
    }

    /// Plans among `crowd` (at its step `step`), adds the operator noise and moves one step.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        layout: &Layout,
        route: &Route,
        crowd: &CrowdTrack,
        cfg: &RobotConfig,
        dt: f32,
        step: usize,
        rng: &mut Rng,
    ) {
        let horizon_steps = HORIZON_STEPS;
        let h_dt = cfg.horizon_s / horizon_steps as f32;
        let crowd_steps = crowd.pos.len();
        let st = self.st;
        // People who can matter within the horizon: the robot covers at most
        // max_speed * horizon, a person (speed capped at 2.6 m/s) 2.6 * horizon, and the
        // social cost is cut off at 5 m.
        let reach = (cfg.max_speed + 2.6) * cfg.horizon_s + 5.0;
        let cs_now = step.min(crowd_steps - 1);
        let near: Vec<usize> = (0..crowd.people.len())
            .filter(|&i| (crowd.pos[cs_now][i] - st.pos).norm() < reach)
            .collect();
        // Candidate commands.
        let mut best = (f32::INFINITY, self.cmd_v, self.cmd_w);
        for iv in 0..cfg.speed_samples {
            let vc = cfg.max_speed * iv as f32 / (cfg.speed_samples - 1).max(1) as f32;
            for iw in 0..cfg.turn_samples {
                let wc = cfg.max_turn_rate
                    * (2.0 * iw as f32 / (cfg.turn_samples - 1).max(1) as f32 - 1.0);
                let cost = rollout_cost(
                    layout,
                    route,
                    crowd,
                    &near,
                    cfg,
                    st,
                    self.s_now,
                    vc,
                    wc,
                    self.cmd_v,
                    self.cmd_w,
                    step,
                    dt,
                    h_dt,
                    horizon_steps,
                    crowd_steps,
                );
                if cost < best.0 {
                    best = (cost, vc, wc);
                }
            }
        }
        self.cmd_v = best.1;
        self.cmd_w = best.2;
        // Operator noise (OU, time constant 1 s).
        self.noise_w += -self.noise_w * dt + cfg.noise_turn * (2.0 * dt).sqrt() * rng.normal();
        self.noise_v += -self.noise_v * dt + cfg.noise_speed * (2.0 * dt).sqrt() * rng.normal();
        let target_v = (self.cmd_v + self.noise_v).clamp(0.0, cfg.max_speed);
        let target_w = (self.cmd_w + self.noise_w).clamp(-cfg.max_turn_rate, cfg.max_turn_rate);
        self.st = advance(st, target_v, target_w, cfg, dt);
        // Never drive into a wall: if the step would bring the body too close, stop there.
        if layout.wall_distance(self.st.pos) < cfg.radius * 0.8 {
            self.st.pos = st.pos;
            self.st.v = 0.0;
        }
    }
}

/// Runs the expert along `route` for at most `steps` steps among the crowd's true
/// trajectories. Returns the state at every step (stops early at the route's end).
pub fn drive(
    layout: &Layout,
    route: &Route,
    crowd: &CrowdTrack,
    cfg: &RobotConfig,
    dt: f32,
    steps: usize,
    rng: &mut Rng,
) -> Vec<RobotState> {
    drive_keeping(layout, route, crowd, cfg, dt, steps, 0, rng).0
}

/// [`drive`], also keeping the expert and its random stream as they were before every
/// `every`-th step (none for 0), for replays from those steps.
#[allow(clippy::too_many_arguments)]
pub fn drive_keeping(
    layout: &Layout,
    route: &Route,
    crowd: &CrowdTrack,
    cfg: &RobotConfig,
    dt: f32,
    steps: usize,
    every: usize,
    rng: &mut Rng,
) -> (Vec<RobotState>, Vec<(Expert, Rng)>) {
    let mut e = Expert::start(route);
    let mut out = Vec::with_capacity(steps);
    let mut kept = Vec::new();
    let mut progress_log: Vec<f32> = Vec::with_capacity(steps);
    for step in 0..steps {
        out.push(e.st);
        if every > 0 && step % every == 0 {
            kept.push((e.clone(), rng.clone()));
        }
        if e.progress(route) {
            break;
        }
        // A robot that has made no progress for 8 s is stuck (a planner dead end): the
        // episode ends there rather than filling the data with a robot standing still.
        progress_log.push(e.s_now);
        let window = (8.0 / dt) as usize;
        if progress_log.len() > window
            && e.s_now - progress_log[progress_log.len() - 1 - window] < 0.5
        {
            out.truncate(out.len().saturating_sub(window));
            break;
        }
        e.step(layout, route, crowd, cfg, dt, step, rng);
    }
    (out, kept)
}

/// Replays the expert from `e` (as kept before step `from`) for `steps` steps among
/// `crowd`: the state after each step. At the route's end it stays where it is. `from`
/// only says which of `crowd`'s steps is now: a window of a crowd starting there replays
/// with `from` 0 (see [`crowd_lookahead`] for how far it must reach).
#[allow(clippy::too_many_arguments)]
pub fn replay(
    layout: &Layout,
    route: &Route,
    crowd: &CrowdTrack,
    cfg: &RobotConfig,
    dt: f32,
    mut e: Expert,
    from: usize,
    steps: usize,
    rng: &mut Rng,
) -> Vec<RobotState> {
    let mut out = Vec::with_capacity(steps);
    let mut ended = false;
    for step in from..from + steps {
        ended = ended || e.progress(route);
        if !ended {
            e.step(layout, route, crowd, cfg, dt, step, rng);
        }
        out.push(e.st);
    }
    out
}

fn advance(mut st: RobotState, vc: f32, wc: f32, cfg: &RobotConfig, dt: f32) -> RobotState {
    let dv = (vc - st.v).clamp(-cfg.max_accel * dt, cfg.max_accel * dt);
    let dw = (wc - st.w).clamp(-cfg.max_turn_accel * dt, cfg.max_turn_accel * dt);
    st.v += dv;
    st.w += dw;
    st.yaw = wrap(st.yaw + st.w * dt);
    st.pos = st.pos + V2::from_angle(st.yaw) * (st.v * dt);
    st
}

#[allow(clippy::too_many_arguments)]
fn rollout_cost(
    layout: &Layout,
    route: &Route,
    crowd: &CrowdTrack,
    near: &[usize],
    cfg: &RobotConfig,
    st0: RobotState,
    s_now: f32,
    vc: f32,
    wc: f32,
    prev_v: f32,
    prev_w: f32,
    step: usize,
    dt: f32,
    h_dt: f32,
    horizon_steps: usize,
    crowd_steps: usize,
) -> f32 {
    let mut st = st0;
    // A carrot 4 m ahead on the route, which the robot should face.
    let carrot = route.point_at(s_now + 4.0);
    let mut social = 0.0f32;
    let mut wall = 0.0f32;
    let mut track = 0.0f32;
    let sub = ((h_dt / dt).round() as usize).max(1);
    let sub_dt = h_dt / sub as f32;
    let foresight = (cfg.foresight_s / dt).round() as usize;
    for k in 1..=horizon_steps {
        for _ in 0..sub {
            st = advance(st, vc, wc, cfg, sub_dt);
        }
        let (_, d, _) = route.project(st.pos, s_now - 1.0, s_now + 8.0);
        track += d * d;
        let wd = layout.wall_distance(st.pos);
        if wd < cfg.radius + 0.05 {
            wall += 100.0;
        } else {
            wall += (-(wd - cfg.radius) / 0.25).exp();
        }
        // People at the matching future time: as they will be, up to the foresight, and
        // beyond it extrapolated from there at their velocity then.
        let ahead = k * sub;
        let cs = (step + ahead.min(foresight)).min(crowd_steps - 1);
        let beyond = (step + ahead).min(crowd_steps - 1) - cs;
        let disc = 1.0 - 0.5 * k as f32 / horizon_steps as f32;
        for &i in near {
            let v = crowd.vel[cs][i];
            let p = crowd.pos[cs][i] + v * (beyond as f32 * dt);
            let d = st.pos - p;
            let dist2 = d.dot(d);
            if dist2 > 25.0 {
                continue;
            }
            let sp = v.norm();
            let fwd = if sp > 0.2 {
                v * (1.0 / sp)
            } else {
                V2::from_angle(crowd.stand_facing[cs][i])
            };
            let along = d.dot(fwd);
            let side = d.cross(fwd);
            let sx = if along > 0.0 {
                cfg.space_front + cfg.front_per_speed * sp
            } else {
                cfg.space_back
            };
            let e =
                0.5 * (along * along / (sx * sx) + side * side / (cfg.space_side * cfg.space_side));
            social += disc * (-e).exp();
            if dist2 < (cfg.radius + 0.4) * (cfg.radius + 0.4) {
                social += 40.0 * disc;
            }
        }
    }
    // Progress: arc length gained along the route (projection searched near the robot's
    // current arc length only, so corners and nearby parts of the route cannot jump it).
    let (s_end, _, _) = route.project(
        st.pos,
        s_now - 1.0,
        s_now + cfg.max_speed * cfg.horizon_s + 1.5,
    );
    let progress = (s_end - s_now) / (cfg.max_speed * cfg.horizon_s);
    let smooth =
        ((vc - prev_v) / cfg.max_speed).powi(2) + ((wc - prev_w) / cfg.max_turn_rate).powi(2);
    // Facing the carrot at the end (lets the robot turn in place when the route turns back).
    let to_c = carrot - st.pos;
    let facing = if to_c.norm() > 0.3 {
        (1.0 - V2::from_angle(st.yaw).dot(to_c.normalized())) * 0.5
    } else {
        0.0
    };
    -cfg.w_progress * progress
        + 0.3 * facing
        + cfg.w_track * (track / horizon_steps as f32).min(4.0)
        + cfg.w_social * social / horizon_steps as f32
        + cfg.w_wall * wall / horizon_steps as f32
        + cfg.w_smooth * smooth
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{LayoutConfig, LayoutKind, RobotConfig};
    use crate::pedestrians::{CrowdTrack, Person};

    /// One person crossing the robot's straight route from its right to its left, timed to
    /// reach the route just before the robot does.
    fn crossing(delay_s: f32) -> (Layout, Route, CrowdTrack) {
        let lc = LayoutConfig {
            boxes: [0, 0],
            plaza_size_m: [30.0, 30.0],
            ..LayoutConfig::default()
        };
        let layout = Layout::build(LayoutKind::Plaza, &lc, &mut Rng::new(0));
        let route = Route::new(vec![v2(3.0, 15.0), v2(27.0, 15.0)]);
        let dt = 0.05;
        let steps = 600;
        let mut pos = Vec::new();
        let mut vel = Vec::new();
        for s in 0..steps {
            let t = s as f32 * dt;
            // Crosses y = 15 at x = 9 at time 4.6 s + delay.
            let y = 15.0 + 1.3 * (t - 4.6 - delay_s);
            pos.push(vec![v2(9.0, y)]);
            vel.push(vec![v2(0.0, 1.3)]);
        }
        let person = Person {
            route: vec![v2(9.0, 0.0)],
            stops: vec![0.0],
            speed: 1.3,
            initial_wait: 0.0,
            stand_facing: 1.57,
            lateral: 0.0,
            height: 1.75,
            look: 0,
        };
        let crowd = CrowdTrack {
            people: vec![person],
            pos,
            vel,
            stand_facing: vec![vec![1.57]; steps],
            dt,
        };
        (layout, route, crowd)
    }

    /// A replay from a kept step among the same people is the drive itself, bit for bit
    /// (noise included); among nobody it departs from it where the person was in the way.
    #[test]
    fn a_replay_from_a_kept_step_is_the_drive_itself() {
        let (layout, route, crowd) = crossing(0.0);
        let cfg = RobotConfig::default();
        let mut rng = Rng::new(3);
        let (d, kept) = drive_keeping(&layout, &route, &crowd, &cfg, 0.05, 300, 5, &mut rng);
        assert_eq!(d.len(), 300);
        assert_eq!(kept.len(), 60);
        assert_eq!(
            d,
            drive(&layout, &route, &crowd, &cfg, 0.05, 300, &mut Rng::new(3))
        );
        for from in [0usize, 40, 150] {
            let (e, r) = &kept[from / 5];
            let again = replay(
                &layout,
                &route,
                &crowd,
                &cfg,
                0.05,
                e.clone(),
                from,
                100,
                &mut r.clone(),
            );
            assert_eq!(
                &again[..],
                &d[from + 1..from + 101],
                "replay from step {from}"
            );
        }
        let nobody = CrowdTrack::empty(0.05);
        let (e, r) = &kept[0];
        let alone = replay(
            &layout,
            &route,
            &nobody,
            &cfg,
            0.05,
            e.clone(),
            0,
            150,
            &mut r.clone(),
        );
        let apart = (0..150)
            .map(|s| (alone[s].pos - d[s + 1].pos).norm())
            .fold(0.0, f32::max);
        assert!(
            apart > 0.3,
            "without the crossing person the drive moved by {apart} m only"
        );
    }

    #[test]
    fn the_expert_passes_behind_a_crossing_person_and_keeps_its_distance() {
        for delay in [-0.5f32, 0.0, 0.5] {
            let (layout, route, crowd) = crossing(delay);
            let cfg = RobotConfig {
                noise_turn: 0.0,
                noise_speed: 0.0,
                ..RobotConfig::default()
            };
            let d = drive(&layout, &route, &crowd, &cfg, 0.05, 500, &mut Rng::new(1));
            // Where is the person when the robot crosses their line (x = 9)?
            let s = d
                .iter()
                .position(|st| st.pos.x >= 9.0)
                .expect("robot never reached x = 9");
            let person_y = crowd.pos[s][0].y;
            let robot_y = d[s].pos.y;
            assert!(
                person_y > robot_y + 0.5,
                "delay {delay}: robot crossed in front of the person (person y {person_y}, robot y {robot_y})"
            );
            let min_d = d
                .iter()
                .enumerate()
                .map(|(i, st)| (st.pos - crowd.pos[i][0]).norm())
                .fold(f32::INFINITY, f32::min);
            assert!(min_d > 0.7, "delay {delay}: came within {min_d} m");
            // And it gets there: the route is followed afterwards.
            assert!(
                d.last().unwrap().pos.x > 20.0,
                "delay {delay}: stopped at {:?}",
                d.last().unwrap().pos
            );
        }
    }

    /// The expert foresees a person's true path only `foresight_s` ahead and extrapolates
    /// their velocity beyond. For a person at constant velocity that is the truth, so the
    /// foresight changes nothing; for one who stops short of the route, an expert that
    /// cannot foresee the stop gives way to where they would have been.
    #[test]
    fn the_foresight_limits_what_the_expert_knows_of_a_persons_future() {
        let quiet = |foresight_s| RobotConfig {
            noise_turn: 0.0,
            noise_speed: 0.0,
            foresight_s,
            ..RobotConfig::default()
        };
        let apart = |a: &[RobotState], b: &[RobotState]| {
            a.iter()
                .zip(b)
                .map(|(p, q)| (p.pos - q.pos).norm())
                .fold(0.0f32, f32::max)
        };
        let (layout, route, crowd) = crossing(0.0);
        let run =
            |c: &CrowdTrack, f| drive(&layout, &route, c, &quiet(f), 0.05, 400, &mut Rng::new(1));
        let steady = apart(&run(&crowd, 0.0), &run(&crowd, 3.0));
        assert!(
            steady < 0.05,
            "constant velocity: foresight moved the drive by {steady} m"
        );

        // The same person stops 2 m short of the route, at 3.1 s.
        let mut stopper = crowd.clone();
        for s in 0..stopper.pos.len() {
            if stopper.pos[s][0].y > 13.0 {
                stopper.pos[s][0].y = 13.0;
                stopper.vel[s][0] = v2(0.0, 0.0);
            }
        }
        let knows = run(&stopper, 3.0);
        let guesses = run(&stopper, 0.25);
        let gap = apart(&knows, &guesses);
        assert!(
            gap > 0.1,
            "foreseeing the stop or not moved the drive by {gap} m only"
        );
    }
}
