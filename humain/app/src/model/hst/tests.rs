use super::features::constant_velocity;
use super::mixture::{closest_mode_loss, human_forecasts, mixture_nll};
use super::*;
use crate::model::batch::ModelBatch;
use humain_nn::{AdamW, AdamWConfig, Init, ModuleExt, Optimizer};
use humain_tensor::{DType, Rng, Tensor};

/// A synthetic batch of the tiny shapes: people walking straight, some slots empty.
pub(crate) fn batch(n: usize, seed: u64) -> ModelBatch {
    let c = HstConfig::tiny().shapes;
    let (t, m, p) = (c.t_obs, c.max_humans, c.t_pred);
    let mut rng = Rng::new(seed);
    let dt = DType::F32;
    let mut pos = vec![0.0; n * t * m * 2];
    let mut present = vec![0.0; n * t * m];
    let mut future = vec![0.0; n * m * p * 2];
    let mut fmask = vec![0.0; n * m * p];
    for i in 0..n {
        for h in 0..m {
            if h >= 3 + i % 3 {
                continue; // empty slots
            }
            let (x0, y0) = (rng.range(-3.0, 6.0), rng.range(-4.0, 4.0));
            let (vx, vy) = (rng.range(-0.35, 0.35), rng.range(-0.35, 0.35));
            for k in 0..t {
                // The first human of every sample is seen only from step 2.
                if h == 0 && k < 2 {
                    continue;
                }
                let o = (i * t + k) * m + h;
                let s = k as f64 - (t - 1) as f64;
                pos[2 * o] = x0 + vx * s;
                pos[2 * o + 1] = y0 + vy * s;
                present[o] = 1.0;
            }
            for j in 0..p {
                if h == 1 && j > 8 {
                    continue; // leaves the scene
                }
                let o = (i * m + h) * p + j;
                future[2 * o] = x0 + vx * (j + 1) as f64;
                future[2 * o + 1] = y0 + vy * (j + 1) as f64;
                fmask[o] = 1.0;
            }
        }
    }
    let r = |shape: &[usize], rng: &mut Rng| rng.normal_tensor(shape, 0.0, 0.3, dt);
    let mut robot = vec![0.0; n * t * 4];
    for i in 0..n {
        for k in 0..t {
            let o = (i * t + k) * 4;
            robot[o] = 0.3 * (k as f64 - (t - 1) as f64);
            robot[o + 2] = 1.0;
        }
    }
    let f = |v: &[f64], s: &[usize]| Tensor::from_f64s(v, s, dt).unwrap();
    ModelBatch {
        size: n,
        indices: (0..n).collect(),
        images: Tensor::zeros(&[n, t, 3, 0, 0], dt),
        robot: f(&robot, &[n, t, 4]),
        goal: f(&vec![10.0; n * 2], &[n, 2]),
        keypoints: r(&[n, t, m, 30, 3], &mut rng),
        pos: f(&pos, &[n, t, m, 2]),
        facing: r(&[n, t, m, 2], &mut rng),
        present: f(&present, &[n, t, m]),
        future: f(&future[..n * p * 2], &[n, p, 2]),
        human_future: f(&future, &[n, m, p, 2]),
        human_future_mask: f(&fmask, &[n, m, p]),
        future_heading: Tensor::zeros(&[n, p, 2], dt),
        goal_image: Tensor::zeros(&[n, 3, 0, 0], dt),
        goal_steps: vec![40; n],
    }
}

#[test]
fn constant_velocity_extrapolates_the_last_observed_step() {
    let pos = [[0.0, 0.0], [1.0, 0.5], [2.0, 1.0], [9.0, 9.0]];
    let here = [true, true, true, false];
    // Last seen at step 2 (one step before t0): one step later is t0, two is the first future.
    let f = constant_velocity(&pos, &here, 2).unwrap();
    assert_eq!(f, vec![[4.0, 2.0], [5.0, 2.5]]);
    assert_eq!(
        constant_velocity(&pos, &[false, false, true, false], 1),
        Some(vec![[2.0, 1.0]])
    );
    assert_eq!(constant_velocity(&pos, &[false; 4], 3), None);
}

#[test]
fn the_nll_is_the_mixture_density_computed_directly() {
    let c = HstConfig {
        modes: 3,
        ..HstConfig::tiny()
    };
    let hst = Hst::new(&c, &mut Init::new(3, DType::F64)).unwrap();
    let b = batch(2, 5);
    let x = HstInput::from_batch(&b, c.position_unit_m).unwrap();
    let x = HstInput {
        motion: x.motion.to_dtype(DType::F64),
        facing: x.facing.to_dtype(DType::F64),
        pose: x.pose.to_dtype(DType::F64),
        present: x.present.to_dtype(DType::F64),
        tracked: x.tracked.to_dtype(DType::F64),
        constant_velocity: x.constant_velocity.to_dtype(DType::F64),
    };
    let f = hst.forward(&x).unwrap();
    let (future, mask) = (
        b.human_future.to_dtype(DType::F64),
        b.human_future_mask.to_dtype(DType::F64),
    );
    let tracked_h = x
        .tracked
        .narrow(1, 1, c.shapes.max_humans)
        .unwrap()
        .contiguous();
    let nll = mixture_nll(&f, &future, &mask, &tracked_h)
        .unwrap()
        .value()
        .item()
        .unwrap();
    // Directly, in f64 loops.
    let forecasts = human_forecasts(&f, &x.tracked);
    let (m, p) = (c.shapes.max_humans, c.shapes.t_pred);
    let (y, mk, ls) = (
        future.to_vec_f64(),
        mask.to_vec_f64(),
        f.log_sigma.value().to_vec_f64(),
    );
    let k_modes = c.modes;
    // Per forecast human with a known future: per mode, log pi_k + the log-likelihood of
    // the known steps, and the squared distance over them.
    let (mut per_human, mut steps) = (Vec::new(), 0.0);
    for (i, humans) in forecasts.iter().enumerate() {
        for (h, fc) in humans.iter().enumerate() {
            let Some(fc) = fc else { continue };
            let known: Vec<usize> = (0..p).filter(|&j| mk[(i * m + h) * p + j] != 0.0).collect();
            if known.is_empty() {
                continue;
            }
            steps += known.len() as f64;
            let modes: Vec<(f64, f64)> = (0..k_modes)
                .map(|k| {
                    let (mut l, mut sq) = (fc.probs[k].ln(), 0.0);
                    for &j in &known {
                        for d in 0..2 {
                            let s = ls[((((i * m + h) * k_modes + k) * p + j) * 2) + d];
                            let err = y[((i * m + h) * p + j) * 2 + d] - fc.means[k][j][d];
                            let z = err / s.exp();
                            l += -0.5 * z * z - s - 0.5 * (2.0 * std::f64::consts::PI).ln();
                            sq += err * err;
                        }
                    }
                    (l, sq)
                })
                .collect();
            per_human.push(modes);
        }
    }
    let close = |a: f64, want: f64| (a - want).abs() < 1e-9 * want.abs().max(1.0);
    // The mixture: minus the log of the summed mode likelihoods.
    let want = -per_human
        .iter()
        .map(|modes| modes.iter().map(|(l, _)| l.exp()).sum::<f64>().ln())
        .sum::<f64>()
        / steps;
    assert!(close(nll, want), "{nll} vs {want}");
    // The closest-mode loss: the mode nearest the truth (squared distance over the known
    // steps), its log probability and log-likelihood.
    let wta = closest_mode_loss(&f, &future, &mask, &tracked_h)
        .unwrap()
        .value()
        .item()
        .unwrap();
    let want = -per_human
        .iter()
        .map(|modes| modes.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0)
        .sum::<f64>()
        / steps;
    assert!(close(wta, want), "{wta} vs {want}");
    // Untracked humans have no forecast; tracked ones have probabilities summing to one.
    assert!(forecasts[0][9].is_none() && forecasts[0][0].is_some());
    let sum: f64 = forecasts[0][0].as_ref().unwrap().probs.iter().sum();
    assert!((sum - 1.0).abs() < 1e-12);
}

#[test]
fn one_adamw_step_moves_every_parameter() {
    let c = HstConfig {
        modes: 3,
        ..HstConfig::tiny()
    };
    let hst = Hst::new(&c, &mut Init::f32(1)).unwrap();
    let b = batch(3, 9);
    let x = HstInput::from_batch(&b, c.position_unit_m).unwrap();
    let params = hst.named_parameters();
    let before: Vec<Vec<f32>> = params.iter().map(|(_, v)| v.value().to_vec_f32()).collect();
    let tracked = x
        .tracked
        .narrow(1, 1, c.shapes.max_humans)
        .unwrap()
        .contiguous();
    let loss = mixture_nll(
        &hst.forward(&x).unwrap(),
        &b.human_future,
        &b.human_future_mask,
        &tracked,
    )
    .unwrap();
    assert!(loss.value().item().unwrap().is_finite());
    let mut opt = AdamW::new(params.clone(), AdamWConfig::default());
    let grads = loss.backward().unwrap();
    opt.step(&grads).unwrap();
    for ((name, v), b) in params.iter().zip(before) {
        assert!(grads.get(v).is_some(), "{name} got no gradient");
        assert_ne!(v.value().to_vec_f32(), b, "{name} did not move");
    }
}
