//! Baseline tests: shapes, sizes, a training step that moves every parameter, NoMaD's goal
//! masking and seeded sampling, and the configurations' checks.

use super::*;
use crate::model::{ModelConfig, Student};
use humain_autograd::Var;
use humain_nn::{AdamW, AdamWConfig, Init, ModuleExt, Optimizer};
use humain_tensor::{DType, Rng, Tensor};

struct Inputs {
    images: Var,
    goal_image: Var,
    future: Tensor,
    heading: Tensor,
    goal_steps: Vec<usize>,
}

fn inputs(c: &BaselineConfig, b: usize, seed: u64) -> Inputs {
    let mut rng = Rng::new(seed);
    let s = &c.shapes;
    let (t, p, hw) = (s.t_obs, s.t_pred, s.image_size);
    let dt = DType::F32;
    // A forward path of 0.3 m steps with a little noise, headings along it.
    let mut future = Vec::new();
    for _ in 0..b {
        for k in 0..p {
            future.extend([0.3 * (k + 1) as f32, 0.05 * rng.uniform() as f32]);
        }
    }
    Inputs {
        images: Var::constant(rng.uniform_tensor(&[b, t, 3, hw, hw], -2.0, 2.0, dt)),
        goal_image: Var::constant(rng.uniform_tensor(&[b, 3, hw, hw], -2.0, 2.0, dt)),
        future: Tensor::from_vec(future, &[b, p, 2]).unwrap(),
        heading: Tensor::from_vec((0..b * p).flat_map(|_| [1.0f32, 0.0]).collect(), &[b, p, 2])
            .unwrap(),
        goal_steps: (0..b).map(|i| 40 + i).collect(),
    }
}

fn loss(m: &Baseline, x: &Inputs, seed: u64) -> Var {
    let y = BaselineTargets {
        future: &x.future,
        heading: &x.heading,
        goal_steps: &x.goal_steps,
    };
    m.loss(&x.images, &x.goal_image, &y, &mut Rng::new(seed))
        .unwrap()
        .0
}

#[test]
fn every_tiny_baseline_plans_its_shape_and_one_step_moves_every_parameter() {
    for kind in BaselineKind::ALL {
        let c = BaselineConfig::tiny(kind);
        let m = Baseline::new(&c, &mut Init::f32(1)).unwrap();
        let x = inputs(&c, 4, 2);
        let params = m.named_parameters();
        let before: Vec<Vec<f32>> = params.iter().map(|(_, v)| v.value().to_vec_f32()).collect();
        let mut opt = AdamW::new(params.clone(), AdamWConfig::default());
        // Seed 3 masks some goals of the four and not others (asserted below for NoMaD).
        let grads = loss(&m, &x, 3).backward().unwrap();
        opt.step(&grads).unwrap();
        for ((name, v), b) in params.iter().zip(before) {
            assert!(grads.get(v).is_some(), "{kind:?}: {name} got no gradient");
            assert_ne!(v.value().to_vec_f32(), b, "{kind:?}: {name} did not move");
        }
        m.eval();
        let plan = m.plan(&x.images, &x.goal_image, 9).unwrap();
        assert_eq!(plan.traj.shape(), [4, c.shapes.t_pred, 2], "{kind:?}");
        assert!(plan.traj.to_vec_f32().iter().all(|v| v.is_finite()));
        match kind {
            BaselineKind::Nomad => {
                let s = plan.samples.unwrap();
                assert_eq!(s.shape(), [8, 4, c.shapes.t_pred, 2]);
                // The plan is the samples' mean, and the same seed draws the same samples.
                let mean = s.mean(&[0], false).unwrap().to_vec_f32();
                assert_eq!(mean, plan.traj.to_vec_f32());
                let again = m.plan(&x.images, &x.goal_image, 9).unwrap();
                assert_eq!(again.traj.to_vec_f32(), plan.traj.to_vec_f32());
                let other = m.plan(&x.images, &x.goal_image, 10).unwrap();
                assert_ne!(other.traj.to_vec_f32(), plan.traj.to_vec_f32());
            }
            _ => assert!(plan.samples.is_none()),
        }
        // A wrong image size is an error that names the shapes.
        let bad = Var::constant(Tensor::zeros(&[1, 3, 8, 8], DType::F32));
        assert!(m.plan(&x.images, &bad, 0).is_err());
    }
}

#[test]
fn nomad_masks_the_goal_of_the_samples_it_is_told_to() {
    let c = BaselineConfig::tiny(BaselineKind::Nomad);
    let Baseline::Nomad(m) = Baseline::new(&c, &mut Init::f32(4)).unwrap() else {
        unreachable!()
    };
    // Train mode, one sample a call: BatchNorm normalises with the sample's own statistics
    // (an untrained net in eval mode passes almost nothing of its input to the output,
    // and in a batch the statistics would mix the samples).
    let x = inputs(&c, 1, 5);
    let flat = Var::constant(Tensor::full(x.goal_image.shape(), 1.5, DType::F32));
    let ctx = |g: &Var, masked: bool| {
        m.context(&x.images, g, &[masked])
            .unwrap()
            .value()
            .to_vec_f32()
    };
    let most = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(u, v)| (u - v).abs())
            .fold(0.0, f32::max)
    };
    let masked = most(&ctx(&x.goal_image, true), &ctx(&flat, true));
    assert!(
        masked < 1e-6,
        "a masked goal changed the context by {masked}"
    );
    let seen = most(&ctx(&x.goal_image, false), &ctx(&flat, false));
    assert!(
        seen > 1e-3,
        "a seen goal changed the context by {seen} at most"
    );
    // The seed of the training-step test masks some of its four goals and not others.
    let mut rng = Rng::new(3);
    let masked: Vec<bool> = (0..4).map(|_| rng.uniform() < 0.5).collect();
    assert!(
        masked.iter().any(|&m| m) && masked.iter().any(|&m| !m),
        "{masked:?}"
    );
}

#[test]
fn base_baselines_are_within_twice_the_student() {
    let student = Student::new(&ModelConfig::base(), &mut Init::f32(0))
        .unwrap()
        .num_parameters();
    for kind in BaselineKind::ALL {
        let n = Baseline::new(&BaselineConfig::base(kind), &mut Init::f32(0))
            .unwrap()
            .num_parameters();
        eprintln!("{kind:?}: {n} parameters (student {student})");
        assert!(
            n * 2 >= student && n <= 2 * student,
            "{kind:?} has {n} parameters, the student {student}"
        );
    }
}

#[test]
fn configurations_round_trip_and_bad_ones_are_named() {
    let dir = std::env::temp_dir().join(format!("humain-bcfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("c.json");
    let mut c = BaselineConfig::tiny(BaselineKind::Nomad);
    std::fs::write(&p, serde_json::to_string(&c).unwrap()).unwrap();
    let path = p.to_str().unwrap();
    assert_eq!(
        BaselineConfig::resolve(BaselineKind::Nomad, path).unwrap(),
        c
    );
    let e = BaselineConfig::resolve(BaselineKind::Gnm, path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("is for nomad, not gnm"), "{e}");
    c.diffusion.as_mut().unwrap().widths = vec![16, 32, 64, 128];
    c.dim = 1 << 20;
    std::fs::write(&p, serde_json::to_string(&c).unwrap()).unwrap();
    let e = BaselineConfig::resolve(BaselineKind::Nomad, path)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("does not halve 3 times") && e.contains("above 4096"),
        "{e}"
    );
    for kind in BaselineKind::ALL {
        BaselineConfig::base(kind).validate().unwrap();
        assert_eq!(BaselineKind::parse(kind.name()).unwrap(), kind);
    }
    assert!(BaselineKind::parse("rt2").is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_kernel_too_large_to_allocate_is_refused() {
    let mut c = BaselineConfig::tiny(BaselineKind::Nomad);
    c.encoder.blocks[0].kernel = (1usize << 63) + 1;
    c.diffusion.as_mut().unwrap().kernel = 33;
    let e = c.validate().unwrap_err().to_string();
    assert!(
        e.contains("odd kernel of at most 31") && e.contains("diffusion.kernel"),
        "{e}"
    );
    let mut m = crate::model::ModelConfig::tiny();
    m.backbone.patch = 128;
    m.image_size = 256;
    assert!(m
        .validate()
        .unwrap_err()
        .to_string()
        .contains("backbone.patch 128"));
}
