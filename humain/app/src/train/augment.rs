//! Augmentation of the student's training images [B, T, 3, H, W] (normalised): a random
//! camera (zoom and shift) and a random colour response, each drawn once per sample and
//! applied to all T frames alike, so the motion between frames, which carries the robot's
//! speed, is untouched. Labels, the goal and the teacher's latent are unchanged: neither the
//! camera's intrinsics nor its colours change the plan.

use crate::{Error, Result};
use humain_tensor::{Rng, Tensor};

fn check_frames(images: &Tensor, what: &str) -> Result<(usize, usize, usize, usize)> {
    let s = images.shape();
    if s.len() != 5 || s[2] != 3 {
        return Err(Error::invalid(format!(
            "{what} wants [B, T, 3, H, W], got {s:?}"
        )));
    }
    Ok((s[0], s[1], s[3], s[4]))
}

/// Photometric jitter of normalised images [B, T, 3, H, W]: per sample, one random gain
/// in [0.75, 1.25] and one offset in [-0.4, 0.4] (normalised units) per channel, the same
/// for all T frames of the sample so motion between frames is untouched. The student sees
/// only pixels, and a small CNN trained on a few hundred samples latches onto the exact
/// colours of the training world; jitter makes it rely on structure (the layout, the
/// motion, where the people are), which is what transfers to the OOD split's other
/// colours and textures. Labels, the goal and the teacher's latent are unchanged (colour
/// does not change the plan).
pub fn photometric_jitter(images: &Tensor, seed: u64) -> Result<Tensor> {
    let (b, t, h, w) = check_frames(images, "photometric jitter")?;
    let hw = h * w;
    let mut v = images.to_vec_f32();
    let mut rng = Rng::new(seed);
    for bi in 0..b {
        let gains: Vec<f32> = (0..3).map(|_| 0.75 + 0.5 * rng.uniform() as f32).collect();
        let offs: Vec<f32> = (0..3).map(|_| -0.4 + 0.8 * rng.uniform() as f32).collect();
        for ti in 0..t {
            for ch in 0..3 {
                let start = ((bi * t + ti) * 3 + ch) * hw;
                for x in &mut v[start..start + hw] {
                    *x = *x * gains[ch] + offs[ch];
                }
            }
        }
    }
    Tensor::from_vec(v, images.shape()).map_err(Error::from)
}

/// The largest zoom `camera_jitter` draws: 1.5 covers a field of view from the training
/// camera's 90 degrees down to about 67 (tan 45 / tan 33.7 = 1.5).
pub const MAX_ZOOM: f32 = 1.5;
/// The largest vertical shift, as a share of the image height (a camera mounted higher or
/// lower, or pitched: the horizon moves).
pub const MAX_SHIFT_Y: f32 = 0.12;
/// The largest horizontal shift, as a share of the width (a camera a little off-centre).
pub const MAX_SHIFT_X: f32 = 0.05;

/// Camera jitter: for half the samples (drawn per sample), a zoom in [1, MAX_ZOOM] about
/// the image centre and a shift of up to MAX_SHIFT_Y of the height and MAX_SHIFT_X of the
/// width, resampled bilinearly with the border pixels repeated; the other half pass
/// unchanged. The student is a CNN on pixels of one camera; robots differ in lens and
/// mounting (the OOD split's camera has a narrower field of view and sits lower), and a
/// small CNN trained on one camera reads scale and horizon height as if they were fixed.
/// Randomising them is the usual domain randomisation of cross-robot navigation datasets.
pub fn camera_jitter(images: &Tensor, seed: u64) -> Result<Tensor> {
    let (b, t, h, w) = check_frames(images, "camera jitter")?;
    let src = images.to_vec_f32();
    let mut out = src.clone();
    let mut rng = Rng::new(seed);
    let plane = h * w;
    for bi in 0..b {
        let (apply, zoom, sy, sx) = (
            rng.uniform() < 0.5,
            1.0 + (MAX_ZOOM - 1.0) * rng.uniform() as f32,
            MAX_SHIFT_Y * (2.0 * rng.uniform() as f32 - 1.0),
            MAX_SHIFT_X * (2.0 * rng.uniform() as f32 - 1.0),
        );
        if !apply {
            continue;
        }
        let sample = bi * t * 3 * plane..(bi + 1) * t * 3 * plane;
        warp(
            &src[sample.clone()],
            &mut out[sample],
            h,
            w,
            zoom,
            sy * h as f32,
            sx * w as f32,
        );
    }
    Tensor::from_vec(out, images.shape()).map_err(Error::from)
}

/// Resamples every H x W plane of `src` into `dst`: output pixel (y, x) reads the source at
/// centre + (p - centre) / zoom + shift, bilinearly, coordinates clamped to the image.
fn warp(src: &[f32], dst: &mut [f32], h: usize, w: usize, zoom: f32, dy: f32, dx: f32) {
    let (cy, cx) = ((h as f32 - 1.0) / 2.0, (w as f32 - 1.0) / 2.0);
    // Per output row and column: the two source indices and the weight of the second.
    let taps = |n: usize, c: f32, d: f32| -> Vec<(usize, usize, f32)> {
        (0..n)
            .map(|i| {
                let p = (c + (i as f32 - c) / zoom + d).clamp(0.0, (n - 1) as f32);
                let i0 = p.floor() as usize;
                let i1 = (i0 + 1).min(n - 1);
                (i0, i1, p - i0 as f32)
            })
            .collect()
    };
    let (rows, cols) = (taps(h, cy, dy), taps(w, cx, dx));
    for (s, d) in src.chunks_exact(h * w).zip(dst.chunks_exact_mut(h * w)) {
        for (y, &(y0, y1, fy)) in rows.iter().enumerate() {
            let (r0, r1) = (&s[y0 * w..(y0 + 1) * w], &s[y1 * w..(y1 + 1) * w]);
            for (x, &(x0, x1, fx)) in cols.iter().enumerate() {
                let top = r0[x0] + (r0[x1] - r0[x0]) * fx;
                let bottom = r1[x0] + (r1[x1] - r1[x0]) * fx;
                d[y * w + x] = top + (bottom - top) * fy;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(b: usize, t: usize, h: usize, w: usize) -> Tensor {
        let v: Vec<f32> = (0..b * t * 3 * h * w)
            .map(|i| ((i % (h * w)) as f32) * 0.01)
            .collect();
        Tensor::from_vec(v, &[b, t, 3, h, w]).unwrap()
    }

    #[test]
    fn unit_zoom_and_no_shift_is_the_identity() {
        let x = ramp(1, 2, 6, 5).to_vec_f32();
        let mut y = vec![0.0; x.len()];
        warp(&x, &mut y, 6, 5, 1.0, 0.0, 0.0);
        assert_eq!(x, y);
    }

    #[test]
    fn a_whole_pixel_shift_moves_the_image() {
        // dst(y, x) = src(y + 1, x): row y of the output is row y + 1 of the input, the
        // last row repeated.
        let (h, w) = (4, 3);
        let x: Vec<f32> = (0..h * w).map(|i| i as f32).collect();
        let mut y = vec![0.0; x.len()];
        warp(&x, &mut y, h, w, 1.0, 1.0, 0.0);
        assert_eq!(&y[..(h - 1) * w], &x[w..]);
        assert_eq!(&y[(h - 1) * w..], &x[(h - 1) * w..]);
    }

    #[test]
    fn zoom_reads_the_centre_and_keeps_it_fixed() {
        // A 5x5 plane with a bright centre: zooming by 2 spreads the centre pixel, which
        // stays at the centre.
        let mut x = vec![0.0f32; 25];
        x[12] = 1.0;
        let mut y = vec![0.0; 25];
        warp(&x, &mut y, 5, 5, 2.0, 0.0, 0.0);
        assert_eq!(y[12], 1.0);
        assert!(y[11] > 0.0 && y[11] < 1.0 && y[13] == y[11] && y[7] == y[11]);
        assert_eq!(y[0], 0.0);
    }

    #[test]
    fn every_frame_of_a_sample_gets_the_same_camera() {
        let x = ramp(8, 3, 8, 8);
        let y = camera_jitter(&x, 7).unwrap().to_vec_f32();
        let frame = 3 * 64;
        let mut changed = 0;
        for s in y.chunks_exact(3 * frame) {
            assert_eq!(&s[..frame], &s[frame..2 * frame]);
            assert_eq!(&s[..frame], &s[2 * frame..]);
            changed += (s[..frame] != x.to_vec_f32()[..frame]) as usize;
        }
        // About half the samples are warped: with 8 samples, neither none nor all.
        assert!(changed > 0 && changed < 8, "{changed} of 8 changed");
        // Same seed, same result.
        assert_eq!(camera_jitter(&x, 7).unwrap().to_vec_f32(), y);
    }

    #[test]
    fn refuses_other_shapes() {
        let x = Tensor::from_vec(vec![0.0f32; 12], &[1, 1, 2, 2, 3]).unwrap();
        assert!(camera_jitter(&x, 0)
            .unwrap_err()
            .to_string()
            .contains("[B, T, 3, H, W]"));
        assert!(photometric_jitter(&x, 0)
            .unwrap_err()
            .to_string()
            .contains("[B, T, 3, H, W]"));
    }
}
