//! `humain demo`: the whole system on embedded defaults. Generates train, test and OOD
//! data, trains the teacher, distills the student, trains the same student without
//! distillation and (not in the paper) a distilled student that also gets the robot's
//! odometry, trains the paper's image-goal baselines GNM, ViNT and NoMaD and its modular
//! baseline's forecaster (HST, planned from by an MPC), evaluates all of them, constant
//! velocity and straight ahead on test and OOD, prints the table and writes a Markdown
//! report with figures.

use super::eval::{evaluate_with_predictions, Untrained};
use super::lanes::{self, Job};
use super::train::{
    train_baseline, train_hst, train_student, train_teacher, BaselineArgs, Common, HstArgs,
    StudentArgs, TeacherArgs,
};
use crate::eval::by_speed::{ade_by_speed, speeds_at_t0, SpeedBin, SPEED_EDGES};
use crate::eval::run::EvalReport;
use crate::eval::run::Predictions;
use crate::report::canvas::{Canvas, BLACK, PALETTE, WHITE};
use crate::{Error, Result};
use clap::Args;
use humain_data::Dataset;
use humain_world::{self as world, GenConfig, Split};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// The small version CI runs: tiny models, small data, about 5.5 minutes on two cores.
    #[arg(long)]
    pub quick: bool,
    /// Where data, models and the report go.
    #[arg(long, default_value = "humain-demo")]
    pub out: PathBuf,
    /// Print {"test": <eval json>, "ood": <eval json>} on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The sizes of one demo run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DemoScale {
    pub config: &'static str,
    pub train_samples: usize,
    pub test_samples: usize,
    pub ood_samples: usize,
    pub teacher_epochs: usize,
    pub student_epochs: usize,
    /// GNM, ViNT and NoMaD: (kind, epochs, peak learning rate) each, chosen on a
    /// validation set of the training world (docs/baselines.md).
    pub baselines: Vec<(&'static str, usize, f64)>,
    /// HST (of HST + MPC): epochs and peak learning rate.
    pub hst: (usize, f64),
    pub batch_size: usize,
    pub lr: f64,
    /// Frames between the t0 of consecutive samples of an episode (the generator's
    /// `window_stride`). Wider than the generator's default of 3 so that a fixed number of
    /// samples comes from more episodes: at the quick scale, 480 samples from 50 episodes
    /// instead of 17 took the tiny teacher's OOD ADE from 0.660 to 0.400 m (40 epochs,
    /// 400-sample test and OOD sets of stride 8). Likewise 960 samples over 480 took the
    /// students' test ADE from 0.55 to 0.49-0.52 m for 12 epochs each, where 30 epochs on
    /// 480 samples gave 0.53 and a worse OOD ADE (0.65 against 0.57).
    pub window_stride: usize,
    /// Trainings run side by side, this many at a time, the cores split between them
    /// (`cli/lanes.rs`): one training keeps two cores 85% busy, two keep them full.
    pub lanes: usize,
}

impl DemoScale {
    pub fn quick() -> DemoScale {
        DemoScale {
            config: "tiny",
            train_samples: 960,
            // Evaluation is cheap next to training; more samples, steadier figures.
            test_samples: 240,
            ood_samples: 240,
            // Measured 2026-12-16 on Sapphire Rapids: 169 s for the four models of then with
            // the test build's binary in `.ci/run`, 138 s with the release build. On AMD
            // EPYC, 2026-12-21, release build: 444 s with the three baselines (data
            // 48 s; teacher and students about 190 s; GNM 43 s, ViNT 46 s, NoMaD 100 s);
            // with HST + MPC too, 371 s on a quiet machine and 462 s on a busier one. With
            // the trainings two at a time on one thread each (`lanes`), 2026-12-22, quiet
            // machine: 326 s (578 s of CPU), then 347 s in the order the lanes use now, on a
            // busier machine (the same jobs' epochs took 566 s against 497): still over the
            // 5 minutes issues 16 and 17 ask for.
            teacher_epochs: 30,
            student_epochs: 10,
            baselines: vec![("gnm", 30, 1e-3), ("vint", 10, 3e-3), ("nomad", 20, 3e-3)],
            // Chosen on the validation set (docs/hst_mpc.md): 10 epochs only matched
            // constant velocity on the people.
            hst: (20, 2e-3),
            batch_size: 32,
            lr: 1e-3,
            window_stride: 8,
            lanes: 2,
        }
    }
    /// Sized to train in about an hour on two cores. Measured 2026-12-16 (load about 1-2):
    /// 52 min 40 s and 1.95 GB peak RSS with these 6,000 training samples and the three
    /// students (data 2 min, teacher 12 min, students 12-15 min each); before the odometry
    /// student, 50 min 52 s (teacher 16 min) and 17 min 16 s and 958 MB with 2,000.
    pub fn full() -> DemoScale {
        DemoScale {
            config: "base",
            train_samples: 6000,
            test_samples: 400,
            ood_samples: 400,
            teacher_epochs: 20,
            student_epochs: 8,
            // Not yet tuned at this scale: the students' budget.
            baselines: vec![("gnm", 8, 3e-4), ("vint", 8, 3e-4), ("nomad", 8, 3e-4)],
            // Not tuned at this scale: ten epochs at half the quick scale's rate.
            hst: (10, 1e-3),
            batch_size: 32,
            lr: 3e-4,
            window_stride: 8,
            lanes: 2,
        }
    }
}

/// The demo's trained models, in training order (each `<name>.safetensors` in --out).
const TRAINED: [&str; 8] = [
    "teacher",
    "student",
    "student-nodistill",
    "student-odometry",
    "gnm",
    "vint",
    "nomad",
    // HST, evaluated as HST + MPC.
    "hst-mpc",
];

fn gen_split(
    dir: &Path,
    split: Split,
    samples: usize,
    seed: u64,
    image: usize,
    window_stride: usize,
    verbose: bool,
) -> Result<()> {
    if dir.join("manifest.json").exists() {
        if verbose {
            eprintln!("demo: reusing {}", dir.display());
        }
        return Ok(());
    }
    let mut cfg = GenConfig::for_split(split);
    cfg.camera.width = image;
    cfg.camera.height = image;
    cfg.window_stride = window_stride;
    let mut progress = |_: &world::Progress| {};
    let s = world::generate(&cfg, split, samples, seed, dir, &mut progress)?;
    if verbose {
        eprintln!(
            "demo: generated {} {} samples ({} images) in {:.1}s",
            s.samples, s.split, s.images, s.seconds
        );
    }
    Ok(())
}

/// A grouped bar chart of ADE: one group per (label, ADE per method), one bar per method
/// of `names` (a method missing from a group, such as in an empty bin, has no bar).
fn ade_chart(
    title: &str,
    groups: &[(String, BTreeMap<String, f64>)],
    names: &[String],
    path: &Path,
) -> Result<()> {
    let w = (160 + 45 * (groups.len() * names.len()) as u32).max(640);
    let h = 360u32;
    let mut c = Canvas::new(w, h, WHITE);
    let max = groups
        .iter()
        .flat_map(|(_, g)| g.values().copied())
        .fold(0.0f64, f64::max)
        .max(1e-6);
    let (left, bottom, top) = (60i64, 40i64, 64i64);
    let ph = h as i64 - top - bottom;
    let group_w = (w as i64 - left - 20) / groups.len().max(1) as i64;
    let bar_w = (group_w - 30) / names.len().max(1) as i64;
    c.text(left, 10, title, 2, BLACK);
    for (g, (label, values)) in groups.iter().enumerate() {
        let x0 = left + g as i64 * group_w + 15;
        for (i, n) in names.iter().enumerate() {
            let Some(&v) = values.get(n) else { continue };
            let bh = (v / max * ph as f64) as i64;
            let x = x0 + i as i64 * bar_w;
            c.fill_rect(
                x,
                top + ph - bh,
                x + bar_w - 4,
                top + ph,
                PALETTE[i % PALETTE.len()],
            );
            c.text(x, top + ph - bh - 10, &format!("{v:.2}"), 1, BLACK);
        }
        let lw = Canvas::text_width(label, 1);
        c.text(x0 + (group_w - 30 - lw) / 2, top + ph + 8, label, 1, BLACK);
    }
    // Legend in one row under the title, clear of the bars.
    let mut x = left;
    for (i, n) in names.iter().enumerate() {
        c.fill_rect(x, 32, x + 10, 40, PALETTE[i % PALETTE.len()]);
        c.text(x + 14, 32, n, 1, BLACK);
        x += 24 + Canvas::text_width(n, 1);
    }
    c.save_png(path)
}

/// Rows of speed bins, a column per method: mean ADE (m) and the bin's sample count.
fn speed_table(bins: &[SpeedBin], names: &[String]) -> String {
    let mut s = String::from("| speed at t0 | samples |");
    for n in names {
        let _ = write!(s, " {n} |");
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---|".repeat(names.len()));
    s.push('\n');
    for b in bins {
        let _ = write!(s, "| {} | {} |", b.label(), b.samples);
        for n in names {
            match b.ade.get(n) {
                Some(v) => {
                    let _ = write!(s, " {v:.3} |");
                }
                None => s.push_str(" - |"),
            }
        }
        s.push('\n');
    }
    s
}

/// The data rate of a dataset (Hz).
fn config_rate_hz(dir: &Path) -> Result<f64> {
    Ok(Dataset::open(dir)?.manifest().rate_hz as f64)
}

fn markdown_table(r: &EvalReport) -> String {
    let mut s = String::from("| method | ADE (m) | FDE (m) | AOE (rad) | ADE@1s | ADE@2s | min dist to human (m) | near-miss < 0.5 m |\n|---|---|---|---|---|---|---|---|\n");
    for (n, m) in &r.methods {
        let _ = writeln!(
            s,
            "| {n} | {:.3} ± {:.3} | {:.3} ± {:.3} | {:.3} ± {:.3} | {:.3} | {:.3} | {:.2} | {:.1}% |",
            m.ade.mean, m.ade.std, m.fde.mean, m.fde.std, m.aoe.mean, m.aoe.std, m.ade_1s.mean, m.ade_2s.mean, m.min_human_distance.mean, 100.0 * m.near_miss_rate
        );
    }
    if !r.forecasts.is_empty() {
        use crate::eval::forecast::ForecastSummary;
        let cols = ForecastSummary::COLUMNS;
        let _ = write!(
            s,
            "\nThe human forecaster's own scores (m; NLL in nats per known step), against constant velocity for the same people:\n\n| forecaster | humans | {} |\n|---|---|{}\n",
            cols.join(" | "),
            "---|".repeat(cols.len())
        );
        for (n, f) in &r.forecasts {
            let values: Vec<String> = f.values().iter().map(|v| format!("{v:.3}")).collect();
            let _ = writeln!(s, "| {n} | {} | {} |", f.humans, values.join(" | "));
        }
    }
    s
}

/// The OOD sample of the HST + MPC figure, by a stated rule: the one with the most people
/// whose true future comes within 3 m of the robot's true path at the same step (the
/// first such sample on a tie). None if no sample has anyone that close.
fn crowded_sample(p: &Predictions) -> Option<usize> {
    let near = |i: usize| {
        p.humans[i]
            .iter()
            .filter(|h| {
                h.iter()
                    .zip(&p.truth[i])
                    .any(|(q, t)| q.is_some_and(|q| (q[0] - t[0]).hypot(q[1] - t[1]) < 3.0))
            })
            .count()
    };
    let (best, n) = (0..p.truth.len())
        .map(|i| (i, near(i)))
        .fold((0, 0), |a, b| if b.1 > a.1 { b } else { a });
    (n > 0).then_some(best)
}

/// Draws HST + MPC on sample `i` of `data` (forecasts, plan, truth) into `png`.
fn hst_mpc_figure(model: &Path, data: &Path, i: usize, png: &Path) -> Result<()> {
    use crate::model::batch::ModelBatch;
    use crate::model::hst::features::human_tracks;
    use crate::model::hst::forecast::forecast_batch;
    use crate::mpc::{mpc_seed, sample_problem};
    use crate::report::forecast_figure::{forecast_figure, ForecastScene};
    let crate::model::bundle::LoadedModel::Hst(hst) = crate::model::bundle::load_model(model)?
    else {
        return Err(Error::invalid(format!(
            "{} is not an HST checkpoint",
            model.display()
        )));
    };
    let ds = Dataset::open(data)?;
    let rate = ds.manifest().rate_hz as f64;
    let b = ds
        .label_batches_in_order(vec![i], 1, 1)
        .next()
        .ok_or_else(|| Error::invalid(format!("{} has no sample {i}", data.display())))??;
    let mb = ModelBatch::from_batch(&b, &hst.config.shapes)?;
    let forecasts = forecast_batch(&hst, &mb)?.people;
    let (t, p) = (hst.config.shapes.t_obs, hst.config.shapes.t_pred);
    let robot = mb.robot.to_vec_f64();
    let history: Vec<[f64; 4]> = robot.chunks(4).map(|r| [r[0], r[1], r[2], r[3]]).collect();
    let goal = mb.goal.to_vec_f64();
    let goal = [goal[0], goal[1]];
    let people_f: Vec<_> = forecasts[0].iter().flatten().cloned().collect();
    let problem = sample_problem(&history, goal, &people_f, &hst.config.mpc, rate, p);
    let plan = crate::mpc::plan(&problem, &hst.config.mpc, None, mpc_seed(i));
    let tracks = human_tracks(&mb);
    let (hf, hm) = (
        mb.human_future.to_vec_f64(),
        mb.human_future_mask.to_vec_f64(),
    );
    let people = forecasts[0]
        .iter()
        .enumerate()
        .filter_map(|(h, f)| {
            let f = f.as_ref()?;
            let (pos, here) = &tracks[0][h];
            let observed = (0..t).filter(|&k| here[k]).map(|k| pos[k]).collect();
            let future = (0..p)
                .map(|j| {
                    let o = h * p + j;
                    (hm[o] != 0.0).then(|| [hf[2 * o], hf[2 * o + 1]])
                })
                .collect();
            Some((observed, f, future))
        })
        .collect();
    let truth: Vec<[f64; 2]> = mb
        .future
        .to_vec_f64()
        .chunks(2)
        .map(|c| [c[0], c[1]])
        .collect();
    forecast_figure(
        &ForecastScene {
            title: format!("HST + MPC, {} sample {i}", ds.manifest().split),
            robot_history: history.iter().map(|r| [r[0], r[1]]).collect(),
            plan: plan.path.iter().map(|q| [q[0], q[1]]).collect(),
            truth,
            goal,
            people,
            mpc: &hst.config.mpc,
        },
        png,
    )
}

pub fn run(a: DemoArgs) -> Result<()> {
    let scale = if a.quick {
        DemoScale::quick()
    } else {
        DemoScale::full()
    };
    let verbose = true;
    let start = Instant::now();
    let config = crate::model::ModelConfig::resolve(scale.config)?;
    let out = &a.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let data = |s: &str| out.join("data").join(s);
    gen_split(
        &data("train"),
        Split::Train,
        scale.train_samples,
        1,
        config.image_size,
        scale.window_stride,
        verbose,
    )?;
    gen_split(
        &data("test"),
        Split::Test,
        scale.test_samples,
        2,
        config.image_size,
        scale.window_stride,
        verbose,
    )?;
    gen_split(
        &data("ood"),
        Split::Ood,
        scale.ood_samples,
        3,
        config.image_size,
        scale.window_stride,
        verbose,
    )?;
    let t_data = start.elapsed().as_secs_f64();

    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let lanes = scale.lanes.clamp(1, cores);
    let threads_per_lane = (cores / lanes).max(1);
    let common = |name: &str, epochs: usize| Common {
        data: data("train"),
        out: out.join(format!("{name}.safetensors")),
        epochs,
        batch_size: scale.batch_size,
        lr: scale.lr,
        seed: 0,
        resume: false,
        threads: None,
        force: false,
        shared_stderr: lanes > 1,
    };
    let teacher_path = out.join("teacher.safetensors");
    let teacher = TeacherArgs {
        common: common("teacher", scale.teacher_epochs),
        variant: "full".into(),
        config: scale.config.into(),
        backbone: None,
        token_cache: false,
        token_dtype: "f32".into(),
    };
    // Distilled (lambda > 0) from the teacher, whose configuration it takes; without
    // distillation from the scale's configuration.
    let student = |name: &str, lambda: f64, odometry: bool| StudentArgs {
        common: common(name, scale.student_epochs),
        teacher: (lambda > 0.0).then(|| teacher_path.clone()),
        lambda,
        config: (lambda == 0.0).then(|| scale.config.into()),
        no_augment: false,
        odometry,
    };
    // The paper's image-goal baselines, at the scale's configuration.
    let baseline = |kind: &str| -> Result<BaselineArgs> {
        let &(kind, epochs, lr) = scale
            .baselines
            .iter()
            .find(|b| b.0 == kind)
            .ok_or_else(|| Error::invalid(format!("demo: no {kind} in the scale")))?;
        Ok(BaselineArgs {
            common: Common {
                lr,
                ..common(kind, epochs)
            },
            kind: kind.into(),
            config: scale.config.into(),
            no_augment: false,
        })
    };
    // The modular baseline: HST forecasts the people, the MPC in its checkpoint plans.
    let hst = HstArgs {
        common: Common {
            lr: scale.hst.1,
            ..common("hst-mpc", scale.hst.0)
        },
        config: scale.config.into(),
        mpc_config: None,
    };
    let (st, nodistill, odometry) = (
        student("student", 1.0, false),
        student("student-nodistill", 0.0, false),
        // Not the paper's: the distilled student given the odometry too, for what a
        // student that sees the robot's speed gains (docs/models.md).
        student("student-odometry", 1.0, true),
    );
    let (gnm, vint, nomad) = (baseline("gnm")?, baseline("vint")?, baseline("nomad")?);
    // In the order that ends the two lanes closest together, found by simulating every
    // order on the quick scale's measured times on one thread (teacher 36 s, NoMaD 121,
    // the students 57-61, HST 60, ViNT 56, GNM 49; two lanes: 255 s, against 270 for
    // longest first): the teacher first, three students wait for it.
    let jobs = vec![
        Job::new("teacher", &[], move || train_teacher(&teacher).map(drop)),
        Job::new("hst-mpc", &[], move || train_hst(&hst).map(drop)),
        Job::new("student", &["teacher"], move || {
            train_student(&st).map(drop)
        }),
        Job::new("student-nodistill", &[], move || {
            train_student(&nodistill).map(drop)
        }),
        Job::new("vint", &[], move || train_baseline(&vint).map(drop)),
        Job::new("nomad", &[], move || train_baseline(&nomad).map(drop)),
        Job::new("gnm", &[], move || train_baseline(&gnm).map(drop)),
        Job::new("student-odometry", &["teacher"], move || {
            train_student(&odometry).map(drop)
        }),
    ];
    if verbose && lanes > 1 {
        eprintln!(
            "demo: training {} models, {lanes} at a time on {threads_per_lane} thread(s) each",
            jobs.len()
        );
    }
    lanes::run(jobs, lanes, threads_per_lane)?;
    let t_train = start.elapsed().as_secs_f64() - t_data;

    let models: Vec<(String, PathBuf)> = TRAINED
        .iter()
        .map(|n| (n.to_string(), out.join(format!("{n}.safetensors"))))
        .collect();
    let untrained = Untrained::with_train(Some(&data("train")))?;
    let (test, test_pred) =
        evaluate_with_predictions(&data("test"), &models, untrained, scale.batch_size, None)?;
    let (ood, ood_pred) =
        evaluate_with_predictions(&data("ood"), &models, untrained, scale.batch_size, None)?;
    let total = start.elapsed().as_secs_f64();

    eprint!("\n{}\n{}", test.table(), ood.table());
    let names: Vec<String> = test.methods.keys().cloned().collect();
    let means = |r: &EvalReport| -> BTreeMap<String, f64> {
        r.methods
            .iter()
            .map(|(n, m)| (n.clone(), m.ade.mean))
            .collect()
    };
    ade_chart(
        "ADE (m), lower is better",
        &[("test".into(), means(&test)), ("ood".into(), means(&ood))],
        &names,
        &out.join("ade.png"),
    )?;
    let rate = config_rate_hz(&data("test"))?;
    let by_speed = |p: &BTreeMap<String, Predictions>| -> Result<Vec<SpeedBin>> {
        let cv = p
            .get("constant-velocity")
            .ok_or_else(|| Error::invalid("demo: the constant-velocity baseline is missing"))?;
        ade_by_speed(p, &speeds_at_t0(cv, rate), &SPEED_EDGES)
    };
    let (test_bins, ood_bins) = (by_speed(&test_pred)?, by_speed(&ood_pred)?);
    let groups: Vec<(String, BTreeMap<String, f64>)> = [("test", &test_bins), ("ood", &ood_bins)]
        .iter()
        .flat_map(|(split, bins)| {
            bins.iter()
                .map(move |b| (format!("{split} {}", b.label()), b.ade.clone()))
        })
        .collect();
    ade_chart(
        "ADE (m) by the robot's speed at t0",
        &groups,
        &names,
        &out.join("ade_by_speed.png"),
    )?;
    // One OOD sample of HST + MPC, drawn.
    let figure = match ood_pred.get("hst-mpc").and_then(crowded_sample) {
        Some(i) => {
            hst_mpc_figure(
                &out.join("hst-mpc.safetensors"),
                &data("ood"),
                i,
                &out.join("hst_mpc_ood.png"),
            )?;
            Some(i)
        }
        None => None,
    };
    let mut md = String::new();
    let _ = writeln!(md, "# HumAIN demo report\n");
    let _ = writeln!(
        md,
        "Scale: `{}` configuration; {} train, {} test and {} OOD samples of the synthetic world at {}x{} px, one sample every {} frames of an episode; \
         teacher {} epochs, students {} epochs, baselines (epochs, learning rate) {}, hst ({}, {}); batch {}, peak learning rate {}. \
         Data {:.0} s, training {:.0} s, total {:.0} s on this machine.\n",
        scale.config, scale.train_samples, scale.test_samples, scale.ood_samples, config.image_size, config.image_size,
        scale.window_stride, scale.teacher_epochs, scale.student_epochs,
        scale.baselines.iter().map(|(k, e, lr)| format!("{k} ({e}, {lr})")).collect::<Vec<_>>().join(", "),
        scale.hst.0, scale.hst.1,
        scale.batch_size, scale.lr, t_data, t_train, total
    );
    let _ = writeln!(
        md,
        "Reproduce: `humain demo{} --out {}`.\n",
        if a.quick { " --quick" } else { "" },
        out.display()
    );
    let _ = writeln!(
        md,
        "## Test split ({} samples)\n\n{}",
        test.samples,
        markdown_table(&test)
    );
    let _ = writeln!(
        md,
        "## OOD split ({} samples)\n\n{}",
        ood.samples,
        markdown_table(&ood)
    );
    let _ = writeln!(md, "![ADE per method](ade.png)\n");
    if let Some(i) = figure {
        let _ = writeln!(
            md,
            "## HST + MPC on one OOD sample\n\n\
             Sample {i}, the OOD sample with the most people whose true future comes within 3 m of the robot's true path: \
             each person's track and the keep-out discs of their most likely forecast mode over the next 3 s, the MPC's plan and the ground truth, top-down in the robot's frame at t0.\n\n\
             ![HST + MPC, OOD sample {i}](hst_mpc_ood.png)\n"
        );
    }
    let _ = writeln!(
        md,
        "## Error by the robot's speed at t0\n\n\
         Speed at t0 is the last observed step times the data rate (what constant velocity \
         extrapolates). The teacher and constant velocity know it from the odometry (and so \
         does `student-odometry`); the student has to see it in the frames.\n\n\
         Test:\n\n{}\nOOD:\n\n{}\n![ADE by speed](ade_by_speed.png)\n\n## Training curves\n",
        speed_table(&test_bins, &names),
        speed_table(&ood_bins, &names)
    );
    for n in TRAINED {
        let _ = writeln!(md, "![{n} loss]({n}.loss.png)\n");
    }
    let _ = writeln!(md, "The constant-velocity baseline extrapolates the robot's last observed step. \
        `student` is distilled from the teacher (lambda = 1); `student-nodistill` is the same student trained on trajectories alone (lambda = 0). \
        `student-odometry` is not the paper's: the distilled student given the robot's odometry (its T observed poses) beside the frames and the goal, \
        to show what seeing the robot's own speed is worth (docs/models.md). \
        `gnm`, `vint` and `nomad` are the paper's vision-only baselines, told their goal by the image taken at it instead of its coordinates \
        (docs/baselines.md); `nomad` is scored on the mean of its 8 sampled paths, `nomad (best of 8)` on the sample closest to the truth (an oracle choice). \
        `hst-mpc` is the paper's modular baseline: a Human Scene Transformer forecasts every tracked person from their positions, facing and keypoints, and an MPC plans from the robot's odometry toward the goal around the forecasts (docs/hst_mpc.md). \
        `straight-ahead` drives along the current heading at the training set's mean speed: the floor every learned planner must beat.");
    std::fs::write(out.join("report.md"), md).map_err(|e| Error::io(out.join("report.md"), e))?;
    eprintln!(
        "demo: report in {} ({:.0} s)",
        out.join("report.md").display(),
        total
    );
    if a.json {
        println!("{}", serde_json::json!({ "test": test, "ood": ood }));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figure_takes_the_sample_with_most_people_near_the_robots_path() {
        let truth = vec![[1.0, 0.0], [2.0, 0.0]];
        let near = |d: f64| vec![Some([1.0, d]), None];
        let p = Predictions {
            pred: vec![truth.clone(); 3],
            truth: vec![truth.clone(); 3],
            // Sample 0: one person 1 m off; sample 1: two people 2.9 m off and one 3.1 m;
            // sample 2: two people 1 m off (a tie with sample 1 goes to the first).
            humans: vec![
                vec![near(1.0)],
                vec![near(2.9), near(-2.9), near(3.1)],
                vec![near(1.0), near(1.0)],
            ],
        };
        assert_eq!(crowded_sample(&p), Some(1));
        let empty = Predictions {
            humans: vec![vec![near(5.0)]; 3],
            ..p
        };
        assert_eq!(crowded_sample(&empty), None);
    }
}
