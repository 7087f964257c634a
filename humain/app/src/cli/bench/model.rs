//! `humain bench train-step` and `humain bench infer`: whole-model timings of the `base`
//! configuration on random inputs of the right shapes, median of several runs after
//! warm-up, f32. These are the figures compared with the PyTorch peer
//! (`shared/peers/torch_humain.py`, same shapes, same losses, same optimiser).
//!
//! B batch, T frames, M humans, J keypoints, N visual tokens, Dv backbone width, P future
//! steps, H = W image size.
//! - train-step (default B = 32, 2 threads): forward, backward and one AdamW step.
//!   Teacher (`full`): inputs [B, T, N, Dv] visual tokens, robot [B, T, 4], keypoints
//!   [B, T, M, J, 3], positions and facing [B, T, M, 2], presence [B, T, M], goal [B, 2];
//!   loss MSE(traj). The frozen ViT backbone is not in the step: in training its tokens
//!   are computed once and cached. Student: images [B, T, 3, H, W], goal [B, 2]; loss
//!   MSE(traj) + MSE(projected CLS, a fixed teacher latent). Train mode (dropout, batch
//!   statistics), no gradient clipping (the peer has none).
//! - infer (default B = 1, 1 thread): eval mode, no graph. Student on six frames; teacher
//!   from cached visual tokens; a streamed frame is one `Planner::push_frame` (one CNN
//!   pass) plus one `Planner::plan`. GNM, ViNT and NoMaD (the configuration's size of
//!   each, `model::baselines::config`) on six frames and a goal image; NoMaD's figure is
//!   its whole plan: the encoder and K = 10 denoising steps over its 8 samples.
//!
//! Reproduce: `cargo run --release -p humain -- bench train-step --json` and
//! `cargo run --release -p humain -- bench infer --json`.

use crate::hst_mpc_planner::{HstMpcPlanner, Observation, TrackedPerson, KEYPOINTS};
use crate::model::baselines::{Baseline, BaselineConfig, BaselineKind};
use crate::model::hst::{Hst, HstConfig};
use crate::model::loss::{distillation, mse};
use crate::model::{ModelConfig, Student, Teacher, TeacherInput, Variant};
use crate::mpc::sample_problem;
use crate::plan::Planner;
use crate::{Error, Result};
use humain_autograd::{no_grad, Var};
use humain_nn::{AdamW, AdamWConfig, Init, ModuleExt, Optimizer};
use humain_schema::limits::{MAX_BENCH_BATCH, MAX_BENCH_RUNS, MAX_THREADS};
use humain_tensor::{DType, Rng, Tensor};
use serde_json::{json, Value};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct ModelBenchArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Timed runs per case (the median is reported).
    #[arg(long, value_parser = crate::cli::count_in(1..=MAX_BENCH_RUNS))]
    pub runs: Option<usize>,
    /// Untimed warm-up runs per case.
    #[arg(long, default_value_t = 2, value_parser = crate::cli::count_in(0..=MAX_BENCH_RUNS))]
    pub warmup: usize,
    /// Samples per batch (train-step: 32, infer: 1).
    #[arg(long, value_parser = crate::cli::count_in(1..=MAX_BENCH_BATCH))]
    pub batch: Option<usize>,
    /// Threads (train-step: 2, infer: 1).
    #[arg(long, value_parser = crate::cli::count_in(1..=MAX_THREADS))]
    pub threads: Option<usize>,
    /// Configuration: `base` (the spec), `tiny`, or a JSON file.
    #[arg(long, default_value = "base")]
    pub config: String,
    /// Time just one case, for a profiler: `teacher` or `student` (train-step and infer),
    /// or `stream`, `gnm`, `vint`, `nomad`, `hst_mpc` (infer).
    #[arg(long, value_parser = ["teacher", "student", "stream", "gnm", "vint", "nomad", "hst_mpc"])]
    pub only: Option<String>,
    /// Infer only: a Python with onnxruntime and numpy. The benchmark's student is
    /// exported to ONNX and ONNX Runtime timed on it in the same run (batch and streamed
    /// frame), with ratios ours / ONNX Runtime.
    #[arg(long)]
    pub onnx_runtime: Option<std::path::PathBuf>,
}

impl ModelBenchArgs {
    /// (warm-up, runs) of a case: none for the ones `--only` leaves out.
    fn plan(&self, case: &str, runs: usize) -> (usize, usize) {
        match self.only.as_deref() {
            Some(o) if o != case => (0, 0),
            _ => (self.warmup, runs),
        }
    }
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// Milliseconds of each of `runs` calls after `warmup` untimed ones.
fn time_ms(warmup: usize, runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<Vec<f64>> {
    let mut out = Vec::with_capacity(runs);
    for i in 0..warmup + runs {
        let t0 = Instant::now();
        f()?;
        if i >= warmup {
            out.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(out)
}

/// Random teacher inputs of the configuration's shapes, about 60% of the humans present.
fn teacher_input(c: &ModelConfig, b: usize, rng: &mut Rng) -> TeacherInput {
    let (t, m, j) = (c.t_obs, c.max_humans, 30);
    let mut normal =
        |shape: &[usize]| Var::constant(rng.normal_tensor(shape, 0.0, 1.0, DType::F32));
    let vis = normal(&[b, t, c.visual_tokens(), c.backbone.width]);
    let robot = normal(&[b, t, 4]);
    let goal = normal(&[b, 2]);
    let keypoints = normal(&[b, t, m, j, 3]);
    let pos = normal(&[b, t, m, 2]);
    let facing = normal(&[b, t, m, 2]);
    let present: Vec<f32> = (0..b * t * m)
        .map(|_| if rng.uniform() > 0.4 { 1.0 } else { 0.0 })
        .collect();
    TeacherInput {
        vis,
        robot,
        goal,
        keypoints,
        pos,
        facing,
        present: Tensor::from_vec(present, &[b, t, m]).expect("presence shape"),
    }
}

fn adamw(m: &dyn humain_nn::Module) -> AdamW {
    AdamW::new(
        m.trainable_parameters(),
        AdamWConfig {
            lr: 3e-4,
            ..Default::default()
        },
    )
}

fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    if threads == 0 {
        return Err(Error::invalid("--threads must be at least 1"));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::invalid(format!("cannot start {threads} threads: {e}")))
}

fn print(out: &Value, json_out: bool, title: &str, keys: &[&str]) -> Result<()> {
    if json_out {
        println!("{}", serde_json::to_string_pretty(out)?);
    } else {
        println!(
            "{title} ({} config, batch {}, {} threads, median of {} after {} warm-up)",
            out["config"], out["batch"], out["threads"], out["runs"], out["warmup"]
        );
        for k in keys {
            let v = out[*k].as_f64().unwrap_or(f64::NAN);
            // Times end in _ms; the rest are ratios (ours / the peer's).
            let unit = if k.ends_with("_ms") { " ms" } else { "x" };
            println!("  {k:<30} {v:>9.2}{unit}");
        }
    }
    Ok(())
}

pub fn run_train_step(a: &ModelBenchArgs) -> Result<()> {
    let c = ModelConfig::resolve(&a.config)?;
    let (b, threads, runs) = (
        a.batch.unwrap_or(32),
        a.threads.unwrap_or(2),
        a.runs.unwrap_or(5),
    );
    if b == 0 || runs == 0 {
        return Err(Error::invalid("--batch and --runs must be positive"));
    }
    if a.onnx_runtime.is_some() {
        return Err(Error::invalid(
            "--onnx-runtime is for `bench infer`: ONNX Runtime does not train",
        ));
    }
    if let Some(o @ ("stream" | "gnm" | "vint" | "nomad")) = a.only.as_deref() {
        return Err(Error::invalid(format!(
            "--only {o} is a case of `bench infer`; train-step has teacher and student"
        )));
    }
    let mut rng = Rng::new(7);
    let x = teacher_input(&c, b, &mut rng);
    let target = Var::constant(rng.normal_tensor(&[b, c.t_pred, 2], 0.0, 1.0, DType::F32));
    let (t, hw) = (c.t_obs, c.image_size);
    let images = Var::constant(rng.normal_tensor(&[b, t, 3, hw, hw], 0.0, 1.0, DType::F32));
    let goal = x.goal.clone();
    let latent = rng.normal_tensor(&[b, c.teacher.dim], 0.0, 1.0, DType::F32);

    let plan = |model: &str| a.plan(model, runs);
    let (teacher_ms, student_ms, tp, sp) = pool(threads)?.install(|| {
        let teacher = Teacher::new(&c, Variant::Full, &mut Init::f32(1))?;
        teacher.train();
        let mut opt = adamw(&teacher);
        let (w, r) = plan("teacher");
        let teacher_ms = time_ms(w, r, || {
            let _scope = humain_nn::WorkScope::begin();
            let out = teacher.forward(&x)?;
            let grads = mse(&out.traj, &target)?.backward()?;
            Ok(opt.step(&grads)?)
        })?;

        let student = Student::new(&c, &mut Init::f32(2))?;
        student.train();
        let mut opt = adamw(&student);
        let (w, r) = plan("student");
        let student_ms = time_ms(w, r, || {
            let _scope = humain_nn::WorkScope::begin();
            let out = student.forward(&images, &goal, Some(&x.robot))?;
            let (loss, _, _) = distillation(&out.traj, &target, &out.projected, &latent, 1.0)?;
            Ok(opt.step(&loss.backward()?)?)
        })?;
        Ok::<_, Error>((
            teacher_ms,
            student_ms,
            teacher.num_parameters(),
            student.num_parameters(),
        ))
    })?;

    let out = json!({
        "bench": "train-step",
        "config": c.name,
        "dtype": "f32",
        "matmul_precision": if humain_kernels::precision::bf16_matmul_active() { "bf16" } else { "f32" },
        "batch": b,
        "threads": threads,
        "warmup": a.warmup,
        "runs": runs,
        "statistic": "median",
        "step": "forward + backward + AdamW, train mode, no gradient clipping",
        "teacher_train_step_ms": median(&teacher_ms),
        "student_train_step_ms": median(&student_ms),
        "teacher_runs_ms": teacher_ms,
        "student_runs_ms": student_ms,
        "teacher_params": tp,
        "student_params": sp,
        "teacher_note": "variant full; inputs are cached backbone tokens, the frozen ViT is not in the step",
        "shapes": {
            "teacher": {
                "vis": [b, t, c.visual_tokens(), c.backbone.width],
                "robot": [b, t, 4],
                "keypoints": [b, t, c.max_humans, 30, 3],
                "pos": [b, t, c.max_humans, 2],
                "facing": [b, t, c.max_humans, 2],
                "present": [b, t, c.max_humans],
                "goal": [b, 2],
            },
            "student": { "images": [b, t, 3, hw, hw], "goal": [b, 2] },
        },
    });
    print(
        &out,
        a.json,
        "bench train-step",
        &["teacher_train_step_ms", "student_train_step_ms"],
    )
}

pub fn run_infer(a: &ModelBenchArgs) -> Result<()> {
    let c = ModelConfig::resolve(&a.config)?;
    let (b, threads, runs) = (
        a.batch.unwrap_or(1),
        a.threads.unwrap_or(1),
        a.runs.unwrap_or(21),
    );
    if b == 0 || runs == 0 {
        return Err(Error::invalid("--batch and --runs must be positive"));
    }
    if a.onnx_runtime.is_some() && !matches!(a.only.as_deref(), None | Some("student" | "stream")) {
        return Err(Error::invalid(
            "--onnx-runtime times the student: give it without --only, or with --only student or stream",
        ));
    }
    let plan = |case: &str| a.plan(case, runs);
    let mut rng = Rng::new(7);
    let x = teacher_input(&c, b, &mut rng);
    let (t, hw) = (c.t_obs, c.image_size);
    let images = Var::constant(rng.normal_tensor(&[b, t, 3, hw, hw], 0.0, 1.0, DType::F32));
    let frames: Vec<Tensor> = (0..t + runs + a.warmup)
        .map(|_| rng.normal_tensor(&[3, hw, hw], 0.0, 1.0, DType::F32))
        .collect();

    let (student_ms, teacher_ms, (stream_ms, stream_split), baseline_ms, hst_ms) =
        pool(threads)?.install(|| {
            let student = Student::new(&c, &mut Init::f32(2))?;
            student.prepare();
            let (w, r) = plan("student");
            let student_ms = time_ms(w, r, || {
                no_grad(|| student.forward(&images, &x.goal, Some(&x.robot)))?;
                Ok(())
            })?;

            let teacher = Teacher::new(&c, Variant::Full, &mut Init::f32(1))?;
            teacher.prepare();
            let (w, r) = plan("teacher");
            let teacher_ms = time_ms(w, r, || {
                no_grad(|| teacher.forward(&x))?;
                Ok(())
            })?;

            // The stream: fill the ring buffer, then time one new frame + one plan each.
            let mut planner = Planner::new(Student::new(&c, &mut Init::f32(2))?);
            for f in &frames[..t] {
                planner.push_frame(f)?;
            }
            let mut next = frames[t..].iter();
            let (w, r) = plan("stream");
            // The CNN pass of each run, to split the frame into its two parts.
            let mut encoder_ms = Vec::with_capacity(w + r);
            let stream_ms = time_ms(w, r, || {
                let t0 = Instant::now();
                planner.push_frame(next.next().expect("one frame per run"))?;
                encoder_ms.push(t0.elapsed().as_secs_f64() * 1e3);
                if planner.takes_odometry() {
                    let poses: Vec<[f32; 3]> =
                        (0..t).map(|k| [0.25 * k as f32, 0.0, 0.0]).collect();
                    planner.plan_with_odometry([3.0, -1.0], &poses).map(|_| ())
                } else {
                    planner.plan([3.0, -1.0]).map(|_| ())
                }
            })?;
            let encoder_ms = encoder_ms.split_off(w);
            let stream_split = (
                median(&encoder_ms),
                median(
                    &stream_ms
                        .iter()
                        .zip(&encoder_ms)
                        .map(|(s, e)| s - e)
                        .collect::<Vec<_>>(),
                ),
            );
            // The image-goal baselines at the configuration's size and shapes.
            let mut baseline_ms = Vec::new();
            let goal_image =
                Var::constant(rng.normal_tensor(&[b, 3, hw, hw], 0.0, 1.0, DType::F32));
            for kind in BaselineKind::ALL {
                let mut bc = if c.name == "tiny" {
                    BaselineConfig::tiny(kind)
                } else {
                    BaselineConfig::base(kind)
                };
                bc.shapes = c.clone();
                let m = Baseline::new(&bc, &mut Init::f32(3))?;
                m.prepare();
                let (w, r) = plan(kind.name());
                baseline_ms.push((
                    kind.name(),
                    m.num_parameters(),
                    time_ms(w, r, || Ok(m.plan(&images, &goal_image, 5).map(|_| ())?))?,
                ));
            }
            // HST + MPC: one streamed plan among ten tracked people (the forecast, then the
            // MPC, warm-started from the plan before), and the MPC alone on that scene.
            let hc = if c.name == "tiny" {
                HstConfig::tiny()
            } else {
                HstConfig::base()
            };
            let hc = HstConfig {
                shapes: c.clone(),
                ..hc
            };
            let mut hst = HstMpcPlanner::new(Hst::new(&hc, &mut Init::f32(4))?, 4.0)?;
            let odometry: Vec<[f32; 3]> = (0..t).map(|k| [0.3 * k as f32, 0.0, 0.0]).collect();
            let people: Vec<TrackedPerson> = (0..c.max_humans)
                .map(|i| TrackedPerson {
                    steps: (0..t)
                        .map(|k| {
                            Some(Observation {
                                pos: [1.0 + i as f32 + 0.2 * k as f32, (i % 3) as f32 - 1.0],
                                facing: [0.0, 1.0],
                                keypoints: vec![[0.1, 0.0, 0.4]; KEYPOINTS],
                            })
                        })
                        .collect(),
                })
                .collect();
            let (w, r) = plan("hst_mpc");
            let hst_mpc_ms = time_ms(w, r, || {
                hst.plan([12.0, 2.0], &odometry, &people).map(|_| ())
            })?;
            let scene = hst.plan([12.0, 2.0], &odometry, &people)?.forecasts;
            let history = [[-0.3, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
            let problem = sample_problem(&history, [12.0, 2.0], &scene, &hc.mpc, 4.0, c.t_pred);
            let mpc_ms = time_ms(w, r, || {
                crate::mpc::plan(&problem, &hc.mpc, None, 9);
                Ok(())
            })?;
            Ok::<_, Error>((
                student_ms,
                teacher_ms,
                (stream_ms, stream_split),
                baseline_ms,
                (hst_mpc_ms, mpc_ms),
            ))
        })?;

    let mut out = json!({
        "bench": "infer",
        "config": c.name,
        "dtype": "f32",
        "matmul_precision": if humain_kernels::precision::bf16_matmul_active() { "bf16" } else { "f32" },
        "batch": b,
        "threads": threads,
        "warmup": a.warmup,
        "runs": runs,
        "statistic": "median",
        "mode": "eval, no graph",
        "student_infer_b1_ms": median(&student_ms),
        "teacher_infer_b1_ms": median(&teacher_ms),
        "student_stream_frame_ms": median(&stream_ms),
        "student_stream_encoder_ms": stream_split.0,
        "student_stream_plan_ms": stream_split.1,
        "student_runs_ms": student_ms,
        "teacher_runs_ms": teacher_ms,
        "stream_runs_ms": stream_ms,
        "teacher_note": "variant full; inputs are cached backbone tokens, the frozen ViT is not included",
        "stream_note": "one Planner::push_frame (one CNN pass, batch 1) + one Planner::plan; encoder and plan are the medians of the two parts",
        "shapes": {
            "student": { "images": [b, t, 3, hw, hw], "goal": [b, 2] },
            "teacher_vis": [b, t, c.visual_tokens(), c.backbone.width],
            "stream_frame": [3, hw, hw],
            "baselines": { "images": [b, t, 3, hw, hw], "goal_image": [b, 3, hw, hw] },
        },
        "nomad_note": "the whole plan: the encoder, then 10 denoising steps of the U-Net over 8 samples, and their mean",
        "hst_mpc_plan_ms": median(&hst_ms.0),
        "mpc_plan_ms": median(&hst_ms.1),
        "hst_mpc_runs_ms": hst_ms.0,
        "mpc_runs_ms": hst_ms.1,
        "hst_mpc_note": "HstMpcPlanner::plan among max_humans tracked people: HST's forecast, then the MPC (CEM), warm-started; mpc_plan_ms is the MPC alone on that scene's forecasts, cold",
    });
    let mut keys = vec![
        "student_infer_b1_ms".to_string(),
        "teacher_infer_b1_ms".to_string(),
        "student_stream_frame_ms".to_string(),
        "hst_mpc_plan_ms".to_string(),
        "mpc_plan_ms".to_string(),
    ];
    for (name, params, ms) in &baseline_ms {
        out[format!("{name}_infer_b1_ms")] = json!(median(ms));
        out[format!("{name}_runs_ms")] = json!(ms);
        out[format!("{name}_params")] = json!(params);
        keys.push(format!("{name}_infer_b1_ms"));
    }
    if let Some(py) = &a.onnx_runtime {
        // The same student (seed 2) as timed above, on the same threads.
        let student = Student::new(&c, &mut Init::f32(2))?;
        let peer = super::ort_peer::time_student(py, &student, b, threads, runs, a.warmup)?;
        for (ours, key) in [
            ("student_infer_b1_ms", "student_infer_b1_vs_ort"),
            ("student_stream_frame_ms", "student_stream_frame_vs_ort"),
            ("student_stream_encoder_ms", "student_stream_encoder_vs_ort"),
            ("student_stream_plan_ms", "student_stream_plan_vs_ort"),
        ] {
            let theirs = peer[ours].as_f64().unwrap_or(f64::NAN);
            out[format!("ort_{ours}")] = json!(theirs);
            out[key] = json!(out[ours].as_f64().unwrap_or(f64::NAN) / theirs);
            keys.push(format!("ort_{ours}"));
            keys.push(key.to_string());
        }
        out["ort_note"] = json!("ONNX Runtime (CPU provider, intra-op threads = --threads) on this student exported by `humain export onnx`; ratios are ours / ONNX Runtime (below 1: we are faster)");
        out["onnxruntime"] = peer;
    }
    let keys: Vec<&str> = keys.iter().map(|k| k.as_str()).collect();
    print(&out, a.json, "bench infer", &keys)
}

#[cfg(test)]
mod tests {
    use crate::cli::{run, Cli};
    use clap::Parser;

    #[test]
    fn model_benches_run_on_tiny() {
        for cmd in ["train-step", "infer"] {
            let cli = Cli::try_parse_from([
                "humain", "bench", cmd, "--json", "--config", "tiny", "--batch", "2", "--runs",
                "1", "--warmup", "0",
            ])
            .unwrap();
            run(cli).unwrap();
        }
        // Refused as clap parses it, naming the flag and the range (`limits::MAX_THREADS`).
        let e = Cli::try_parse_from(["humain", "bench", "infer", "--threads", "0"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--threads") && e.contains("0 is not in 1..=1024"),
            "{e}"
        );
    }
}
