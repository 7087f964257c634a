//! The MPC's promises: limits respected, a static person on the line to the goal is passed
//! outside its disc, with nobody about it heads for the goal, and optimising lowers the
//! cost.

use super::*;
use crate::mpc::cem::shift_warm_start;
use crate::mpc::cost::penetration;
use crate::mpc::unicycle::{project, rollout};

const DT: f64 = 0.25;
const P: usize = 12;

fn start(speed: f64) -> State {
    State {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
        speed,
        turn_rate: 0.0,
    }
}

fn problem(goal: [f64; 2], keep_out: Vec<Vec<Disc>>) -> Problem {
    Problem {
        start: start(1.2),
        goal,
        keep_out,
        dt: DT,
        steps: P,
    }
}

/// One person standing at `at` for the whole horizon, certain (one mode, no spread).
fn standing(at: [f64; 2]) -> HumanForecast {
    HumanForecast {
        probs: vec![1.0],
        means: vec![vec![at; P]],
        sigmas: vec![vec![0.0; P]],
    }
}

fn assert_feasible(s: &State, controls: &[[f64; 2]], c: &MpcConfig) {
    let mut prev = [s.speed, s.turn_rate];
    for u in controls {
        assert!(u[0] >= 0.0 && u[0] <= c.max_speed + 1e-12, "{u:?}");
        assert!(u[1].abs() <= c.max_turn_rate + 1e-12, "{u:?}");
        assert!(
            (u[0] - prev[0]).abs() <= c.max_accel * DT + 1e-12,
            "{prev:?} -> {u:?}"
        );
        assert!(
            (u[1] - prev[1]).abs() <= c.max_turn_accel * DT + 1e-12,
            "{prev:?} -> {u:?}"
        );
        prev = *u;
    }
}

#[test]
fn projected_controls_respect_every_limit() {
    let c = MpcConfig::default();
    let s = start(0.4);
    let mut rng = humain_tensor::Rng::new(7);
    for _ in 0..200 {
        let mut u: Vec<[f64; 2]> = (0..P)
            .map(|_| [rng.range(-5.0, 5.0), rng.range(-9.0, 9.0)])
            .collect();
        u[3] = [f64::NAN, f64::INFINITY];
        project(&s, &mut u, &c, DT);
        assert_feasible(&s, &u, &c);
    }
    // A plan from the optimiser too.
    let pr = problem([10.0, 6.0], vec![]);
    let plan = plan(&pr, &c, None, 1);
    assert_feasible(&pr.start, &plan.controls, &c);
    // The rollout integrates what the controls say: straight at 1 m/s is 1 m per second.
    let path = rollout(&start(1.0), &[[1.0, 0.0]; 4], DT);
    assert!((path[3][0] - 1.0).abs() < 1e-12 && path[3][1].abs() < 1e-12);
}

#[test]
fn with_nobody_about_it_heads_for_the_goal() {
    let c = MpcConfig::default();
    for goal in [[15.0, 0.0], [10.0, 7.0], [10.0, -7.0]] {
        let pr = problem(goal, vec![]);
        let plan = plan(&pr, &c, None, 3);
        let end = plan.path[P - 1];
        let before = goal[0].hypot(goal[1]);
        let after = (goal[0] - end[0]).hypot(goal[1] - end[1]);
        let travelled: f64 = plan.controls.iter().map(|u| u[0] * DT).sum();
        // It moves on, and gets closer to the goal than the same distance straight ahead
        // would (nearly all of it for a goal dead ahead).
        assert!(
            travelled > 0.5 * c.preferred_speed * DT * P as f64,
            "{travelled}"
        );
        let straight = before - (goal[0] - travelled).hypot(goal[1]);
        let margin = if goal[1] == 0.0 { -0.01 } else { 0.05 };
        assert!(
            before - after > straight + margin,
            "goal {goal:?}: from {before:.2} to {after:.2} m; straight ahead {straight:.2} m closer"
        );
        // It turns to the goal's side.
        let bearing = goal[1].atan2(goal[0]);
        assert!(
            end[2] * bearing.signum() > 0.05 || bearing.abs() < 0.05,
            "goal {goal:?}: end heading {:.2}, bearing {bearing:.2}",
            end[2]
        );
    }
}

#[test]
fn a_person_on_the_line_to_the_goal_is_passed_outside_their_disc() {
    // As a hard constraint the disc is never entered; as the soft hinge alone, barely.
    for (hard, slack) in [(true, 0.0), (false, 0.05)] {
        let c = MpcConfig {
            hard_keep_out: hard,
            ..MpcConfig::default()
        };
        let person = [2.0, 0.0];
        let discs = keep_out_discs(&[standing(person)], P, &c);
        let radius = c.r0;
        assert!(discs.iter().all(|d| d.len() == 1 && d[0].radius == radius));
        let pr = problem([15.0, 0.0], discs.clone());
        let plan = plan(&pr, &c, None, 5);
        let closest = plan
            .path
            .iter()
            .map(|q| (q[0] - person[0]).hypot(q[1] - person[1]))
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest >= radius - slack - 1e-9,
            "hard {hard}: came within {closest:.3} m (disc {radius} m)"
        );
        // And it still makes progress past them rather than stopping short.
        assert!(plan.path[P - 1][0] > person[0], "{:?}", plan.path[P - 1]);
        if hard {
            let inside = |(q, d): (&[f64; 3], &Vec<Disc>)| penetration([q[0], q[1]], d).1 > 0.0;
            assert!(!plan.path.iter().zip(&discs).any(inside));
        }
    }
}

#[test]
fn optimising_lowers_the_cost() {
    let c = MpcConfig::default();
    let people = [standing([2.0, 0.2]), standing([3.0, -0.6])];
    let pr = problem([12.0, 3.0], keep_out_discs(&people, P, &c));
    let plan = plan(&pr, &c, None, 11);
    let h = &plan.best_cost_per_iteration;
    assert_eq!(h.len(), c.iterations + 1);
    assert!(h.windows(2).all(|w| w[1] <= w[0]), "{h:?}");
    assert!(h[h.len() - 1] < 0.95 * h[0], "{h:?}");
    // The same seed gives the same plan; a warm start from it is no worse.
    let again = super::plan(&pr, &c, None, 11);
    assert_eq!(plan.controls, again.controls);
    let warm = super::plan(&pr, &c, Some(&plan.controls), 12);
    assert!(warm.cost <= plan.cost + 1e-12);
    assert_eq!(
        shift_warm_start(&[[1.0, 0.0], [2.0, 0.1]]),
        vec![[2.0, 0.1], [2.0, 0.1]]
    );
}

#[test]
fn the_start_state_comes_from_the_odometry() {
    // Moving at 0.3 m per step along a heading of 0.1 rad that turned 0.05 rad last step.
    let h = [
        [
            -0.3 * 0.05f64.cos(),
            -0.3 * 0.05f64.sin(),
            0.05f64.cos(),
            0.05f64.sin(),
        ],
        [0.0, 0.0, 0.1f64.cos(), 0.1f64.sin()],
    ];
    let s = State::from_history(&h, 4.0);
    assert!((s.yaw - 0.1).abs() < 1e-12);
    assert!((s.turn_rate - 0.2).abs() < 1e-9, "{s:?}");
    assert!(
        (s.speed - 0.3 * 4.0 * (0.05f64).cos()).abs() < 1e-9,
        "{s:?}"
    );
    assert_eq!(State::from_history(&h[1..], 4.0).speed, 0.0);
}

#[test]
fn bad_configs_are_refused() {
    let mut c = MpcConfig::default();
    assert!(c.validate().is_ok());
    c.population = 0;
    c.elites = 5;
    c.w_keep_out = f64::NAN;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("population") && e.contains("w_keep_out"), "{e}");
}
