//! The HST + MPC figure of one sample, top-down in the t0 robot frame: each forecast
//! person's observed track, the keep-out discs of its most likely mode at every future step
//! (light to dark with time), the MPC's plan, the ground truth, the goal's direction, and
//! the people's true futures dashed.

use super::canvas::{Canvas, Color, BLACK, GREY, LIGHT_GREY, WHITE};
use crate::mpc::{Disc, HumanForecast, MpcConfig};
use crate::Result;
use std::path::Path;

/// One person in the figure: the observed positions, the forecast, the true future (known
/// steps).
pub type FigurePerson<'a> = (Vec<[f64; 2]>, &'a HumanForecast, Vec<Option<[f64; 2]>>);

/// What the figure shows.
pub struct ForecastScene<'a> {
    pub title: String,
    /// T robot positions, oldest first (t0 last, at the origin).
    pub robot_history: Vec<[f64; 2]>,
    /// P positions each.
    pub plan: Vec<[f64; 2]>,
    pub truth: Vec<[f64; 2]>,
    pub goal: [f64; 2],
    pub people: Vec<FigurePerson<'a>>,
    pub mpc: &'a MpcConfig,
}

const PLAN: Color = [214, 39, 40];
const TRUTH: Color = [44, 160, 44];
const PERSON: Color = [31, 119, 180];
const GOAL: Color = [255, 180, 0];

/// A disc's outline, `thick` pixels.
fn ring(c: &mut Canvas, (cx, cy): (f64, f64), r: f64, thick: i64, color: Color) {
    let n = ((r * 0.8).ceil() as usize).clamp(16, 256);
    for i in 0..n {
        let (a0, a1) = (
            i as f64 / n as f64 * std::f64::consts::TAU,
            (i + 1) as f64 / n as f64 * std::f64::consts::TAU,
        );
        c.line(
            (cx + r * a0.cos(), cy + r * a0.sin()),
            (cx + r * a1.cos(), cy + r * a1.sin()),
            thick,
            color,
        );
    }
}

fn blend(a: Color, b: Color, t: f64) -> Color {
    [0, 1, 2].map(|i| (a[i] as f64 + (b[i] as f64 - a[i] as f64) * t).round() as u8)
}

pub fn forecast_figure(s: &ForecastScene<'_>, path: &Path) -> Result<()> {
    let (w, h) = (720u32, 640u32);
    let mut c = Canvas::new(w, h, WHITE);
    // Metres to pixels: x forward is up, y left is left; the origin a third from the bottom.
    let scale = 60.0; // px per metre: 10 m across
    let (ox, oy) = (w as f64 / 2.0, h as f64 * 0.72);
    let px = |p: [f64; 2]| (ox - p[1] * scale, oy - p[0] * scale);
    // A 1 m grid.
    for k in -6..=10 {
        let (x0, y0) = px([k as f64, -6.0]);
        let (x1, y1) = px([k as f64, 6.0]);
        c.line((x0, y0), (x1, y1), 1, LIGHT_GREY);
        let (x0, y0) = px([-3.0, k as f64]);
        let (x1, y1) = px([10.0, k as f64]);
        c.line((x0, y0), (x1, y1), 1, LIGHT_GREY);
    }
    // The keep-out discs of each person's most likely mode, light (soon) to dark (3 s).
    let p = s.plan.len().max(1);
    for (_, f, _) in &s.people {
        let Some(best) = (0..f.probs.len()).max_by(|&a, &b| f.probs[a].total_cmp(&f.probs[b]))
        else {
            continue;
        };
        for (j, (m, sigma)) in f.means[best].iter().zip(&f.sigmas[best]).enumerate() {
            let d = Disc {
                centre: *m,
                radius: s.mpc.r0 + s.mpc.k_sigma * sigma,
                weight: f.probs[best],
            };
            let shade = blend(
                [200, 215, 235],
                [40, 70, 140],
                j as f64 / (p - 1).max(1) as f64,
            );
            ring(&mut c, px(d.centre), d.radius * scale, 1, shade);
        }
    }
    let path_line = |c: &mut Canvas, pts: &[[f64; 2]], from: Option<[f64; 2]>, thick, color| {
        let mut prev = from;
        for &q in pts {
            if let Some(a) = prev {
                c.line(px(a), px(q), thick, color);
            }
            prev = Some(q);
        }
    };
    for (obs, _, future) in &s.people {
        path_line(&mut c, obs, None, 2, PERSON);
        if let Some(&last) = obs.last() {
            let (x, y) = px(last);
            c.circle(x, y, 4.0, PERSON);
        }
        // The true future, dotted.
        for q in future.iter().flatten() {
            let (x, y) = px(*q);
            c.circle(x, y, 1.8, GREY);
        }
    }
    path_line(&mut c, &s.robot_history, None, 3, BLACK);
    path_line(&mut c, &s.truth, Some([0.0, 0.0]), 3, TRUTH);
    path_line(&mut c, &s.plan, Some([0.0, 0.0]), 3, PLAN);
    // The plan's waypoints shaded as the discs are, so where the robot is at a step can be
    // matched with where the people are forecast then.
    for (j, q) in s.plan.iter().enumerate() {
        let (x, y) = px(*q);
        let shade = blend(
            [255, 200, 200],
            [120, 0, 0],
            j as f64 / (p - 1).max(1) as f64,
        );
        c.circle(x, y, 3.5, shade);
    }
    let (x, y) = px([0.0, 0.0]);
    c.circle(x, y, 5.0, BLACK);
    // The goal, or, when it is further, a marker 5 m along its direction (inside the plot).
    let g = s.goal;
    let dist = g[0].hypot(g[1]).max(1e-9);
    let shown = if dist > 5.0 {
        [g[0] / dist * 5.0, g[1] / dist * 5.0]
    } else {
        g
    };
    let (gx, gy) = px(shown);
    c.circle(gx, gy, 6.0, GOAL);
    let label_x = (gx as i64 + 8).min(w as i64 - 90);
    c.text(
        label_x,
        gy as i64 + 8,
        &format!("goal {dist:.0} m"),
        1,
        BLACK,
    );
    c.text(10, 10, &s.title, 2, BLACK);
    let legend: [(&str, Color); 6] = [
        ("MPC plan (dots light to dark by step)", PLAN),
        ("ground truth", TRUTH),
        ("robot past", BLACK),
        ("people: past, true future (dots)", PERSON),
        ("forecast discs, light = soon, dark = 3 s", [40, 70, 140]),
        ("goal (beyond 5 m: its direction, at 5 m)", GOAL),
    ];
    c.fill_rect(4, 30, 330, 34 + 14 * legend.len() as i64, WHITE);
    for (i, (label, color)) in legend.iter().enumerate() {
        let y = 34 + 14 * i as i64;
        c.fill_rect(10, y, 22, y + 8, *color);
        c.text(28, y, label, 1, BLACK);
    }
    c.save_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figure_draws_the_plan_the_truth_the_discs_and_the_goal() {
        let mpc = MpcConfig::default();
        let f = HumanForecast {
            probs: vec![1.0],
            means: vec![(1..=12).map(|k| [2.0, 1.5 - 0.25 * k as f64]).collect()],
            sigmas: vec![vec![0.2; 12]],
        };
        let scene = ForecastScene {
            title: "test".into(),
            robot_history: (0..6).map(|k| [-0.3 * (5 - k) as f64, 0.0]).collect(),
            plan: (1..=12)
                .map(|k| [0.3 * k as f64, 0.02 * k as f64])
                .collect(),
            truth: (1..=12)
                .map(|k| [0.3 * k as f64, -0.05 * k as f64])
                .collect(),
            goal: [15.0, 3.0],
            people: vec![(vec![[2.0, 2.5], [2.0, 2.0]], &f, vec![Some([2.0, 1.0]); 12])],
            mpc: &mpc,
        };
        let path = std::env::temp_dir().join(format!("humain-fig-{}.png", std::process::id()));
        forecast_figure(&scene, &path).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        let count = |c: Color| img.pixels().filter(|p| p.0 == c).count();
        // Each element is there (in the plot, not only in the legend's swatch of 12 x 8).
        for (what, c) in [
            ("plan", PLAN),
            ("truth", TRUTH),
            ("person", PERSON),
            ("goal", GOAL),
        ] {
            assert!(count(c) > 96, "{what}: {} pixels", count(c));
        }
        let _ = std::fs::remove_file(&path);
    }
}
