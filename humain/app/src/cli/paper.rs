//! `humain paper`: the paper's Tables I and II and its qualitative figure, from nothing, in
//! the cue world and in its control (every intent lead zero, same paths).
//!
//! Data flow: `data/<world>/<split>` is generated (or reused when its manifest says it was
//! made the same way); each world and seed trains the 13 runs of `paper::runs` into
//! `<world>/seed<k>/`; each is evaluated on test and OOD into `eval-<split>.json`; the
//! seeds are summarised (`paper::seeds`) into the tables (`paper::tables`) and the figure
//! (`paper::figure`) of `paper.md`. Every step keeps its result under --out keyed by what
//! made it, so a killed run continues where it stopped and a finished one only rebuilds
//! the report.

use super::eval::{evaluate_with_predictions, Untrained};
use super::lanes::{self, Job};
use super::train::{
    train_baseline, train_hst, train_student, train_teacher, BaselineArgs, Common, HstArgs,
    StudentArgs, TeacherArgs,
};
use crate::eval::forecast::ForecastSummary;
use crate::eval::metrics::MetricSummary;
use crate::paper::figure;
use crate::paper::runs::{self, Run, RunFiles, State, Trained, RUNS};
use crate::paper::scale::PaperScale;
use crate::paper::seeds::{SeedReport, SeedSummary};
use crate::paper::tables;
use crate::{Error, Result};
use clap::Args;
use humain_data::Dataset;
use humain_world::{self as world, GaitConfig, GenConfig, Split};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// At most this many training seeds (each one trains 26 models).
pub const MAX_SEEDS: usize = 10;

#[derive(Args, Debug)]
pub struct PaperArgs {
    /// The smoke test: tiny models on small data, one seed, both worlds (a few minutes on
    /// two cores). Its numbers show that every row is there, not which method wins.
    #[arg(long)]
    pub quick: bool,
    /// Where data, models, evaluations and the report go [default: humain-paper, or
    /// humain-paper-quick with --quick].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print {"cue": {"test": E, "ood": E}, "control": {...}} on stdout, each E shaped as
    /// `humain eval --json` with every metric's seed spread.
    #[arg(long)]
    pub json: bool,
    /// Training seeds per row [default: 3, or 1 with --quick].
    #[arg(long, value_parser = super::count_in(1..=MAX_SEEDS))]
    pub seeds: Option<usize>,
}

/// The two worlds: the cue world, whose pose leads the path, and its control.
pub const WORLDS: [&str; 2] = ["cue", "control"];
const SPLITS: [(Split, &str, u64); 3] = [
    (Split::Train, "train", 1),
    (Split::Test, "test", 2),
    (Split::Ood, "ood", 3),
];

/// A short, stable name for a long key (FNV-1a, as the token cache's).
fn digest(s: &str) -> String {
    use crate::model::backbone::{fnv1a, FNV_OFFSET};
    format!("{:016x}", fnv1a(FNV_OFFSET, s.as_bytes()))
}

/// The generator configuration of one world's split at `scale`.
fn gen_config(world: &str, split: Split, scale: &PaperScale, image: usize) -> GenConfig {
    let mut cfg = GenConfig::for_split(split);
    cfg.camera.width = image;
    cfg.camera.height = image;
    cfg.window_stride = scale.sizes.window_stride;
    if world == "control" {
        cfg.gait = GaitConfig::control();
    }
    cfg
}

/// Makes (or reuses) one split; returns its key. A directory whose manifest says it was
/// made otherwise is refused, never overwritten: it may be someone's data.
fn ensure_split(
    dir: &Path,
    cfg: &GenConfig,
    split: Split,
    samples: usize,
    seed: u64,
) -> Result<String> {
    let wanted = serde_json::to_value(cfg).map_err(|e| Error::invalid(e.to_string()))?;
    let key = digest(&format!("{split:?}:{samples}:{seed}:{wanted}"));
    if dir.join("manifest.json").exists() {
        let ds = Dataset::open(dir)?;
        let m = ds.manifest();
        let differs = match &m.generator {
            None => Some("it was imported, not generated".to_string()),
            Some(g) if g.seed != seed => Some(format!("seed {} instead of {seed}", g.seed)),
            Some(_) if m.counts.samples != samples => {
                Some(format!("{} samples instead of {samples}", m.counts.samples))
            }
            Some(g) => first_difference(&g.config, &wanted, "config"),
        };
        if let Some(d) = differs {
            return Err(Error::invalid(format!(
                "{} holds a dataset made otherwise than this paper run's ({d}); remove it or choose another --out",
                dir.display()
            )));
        }
        return Ok(key);
    }
    // Generated beside, then renamed: a killed generation leaves no half dataset here.
    let partial = dir.with_extension("partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(|e| Error::io(&partial, e))?;
    }
    if let Some(p) = dir.parent() {
        std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))?;
    }
    let start = Instant::now();
    let s = world::generate(cfg, split, samples, seed, &partial, &mut |_| {})?;
    std::fs::rename(&partial, dir).map_err(|e| Error::io(dir, e))?;
    eprintln!(
        "paper: generated {} ({} samples) in {:.0} s",
        dir.display(),
        s.samples,
        start.elapsed().as_secs_f64()
    );
    Ok(key)
}

/// The first place where JSON `have` differs from `want`, as a dotted path and both values.
fn first_difference(
    have: &serde_json::Value,
    want: &serde_json::Value,
    at: &str,
) -> Option<String> {
    use serde_json::Value;
    match (have, want) {
        (Value::Object(h), Value::Object(w)) => w
            .iter()
            .find_map(|(k, wv)| match h.get(k) {
                None => Some(format!("{at}.{k} missing")),
                Some(hv) => first_difference(hv, wv, &format!("{at}.{k}")),
            })
            .or_else(|| {
                h.keys()
                    .find(|k| !w.contains_key(*k))
                    .map(|k| format!("{at}.{k} not expected"))
            }),
        // The generator's numbers are f32: the manifest's text may round them otherwise.
        (Value::Number(h), Value::Number(w))
            if h.as_f64().map(|v| v as f32) == w.as_f64().map(|v| v as f32) =>
        {
            None
        }
        _ if have == want => None,
        _ => Some(format!("{at} is {have}, this run's is {want}")),
    }
}

/// What the lanes report as runs start and end, for the time left.
struct Clock {
    start: Instant,
    total: usize,
    started: usize,
    finished: Vec<f64>,
    lanes: usize,
}

impl Clock {
    fn begin(&mut self, name: &str) {
        self.started += 1;
        let left = match self.finished.len() {
            0 => "time left unknown until a run ends".to_string(),
            n => {
                let mean = self.finished.iter().sum::<f64>() / n as f64;
                let runs_left = (self.total - n) as f64;
                format!(
                    "about {:.0} min left",
                    mean * runs_left / self.lanes as f64 / 60.0
                )
            }
        };
        eprintln!(
            "paper: [{}/{}] training {name} ({} done in {:.0} s; {left})",
            self.started,
            self.total,
            self.finished.len(),
            self.start.elapsed().as_secs_f64()
        );
    }
}

/// A run's training arguments.
fn train_run(r: &Run, common: Common, scale: &PaperScale, dir: &Path) -> Result<()> {
    match r.trained {
        Trained::Teacher(variant) => train_teacher(&TeacherArgs {
            common,
            variant: variant.into(),
            config: scale.sizes.config.into(),
            backbone: None,
            token_cache: false,
            token_dtype: "f32".into(),
        })
        .map(drop),
        Trained::Student { teacher, odometry } => train_student(&StudentArgs {
            common,
            teacher: teacher.map(|t| RunFiles::new(dir, t).model),
            lambda: if teacher.is_some() { 1.0 } else { 0.0 },
            config: teacher.is_none().then(|| scale.sizes.config.into()),
            no_augment: false,
            odometry,
        })
        .map(drop),
        Trained::Baseline(kind) => train_baseline(&BaselineArgs {
            common,
            kind: kind.into(),
            config: scale.sizes.config.into(),
            no_augment: false,
        })
        .map(drop),
        Trained::Hst => train_hst(&HstArgs {
            common,
            config: scale.sizes.config.into(),
            mpc_config: None,
        })
        .map(drop),
    }
}

/// Writes `text` to `path` atomically: the project's one atomic writer (fsync, rename,
/// and a killed writer's temporary swept away).
fn write_atomic(path: &Path, text: &str) -> Result<()> {
    Ok(humain_nn::safetensors::write_atomic(path, text.as_bytes())?)
}

/// One evaluation, as kept on disk.
#[derive(Serialize, Deserialize)]
struct EvalCache {
    key: String,
    samples: usize,
    methods: BTreeMap<String, MetricSummary>,
    forecasts: BTreeMap<String, ForecastSummary>,
    /// Every method's plan for every sample (the figure's paths).
    pred: BTreeMap<String, Vec<Vec<[f64; 2]>>>,
}

/// Evaluates every run of one world and seed on one split, or reads the kept result.
fn evaluate(
    dir: &Path,
    data: &Path,
    train: &Path,
    split: &str,
    key: &str,
    batch: usize,
) -> Result<EvalCache> {
    let path = dir.join(format!("eval-{split}.json"));
    if let Ok(s) = std::fs::read_to_string(&path) {
        if let Ok(c) = serde_json::from_str::<EvalCache>(&s) {
            if c.key == key {
                return Ok(c);
            }
        }
    }
    let start = Instant::now();
    let models: Vec<(String, PathBuf)> = RUNS
        .iter()
        .map(|r| (r.name.to_string(), RunFiles::new(dir, r.name).model))
        .collect();
    let untrained = Untrained::with_train(Some(train))?;
    let (report, pred) = evaluate_with_predictions(data, &models, untrained, batch, None)?;
    let c = EvalCache {
        key: key.into(),
        samples: report.samples,
        methods: report.methods,
        forecasts: report.forecasts,
        pred: pred.into_iter().map(|(n, p)| (n, p.pred)).collect(),
    };
    let text = serde_json::to_string(&c).map_err(|e| Error::invalid(e.to_string()))?;
    write_atomic(&path, &text)?;
    eprintln!(
        "paper: evaluated {} on {split} in {:.0} s",
        dir.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(c)
}

/// The seeds' evaluations of one world and split, summarised.
fn summarise(split: &str, evals: &[&EvalCache]) -> SeedReport {
    let mut methods = BTreeMap::new();
    for name in evals[0].methods.keys() {
        let per_seed: Vec<&MetricSummary> =
            evals.iter().filter_map(|e| e.methods.get(name)).collect();
        if per_seed.len() == evals.len() {
            methods.insert(name.clone(), SeedSummary::of(&per_seed));
        }
    }
    SeedReport {
        split: split.into(),
        samples: evals[0].samples,
        seeds: evals.len(),
        methods,
        forecasts: evals[0].forecasts.clone(),
    }
}

pub fn run(a: PaperArgs) -> Result<()> {
    let mut scale = if a.quick {
        PaperScale::quick()
    } else {
        PaperScale::full()
    };
    if let Some(n) = a.seeds {
        scale.seeds = n;
    }
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from(if a.quick {
            "humain-paper-quick"
        } else {
            "humain-paper"
        })
    });
    let command = format!(
        "humain paper{}{} --out {}",
        if a.quick { " --quick" } else { "" },
        a.seeds.map_or(String::new(), |n| format!(" --seeds {n}")),
        out.display()
    );
    let json = run_at(&scale, &out, &command)?;
    if a.json {
        println!("{json}");
    }
    Ok(())
}

/// Runs (or continues) the paper at `scale` in `out`; returns the JSON of the seed
/// reports. `command` is how the report says to reproduce it.
pub fn run_at(scale: &PaperScale, out: &Path, command: &str) -> Result<serde_json::Value> {
    let scale = scale.clone();
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let start = Instant::now();
    let image = crate::model::ModelConfig::resolve(scale.sizes.config)?.image_size;

    // 1. Data: the same seeds in both worlds, so the control keeps the same paths.
    let mut data_keys = BTreeMap::new();
    for w in WORLDS {
        for (split, name, seed) in SPLITS {
            let samples = match split {
                Split::Train => scale.sizes.train_samples,
                Split::Test => scale.sizes.test_samples,
                Split::Ood => scale.sizes.ood_samples,
            };
            let dir = out.join("data").join(w).join(name);
            let cfg = gen_config(w, split, &scale, image);
            data_keys.insert((w, name), ensure_split(&dir, &cfg, split, samples, seed)?);
        }
    }
    let t_data = start.elapsed().as_secs_f64();

    // 2. Training: every run not yet done, two lanes side by side.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let lanes = scale.sizes.lanes.clamp(1, cores);
    let threads = (cores / lanes).max(1);
    let mut keys: BTreeMap<(&str, usize, &str), String> = BTreeMap::new();
    let mut todo: Vec<(String, &str, usize, &'static Run, PathBuf, String, State)> = Vec::new();
    for w in WORLDS {
        for seed in 0..scale.seeds {
            let dir = out.join(w).join(format!("seed{seed}"));
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            for r in &RUNS {
                let teacher = match r.trained {
                    Trained::Student {
                        teacher: Some(t), ..
                    } => Some(keys[&(w, seed, t)].clone()),
                    _ => None,
                };
                let k = runs::key(
                    r,
                    &scale,
                    seed as u64,
                    &data_keys[&(w, "train")],
                    teacher.as_deref(),
                );
                let st = runs::state(&RunFiles::new(&dir, r.name), &k);
                keys.insert((w, seed, r.name), k.clone());
                if st != State::Done {
                    todo.push((
                        format!("{w}/seed{seed}/{}", r.name),
                        w,
                        seed,
                        r,
                        dir.clone(),
                        k,
                        st,
                    ));
                }
            }
        }
    }
    let all = WORLDS.len() * scale.seeds * RUNS.len();
    eprintln!(
        "paper: {} scale, {} seed(s), 2 worlds: {} of {all} runs to train, {lanes} at a time on {threads} thread(s) each (data {t_data:.0} s)",
        scale.name,
        scale.seeds,
        todo.len()
    );
    let clock = Mutex::new(Clock {
        start: Instant::now(),
        total: todo.len(),
        started: 0,
        finished: Vec::new(),
        lanes,
    });
    let names: Vec<String> = todo.iter().map(|t| t.0.clone()).collect();
    let jobs: Vec<Job> = todo
        .into_iter()
        .map(|(name, w, seed, r, dir, key, st)| {
            let after: Vec<String> = match r.trained {
                Trained::Student {
                    teacher: Some(t), ..
                } => {
                    let tn = name.replace(r.name, t);
                    names.contains(&tn).then_some(tn).into_iter().collect()
                }
                _ => Vec::new(),
            };
            let (epochs, lr) = runs::budget(r, &scale);
            let files = RunFiles::new(&dir, r.name);
            let common = Common {
                data: out.join("data").join(w).join("train"),
                out: files.model.clone(),
                epochs,
                batch_size: scale.sizes.batch_size,
                lr,
                seed: seed as u64,
                resume: st == State::Resume,
                threads: None,
                // Files of an earlier attempt with another key are this run's own.
                force: true,
                shared_stderr: lanes > 1,
            };
            let (clock, scale) = (&clock, &scale);
            let job_name = name.clone();
            Job {
                name,
                after,
                run: Box::new(move || {
                    clock
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .begin(&job_name);
                    let t = Instant::now();
                    if st == State::Fresh {
                        write_atomic(&files.key, &key)?;
                    }
                    train_run(r, common, scale, &dir)?;
                    write_atomic(&files.done, &key)?;
                    clock
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .finished
                        .push(t.elapsed().as_secs_f64());
                    Ok(())
                }),
            }
        })
        .collect();
    lanes::run(jobs, lanes, threads)?;
    let t_train = start.elapsed().as_secs_f64() - t_data;

    // 3. Evaluation of every world and seed on test and OOD, then over seeds.
    let mut reports: BTreeMap<&str, BTreeMap<&str, SeedReport>> = BTreeMap::new();
    let mut first: BTreeMap<(&str, &str), EvalCache> = BTreeMap::new();
    for w in WORLDS {
        for split in ["test", "ood"] {
            let data = out.join("data").join(w).join(split);
            let train = out.join("data").join(w).join("train");
            let mut evals = Vec::new();
            for seed in 0..scale.seeds {
                let dir = out.join(w).join(format!("seed{seed}"));
                // The runs' keys and their models' modification times: a model trained
                // again, or replaced, is evaluated again.
                let run_keys: Vec<String> = RUNS
                    .iter()
                    .map(|r| {
                        let m = RunFiles::new(&dir, r.name).model;
                        let t = std::fs::metadata(&m)
                            .and_then(|m| m.modified())
                            .ok()
                            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                            .map_or(0, |d| d.as_nanos());
                        format!("{}@{t}", keys[&(w, seed, r.name)])
                    })
                    .collect();
                let key = digest(&format!(
                    "{}|{}",
                    data_keys[&(w, split)],
                    run_keys.join("|")
                ));
                evals.push(evaluate(
                    &dir,
                    &data,
                    &train,
                    split,
                    &key,
                    scale.sizes.batch_size,
                )?);
            }
            let refs: Vec<&EvalCache> = evals.iter().collect();
            reports
                .entry(w)
                .or_default()
                .insert(split, summarise(split, &refs));
            first.insert((w, split), evals.swap_remove(0));
        }
    }

    // 4. The figure, from the first seed in the cue world.
    let mut figures = Vec::new();
    for split in ["test", "ood"] {
        let ds = Dataset::open(out.join("data").join("cue").join(split))?;
        let picked = figure::pick(&ds, 4)?;
        let cache = &first[&("cue", split)];
        let paths = |i: usize| {
            figure::DRAWN[1..]
                .iter()
                .filter_map(|(n, _, _)| Some((*n, cache.pred.get(*n)?.get(i)?.clone())))
                .collect()
        };
        let png = format!("figure_{split}.png");
        figure::figure(
            &ds,
            &format!("cue world, {split} split, seed 0: paths over the next 3 s"),
            &picked,
            &paths,
            &out.join(&png),
        )?;
        figures.push((split, png, picked));
    }

    // 5. The report.
    let total = start.elapsed().as_secs_f64();
    let md = report(
        &scale,
        command,
        &reports,
        &figures,
        (t_data, t_train, total),
    );
    write_atomic(&out.join("paper.md"), &md)?;
    let json = serde_json::json!({
        "cue": { "test": reports["cue"]["test"], "ood": reports["cue"]["ood"] },
        "control": { "test": reports["control"]["test"], "ood": reports["control"]["ood"] },
    });
    write_atomic(&out.join("paper.json"), &format!("{json}\n"))?;
    eprintln!(
        "paper: report in {} ({total:.0} s)",
        out.join("paper.md").display()
    );
    Ok(json)
}

fn report(
    scale: &PaperScale,
    command: &str,
    reports: &BTreeMap<&str, BTreeMap<&str, SeedReport>>,
    figures: &[(&str, String, Vec<usize>)],
    (t_data, t_train, total): (f64, f64, f64),
) -> String {
    let mut md = String::from("# HumAIN: the paper's tables\n\n");
    let _ = writeln!(
        md,
        "Reproduce: `{command}`. Scale `{}`: `{}` configurations, {} training seed(s), \
         {} train / {} test / {} OOD samples per world (one every {} frames), teachers {} epochs, students {}, \
         baselines (epochs, learning rate) {}, HST ({}, {}); batch {}, peak learning rate {}. \
         Data {t_data:.0} s, training {t_train:.0} s, total {total:.0} s on this machine \
         (trainings already done before this invocation are not counted).\n",
        scale.name,
        scale.sizes.config,
        scale.seeds,
        scale.sizes.train_samples,
        scale.sizes.test_samples,
        scale.sizes.ood_samples,
        scale.sizes.window_stride,
        scale.sizes.teacher_epochs,
        scale.sizes.student_epochs,
        scale.sizes.baselines.iter().map(|(k, e, lr)| format!("{k} ({e}, {lr})")).collect::<Vec<_>>().join(", "),
        scale.sizes.hst.0,
        scale.sizes.hst.1,
        scale.sizes.batch_size,
        scale.sizes.lr,
    );
    md.push_str(
        "Every cell is the mean over seeds ± the per-sample standard deviation, and in brackets the \
         seed-to-seed spread (the sample standard deviation of the per-seed means; none with one seed). \
         A difference between two rows counts only beyond their combined spread, sqrt(a^2 + b^2); \
         smaller ones are written as within seed noise. The cue world's people turn their heads \
         about 1 s before their paths turn; the control world has the same paths with every such \
         lead at zero, so pose there says nothing the path does not.\n\n",
    );
    for w in WORLDS {
        let (test, ood) = (&reports[w]["test"], &reports[w]["ood"]);
        let _ = writeln!(md, "## Table I, {w} world\n");
        for (split, r) in [("OOD (the paper's quantitative set)", ood), ("test", test)] {
            let _ = writeln!(
                md,
                "{split}, {} samples:\n\n{}\n{}\n",
                r.samples,
                tables::metric_table(r, &tables::TABLE_I, &tables::TABLE_I_REFERENCES),
                tables::against_strongest(r)
            );
        }
    }
    for w in WORLDS {
        let (test, ood) = (&reports[w]["test"], &reports[w]["ood"]);
        let _ = writeln!(md, "## Table II, {w} world\n");
        for (split, r) in [("OOD", ood), ("test", test)] {
            let _ = writeln!(
                md,
                "{split}:\n\n{}",
                tables::metric_table(r, &tables::TABLE_II, &tables::TABLE_II_BEYOND)
            );
        }
    }
    md.push_str("## Does the pose gain survive the control?\n\n");
    for split in ["ood", "test"] {
        let (c, k) = (&reports["cue"][split], &reports["control"][split]);
        let _ = writeln!(md, "{split}:\n");
        for (better, worse) in [
            ("teacher-full", "teacher-vision"),
            ("humain", "student-vision"),
            ("humain", "student-nodistill"),
            ("odometry", "odometry-nodistill"),
        ] {
            let _ = writeln!(md, "- {}", tables::pose_gain_line(c, k, better, worse));
        }
        md.push('\n');
    }
    md.push_str("## Secondary metrics\n\n");
    for w in WORLDS {
        for split in ["ood", "test"] {
            let _ = writeln!(
                md,
                "{w} world, {split}:\n\n{}",
                tables::secondary_table(&reports[w][split])
            );
        }
    }
    md.push_str("## The qualitative figure\n\n");
    let _ = writeln!(
        md,
        "Samples chosen by a fixed rule: among those with a person within {} m of the robot at t0, \
         the four whose true path turns most by its last step (ties to the lower index). Left: the \
         last observed frame with every path projected onto the ground; right: top-down in the \
         robot's frame at t0 (x up), people as grey dots with a white facing stroke, the goal as a \
         star (clamped to the panel's edge).\n",
        figure::NEAR_M
    );
    for (split, png, picked) in figures {
        let _ = writeln!(md, "{split}, samples {picked:?}:\n\n![{split}]({png})\n");
    }
    md
}
