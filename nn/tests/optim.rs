//! Optimisers against hand-computed updates; clipping; schedules.

use humain_autograd::{Grads, Var};
use humain_nn::optim::MAX_STEPS;
use humain_nn::*;
use humain_tensor::{DType, Tensor};

fn t(v: &[f64]) -> Tensor {
    Tensor::from_f64s(v, &[v.len()], DType::F64).unwrap()
}

/// Gradients for p: d/dp sum(p * c) = c.
fn grads_of(p: &Var, c: &[f64]) -> Grads {
    p.mul(&Var::constant(t(c)))
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap()
}

fn close(a: &[f64], b: &[f64], tol: f64) {
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() < tol, "{a:?} vs {b:?}");
    }
}

#[test]
fn adamw_matches_hand_computed_steps() {
    let p = Var::parameter(t(&[1.0, -2.0]));
    let cfg = AdamWConfig {
        lr: 0.1,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.1,
    };
    let mut opt = AdamW::new(vec![("p".into(), p.clone())], cfg);
    // Step 1, g = [0.5, -1]: decay p *= 1 - 0.1 * 0.1 = 0.99 -> [0.99, -1.98];
    // m = 0.1 g, v = 0.001 g^2; m_hat = g, v_hat = g^2; step 0.1 * g / (|g| + 1e-8).
    opt.step(&grads_of(&p, &[0.5, -1.0])).unwrap();
    let s1 = [
        0.99 - 0.1 * 0.5 / (0.5 + 1e-8),
        -1.98 + 0.1 * 1.0 / (1.0 + 1e-8),
    ];
    close(&p.value().to_vec_f64(), &s1, 1e-12);
    close(&p.value().to_vec_f64(), &[0.890000002, -1.880000001], 1e-9);
    // Step 2, same g: m = 0.9 * 0.05 + 0.05 = 0.095, bc1 = 0.19 -> m_hat = 0.5;
    // v = 0.999 * 0.00025 + 0.00025 = 0.00049975, bc2 = 0.001999 -> v_hat = 0.25.
    opt.step(&grads_of(&p, &[0.5, -1.0])).unwrap();
    let s2 = [
        s1[0] * 0.99 - 0.1 * 0.5 / (0.5 + 1e-8),
        s1[1] * 0.99 + 0.1 * 1.0 / (1.0 + 1e-8),
    ];
    close(&p.value().to_vec_f64(), &s2, 1e-12);
    close(
        &p.value().to_vec_f64(),
        &[0.78110000398, -1.76120000199],
        1e-9,
    );
}

#[test]
fn adamw_f32_no_decay_and_skips_params_without_grads() {
    let a = Var::parameter(Tensor::from_f64s(&[1.0], &[1], DType::F32).unwrap());
    let b = Var::parameter(Tensor::from_f64s(&[1.0, 1.0], &[1, 2], DType::F32).unwrap());
    let unused = Var::parameter(Tensor::from_f64s(&[3.0], &[1], DType::F32).unwrap());
    let cfg = AdamWConfig {
        lr: 0.1,
        weight_decay: 0.5,
        ..Default::default()
    };
    let mut opt = AdamW::new(
        vec![
            ("a".into(), a.clone()),
            ("b".into(), b.clone()),
            ("u".into(), unused.clone()),
        ],
        cfg,
    )
    .no_decay(|_, v| v.rank() < 2);
    let l = a.sum_all().unwrap().add(&b.sum_all().unwrap()).unwrap();
    opt.step(&l.backward().unwrap()).unwrap();
    // a: no decay, step 0.1 * 1 / (1 + 1e-8); b: decay 1 - 0.05 then the same step.
    assert!((a.value().item().unwrap() - 0.9).abs() < 1e-6);
    assert!((b.value().to_vec_f64()[0] - (0.95 - 0.1)).abs() < 1e-6);
    assert_eq!(unused.value().item().unwrap(), 3.0);
    assert_eq!(a.dtype(), DType::F32);
}

#[test]
fn sgd_momentum_matches_hand_computed_steps() {
    let p = Var::parameter(t(&[1.0]));
    let cfg = SgdConfig {
        lr: 0.1,
        momentum: 0.9,
        weight_decay: 0.0,
        nesterov: false,
    };
    let mut opt = Sgd::new(vec![("p".into(), p.clone())], cfg);
    opt.step(&grads_of(&p, &[0.5])).unwrap(); // buf = 0.5, p = 0.95
    close(&p.value().to_vec_f64(), &[0.95], 1e-12);
    opt.step(&grads_of(&p, &[0.5])).unwrap(); // buf = 0.95, p = 0.855
    close(&p.value().to_vec_f64(), &[0.855], 1e-12);
    // Nesterov with weight decay: g = 0.5 + 0.1 * 1 = 0.6; buf = 0.6; p -= 0.1 (0.6 + 0.9 * 0.6)
    let q = Var::parameter(t(&[1.0]));
    let mut opt = Sgd::new(
        vec![("q".into(), q.clone())],
        SgdConfig {
            lr: 0.1,
            momentum: 0.9,
            weight_decay: 0.1,
            nesterov: true,
        },
    );
    opt.step(&grads_of(&q, &[0.5])).unwrap();
    close(&q.value().to_vec_f64(), &[1.0 - 0.1 * (0.6 + 0.54)], 1e-12);
}

#[test]
fn clip_grad_norm_scales_to_max() {
    let a = Var::parameter(t(&[3.0]));
    let b = Var::parameter(t(&[4.0]));
    let l = a
        .square()
        .unwrap()
        .mul_scalar(0.5)
        .unwrap()
        .add(&b.square().unwrap().mul_scalar(0.5).unwrap())
        .unwrap();
    let mut g = l.sum_all().unwrap().backward().unwrap();
    let n = clip_grad_norm(&mut g, &[a.clone(), b.clone()], 1.0).unwrap();
    assert!((n - 5.0).abs() < 1e-12);
    close(&g.get(&a).unwrap().to_vec_f64(), &[0.6], 1e-6);
    close(&g.get(&b).unwrap().to_vec_f64(), &[0.8], 1e-6);
    // Below the limit: unchanged.
    let n2 = clip_grad_norm(&mut g, &[a.clone(), b.clone()], 10.0).unwrap();
    assert!((n2 - 1.0).abs() < 1e-5);
    close(&g.get(&a).unwrap().to_vec_f64(), &[0.6], 1e-6);
}

#[test]
fn lr_schedules() {
    let c = LrSchedule::Constant { lr: 0.3 };
    assert_eq!(c.lr_at(0), 0.3);
    assert_eq!(c.lr_at(1000), 0.3);
    let s = LrSchedule::WarmupCosine {
        lr: 1.0,
        warmup: 10,
        total: 20,
        min_lr: 0.0,
    };
    assert!((s.lr_at(0) - 0.1).abs() < 1e-12);
    assert!((s.lr_at(4) - 0.5).abs() < 1e-12);
    assert!((s.lr_at(9) - 1.0).abs() < 1e-12);
    assert!((s.lr_at(10) - 1.0).abs() < 1e-12);
    assert!((s.lr_at(15) - 0.5).abs() < 1e-12);
    assert!(s.lr_at(20).abs() < 1e-12);
    assert!(s.lr_at(100).abs() < 1e-12);
    let m = LrSchedule::WarmupCosine {
        lr: 1.0,
        warmup: 0,
        total: 10,
        min_lr: 0.1,
    };
    assert!((m.lr_at(0) - 1.0).abs() < 1e-12);
    assert!((m.lr_at(10) - 0.1).abs() < 1e-12);
}

/// The step reuses buffers nothing else holds; a value someone kept (a saved activation, a
/// snapshot) must not change under them.
#[test]
fn adamw_in_place_step_leaves_shared_values_alone() {
    let cfg = AdamWConfig {
        lr: 0.1,
        ..Default::default()
    };
    let shared = Var::parameter(t(&[1.0, -2.0]));
    let alone = Var::parameter(t(&[1.0, -2.0]));
    let kept = shared.value();
    let mut opt = AdamW::new(
        vec![
            ("shared".into(), shared.clone()),
            ("alone".into(), alone.clone()),
        ],
        cfg,
    );
    for _ in 0..3 {
        let g = shared
            .add(&alone)
            .unwrap()
            .mul(&Var::constant(t(&[0.5, -1.0])))
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        opt.step(&g).unwrap();
    }
    assert_eq!(kept.to_vec_f64(), vec![1.0, -2.0]);
    // Both took the same three steps, one in place and one copied.
    assert_eq!(shared.value().to_vec_f64(), alone.value().to_vec_f64());
    assert_ne!(alone.value().to_vec_f64(), vec![1.0, -2.0]);
}

#[test]
fn a_restored_state_with_a_bad_step_count_is_refused() {
    let p = Var::parameter(t(&[1.0, -2.0]));
    let cfg = AdamWConfig {
        lr: 0.1,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.0,
    };
    let mut opt = AdamW::new(vec![("p".into(), p.clone())], cfg);
    opt.step(&grads_of(&p, &[0.5, -1.0])).unwrap();
    let (tensors, meta) = opt.state();
    assert_eq!(meta["step.p"], "1");
    let restored = |meta: &std::collections::BTreeMap<String, String>| {
        let mut fresh = AdamW::new(vec![("p".into(), p.clone())], cfg);
        fresh.load_state(&tensors, meta).map(|()| fresh)
    };
    // As saved, it restores and steps on.
    restored(&meta)
        .unwrap()
        .step(&grads_of(&p, &[0.5, -1.0]))
        .unwrap();
    // 2^64 - 1 updates overflowed the count (a panic); past MAX_STEPS is refused on load.
    for n in [u64::MAX.to_string(), (MAX_STEPS + 1).to_string()] {
        let mut m = meta.clone();
        m.insert("step.p".into(), n.clone());
        let e = restored(&m).err().expect(&n).to_string();
        assert!(e.contains("step.p") && e.contains("more than"), "{n}: {e}");
    }
    // Its moments without a step count would restart the bias correction.
    let mut m = meta.clone();
    m.remove("step.p");
    let e = restored(&m).err().expect("no step").to_string();
    assert!(
        e.contains("step.p: missing beside the stored exp_avg.p and exp_avg_sq.p"),
        "{e}"
    );
    // At the limit, the next update is an error, never a wrapped count.
    let mut m = meta.clone();
    m.insert("step.p".into(), MAX_STEPS.to_string());
    let mut at_limit = restored(&m).unwrap();
    let e = at_limit
        .step(&grads_of(&p, &[0.5, -1.0]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("more than"), "{e}");
}
