//! Pedestrians with intent: each walks a route of waypoints on the layout's graph (turning at
//! corners, crossing open areas), some in groups of 2-3 side by side, some stopping at
//! waypoints or standing in talking groups and then walking off. Motion comes from the social
//! force model at the simulation step; the full trajectory of every person is simulated
//! first (people do not react to the robot), so the expert can use the true futures.

use crate::config::GenConfig;
use crate::layout::Layout;
use crate::social_force::{self, Agent};
use humain_schema::geom::{v2, V2};
use humain_schema::rng::Rng;

/// People keep more room from the robot than from each other.
pub const ROBOT_STRENGTH: f32 = 2.0;

/// What a person intends, fixed at spawn.
#[derive(Clone, Debug)]
pub struct Person {
    pub route: Vec<V2>,
    /// Stop duration (s) at each route waypoint (0 = walk through).
    pub stops: Vec<f32>,
    pub speed: f32,
    /// Seconds standing at the start (talking groups), 0 for walkers.
    pub initial_wait: f32,
    /// Where a standing person faces (e.g. the centre of their group), radians.
    pub stand_facing: f32,
    /// Lateral offset (m) from the group's path, for people walking side by side.
    pub lateral: f32,
    /// Body height (m) and clothing indices (used by the renderer).
    pub height: f32,
    pub look: u32,
}

/// The simulated crowd: positions and velocities at every simulation step.
#[derive(Clone, Debug)]
pub struct CrowdTrack {
    pub people: Vec<Person>,
    /// steps x people
    pub pos: Vec<Vec<V2>>,
    pub vel: Vec<Vec<V2>>,
    /// Facing while standing (radians), steps x people.
    pub stand_facing: Vec<Vec<f32>>,
    pub dt: f32,
}

impl CrowdTrack {
    /// A world with nobody in it (for replays of the expert without the people).
    pub fn empty(dt: f32) -> CrowdTrack {
        CrowdTrack {
            people: Vec::new(),
            pos: vec![Vec::new()],
            vel: vec![Vec::new()],
            stand_facing: vec![Vec::new()],
            dt,
        }
    }
}

/// Spawns the crowd for a layout.
pub fn spawn(layout: &Layout, cfg: &GenConfig, rng: &mut Rng) -> Vec<Person> {
    let c = &cfg.crowd;
    let n_nodes = layout.nodes.len();
    let mut people = Vec::new();
    if n_nodes < 2 {
        return people;
    }
    let target = ((layout.floor_area() / 100.0 * c.density_per_100m2).round() as usize)
        .clamp(c.min_people, c.max_people);
    while people.len() < target {
        let standing = rng.chance(c.standing_share);
        let group = if standing || rng.chance(c.group_prob) {
            2 + rng.below(2)
        } else {
            1
        };
        let group = group.min(target - people.len()).max(1);
        let start = rng.below(n_nodes);
        let route_nodes = random_walk(layout, start, 24, rng);
        let jitter = |p: V2, rng: &mut Rng| {
            let q = p + v2(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5));
            if layout.walkable(q, 0.45) {
                q
            } else {
                p
            }
        };
        let route: Vec<V2> = route_nodes
            .iter()
            .map(|&i| jitter(layout.nodes[i], rng))
            .collect();
        let stops: Vec<f32> = (0..route.len())
            .map(|i| {
                if i > 0 && rng.chance(c.stop_prob) {
                    rng.range(c.stop_seconds[0], c.stop_seconds[1])
                } else {
                    0.0
                }
            })
            .collect();
        let speed = (c.speed_mean + c.speed_std * rng.normal()).clamp(0.6, 2.0);
        let wait = if standing { rng.range(2.0, 30.0) } else { 0.0 };
        let centre = route[0];
        for g in 0..group {
            let (offset, facing) = if standing {
                // A ring around the group's centre, everyone facing the centre.
                let a = std::f32::consts::TAU * g as f32 / group as f32 + rng.range(-0.3, 0.3);
                (V2::from_angle(a) * 0.6, a + std::f32::consts::PI)
            } else {
                (
                    V2::default(),
                    rng.range(-std::f32::consts::PI, std::f32::consts::PI),
                )
            };
            let lateral = if standing || group == 1 {
                0.0
            } else {
                (g as f32 - (group as f32 - 1.0) * 0.5) * 0.7
            };
            let mut r = route.clone();
            r[0] = centre + offset;
            if !layout.walkable(r[0], 0.3) {
                r[0] = centre;
            }
            people.push(Person {
                route: r,
                stops: stops.clone(),
                speed: speed + rng.range(-0.03, 0.03),
                initial_wait: wait,
                stand_facing: facing,
                lateral,
                height: rng.range(1.55, 1.95),
                look: rng.next_u64() as u32,
            });
        }
    }
    people
}

/// A walk on the graph that avoids going straight back unless at a dead end and prefers
/// continuing roughly straight (people rarely zig-zag).
pub fn random_walk(layout: &Layout, start: usize, len: usize, rng: &mut Rng) -> Vec<usize> {
    let mut walk = vec![start];
    let mut prev = usize::MAX;
    let mut cur = start;
    for _ in 0..len {
        let nbrs = &layout.edges[cur];
        if nbrs.is_empty() {
            break;
        }
        let cands: Vec<usize> = nbrs.iter().cloned().filter(|&n| n != prev).collect();
        let cands = if cands.is_empty() {
            nbrs.clone()
        } else {
            cands
        };
        // Weight by straightness relative to the incoming direction.
        let next = if prev != usize::MAX && rng.chance(0.6) {
            let d_in = (layout.nodes[cur] - layout.nodes[prev]).normalized();
            *cands
                .iter()
                .max_by(|&&a, &&b| {
                    let da = (layout.nodes[a] - layout.nodes[cur]).normalized().dot(d_in);
                    let db = (layout.nodes[b] - layout.nodes[cur]).normalized().dot(d_in);
                    da.partial_cmp(&db).unwrap()
                })
                .unwrap()
        } else {
            cands[rng.below(cands.len())]
        };
        walk.push(next);
        prev = cur;
        cur = next;
    }
    walk
}

/// Simulates the crowd for `steps` steps of `cfg.sim_dt`. With `robot` (its position at
/// every step) people also give way to the robot, which the model cannot move.
pub fn simulate(
    layout: &Layout,
    people: Vec<Person>,
    cfg: &GenConfig,
    steps: usize,
    robot: Option<&[V2]>,
) -> CrowdTrack {
    let dt = cfg.sim_dt;
    let n = people.len();
    let mut agents: Vec<Agent> = people
        .iter()
        .map(|p| Agent {
            pos: p.route[0],
            vel: if p.initial_wait > 0.0 {
                V2::default()
            } else {
                (p.route.get(1).copied().unwrap_or(p.route[0]) - p.route[0]).normalized() * p.speed
            },
            desired: V2::default(),
            active: true,
            strength: 1.0,
            pinned: false,
        })
        .collect();
    if let Some(r) = robot {
        agents.push(Agent {
            pos: r.first().copied().unwrap_or_default(),
            vel: V2::default(),
            desired: V2::default(),
            active: !r.is_empty(),
            strength: ROBOT_STRENGTH,
            pinned: true,
        });
    }
    // Per-person state: next waypoint index, remaining wait, current standing facing.
    let mut next: Vec<usize> = vec![1; n];
    let mut wait: Vec<f32> = people.iter().map(|p| p.initial_wait).collect();
    let mut facing: Vec<f32> = people
        .iter()
        .zip(&agents)
        .map(|(p, a)| {
            if p.initial_wait > 0.0 {
                p.stand_facing
            } else {
                a.vel.angle()
            }
        })
        .collect();
    let mut pos = Vec::with_capacity(steps);
    let mut vel = Vec::with_capacity(steps);
    let mut fac = Vec::with_capacity(steps);
    for _ in 0..steps {
        for i in 0..n {
            let p = &people[i];
            if wait[i] > 0.0 {
                wait[i] -= dt;
                agents[i].desired = V2::default();
                continue;
            }
            if next[i] >= p.route.len() {
                agents[i].desired = V2::default();
                continue;
            }
            let prev_wp = p.route[next[i] - 1];
            let wp = p.route[next[i]];
            let dir = (wp - prev_wp).normalized();
            // Walk beside the group's path: shift the target sideways.
            let target = wp + dir.perp() * p.lateral;
            let to = target - agents[i].pos;
            if to.norm() < 0.7 || (wp - agents[i].pos).dot(dir) < 0.0 {
                let stop = p.stops[next[i]];
                next[i] += 1;
                if stop > 0.0 {
                    wait[i] = stop;
                    facing[i] = agents[i].vel.angle();
                    agents[i].desired = V2::default();
                    continue;
                }
            }
            if next[i] < p.route.len() {
                let wp = p.route[next[i]];
                let dir = (wp - p.route[next[i] - 1]).normalized();
                let target = wp + dir.perp() * p.lateral;
                agents[i].desired = (target - agents[i].pos).normalized() * p.speed;
            }
        }
        if let Some(r) = robot {
            if !r.is_empty() {
                let s = pos.len().min(r.len() - 1);
                let prev = r[s.saturating_sub(1)];
                agents[n].pos = r[s];
                agents[n].vel = (r[s] - prev) * (1.0 / dt);
            }
        }
        social_force::step(&mut agents, layout, &cfg.crowd, dt);
        for i in 0..n {
            if agents[i].vel.norm() > 0.3 && wait[i] <= 0.0 {
                facing[i] = agents[i].vel.angle();
            }
        }
        pos.push(agents[..n].iter().map(|a| a.pos).collect());
        vel.push(agents[..n].iter().map(|a| a.vel).collect());
        fac.push(facing.clone());
    }
    CrowdTrack {
        people,
        pos,
        vel,
        stand_facing: fac,
        dt,
    }
}
