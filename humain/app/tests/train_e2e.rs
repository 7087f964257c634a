//! Training end to end on tiny generated datasets: fit() writes the best and last
//! checkpoints, the CSV log and its PNG; the `hum` teacher and the student train; an
//! interrupted run resumed with --resume ends with the same parameters as one that was
//! never interrupted.
// Test configurations read best as edits of the default, and inputs as literal slices.
#![allow(clippy::field_reassign_with_default, clippy::cloned_ref_to_slice_refs)]

use humain::model::batch::ModelBatch;
use humain::model::bundle::{load_model, LoadedModel};
use humain::model::{ModelConfig, Variant};
use humain::plan::Planner;
use humain::train::distill::StudentTask;
use humain::train::fit::{fit, sibling, Task, TrainOptions};
use humain::train::teacher::TeacherTask;
use humain_autograd::{no_grad, Var};
use humain_data::Dataset;
use humain_nn::ModuleExt;
use humain_world::{self as world, GenConfig, Split};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A fresh scratch directory under Cargo's per-target tmp dir (`target/tmp`), not the
/// system's /tmp, named by the process and the test (two runs at once do not share one).
/// Each test removes its own when it passes ([`done`]); the first call also removes what
/// runs of more than an hour ago left (the shared dataset, a failed test's files).
fn tmp(name: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_TARGET_TMPDIR"));
    static SWEPT: OnceLock<()> = OnceLock::new();
    SWEPT.get_or_init(|| {
        let old = |e: &std::fs::DirEntry| {
            let name = e.file_name().to_string_lossy().into_owned();
            let age = e
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok());
            name.starts_with("train-e2e-") && age.is_some_and(|a| a.as_secs() > 3600)
        };
        for e in std::fs::read_dir(root)
            .into_iter()
            .flatten()
            .flatten()
            .filter(old)
        {
            let _ = std::fs::remove_dir_all(e.path());
        }
    });
    let d = root.join(format!("train-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Removes a passing test's scratch directory.
fn done(dir: &Path) {
    let _ = std::fs::remove_dir_all(dir);
}

/// Ten samples of short episodes at the tiny configuration's 64x64, generated once.
fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tmp("data");
        let mut c = GenConfig::default();
        c.episode_seconds = 14.0;
        c.goal_distance_m = 6.0;
        c.crowd.max_people = 10;
        let size = ModelConfig::tiny().image_size;
        c.camera.width = size;
        c.camera.height = size;
        world::generate(&c, Split::Train, 10, 5, &dir, &mut |_| {}).expect("generate");
        dir
    })
}

fn opts(out: &Path, epochs: usize) -> TrainOptions {
    TrainOptions {
        epochs,
        batch_size: 4,
        lr: 1e-3,
        val_fraction: 0.2,
        out: out.to_path_buf(),
        verbose: false,
        ..Default::default()
    }
}

fn teacher(variant: Variant) -> TeacherTask {
    let mut t = TeacherTask::new(&ModelConfig::tiny(), variant, 3).unwrap();
    t.verbose = false;
    t
}

/// The largest difference between two models' parameters and buffers (the same names,
/// in the same order).
fn max_abs_diff(a: &[(String, Vec<f64>)], b: &[(String, Vec<f64>)]) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut worst = 0.0f64;
    for ((na, va), (nb, vb)) in a.iter().zip(b) {
        assert_eq!(na, nb);
        for (x, y) in va.iter().zip(vb) {
            worst = worst.max((x - y).abs());
        }
    }
    worst
}

/// A fresh task from `make` trained for `epochs` into `out` in two runs, stopped after the
/// first epoch and resumed as a new process would (a new task, --resume): the resumed task.
fn fit_interrupted<T: Task + Send>(
    make: impl Fn() -> T,
    ds: &Dataset,
    out: &Path,
    epochs: usize,
) -> T {
    let mut first = opts(out, epochs);
    first.stop_after = Some(1);
    fit(&mut make(), ds, &first).unwrap();
    let mut second = opts(out, epochs);
    second.resume = true;
    let mut resumed = make();
    fit(&mut resumed, ds, &second).unwrap();
    resumed
}

/// name -> values of every parameter and buffer.
fn params(m: &dyn humain_nn::Module) -> Vec<(String, Vec<f64>)> {
    m.state_dict()
        .iter()
        .map(|(n, t)| (n.clone(), t.to_vec_f64()))
        .collect()
}

#[test]
fn a_non_finite_or_absurd_learning_rate_is_refused_before_training() {
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("bad-lr");
    let out = dir.join("teacher.safetensors");
    for lr in [f64::NAN, f64::INFINITY, 0.0, -1e-3, 1e30] {
        let mut o = opts(&out, 1);
        o.lr = lr;
        let e = fit(&mut teacher(Variant::Full), &ds, &o).err().unwrap();
        assert!(matches!(e, humain::Error::Invalid(_)), "{lr}: {e:?}");
        assert!(e.to_string().contains("--lr"), "{e}");
        assert!(!out.exists(), "{lr}: nothing may be written");
    }
}

#[test]
fn fit_writes_best_and_last_checkpoints_the_log_and_its_plot() {
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("fit");
    let out = dir.join("teacher.safetensors");
    let mut task = teacher(Variant::Full);
    let r = fit(&mut task, &ds, &opts(&out, 3)).unwrap();
    assert_eq!(r.epochs.len(), 3);
    assert!(r
        .epochs
        .iter()
        .all(|e| e.train_loss.is_finite() && e.val_loss.is_finite()));
    let best = r
        .epochs
        .iter()
        .map(|e| e.val_loss)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(r.best_val, best);
    for f in [
        out.clone(),
        sibling(&out, "last.safetensors"),
        sibling(&out, "log.csv"),
        sibling(&out, "loss.png"),
    ] {
        assert!(f.exists(), "{} missing", f.display());
    }
    let csv = std::fs::read_to_string(sibling(&out, "log.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "epoch,step,train_loss,val_loss,lr,seconds,samples_per_s,step_share,loader_wait_share"
    );
    assert_eq!(lines.len(), 4, "{csv}");
    // Where the time went: shares of the epoch that add up to at most all of it.
    for e in &r.epochs {
        assert!(e.samples_per_s > 0.0, "{csv}");
        assert!(e.step_share > 0.0 && e.wait_share >= 0.0, "{csv}");
        assert!(e.step_share + e.wait_share <= 1.0 + 1e-9, "{csv}");
    }
    let png = std::fs::read(sibling(&out, "loss.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // The best file rebuilds a teacher from itself; its recorded validation loss is the best.
    let ck = humain_nn::Checkpoint::load(&out).unwrap();
    assert_eq!(ck.metadata["val_loss"].parse::<f64>().unwrap(), best);
    assert!(matches!(load_model(&out).unwrap(), LoadedModel::Teacher(_)));
    // The last checkpoint carries the optimiser state for --resume.
    assert!(
        humain_nn::Checkpoint::load(&sibling(&out, "last.safetensors"))
            .unwrap()
            .has_optimizer()
    );
    done(&dir);
}

#[test]
fn the_hum_teacher_and_a_distilled_student_train_end_to_end() {
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("hum");
    let out = dir.join("hum.safetensors");
    let mut task = teacher(Variant::Hum);
    let r = fit(&mut task, &ds, &opts(&out, 3)).unwrap();
    assert!(r.epochs.iter().all(|e| e.train_loss.is_finite()));
    assert!(
        r.epochs.last().unwrap().train_loss < r.epochs[0].train_loss,
        "the hum teacher's loss did not fall: {:?}",
        r.epochs.iter().map(|e| e.train_loss).collect::<Vec<_>>()
    );
    let LoadedModel::Teacher(t) = load_model(&out).unwrap() else {
        panic!("not a teacher")
    };
    assert_eq!(t.teacher.variant, Variant::Hum);
    assert!(t.teacher.human_head.is_some());
    // Distil the hum teacher into a student.
    let sout = dir.join("student.safetensors");
    let mut st = StudentTask::new(&ModelConfig::tiny(), Some(t), 1.0, 4).unwrap();
    st.verbose = false;
    let r = fit(&mut st, &ds, &opts(&sout, 2)).unwrap();
    assert!(r.epochs.iter().all(|e| e.train_loss.is_finite()));
    assert!(matches!(
        load_model(&sout).unwrap(),
        LoadedModel::Student(_)
    ));
    done(&dir);
}

#[test]
fn an_odometry_student_trains_reloads_and_plans_from_poses_in_any_frame() {
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("odometry");
    let out = dir.join("odometry.safetensors");
    let mut c = ModelConfig::tiny();
    c.student.odometry = true;
    let mut st = StudentTask::new(&c, None, 0.0, 4).unwrap();
    st.verbose = false;
    assert_eq!(st.name(), "student-odometry-nodistill");
    let r = fit(&mut st, &ds, &opts(&out, 2)).unwrap();
    assert!(r.epochs.iter().all(|e| e.train_loss.is_finite()));
    let LoadedModel::Student(s) = load_model(&out).unwrap() else {
        panic!("not a student")
    };
    assert!(s.takes_odometry());
    s.eval();

    // One sample: the reloaded student on the dataset's own robot history ...
    let b = ds.batches_in_order(vec![0], 1, 1).next().unwrap().unwrap();
    let mb = ModelBatch::from_batch(&b, &c).unwrap();
    let expected = no_grad(|| {
        s.forward(
            &Var::constant(mb.images.clone()),
            &Var::constant(mb.goal.clone()),
            Some(&Var::constant(mb.robot.clone())),
        )
    })
    .unwrap()
    .traj
    .value()
    .to_vec_f32();
    // ... and the deployed planner on the same poses given in another fixed frame.
    let mut planner = Planner::from_checkpoint(&out).unwrap();
    let (t, hw) = (c.t_obs, c.image_size);
    for k in 0..t {
        let frame = mb.images.narrow(1, k, 1).unwrap().reshape(&[3, hw, hw]);
        planner.push_frame(&frame.unwrap()).unwrap();
    }
    let h = mb.robot.to_vec_f32();
    let (turn, shift) = (-2.1f32, [40.0f32, 7.5]);
    let (ct, sn) = (turn.cos(), turn.sin());
    let poses: Vec<[f32; 3]> = h
        .chunks(4)
        .map(|r| {
            let yaw = r[3].atan2(r[2]);
            [
                ct * r[0] - sn * r[1] + shift[0],
                sn * r[0] + ct * r[1] + shift[1],
                yaw + turn,
            ]
        })
        .collect();
    let g = mb.goal.to_vec_f32();
    let planned = planner.plan_with_odometry([g[0], g[1]], &poses).unwrap();
    for (a, e) in planned.iter().flatten().zip(&expected) {
        assert!((a - e).abs() < 1e-3, "planner {a} vs the batch forward {e}");
    }
    done(&dir);
}

#[test]
fn resuming_an_interrupted_run_equals_the_uninterrupted_run() {
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("resume");
    let epochs = 4;
    // Straight through.
    let straight = dir.join("straight.safetensors");
    let mut a = teacher(Variant::Full);
    fit(&mut a, &ds, &opts(&straight, epochs)).unwrap();
    // Interrupted after half the epochs (same schedule), then resumed by a fresh process's
    // worth of state: a new task from the same seed, --resume.
    let split = dir.join("split.safetensors");
    let mut b = teacher(Variant::Full);
    let mut first = opts(&split, epochs);
    first.stop_after = Some(epochs / 2);
    let r = fit(&mut b, &ds, &first).unwrap();
    assert_eq!(r.epochs.len(), epochs / 2);
    drop(b);
    let mut c = teacher(Variant::Full);
    let mut second = opts(&split, epochs);
    second.resume = true;
    let r = fit(&mut c, &ds, &second).unwrap();
    assert_eq!(
        r.epochs.len(),
        epochs,
        "the resumed log keeps the first epochs"
    );
    let pa = params(&a.model);
    let worst = max_abs_diff(&pa, &params(&c.model));
    assert!(worst <= 1e-6, "parameters differ by up to {worst}");
    // And a resumed run that changed its data order or schedule would not be this close:
    // the parameters did move.
    let moved = max_abs_diff(&params(&teacher(Variant::Full).model), &pa);
    assert!(
        moved > 1e-3,
        "training did not move the parameters ({moved})"
    );
    done(&dir);
}

#[test]
fn backbone_weights_load_with_hugging_face_names_and_a_prefix() {
    use humain::model::backbone::Backbone;
    use humain_nn::StateDict;
    use humain_tensor::{DType, Rng};
    let c = ModelConfig::tiny();
    let dir = tmp("backbone");
    // Other weights than the default: perturb the default's and save them as a
    // Hugging Face Dinov2 task model would, `dinov2.`-prefixed, with a mask token.
    let src = Backbone::new_default(&c, DType::F32).unwrap();
    let mut rng = Rng::new(9);
    let mut entries = Vec::new();
    for (n, t) in src.vit.state_dict().iter() {
        let noise = rng.uniform_tensor(t.shape(), -0.1, 0.1, DType::F32);
        entries.push((format!("dinov2.{n}"), t.add(&noise).unwrap()));
    }
    entries.push((
        "dinov2.embeddings.mask_token".into(),
        humain_tensor::Tensor::zeros(&[1, c.backbone.width], DType::F32),
    ));
    let file = dir.join("dinov2.safetensors");
    StateDict::from_entries(entries.clone())
        .save(&file, &Default::default())
        .unwrap();
    let loaded = Backbone::from_safetensors(&c, &file, DType::F32).unwrap();
    for (n, t) in loaded.vit.state_dict().iter() {
        let want = &entries
            .iter()
            .find(|e| e.0 == format!("dinov2.{n}"))
            .unwrap()
            .1;
        assert_eq!(t.to_vec_f32(), want.to_vec_f32(), "{n}");
    }
    assert_ne!(loaded.weights_hash(), src.weights_hash());
    // Without a prefix too; a missing tensor is named.
    let bare: Vec<(String, humain_tensor::Tensor)> = entries
        .iter()
        .map(|(n, t)| (n.trim_start_matches("dinov2.").to_string(), t.clone()))
        .filter(|(n, _)| n != "layernorm.weight")
        .collect();
    let file2 = dir.join("bare.safetensors");
    StateDict::from_entries(bare)
        .save(&file2, &Default::default())
        .unwrap();
    let e = Backbone::from_safetensors(&c, &file2, DType::F32)
        .err()
        .expect("a missing tensor must fail");
    assert!(e.to_string().contains("layernorm.weight"), "{e}");
    done(&dir);
}

#[test]
fn the_disk_token_cache_is_hit_by_the_same_backbone_and_missed_by_another() {
    use humain::model::backbone::Backbone;
    use humain::train::cache::RowDtype;
    use humain::train::fit::Task;
    use humain::train::teacher::token_cache_path;
    use humain_tensor::DType;
    let dir = tmp("cache-data");
    let mut g = GenConfig::default();
    g.episode_seconds = 14.0;
    g.goal_distance_m = 6.0;
    g.crowd.max_people = 6;
    let c = ModelConfig::tiny();
    g.camera.width = c.image_size;
    g.camera.height = c.image_size;
    world::generate(&g, Split::Train, 4, 8, &dir, &mut |_| {}).unwrap();
    let ds = Dataset::open(&dir).unwrap();
    let all: Vec<usize> = (0..ds.len()).collect();
    let run = |backbone: Backbone| {
        let mut t = TeacherTask::with_backbone(&c, Variant::Full, 1, backbone).unwrap();
        t.verbose = false;
        t.disk_cache = true;
        t.prepare(&ds, &all, 2).unwrap();
        let vis = t.vis.as_ref().expect("prepared");
        let rows: Vec<Vec<f32>> = vis
            .indices()
            .map(|i| vis.get(i).unwrap().unwrap().to_vec_f32())
            .collect();
        (
            t.from_disk,
            rows,
            token_cache_path(&ds, &t.model.backbone, RowDtype::F32),
        )
    };
    let (hit0, rows0, path0) = run(Backbone::new_default(&c, DType::F32).unwrap());
    assert_eq!(hit0, 0, "a fresh dataset has no cache");
    assert!(path0.exists());
    let (hit1, rows1, path1) = run(Backbone::new_default(&c, DType::F32).unwrap());
    assert_eq!(
        hit1,
        all.len(),
        "the same backbone reads every sample from disk"
    );
    assert_eq!(path1, path0);
    assert_eq!(rows1, rows0, "the cached tokens are the computed ones");
    // A changed backbone: one weight nudged.
    let other = Backbone::new_default(&c, DType::F32).unwrap();
    let w = &other.vit.layernorm.bias;
    w.set_value(w.value().add_scalar(0.5).unwrap()).unwrap();
    let (hit2, rows2, path2) = run(other);
    assert_eq!(hit2, 0, "another backbone must miss the cache");
    assert_ne!(path2, path0);
    assert_ne!(rows2, rows0);
    // A frame replaced in place (same manifest, same backbone): the cache misses too.
    let [e, t0, _] = ds.row(0).unwrap();
    let frame = ds.frame_path(e, t0);
    let img = image::open(&frame).unwrap().to_rgb8();
    let flipped = image::imageops::flip_horizontal(&img);
    std::thread::sleep(std::time::Duration::from_millis(20));
    flipped.save(&frame).unwrap();
    let (hit3, _, path3) = run(Backbone::new_default(&c, DType::F32).unwrap());
    assert_ne!(path3, path0, "a replaced image must change the cache's key");
    assert_eq!(hit3, 0);
    done(&dir);
}

#[test]
fn the_dataset_gives_each_sample_its_goal_image_and_future_headings() {
    let ds = Dataset::open(dataset()).unwrap();
    let s = ds.sample(3).unwrap();
    let (t, p, hw) = (
        ds.manifest().t_obs,
        ds.manifest().t_pred,
        ds.manifest().image.width,
    );
    assert_eq!(s.goal_image.len(), 3 * hw * hw);
    // The goal image is the goal frame's PNG, normalised as the observed frames are: the
    // same pixels as the last observed frame would be if the goal were t0.
    let rgb = ds.frame_rgb(s.episode, s.goal_frame).unwrap();
    let mean = humain_data::dataset::IMAGENET_MEAN;
    let sd = humain_data::dataset::IMAGENET_STD;
    for (i, v) in [0usize, 7, 3 * hw * hw - 1]
        .iter()
        .map(|&i| (i, s.goal_image[i]))
    {
        let (ch, px) = (i / (hw * hw), i % (hw * hw));
        let want = (rgb[px * 3 + ch] as f32 / 255.0 - mean[ch]) / sd[ch];
        assert!((v - want).abs() < 1e-6, "goal image [{i}] {v} vs {want}");
    }
    assert_eq!(s.images.len(), t * 3 * hw * hw);
    // Headings are unit vectors, and the robot heads the way its path goes.
    assert_eq!(s.future_heading.len(), 2 * p);
    for h in s.future_heading.chunks(2) {
        assert!((h[0].hypot(h[1]) - 1.0).abs() < 1e-5);
    }
    let (dx, dy) = (
        s.future[2 * p - 2] - s.future[0],
        s.future[2 * p - 1] - s.future[1],
    );
    let last = &s.future_heading[2 * p - 2..];
    assert!(
        dx * last[0] + dy * last[1] > 0.0,
        "heading {last:?} against the path ({dx}, {dy})"
    );
    let labels = ds.sample_labels(3).unwrap();
    assert!(labels.goal_image.is_empty() && labels.images.is_empty());
    assert_eq!(labels.future_heading, s.future_heading);
}

#[test]
fn baselines_train_resume_reload_evaluate_and_plan_to_a_goal_image() {
    use humain::cli::eval::{evaluate, Untrained};
    use humain::model::baselines::{BaselineConfig, BaselineKind};
    use humain::train::baseline::BaselineTask;
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("baselines");
    let mut models = Vec::new();
    for kind in BaselineKind::ALL {
        let c = BaselineConfig::tiny(kind);
        let out = dir.join(format!("{}.safetensors", kind.name()));
        // NoMaD interrupted and resumed lands where a straight run does (its random draws
        // follow the step, not the process).
        let mut task = BaselineTask::new(&c, 6).unwrap();
        let r = fit(&mut task, &ds, &opts(&out, 2)).unwrap();
        assert!(
            r.epochs.iter().all(|e| e.train_loss.is_finite()),
            "{kind:?}"
        );
        assert_eq!(task.name(), kind.name());
        if kind == BaselineKind::Nomad {
            let split = dir.join("nomad-split.safetensors");
            let resumed = fit_interrupted(|| BaselineTask::new(&c, 6).unwrap(), &ds, &split, 2);
            let worst = max_abs_diff(&params(&task.model), &params(&resumed.model));
            assert!(worst <= 1e-6, "resumed NoMaD differs by up to {worst}");
        }
        // The checkpoint rebuilds the model, which plans as the trained one does.
        let LoadedModel::Baseline(m) = load_model(&out).unwrap() else {
            panic!("{kind:?}: not a baseline")
        };
        assert_eq!(m.config(), &c);
        let b = ds.batches_in_order(vec![1], 1, 1).next().unwrap().unwrap();
        let mb = ModelBatch::from_batch(&b, &c.shapes).unwrap();
        let (images, goal) = (
            Var::constant(mb.images.clone()),
            Var::constant(mb.goal_image.clone()),
        );
        let want = m.plan(&images, &goal, 3).unwrap().traj.to_vec_f32();
        let mut planner = Planner::with_baseline(m, 3);
        let hw = c.shapes.image_size;
        for k in 0..c.shapes.t_obs {
            let f = mb
                .images
                .narrow(1, k, 1)
                .unwrap()
                .reshape(&[3, hw, hw])
                .unwrap();
            planner.push_frame(&f).unwrap();
        }
        let got = planner
            .plan_to_image(&mb.goal_image.reshape(&[3, hw, hw]).unwrap())
            .unwrap();
        for (a, e) in got.iter().flatten().zip(&want) {
            assert!((a - e).abs() < 1e-4, "{kind:?}: planner {a} vs batch {e}");
        }
        models.push((kind.name().to_string(), out));
    }
    // One table with every baseline, NoMaD's best of 8 and straight ahead.
    let r = evaluate(
        dataset(),
        &models,
        Untrained::with_train(Some(dataset())).unwrap(),
        4,
    )
    .unwrap();
    for name in [
        "gnm",
        "vint",
        "nomad",
        "nomad (best of 8)",
        "straight-ahead",
        "constant-velocity",
    ] {
        let m = r
            .methods
            .get(name)
            .unwrap_or_else(|| panic!("no {name} row"));
        assert!(m.ade.mean.is_finite() && m.ade.mean >= 0.0, "{name}");
    }
    done(&dir);
}

#[test]
fn a_resume_state_that_does_not_fit_the_run_is_refused() {
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("resume-misfit");
    let out = dir.join("t.safetensors");
    let mut first = opts(&out, 3);
    first.stop_after = Some(2);
    fit(&mut teacher(Variant::Full), &ds, &first).unwrap();
    // Fewer epochs than were done, or another batch size (so another step count): the
    // schedule would wrap or rerun epochs.
    for (epochs, batch) in [(1, 4), (3, 2)] {
        let mut again = opts(&out, epochs);
        again.batch_size = batch;
        again.resume = true;
        let e = match fit(&mut teacher(Variant::Full), &ds, &again) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("resumed {epochs} epochs of batch {batch}"),
        };
        assert!(
            e.contains("do not fit this run") && e.contains("t.last.safetensors"),
            "{e}"
        );
    }
    // A best no loss can beat (the resumed run would never save its best model again) is
    // refused, and the file left as it was.
    let last = sibling(&out, "last.safetensors");
    let (sd, meta) = humain_nn::StateDict::load(&last).unwrap();
    let mut m = meta.clone();
    m.insert("best_val".into(), "-inf".into());
    sd.save(&last, &m).unwrap();
    let mut again = opts(&out, 3);
    again.resume = true;
    let e = match fit(&mut teacher(Variant::Full), &ds, &again) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("resumed with best_val = -inf"),
    };
    assert!(e.contains("'best_val' is -inf"), "{e}");
    sd.save(&last, &meta).unwrap();
    // The run's own settings resume.
    let mut again = opts(&out, 3);
    again.resume = true;
    assert_eq!(
        fit(&mut teacher(Variant::Full), &ds, &again)
            .unwrap()
            .epochs
            .len(),
        3
    );
    done(&dir);
}

#[test]
fn hst_trains_resumes_reloads_and_plans_in_eval_and_in_the_planner_alike() {
    use humain::cli::eval::{evaluate_with_predictions, Untrained};
    use humain::hst_mpc_planner::{HstMpcPlanner, Observation, TrackedPerson};
    use humain::model::hst::HstConfig;
    use humain::train::hst::HstTask;
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("hst");
    let c = HstConfig::tiny();
    let out = dir.join("hst-mpc.safetensors");
    let mut task = HstTask::new(&c, 4).unwrap();
    assert!(!humain::train::fit::Task::reads_images(&task));
    let r = fit(&mut task, &ds, &opts(&out, 2)).unwrap();
    assert!(r.epochs.iter().all(|e| e.train_loss.is_finite()));
    // Interrupted after one epoch and resumed, it lands where the straight run did.
    let split = dir.join("split.safetensors");
    let resumed = fit_interrupted(|| HstTask::new(&c, 4).unwrap(), &ds, &split, 2);
    let worst = max_abs_diff(&params(&task.model), &params(&resumed.model));
    assert!(worst <= 1e-6, "resumed HST differs by up to {worst}");
    let LoadedModel::Hst(h) = load_model(&out).unwrap() else {
        panic!("not an HST checkpoint")
    };
    assert_eq!(h.config, c);
    // Evaluated as HST + MPC, with the forecaster's own row.
    let models = vec![("hst-mpc".to_string(), out.clone())];
    let (report, preds) =
        evaluate_with_predictions(dataset(), &models, Untrained::default(), 4, None).unwrap();
    let m = &report.methods["hst-mpc"];
    assert!(m.ade.mean.is_finite() && m.ade.mean > 0.0);
    let f = &report.forecasts["hst-mpc"];
    assert!(
        f.humans > 0 && f.ade.is_finite() && f.constant_velocity_ade.is_finite(),
        "{f:?}"
    );
    // The streaming planner on sample 0's odometry and people plans what eval planned.
    let s = ds.sample_labels(0).unwrap();
    let (t, mh) = (c.shapes.t_obs, c.shapes.max_humans);
    let odometry: Vec<[f32; 3]> = s
        .robot_history
        .chunks(4)
        .map(|r| [r[0], r[1], r[3].atan2(r[2])])
        .collect();
    let people: Vec<TrackedPerson> = (0..mh)
        .map(|h| TrackedPerson {
            steps: (0..t)
                .map(|k| {
                    let o = k * mh + h;
                    (s.human_mask[o] != 0).then(|| Observation {
                        pos: [s.human_pos[2 * o], s.human_pos[2 * o + 1]],
                        facing: [s.human_facing[2 * o], s.human_facing[2 * o + 1]],
                        keypoints: s.human_keypoints[o * 90..(o + 1) * 90]
                            .chunks(3)
                            .map(|q| [q[0], q[1], q[2]])
                            .collect(),
                    })
                })
                .collect(),
        })
        .filter(|p| p.steps.iter().any(Option::is_some))
        .collect();
    let rate = ds.manifest().rate_hz as f64;
    let mut planner = HstMpcPlanner::from_checkpoint(&out, rate).unwrap();
    let plan = planner.plan(s.goal, &odometry, &people).unwrap();
    let want = &preds["hst-mpc"].pred[0];
    for (a, e) in plan.waypoints.iter().zip(want) {
        for d in 0..2 {
            assert!(
                (a[d] as f64 - e[d]).abs() < 1e-3,
                "planner {a:?} vs eval {e:?}"
            );
        }
    }
    done(&dir);
}

#[test]
fn infer_refuses_a_frame_of_another_size_unless_told_to_resize() {
    use humain::model::bundle::student_metadata;
    use humain::model::Student;
    use humain_nn::{save_checkpoint, Init, SaveOptions};
    let ds = Dataset::open(dataset()).unwrap();
    let dir = tmp("infer-size");
    let c = ModelConfig::tiny();
    let model = dir.join("student.safetensors");
    let s = Student::new(&c, &mut Init::f32(1)).unwrap();
    let opts = SaveOptions {
        metadata: student_metadata(&c, 1.0),
        ..Default::default()
    };
    save_checkpoint(&model, &s, &opts).unwrap();
    let [e, t0, _] = ds.row(0).unwrap();
    let frames: Vec<PathBuf> = (t0 + 1 - c.t_obs..=t0)
        .map(|f| ds.frame_path(e, f))
        .collect();
    // The last frame at half the size.
    let small = dir.join("small.png");
    let img = image::open(&frames[c.t_obs - 1]).unwrap();
    img.resize_exact(32, 32, image::imageops::FilterType::Triangle)
        .save(&small)
        .unwrap();
    let mut list: Vec<String> = frames.iter().map(|p| p.display().to_string()).collect();
    let run = |list: &[String], extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_humain"))
            .args([
                "infer",
                "--model",
                model.to_str().unwrap(),
                "--goal",
                "5,1",
                "--json",
            ])
            .arg("--frames")
            .arg(list.join(","))
            .args(extra)
            .output()
            .unwrap()
    };
    assert!(run(&list, &[]).status.success());
    list[c.t_obs - 1] = small.display().to_string();
    let out = run(&list, &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("small.png")
            && err.contains("is 32x32, the model takes 64x64")
            && err.contains("--resize"),
        "{err}"
    );
    assert!(run(&list, &["--resize"]).status.success());
    done(&dir);
}
