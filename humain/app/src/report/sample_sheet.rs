//! The picture of one sample used by `humain data show`: the T observed frames (the last one
//! with the stored keypoints projected through the manifest's camera, a direct check that
//! labels and image agree), a top-down view in the t0 robot frame (robot history and
//! future, goal, humans as numbered dots with facing arrows, their past and future), and
//! each human's skeleton.

use super::canvas::Canvas;
use humain_data::dataset::{DataError, Dataset};
use humain_schema::format::Manifest;

/// Distinct colours for human slots.
pub const SLOT_COLORS: [[u8; 3]; 10] = [
    [230, 25, 75],
    [60, 180, 75],
    [255, 225, 25],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [210, 245, 60],
    [250, 190, 212],
];

fn part_color(m: &Manifest, j: usize) -> [u8; 3] {
    let colors = [[255, 80, 80], [255, 220, 60], [80, 220, 80], [80, 160, 255]];
    for (i, b) in m.body_parts.iter().enumerate() {
        if j >= b.first && j < b.first + b.count {
            return colors[i % 4];
        }
    }
    [255, 255, 255]
}

/// Bones by keypoint name, so the sheet works for any dataset whose names match ours.
fn bones(m: &Manifest) -> Vec<(usize, usize)> {
    let idx = |n: &str| m.keypoints.iter().position(|k| k == n);
    humain_schema::skeleton::BONES
        .iter()
        .filter_map(|&(a, b)| {
            let na = humain_schema::skeleton::KEYPOINT_NAMES[a];
            let nb = humain_schema::skeleton::KEYPOINT_NAMES[b];
            Some((idx(na)?, idx(nb)?))
        })
        .collect()
}

/// Draws the sheet of sample i.
pub fn sample_sheet(ds: &Dataset, i: usize) -> Result<Canvas, DataError> {
    let m = ds.manifest();
    let s = ds.sample_labels(i)?;
    let (iw, ih) = (m.image.width, m.image.height);
    let scale = (192 / iw.max(1)).max(1);
    let (fw, fh) = (iw * scale, ih * scale);
    let cols = 3usize;
    let rows = m.t_obs.div_ceil(cols);
    let td = 2 * fh.max(192);
    let strip = 150;
    let width = cols * fw + td + 8;
    let height = (rows * fh).max(td) + strip;
    let mut cv = Canvas::new(width as u32, height as u32, [24, 24, 28]);
    let first = s.t0 + 1 - m.t_obs;
    let ep = ds.episode(s.episode)?;
    for ti in 0..m.t_obs {
        let f = first + ti;
        let rgb = ds.frame_rgb(s.episode, f)?;
        let (x0, y0) = ((ti % cols) * fw, (ti / cols) * fh);
        cv.blit_scaled(x0 as i64, y0 as i64, &rgb, iw, ih, scale as i64);
        cv.text(
            x0 as i64 + 3,
            y0 as i64 + 3,
            &f.to_string(),
            1,
            [255, 255, 255],
        );
    }
    // Overlay the stored keypoints of the t0 frame, projected with the manifest's camera.
    {
        let ti = m.t_obs - 1;
        let (x0, y0) = ((ti % cols) * fw, (ti / cols) * fh);
        let r = &ep.robot_pose[s.t0 * 3..s.t0 * 3 + 3];
        let c = &m.camera;
        let (sy, cy) = r[2].sin_cos();
        let (sp, cp) = c.pitch_rad.sin_cos();
        let k_n = ep.humans;
        let j_n = m.keypoints.len();
        let project = |p: &[f32]| -> Option<(f32, f32)> {
            let (dx, dy, dz) = (p[0] - r[0], p[1] - r[1], p[2] - c.height_m);
            // Robot axes, then camera axes (right, up, forward).
            let (fx, ly) = (cy * dx + sy * dy, -sy * dx + cy * dy);
            let fwd = cp * fx + sp * dz;
            let up = -sp * fx + cp * dz;
            if fwd < 0.2 {
                return None;
            }
            Some((c.cx + c.fx * (-ly) / fwd, c.cy - c.fy * up / fwd))
        };
        for (slot, &tid) in s.track_ids.iter().enumerate() {
            if tid < 0 {
                continue;
            }
            let k = ep
                .human_track_id
                .iter()
                .position(|&t| t == tid)
                .unwrap_or(0);
            let base = (s.t0 * k_n + k) * j_n * 3;
            let kp = &ep.human_keypoints[base..base + j_n * 3];
            for &(a, b) in &bones(m) {
                if let (Some(pa), Some(pb)) = (
                    project(&kp[a * 3..a * 3 + 3]),
                    project(&kp[b * 3..b * 3 + 3]),
                ) {
                    if pa.0.abs() < 4.0 * iw as f32 && pb.0.abs() < 4.0 * iw as f32 {
                        let sc = scale as f32;
                        let (ax, ay) = (x0 as f32 + pa.0 * sc, y0 as f32 + pa.1 * sc);
                        let (bx, by) = (x0 as f32 + pb.0 * sc, y0 as f32 + pb.1 * sc);
                        if ax >= x0 as f32
                            && ax < (x0 + fw) as f32
                            && bx >= x0 as f32
                            && bx < (x0 + fw) as f32
                            && ay >= y0 as f32
                            && ay < (y0 + fh) as f32
                            && by >= y0 as f32
                            && by < (y0 + fh) as f32
                        {
                            cv.line(
                                (ax as f64, ay as f64),
                                (bx as f64, by as f64),
                                1,
                                SLOT_COLORS[slot % 10],
                            );
                        }
                    }
                }
            }
        }
    }
    // Top-down view, t0 robot frame: x forward (up), y left (left); 24 m across.
    let ox = cols * fw + 8;
    let ppm = td as f32 / 24.0;
    cv.clip = (ox as i64, 0, (ox + td) as i64, td as i64);
    let to_px = |x: f32, y: f32| {
        (
            ox as f32 + td as f32 * 0.5 - y * ppm,
            td as f32 - (x + 6.0) * ppm,
        )
    };
    for g in -2..=4 {
        let (ax, ay) = to_px(g as f32 * 5.0, -12.0);
        let (bx, by) = to_px(g as f32 * 5.0, 12.0);
        cv.line(
            (ax as f64, ay as f64),
            (bx as f64, by as f64),
            1,
            [55, 55, 62],
        );
    }
    for g in -2..=2 {
        let (ax, ay) = to_px(-6.0, g as f32 * 5.0);
        let (bx, by) = to_px(18.0, g as f32 * 5.0);
        cv.line(
            (ax as f64, ay as f64),
            (bx as f64, by as f64),
            1,
            [55, 55, 62],
        );
    }
    let (mn, pn) = (m.max_humans, m.t_pred);
    for slot in 0..mn {
        if s.track_ids[slot] < 0 {
            continue;
        }
        let col = SLOT_COLORS[slot % 10];
        let dim = [col[0] / 2, col[1] / 2, col[2] / 2];
        for p in 0..pn {
            if s.human_future_mask[slot * pn + p] == 1 {
                let o = (slot * pn + p) * 2;
                let (x, y) = to_px(s.human_future[o], s.human_future[o + 1]);
                cv.circle(x as f64, y as f64, 1.0, dim);
            }
        }
        for ti in 0..m.t_obs {
            let sm = ti * mn + slot;
            if s.human_mask[sm] == 0 {
                continue;
            }
            let (x, y) = to_px(s.human_pos[sm * 2], s.human_pos[sm * 2 + 1]);
            if ti + 1 < m.t_obs {
                cv.circle(x as f64, y as f64, 1.5, col);
            } else {
                let (fx, fy) = (s.human_facing[sm * 2], s.human_facing[sm * 2 + 1]);
                let (ax, ay) = to_px(
                    s.human_pos[sm * 2] + fx * 1.0,
                    s.human_pos[sm * 2 + 1] + fy * 1.0,
                );
                cv.line(
                    (x as f64, y as f64),
                    (ax as f64, ay as f64),
                    2,
                    [255, 255, 255],
                );
                cv.circle(x as f64, y as f64, 4.5, col);
                cv.text(x as i64 + 6, y as i64 - 12, &slot.to_string(), 1, col);
            }
        }
    }
    for p in 0..pn {
        let (x, y) = to_px(s.future[p * 2], s.future[p * 2 + 1]);
        cv.circle(x as f64, y as f64, 2.5, [60, 230, 90]);
    }
    for t in 0..m.t_obs {
        let (x, y) = to_px(s.robot_history[t * 4], s.robot_history[t * 4 + 1]);
        cv.circle(x as f64, y as f64, 2.5, [80, 150, 255]);
    }
    let (rx, ry) = to_px(0.0, 0.0);
    let (hx, hy) = to_px(0.8, 0.0);
    cv.line(
        (rx as f64, ry as f64),
        (hx as f64, hy as f64),
        3,
        [80, 150, 255],
    );
    // Goal: a red cross, clamped to the view's edge when it lies outside.
    let (gx, gy) = to_px(s.goal[0].clamp(-6.0, 18.0), s.goal[1].clamp(-12.0, 12.0));
    cv.line(
        ((gx - 6.0) as f64, (gy - 6.0) as f64),
        ((gx + 6.0) as f64, (gy + 6.0) as f64),
        3,
        [255, 60, 60],
    );
    cv.line(
        ((gx - 6.0) as f64, (gy + 6.0) as f64),
        ((gx + 6.0) as f64, (gy - 6.0) as f64),
        3,
        [255, 60, 60],
    );
    cv.unclip();
    // Skeletons of the humans at t0 (oblique view from behind the robot), numbered.
    let top = height - strip;
    let pw = (width / mn.max(1)).min(110);
    let j_n = m.keypoints.len();
    for slot in 0..mn {
        let sm = (m.t_obs - 1) * mn + slot;
        if s.track_ids[slot] < 0 || s.human_mask[sm] == 0 {
            continue;
        }
        let cx = (slot * pw + pw / 2) as f32;
        let cy = top as f32 + 70.0;
        let sc = 55.0;
        let kp = &s.human_keypoints[sm * j_n * 3..(sm + 1) * j_n * 3];
        let proj = |j: usize| {
            let (x, y, z) = (kp[j * 3], kp[j * 3 + 1], kp[j * 3 + 2]);
            (cx + (-y + 0.35 * x) * sc, cy - (z - 0.15 * x) * sc)
        };
        for &(a, b) in &bones(m) {
            let (pa, pb) = (proj(a), proj(b));
            cv.line(
                (pa.0 as f64, pa.1 as f64),
                (pb.0 as f64, pb.1 as f64),
                2,
                part_color(m, b),
            );
        }
        cv.text(
            (slot * pw + 4) as i64,
            top as i64 + 4,
            &slot.to_string(),
            1,
            SLOT_COLORS[slot % 10],
        );
    }
    Ok(cv)
}
