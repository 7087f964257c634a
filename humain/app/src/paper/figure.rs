//! The paper's qualitative figure (its Fig. 5): for a few samples, every method's path
//! projected onto the last observed egocentric frame, with the ground truth and the goal,
//! beside a top-down panel of the people (positions and facing) and the same paths.

use crate::report::canvas::{Canvas, Color, BLACK, WHITE};
use crate::Result;
use humain_data::Dataset;
use humain_schema::format::CameraInfo;
use std::path::Path;

/// Paths drawn, in order, with their colours: the ground truth first.
pub const DRAWN: [(&str, &str, Color); 6] = [
    ("truth", "ground truth", [40, 200, 70]),
    ("humain", "HumAIN", [230, 40, 40]),
    ("gnm", "GNM", [40, 120, 230]),
    ("vint", "ViNT", [250, 170, 20]),
    ("nomad", "NoMaD", [170, 60, 200]),
    ("hst-mpc", "HST + MPC", [20, 200, 210]),
];

/// The rule that picks the figure's samples: among those with a person within
/// `NEAR_M` of the robot at t0, the ones whose true path turns most (the angle of its last
/// step against the robot's heading at t0), ties to the lower index, at most one per
/// episode (neighbouring windows of one episode look alike); if too few have anyone that
/// near, the rest by the same turn among the others.
pub const NEAR_M: f32 = 3.0;

/// Heading change (rad) of the true path over the horizon, and whether a person is near.
pub fn turn_and_near(ds: &Dataset, i: usize) -> Result<(f32, bool)> {
    let s = ds.sample_labels(i)?;
    let m = ds.manifest();
    let p = m.t_pred;
    let (a, b) = (
        [s.future[2 * p - 4], s.future[2 * p - 3]],
        [s.future[2 * p - 2], s.future[2 * p - 1]],
    );
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let turn = if dx.hypot(dy) > 1e-3 {
        dy.atan2(dx).abs()
    } else {
        0.0
    };
    let last = (m.t_obs - 1) * m.max_humans;
    let near = (0..m.max_humans).any(|h| {
        s.human_mask[last + h] == 1
            && s.human_pos[2 * (last + h)].hypot(s.human_pos[2 * (last + h) + 1]) < NEAR_M
    });
    Ok((turn, near))
}

/// The `n` samples of the figure (see [`NEAR_M`]).
pub fn pick(ds: &Dataset, n: usize) -> Result<Vec<usize>> {
    let mut scored = Vec::with_capacity(ds.len());
    for i in 0..ds.len() {
        let (turn, near) = turn_and_near(ds, i)?;
        scored.push((!near, -turn, i, ds.sample_labels(i)?.episode));
    }
    scored.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut episodes = std::collections::HashSet::new();
    Ok(scored
        .iter()
        .filter(|s| episodes.insert(s.3))
        .take(n)
        .map(|s| s.2)
        .collect())
}

/// A robot-frame ground point (x forward, y left, z 0) in the image, if in front.
fn project(c: &CameraInfo, x: f32, y: f32) -> Option<(f64, f64)> {
    let (sp, cp) = c.pitch_rad.sin_cos();
    let dz = -c.height_m;
    let fwd = cp * x + sp * dz;
    let up = -sp * x + cp * dz;
    (fwd > 0.2).then(|| {
        (
            (c.cx + c.fx * (-y) / fwd) as f64,
            (c.cy - c.fy * up / fwd) as f64,
        )
    })
}

const PANEL: i64 = 256;
/// Metres across the top-down panel; the robot sits 2 m above its bottom edge.
const TOP_DOWN_M: f32 = 10.0;

/// One sample's row: `paths` are (name, waypoints in the t0 robot frame).
fn draw_sample(
    cv: &mut Canvas,
    ds: &Dataset,
    i: usize,
    paths: &[(&str, Vec<[f64; 2]>)],
    y0: i64,
) -> Result<()> {
    let m = ds.manifest();
    let s = ds.sample_labels(i)?;
    let (iw, ih) = (m.image.width, m.image.height);
    let rgb = ds.frame_rgb(s.episode, s.t0)?;
    let scale = (PANEL / iw.max(ih).max(1) as i64).max(1);
    cv.blit_scaled(0, y0, &rgb, iw, ih, scale);
    let colour = |name: &str| DRAWN.iter().find(|d| d.0 == name).map_or(WHITE, |d| d.2);
    // On the frame: each path from the robot's feet, through the camera.
    cv.clip = (0, y0, iw as i64 * scale, y0 + ih as i64 * scale);
    let sc = scale as f64;
    let thick = |name: &str| if name == "truth" { 3 } else { 2 };
    // The ground truth (first) is drawn last, over the others.
    for (name, pts) in paths.iter().rev() {
        let mut prev = project(&m.camera, 0.3, 0.0);
        for q in pts {
            let cur = project(&m.camera, q[0] as f32, q[1] as f32);
            if let (Some(a), Some(b)) = (prev, cur) {
                cv.line(
                    (a.0 * sc, y0 as f64 + a.1 * sc),
                    (b.0 * sc, y0 as f64 + b.1 * sc),
                    thick(name),
                    colour(name),
                );
            }
            prev = cur;
        }
    }
    if let Some(g) = project(&m.camera, s.goal[0], s.goal[1]) {
        star(cv, g.0 * sc, y0 as f64 + g.1 * sc, [255, 230, 0]);
    }
    // Top-down, t0 robot frame: x forward (up), y left (left).
    let ox = PANEL + 8;
    cv.clip = (ox, y0, ox + PANEL, y0 + PANEL);
    cv.fill_rect(ox, y0, ox + PANEL, y0 + PANEL, [30, 30, 36]);
    let ppm = PANEL as f32 / TOP_DOWN_M;
    let px = |x: f32, y: f32| {
        (
            (ox as f32 + PANEL as f32 * 0.5 - y * ppm) as f64,
            (y0 as f32 + PANEL as f32 - (x + 2.0) * ppm) as f64,
        )
    };
    let last = (m.t_obs - 1) * m.max_humans;
    for h in 0..m.max_humans {
        if s.human_mask[last + h] == 0 {
            continue;
        }
        let j = last + h;
        let (x, y) = (s.human_pos[2 * j], s.human_pos[2 * j + 1]);
        let (fx, fy) = (s.human_facing[2 * j], s.human_facing[2 * j + 1]);
        let (a, b) = (px(x, y), px(x + 0.8 * fx, y + 0.8 * fy));
        cv.line(a, b, 2, WHITE);
        cv.circle(a.0, a.1, 4.0, [200, 200, 200]);
    }
    for (name, pts) in paths.iter().rev() {
        let mut prev = px(0.0, 0.0);
        for q in pts {
            let cur = px(q[0] as f32, q[1] as f32);
            cv.line(prev, cur, thick(name), colour(name));
            prev = cur;
        }
    }
    let r = px(0.0, 0.0);
    cv.circle(r.0, r.1, 4.0, [80, 150, 255]);
    let half = TOP_DOWN_M / 2.0;
    let g = px(
        s.goal[0].clamp(-2.0, TOP_DOWN_M - 2.0),
        s.goal[1].clamp(-half, half),
    );
    star(cv, g.0, g.1, [255, 230, 0]);
    cv.unclip();
    cv.text(2 * PANEL + 16, y0 + 4, &format!("sample {i}"), 1, BLACK);
    Ok(())
}

/// A five-pointed star outline of radius 7 at (x, y).
fn star(cv: &mut Canvas, x: f64, y: f64, c: Color) {
    let pt = |k: usize| {
        let a = -std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::TAU * 2.0 / 5.0;
        (x + 7.0 * a.cos(), y + 7.0 * a.sin())
    };
    for k in 0..5 {
        cv.line(pt(k), pt(k + 1), 2, c);
    }
}

/// The figure of `samples` of `ds` into `png`; `paths(i)` gives each method's path on
/// sample `i` (the ground truth is taken from the data).
pub fn figure(
    ds: &Dataset,
    title: &str,
    samples: &[usize],
    paths: &dyn Fn(usize) -> Vec<(&'static str, Vec<[f64; 2]>)>,
    png: &Path,
) -> Result<()> {
    let legend_h = 44i64;
    let row_h = PANEL + 12;
    let w = 2 * PANEL + 104;
    let h = legend_h + row_h * samples.len() as i64;
    let mut cv = Canvas::new(w as u32, h as u32, WHITE);
    cv.text(4, 4, title, 1, BLACK);
    let mut x = 4;
    for (_, label, c) in DRAWN {
        cv.fill_rect(x, 22, x + 12, 32, c);
        cv.text(x + 16, 24, label, 1, BLACK);
        x += 28 + Canvas::text_width(label, 1);
    }
    let p = ds.manifest().t_pred;
    for (k, &i) in samples.iter().enumerate() {
        let s = ds.sample_labels(i)?;
        let truth: Vec<[f64; 2]> = (0..p)
            .map(|j| [s.future[2 * j] as f64, s.future[2 * j + 1] as f64])
            .collect();
        let mut drawn = paths(i);
        drawn.insert(0, ("truth", truth));
        draw_sample(&mut cv, ds, i, &drawn, legend_h + k as i64 * row_h)?;
    }
    cv.save_png(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_points_ahead_project_below_the_horizon_and_left_is_left() {
        let c = CameraInfo {
            height_m: 0.6,
            pitch_rad: 0.0,
            hfov_deg: 90.0,
            fx: 32.0,
            fy: 32.0,
            cx: 32.0,
            cy: 32.0,
        };
        let (u, v) = project(&c, 2.0, 0.0).unwrap();
        assert!((u - 32.0).abs() < 1e-6);
        // 0.6 m below the camera at 2 m: 32 * 0.3 px under the centre.
        assert!((v - (32.0 + 32.0 * 0.3)).abs() < 1e-4);
        let (ul, _) = project(&c, 2.0, 1.0).unwrap();
        assert!(ul < 32.0, "a point to the left is left of the centre");
        assert!(project(&c, -1.0, 0.0).is_none(), "behind the camera");
    }
}
