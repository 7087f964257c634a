//! Model tests: shapes, masks, gradients (f64) and learning.

use super::config::{ModelConfig, Variant};
use super::human_encoder::HumanEncoder;
use super::loss::{distillation, masked_mse, mse};
use super::teacher::{Teacher, TeacherInput};
use super::Student;
use humain_autograd::gradcheck::check_leaves;
use humain_autograd::gradcheck::Tolerance;
use humain_autograd::Var;
use humain_nn::{AdamW, AdamWConfig, Init, ModuleExt, Optimizer};
use humain_tensor::{DType, Rng, Tensor};

fn rand(rng: &mut Rng, shape: &[usize], dt: DType) -> Tensor {
    rng.uniform_tensor(shape, -1.0, 1.0, dt)
}

/// A random batch; humans present where `present` says.
fn teacher_input(c: &ModelConfig, b: usize, present: &[f64], seed: u64, dt: DType) -> TeacherInput {
    let mut rng = Rng::new(seed);
    let (t, m) = (c.t_obs, c.max_humans);
    TeacherInput {
        vis: Var::constant(rand(
            &mut rng,
            &[b, t, c.visual_tokens(), c.backbone.width],
            dt,
        )),
        robot: Var::constant(rand(&mut rng, &[b, t, 4], dt)),
        goal: Var::constant(rand(&mut rng, &[b, 2], dt)),
        keypoints: Var::constant(rand(&mut rng, &[b, t, m, 30, 3], dt)),
        pos: Var::constant(rand(&mut rng, &[b, t, m, 2], dt)),
        facing: Var::constant(rand(&mut rng, &[b, t, m, 2], dt)),
        present: Tensor::from_f64s(present, &[b, t, m], dt).unwrap(),
    }
}

fn presence(c: &ModelConfig, b: usize, humans: usize) -> Vec<f64> {
    let mut p = vec![0.0; b * c.t_obs * c.max_humans];
    for bi in 0..b {
        for t in 0..c.t_obs {
            for h in 0..humans {
                p[(bi * c.t_obs + t) * c.max_humans + h] = 1.0;
            }
        }
    }
    p
}

fn eval_mode(m: &impl ModuleExt) {
    m.eval();
}

#[test]
fn teacher_shapes_for_every_variant() {
    let c = ModelConfig::tiny();
    for v in [Variant::Full, Variant::Vision, Variant::Hum] {
        let teacher = Teacher::new(&c, v, &mut Init::f32(1)).unwrap();
        let out = teacher
            .forward(&teacher_input(&c, 3, &presence(&c, 3, 2), 7, DType::F32))
            .unwrap();
        assert_eq!(out.traj.shape(), &[3, c.t_pred, 2]);
        assert_eq!(out.latent.shape(), &[3, c.teacher.dim]);
        assert_eq!(
            out.human_future.as_ref().map(|h| h.shape().to_vec()),
            (v == Variant::Hum).then(|| vec![3, c.max_humans, c.t_pred, 2])
        );
    }
}

#[test]
fn absent_humans_change_nothing_and_a_present_one_does() {
    let c = ModelConfig::tiny();
    let teacher = Teacher::new(&c, Variant::Full, &mut Init::f32(2)).unwrap();
    eval_mode(&teacher);
    let p = presence(&c, 1, 2);
    let a = teacher_input(&c, 1, &p, 11, DType::F32);
    // Same inputs, except the absent slots (humans 2..M) hold other values.
    let mut b = teacher_input(&c, 1, &p, 11, DType::F32);
    let mut rng = Rng::new(99);
    let m = c.max_humans;
    let mask_absent = Tensor::from_f64s(
        &p.iter().map(|v| 1.0 - v).collect::<Vec<_>>(),
        &[1, c.t_obs, m, 1],
        DType::F32,
    )
    .unwrap();
    let replace = |x: &Var, shape: &[usize], rng: &mut Rng| {
        let noise = rand(rng, shape, DType::F32).mul_scalar(5.0).unwrap();
        let mask = mask_absent.reshape(&[1, c.t_obs, m, 1]).unwrap();
        let mask = if shape.len() == 5 {
            mask.unsqueeze(-1).unwrap()
        } else {
            mask
        };
        Var::constant(Tensor::where_cond(&mask, &noise, &x.value()).unwrap())
    };
    b.keypoints = replace(&b.keypoints, &[1, c.t_obs, m, 30, 3], &mut rng);
    b.pos = replace(&b.pos, &[1, c.t_obs, m, 2], &mut rng);
    b.facing = replace(&b.facing, &[1, c.t_obs, m, 2], &mut rng);
    assert_ne!(
        a.keypoints.value().to_vec_f64(),
        b.keypoints.value().to_vec_f64()
    );
    let (ya, yb) = (
        teacher.forward(&a).unwrap().traj.value().to_vec_f64(),
        teacher.forward(&b).unwrap().traj.value().to_vec_f64(),
    );
    let diff = ya
        .iter()
        .zip(&yb)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(diff < 1e-5, "absent humans moved the plan by {diff}");
    // Marking one more human present (with its random features) changes the plan.
    let p2 = presence(&c, 1, 3);
    let mut d = teacher_input(&c, 1, &p2, 11, DType::F32);
    d.present = Tensor::from_f64s(&p2, &[1, c.t_obs, m], DType::F32).unwrap();
    let yd = teacher.forward(&d).unwrap().traj.value().to_vec_f64();
    let diff = ya
        .iter()
        .zip(&yd)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(diff > 1e-4, "a present human changed nothing ({diff})");
}

#[test]
fn human_encoder_gradients_in_f64() {
    let enc = HumanEncoder::new(8, &mut Init::f64(3));
    let mut rng = Rng::new(4);
    let kp = Var::parameter(rand(&mut rng, &[1, 2, 2, 30, 3], DType::F64));
    let pos = Var::parameter(rand(&mut rng, &[1, 2, 2, 2], DType::F64));
    let fac = Var::parameter(rand(&mut rng, &[1, 2, 2, 2], DType::F64));
    let mut vars = enc.named_parameters();
    vars.extend([
        ("kp".to_string(), kp.clone()),
        ("pos".into(), pos.clone()),
        ("facing".into(), fac.clone()),
    ]);
    let tol = Tolerance {
        eps: 1e-6,
        atol: 1e-6,
        rtol: 1e-4,
    };
    check_leaves(|| enc.forward(&kp, &pos, &fac), &vars, tol, 12).unwrap();
}

#[test]
fn social_stage_gradients_in_f64() {
    let mut c = ModelConfig::tiny();
    c.teacher.dim = 8;
    c.teacher.head_hidden = vec![8, 8];
    c.max_humans = 2;
    c.t_obs = 2;
    let teacher = Teacher::new(&c, Variant::Full, &mut Init::f64(5)).unwrap();
    let p = vec![1.0, 0.0, 1.0, 1.0];
    let x = teacher_input(&c, 1, &p, 6, DType::F64);
    let vars: Vec<(String, humain_autograd::Var)> = teacher
        .named_parameters()
        .into_iter()
        .filter(|(n, _)| n.starts_with("social.") || n.starts_with("human_encoder.fusion"))
        .collect();
    assert!(vars.len() > 10);
    let tol = Tolerance {
        eps: 1e-6,
        atol: 1e-6,
        rtol: 1e-4,
    };
    check_leaves(|| teacher.social_tokens(&x), &vars, tol, 6).unwrap();
}

/// Trains on a handful of fixed samples until the loss is near zero.
fn overfit(mut step: impl FnMut() -> f64, steps: usize) -> (f64, f64) {
    let first = step();
    let mut last = first;
    for _ in 0..steps {
        last = step();
    }
    (first, last)
}

#[test]
fn the_teacher_overfits_a_few_samples() {
    let c = ModelConfig::tiny();
    let teacher = Teacher::new(&c, Variant::Full, &mut Init::f32(8)).unwrap();
    let x = teacher_input(&c, 4, &presence(&c, 4, 3), 9, DType::F32);
    let target =
        Var::constant(Rng::new(10).uniform_tensor(&[4, c.t_pred, 2], -2.0, 2.0, DType::F32));
    let mut opt = AdamW::new(
        teacher.trainable_parameters(),
        AdamWConfig {
            lr: 2e-3,
            ..Default::default()
        },
    );
    let (first, last) = overfit(
        || {
            let loss = mse(&teacher.forward(&x).unwrap().traj, &target).unwrap();
            let g = loss.backward().unwrap();
            opt.step(&g).unwrap();
            loss.value().item().unwrap()
        },
        150,
    );
    assert!(last < 0.02 * first, "teacher loss {first} -> {last}");
}

/// Random student images [B, T, 3, H, W] and goals [B, 2].
fn student_input(c: &ModelConfig, b: usize, rng: &mut Rng) -> (Var, Var) {
    let hw = c.image_size;
    let images = Var::constant(rand(rng, &[b, c.t_obs, 3, hw, hw], DType::F32));
    (images, Var::constant(rand(rng, &[b, 2], DType::F32)))
}

#[test]
fn the_student_overfits_and_distillation_pulls_its_cls_to_the_latent() {
    let c = ModelConfig::tiny();
    let student = Student::new(&c, &mut Init::f32(12)).unwrap();
    let mut rng = Rng::new(13);
    let b = 2;
    let (images, goal) = student_input(&c, b, &mut rng);
    let target = Var::constant(rand(&mut rng, &[b, c.t_pred, 2], DType::F32));
    let latent = rand(&mut rng, &[b, c.teacher.dim], DType::F32);
    let mut opt = AdamW::new(
        student.trainable_parameters(),
        AdamWConfig {
            lr: 2e-3,
            ..Default::default()
        },
    );
    let mut feat = Vec::new();
    let (first, last) = overfit(
        || {
            let out = student.forward(&images, &goal, None).unwrap();
            let (total, _, l_feat) =
                distillation(&out.traj, &target, &out.projected, &latent, 1.0).unwrap();
            feat.push(l_feat.value().item().unwrap());
            let g = total.backward().unwrap();
            opt.step(&g).unwrap();
            total.value().item().unwrap()
        },
        80,
    );
    assert!(last < 0.05 * first, "student loss {first} -> {last}");
    assert!(
        feat.last().unwrap() < &(0.1 * feat[0]),
        "L_feat {} -> {}",
        feat[0],
        feat.last().unwrap()
    );
}

#[test]
fn the_odometry_student_reads_the_poses_and_a_step_moves_all_its_parameters() {
    let mut c = ModelConfig::tiny();
    let mut rng = Rng::new(31);
    let b = 2;
    let (images, goal) = student_input(&c, b, &mut rng);
    let odo_a = Var::constant(rand(&mut rng, &[b, c.t_obs, 4], DType::F32));
    let odo_b = Var::constant(rand(&mut rng, &[b, c.t_obs, 4], DType::F32));
    let plan = |s: &Student, o: Option<&Var>| {
        s.forward(&images, &goal, o)
            .map(|out| out.traj.value().to_vec_f64())
    };

    // The paper's student: no odometry parameters, and given poses it ignores them.
    let spec = Student::new(&c, &mut Init::f32(5)).unwrap();
    eval_mode(&spec);
    assert!(!spec.takes_odometry());
    assert!(spec
        .named_parameters()
        .iter()
        .all(|(n, _)| !n.contains("odometry")));
    assert_eq!(
        plan(&spec, None).unwrap(),
        plan(&spec, Some(&odo_a)).unwrap()
    );

    c.student.odometry = true;
    let student = Student::new(&c, &mut Init::f32(5)).unwrap();
    eval_mode(&student);
    assert!(student.takes_odometry());
    let (a, bb) = (
        plan(&student, Some(&odo_a)).unwrap(),
        plan(&student, Some(&odo_b)).unwrap(),
    );
    let diff = a
        .iter()
        .zip(&bb)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(diff > 1e-4, "other poses moved the plan by only {diff}");
    let e = plan(&student, None).unwrap_err().to_string();
    assert!(e.contains("odometry"), "{e}");
    let wrong = Var::constant(rand(&mut rng, &[b, c.t_obs, 3], DType::F32));
    assert!(plan(&student, Some(&wrong)).is_err());

    // One training step moves every parameter, the odometry MLP's among them.
    student.train();
    let target = Var::constant(rand(&mut rng, &[b, c.t_pred, 2], DType::F32));
    let params = student.named_parameters();
    assert!(params.iter().any(|(n, _)| n.starts_with("odometry_mlp.")));
    let before: Vec<Vec<f64>> = params.iter().map(|(_, v)| v.value().to_vec_f64()).collect();
    let mut opt = AdamW::new(
        student.trainable_parameters(),
        AdamWConfig {
            lr: 1e-2,
            ..Default::default()
        },
    );
    let out = student.forward(&images, &goal, Some(&odo_a)).unwrap();
    let g = mse(&out.traj, &target).unwrap().backward().unwrap();
    opt.step(&g).unwrap();
    for ((name, v), b) in params.iter().zip(before) {
        let now = v.value().to_vec_f64();
        assert!(
            now.iter().zip(&b).any(|(x, y)| x != y),
            "{name} did not move"
        );
    }
}

#[test]
fn the_hum_loss_counts_present_humans_only() {
    let pred =
        Var::constant(Tensor::from_f64s(&[1.0, 1.0, 5.0, 5.0], &[1, 2, 1, 2], DType::F64).unwrap());
    let target = Var::constant(Tensor::zeros(&[1, 2, 1, 2], DType::F64));
    let mask = Tensor::from_f64s(&[1.0, 0.0], &[1, 2, 1], DType::F64).unwrap();
    assert_eq!(
        masked_mse(&pred, &target, &mask)
            .unwrap()
            .value()
            .item()
            .unwrap(),
        1.0
    );
    let none = Tensor::zeros(&[1, 2, 1], DType::F64);
    assert_eq!(
        masked_mse(&pred, &target, &none)
            .unwrap()
            .value()
            .item()
            .unwrap(),
        0.0
    );
}
