//! The gait model that drives the 30-keypoint skeleton (`humain_schema::skeleton`).
//!
//! Step length and cadence follow speed, arms swing opposite to legs, standing is still.
//! Intent shows in the pose before it shows in the path: the head turns toward the heading
//! the path will have `head_lead_s` later, the torso toward the heading `torso_lead_s`
//! later; before starting to walk the body leans forward; before stopping the steps
//! shorten (and quicken). With every lead and amplitude zero (the control) the pose is a
//! function of the current motion only.

use crate::config::GaitConfig;
use crate::pedestrians::CrowdTrack;
use humain_schema::geom::{v3, wrap, V2, V3};
use humain_schema::skeleton::{kp, J};

/// The pose of one person at one time: keypoints (world, metres, z up) and the yaws the
/// renderer needs.
#[derive(Clone, Debug)]
pub struct Pose {
    pub kp: [V3; J],
    pub head_yaw: f32,
    pub torso_yaw: f32,
    pub pelvis_yaw: f32,
    /// Head centre and radius (for the renderer).
    pub head_centre: V3,
    pub head_radius: f32,
}

/// The path heading of every person at every step: the direction of motion when walking,
/// the standing facing otherwise, unwrapped and lightly smoothed (the last 0.25 s).
// Indexed loops: the tables are [step][person], filled person by person.
#[allow(clippy::needless_range_loop)]
pub fn path_headings(track: &CrowdTrack) -> Vec<Vec<f32>> {
    let steps = track.pos.len();
    let n = track.people.len();
    let mut h = vec![vec![0.0f32; n]; steps];
    for i in 0..n {
        let mut raw = Vec::with_capacity(steps);
        let mut last = 0.0f32;
        for s in 0..steps {
            let v = track.vel[s][i];
            let a = if v.norm() > 0.3 {
                v.angle()
            } else {
                track.stand_facing[s][i]
            };
            let a = if s == 0 { a } else { last + wrap(a - last) };
            raw.push(a);
            last = a;
        }
        // A trailing window: the heading at step s depends on the past only, so that in the
        // control world the pose shows nothing of the future.
        let w = 4usize;
        for s in 0..steps {
            let lo = s.saturating_sub(w);
            let hi = s;
            let m: f32 = raw[lo..=hi].iter().sum::<f32>() / (hi - lo + 1) as f32;
            h[s][i] = m;
        }
    }
    h
}

/// Gait state integrated along the track: the phase of every person at every step.
pub struct Gait {
    pub phase: Vec<Vec<f32>>,
    /// Step amplitude factor (1 = normal, < 1 = shortened before a stop).
    pub amp: Vec<Vec<f32>>,
    /// Forward lean (rad).
    pub lean: Vec<Vec<f32>>,
    /// Amplitude (0..1) of the small first step a standing person takes just before
    /// walking off (0 for the control).
    pub prestep: Vec<Vec<f32>>,
}

fn stride_length(height: f32, speed: f32) -> f32 {
    (1.4 * height / 1.75 * (speed / 1.3).max(0.05).sqrt()).clamp(0.3, 1.9)
}

/// Integrates the gait phase with the cadence that gives the current speed.
pub fn integrate_gait(track: &CrowdTrack, g: &GaitConfig) -> Gait {
    let steps = track.pos.len();
    let n = track.people.len();
    let dt = track.dt;
    let speed = |s: usize, i: usize| track.vel[s.min(steps - 1)][i].norm();
    let stop_k = (g.stop_lead_s / dt).round() as usize;
    let start_k = (g.start_lead_s / dt).round() as usize;
    let mut phase = vec![vec![0.0f32; n]; steps];
    let mut amp = vec![vec![1.0f32; n]; steps];
    let mut lean = vec![vec![0.0f32; n]; steps];
    let mut prestep = vec![vec![0.0f32; n]; steps];
    for i in 0..n {
        let h = track.people[i].height;
        let mut ph = (track.people[i].look % 628) as f32 / 100.0;
        for s in 0..steps {
            let v = speed(s, i);
            // Before a stop: the least speed over the coming stop_lead_s.
            let mut a = 1.0;
            if stop_k > 0 && v > 0.3 {
                let vmin = (s..=s + stop_k)
                    .map(|k| speed(k, i))
                    .fold(f32::INFINITY, f32::min);
                let drop = ((v - vmin) / v).clamp(0.0, 1.0);
                a = 1.0 - g.stop_shortening * drop;
            }
            // Before a start: the greatest speed over the coming start_lead_s.
            let mut l = 0.05 * (v / 1.3).min(1.5);
            let mut pre = 0.0;
            if start_k > 0 && v < 0.6 {
                let vmax = (s..=s + start_k).map(|k| speed(k, i)).fold(0.0, f32::max);
                let ramp = ((vmax - v) / 0.8).clamp(0.0, 1.0);
                l += g.start_lean_rad * ramp;
                pre = ramp;
            }
            let stride = stride_length(h, v) * a;
            if v > 0.05 {
                ph += std::f32::consts::TAU * v / stride * dt;
            } else if pre > 0.0 {
                // The first step: the legs start to swing before the body moves.
                ph += std::f32::consts::TAU * 0.9 * pre * dt;
            }
            prestep[s][i] = pre;
            phase[s][i] = ph % std::f32::consts::TAU;
            amp[s][i] = a;
            lean[s][i] = l;
        }
    }
    Gait {
        phase,
        amp,
        lean,
        prestep,
    }
}

/// How much earlier or later than the config's leads this person's body shows intent
/// (people differ): uniform in [1 - lead_spread, 1 + lead_spread], from their look bits.
pub fn lead_factor(look: u32, g: &GaitConfig) -> f32 {
    let u = ((look >> 24) & 0xFF) as f32 / 255.0;
    1.0 + g.lead_spread.clamp(0.0, 1.0) * (2.0 * u - 1.0)
}

/// The pose of person `i` at step `s`.
#[allow(clippy::too_many_arguments)]
pub fn pose(
    track: &CrowdTrack,
    headings: &[Vec<f32>],
    gait: &Gait,
    g: &GaitConfig,
    glance: f32,
    s: usize,
    i: usize,
) -> Pose {
    let steps = track.pos.len();
    let dt = track.dt;
    let factor = lead_factor(track.people[i].look, g);
    let at = |lead: f32| headings[(s + (lead * factor / dt).round() as usize).min(steps - 1)][i];
    let h_now = headings[s][i];
    let torso_yaw = h_now + g.torso_gain * wrap(at(g.torso_lead_s) - h_now);
    let mut head_yaw = h_now + g.head_gain * wrap(at(g.head_lead_s) - h_now) + glance;
    // The neck turns at most 80 degrees from the torso.
    let rel = wrap(head_yaw - torso_yaw).clamp(-1.4, 1.4);
    head_yaw = torso_yaw + rel;
    let person = &track.people[i];
    let k = person.height / 1.75;
    let v = track.vel[s][i].norm();
    let ph = gait.phase[s][i];
    let a = gait.amp[s][i];
    let lean = gait.lean[s][i];
    let p = track.pos[s][i];
    let z = v3(0.0, 0.0, 1.0);
    let horiz = |yaw: f32| {
        let d = V2::from_angle(yaw);
        (v3(d.x, d.y, 0.0), v3(-d.y, d.x, 0.0))
    };
    let (fp, lp) = horiz(h_now);
    let (ft, lt) = horiz(torso_yaw);
    let (fh, lh) = horiz(head_yaw);
    // Swing amplitude grows with speed; zero when standing.
    let walk = ((v / 1.3).clamp(0.0, 1.3).powf(0.7) * a).max(0.35 * gait.prestep[s][i]);
    let thigh_amp = 0.42 * walk;
    let (thigh, shin) = (0.45 * k, 0.43 * k);
    let leg = |side: f32| -> (V3, V3, f32) {
        // side = +1 left, -1 right; the right leg is half a cycle behind.
        let phi = ph
            + if side > 0.0 {
                0.0
            } else {
                std::f32::consts::PI
            };
        let alpha = thigh_amp * phi.sin();
        let beta = 0.9 * walk * phi.cos().max(0.0) + 0.05;
        let knee = fp * (thigh * alpha.sin()) - z * (thigh * alpha.cos());
        let sa = alpha - beta;
        let ankle = knee + fp * (shin * sa.sin()) - z * (shin * sa.cos());
        (knee, ankle, -ankle.z)
    };
    let (lk, la, ld) = leg(1.0);
    let (rk, ra, rd) = leg(-1.0);
    // The pelvis height keeps the lower ankle at ankle height above the ground.
    let ankle_h = 0.07 * k;
    let pelvis_z = ld.max(rd) + ankle_h;
    let pelvis = v3(p.x, p.y, pelvis_z);
    let hip_w = 0.09 * k;
    let lhip = pelvis + lp * hip_w;
    let rhip = pelvis - lp * hip_w;
    let up_t = (ft * lean.sin() + z * lean.cos()).normalized();
    let spine = pelvis + up_t * (0.17 * k);
    let chest = pelvis + up_t * (0.34 * k);
    let neck = pelvis + up_t * (0.52 * k);
    let sh_c = pelvis + up_t * (0.47 * k);
    let sh_w = 0.18 * k;
    let lsh = sh_c + lt * sh_w;
    let rsh = sh_c - lt * sh_w;
    let head_r = 0.11 * k;
    let head_centre = neck + z * (0.14 * k) + ft * (0.02 * k);
    let arm = |sh: V3, side: f32, swing: f32| -> (V3, V3, V3) {
        let gamma = swing;
        let out = lt * (side * 0.03 * k);
        let elbow = sh + ft * (0.29 * k * gamma.sin()) - z * (0.29 * k * gamma.cos()) + out;
        let e = gamma + 0.25 + 0.3 * walk;
        let wrist = elbow + ft * (0.26 * k * e.sin()) - z * (0.26 * k * e.cos());
        let hand = wrist + ft * (0.08 * k * e.sin()) - z * (0.08 * k * e.cos());
        (elbow, wrist, hand)
    };
    let arm_amp = 0.5 * thigh_amp;
    // The left arm swings with the right leg.
    let (le, lw, lhd) = arm(lsh, 1.0, -arm_amp * ph.sin());
    let (re, rw, rhd) = arm(rsh, -1.0, arm_amp * ph.sin());
    let foot = |hip: V3, ank: V3, side: f32| -> (V3, V3, V3, V3) {
        let a = hip + ank;
        let heel = a - fp * (0.05 * k) - z * (0.05 * k);
        let big = a + fp * (0.16 * k) - z * (0.06 * k) - lp * (side * 0.02 * k);
        let small = a + fp * (0.13 * k) - z * (0.06 * k) + lp * (side * 0.04 * k);
        (a, heel, big, small)
    };
    let (la, lheel, lbig, lsmall) = foot(lhip, la, 1.0);
    let (ra, rheel, rbig, rsmall) = foot(rhip, ra, -1.0);
    let hc = head_centre;
    let mut kpts = [V3::default(); J];
    use kp::*;
    kpts[HEAD_TOP] = hc + z * head_r;
    kpts[NOSE] = hc + fh * (0.105 * k) - z * (0.01 * k);
    kpts[L_EYE] = hc + fh * (0.085 * k) + lh * (0.032 * k) + z * (0.025 * k);
    kpts[R_EYE] = hc + fh * (0.085 * k) - lh * (0.032 * k) + z * (0.025 * k);
    kpts[L_EAR] = hc + lh * (0.075 * k);
    kpts[R_EAR] = hc - lh * (0.075 * k);
    kpts[NECK] = neck;
    kpts[CHEST] = chest;
    kpts[SPINE] = spine;
    kpts[PELVIS] = pelvis;
    kpts[L_SHOULDER] = lsh;
    kpts[R_SHOULDER] = rsh;
    kpts[L_HIP] = lhip;
    kpts[R_HIP] = rhip;
    kpts[L_ELBOW] = le;
    kpts[R_ELBOW] = re;
    kpts[L_WRIST] = lw;
    kpts[R_WRIST] = rw;
    kpts[L_HAND] = lhd;
    kpts[R_HAND] = rhd;
    kpts[L_KNEE] = lhip + lk;
    kpts[R_KNEE] = rhip + rk;
    kpts[L_ANKLE] = la;
    kpts[R_ANKLE] = ra;
    kpts[L_HEEL] = lheel;
    kpts[R_HEEL] = rheel;
    kpts[L_BIG_TOE] = lbig;
    kpts[R_BIG_TOE] = rbig;
    kpts[L_SMALL_TOE] = lsmall;
    kpts[R_SMALL_TOE] = rsmall;
    Pose {
        kp: kpts,
        head_yaw,
        torso_yaw,
        pelvis_yaw: h_now,
        head_centre,
        head_radius: head_r,
    }
}
