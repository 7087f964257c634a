//! The social force model (after Helbing and Molnar): each person accelerates toward a
//! desired velocity with relaxation time tau, and is pushed away from other people and
//! from walls by forces that decay exponentially with distance.
//!
//!   dv/dt = (v0 e - v) / tau + sum_j A_p exp((r_ij - d_ij) / B_p) n_ij w(phi_ij)
//!                            + sum_w A_w exp((r_i - d_iw) / B_w) n_iw
//!
//! w(phi) = lambda + (1 - lambda) (1 + cos phi) / 2 weights people in front of i more than
//! people behind (anisotropy lambda).

use crate::config::CrowdConfig;
use crate::layout::Layout;
use humain_schema::geom::V2;

/// Radius of a person's body for the model (m).
pub const BODY_RADIUS: f32 = 0.25;

/// One person as the force model sees them.
#[derive(Clone, Copy, Debug)]
pub struct Agent {
    pub pos: V2,
    pub vel: V2,
    /// Desired velocity v0 * e (zero when standing).
    pub desired: V2,
    /// Whether the agent is in the scene (absent agents exert and feel no force).
    pub active: bool,
    /// Scale of the repulsion this agent exerts (1 for people; people keep more room
    /// from a robot).
    pub strength: f32,
    /// Pinned agents (the robot, which follows its own trajectory) exert force but are not
    /// moved by the model.
    pub pinned: bool,
}

/// The acceleration of agent `i`.
pub fn acceleration(i: usize, agents: &[Agent], layout: &Layout, c: &CrowdConfig) -> V2 {
    let me = agents[i];
    let mut acc = (me.desired - me.vel) * (1.0 / c.tau);
    let heading = if me.vel.norm() > 0.1 {
        me.vel.normalized()
    } else {
        me.desired.normalized()
    };
    for (j, o) in agents.iter().enumerate() {
        if j == i || !o.active {
            continue;
        }
        let d = me.pos - o.pos;
        let dist = d.norm();
        if !(1e-6..=6.0).contains(&dist) {
            continue;
        }
        let n = d * (1.0 / dist);
        // cos of the angle between my heading and the direction to the other person.
        let cos_phi = -n.dot(heading);
        let w = c.anisotropy + (1.0 - c.anisotropy) * (1.0 + cos_phi) * 0.5;
        let mag = c.person_a * o.strength * ((2.0 * BODY_RADIUS - dist) / c.person_b).exp() * w;
        acc = acc + n * mag;
        // Body contact: a stiff push to keep bodies from overlapping.
        if dist < 2.0 * BODY_RADIUS {
            acc = acc + n * (40.0 * (2.0 * BODY_RADIUS - dist));
        }
    }
    let (dw, p) = layout.nearest_wall(me.pos);
    if dw < 3.0 && dw > 1e-6 {
        let n = (me.pos - p) * (1.0 / dw);
        acc = acc + n * (c.wall_a * ((BODY_RADIUS - dw) / c.wall_b).exp());
    }
    acc
}

/// One explicit step of all active agents (semi-implicit Euler); speed is capped at 1.3
/// times the desired speed (at least 0.5 m/s) to keep the model stable.
pub fn step(agents: &mut [Agent], layout: &Layout, c: &CrowdConfig, dt: f32) {
    let acc: Vec<V2> = (0..agents.len())
        .map(|i| {
            if agents[i].active && !agents[i].pinned {
                acceleration(i, agents, layout, c)
            } else {
                V2::default()
            }
        })
        .collect();
    for (a, f) in agents.iter_mut().zip(acc) {
        if !a.active || a.pinned {
            continue;
        }
        let mut v = a.vel + f * dt;
        let cap = (a.desired.norm() * 1.3).max(0.5);
        let s = v.norm();
        if s > cap {
            v = v * (cap / s);
        }
        let next = a.pos + v * dt;
        // Never step through a wall: if the step would cross one, stay and stop.
        let crosses = layout
            .walls
            .iter()
            .any(|w| humain_schema::geom::segments_intersect(a.pos, next, w.a, w.b));
        if crosses {
            a.vel = V2::default();
        } else {
            a.vel = v;
            a.pos = next;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{LayoutConfig, LayoutKind};
    use humain_schema::geom::v2;
    use humain_schema::rng::Rng;

    #[test]
    fn relaxes_to_desired_speed_in_about_tau() {
        let lc = LayoutConfig {
            boxes: [0, 0],
            ..LayoutConfig::default()
        };
        let layout = Layout::build(LayoutKind::Plaza, &lc, &mut Rng::new(1));
        let c = CrowdConfig::default();
        let mut a = vec![Agent {
            pos: v2(11.0, 11.0),
            vel: v2(0.0, 0.0),
            desired: v2(1.3, 0.0),
            active: true,
            strength: 1.0,
            pinned: false,
        }];
        // After tau the speed is about (1 - 1/e) of the desired speed.
        let steps = (c.tau / 0.01).round() as usize;
        for _ in 0..steps {
            step(&mut a, &layout, &c, 0.01);
        }
        let s = a[0].vel.norm();
        assert!(
            (s - 1.3 * (1.0 - (-1.0f32).exp())).abs() < 0.05,
            "speed {s}"
        );
    }

    #[test]
    fn people_repel_each_other() {
        let lc = LayoutConfig {
            boxes: [0, 0],
            ..LayoutConfig::default()
        };
        let layout = Layout::build(LayoutKind::Plaza, &lc, &mut Rng::new(1));
        let c = CrowdConfig::default();
        let a = [
            Agent {
                pos: v2(10.0, 10.0),
                vel: v2(0.0, 0.0),
                desired: v2(0.0, 0.0),
                active: true,
                strength: 1.0,
                pinned: false,
            },
            Agent {
                pos: v2(10.6, 10.0),
                vel: v2(0.0, 0.0),
                desired: v2(0.0, 0.0),
                active: true,
                strength: 1.0,
                pinned: false,
            },
        ];
        assert!(acceleration(0, &a, &layout, &c).x < -0.5);
        assert!(acceleration(1, &a, &layout, &c).x > 0.5);
    }

    #[test]
    fn a_pinned_robot_pushes_people_but_does_not_move() {
        let lc = LayoutConfig {
            boxes: [0, 0],
            ..LayoutConfig::default()
        };
        let layout = Layout::build(LayoutKind::Plaza, &lc, &mut Rng::new(1));
        let c = CrowdConfig::default();
        let mut a = vec![
            Agent {
                pos: v2(10.0, 10.0),
                vel: v2(0.0, 0.0),
                desired: v2(0.0, 0.0),
                active: true,
                strength: 1.0,
                pinned: false,
            },
            Agent {
                pos: v2(10.6, 10.0),
                vel: v2(0.0, 0.0),
                desired: v2(0.0, 0.0),
                active: true,
                strength: 2.0,
                pinned: true,
            },
        ];
        step(&mut a, &layout, &c, 0.05);
        assert!(a[0].pos.x < 10.0);
        assert_eq!(a[1].pos, v2(10.6, 10.0));
    }
}
