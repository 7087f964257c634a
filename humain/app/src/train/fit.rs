//! The training loop shared by the teacher and the student: AdamW with linear warm-up and
//! cosine decay, gradient clipping, a progress line, a validation split with best-checkpoint
//! keeping, atomic periodic checkpoints with optimiser state, `--resume`, a NaN/Inf guard,
//! and a CSV loss log with its plotted curves.
//!
//! Files, for `--out DIR/name.safetensors`:
//!   name.safetensors       the best model so far (lowest validation loss)
//!   name.last.safetensors  the latest epoch, with optimiser state (what --resume reads)
//!   name.log.csv           epoch, step, train loss, validation loss, lr, seconds, and where
//!                          the epoch's time went: training samples per second, the steps'
//!                          share of the epoch's wall time, the share spent waiting for
//!                          the loader (docs/scale.md)
//!   name.loss.png          the curves

use crate::model::batch::ModelBatch;
use crate::report::plot::{LineChart, Series};
use crate::report::progress::{Mode, Progress};
use crate::{Error, Result};
use humain_autograd::Var;
use humain_data::Dataset;
use humain_nn::{
    clip_grad_norm, save_checkpoint, AdamW, AdamWConfig, Checkpoint, LoadOptions, LrSchedule,
    Module, ModuleExt, Optimizer, SaveOptions,
};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Named parts of a loss, for the log: (column, value).
use crate::model::loss::LossParts;

/// What a model being trained provides to the loop.
pub trait Task {
    /// "teacher" or "student": names progress lines and files.
    fn name(&self) -> String;
    fn module(&self) -> &dyn Module;
    /// One-time work over the samples the loop will use (frozen caches).
    fn prepare(&mut self, ds: &Dataset, indices: &[usize], batch_size: usize) -> Result<()>;
    /// The loss of a batch, and named parts of it for the log.
    fn loss(&self, b: &ModelBatch) -> Result<(Var, LossParts)>;
    /// Written into every checkpoint's metadata (the config, the variant, ...).
    fn metadata(&self) -> BTreeMap<String, String>;
    /// Converts a loader batch (the task knows its configuration).
    fn convert(&self, b: &humain_data::loader::Batch) -> Result<ModelBatch>;
    /// Training-time augmentation of a batch at optimiser step `step` (deterministic for a
    /// seed); validation and evaluation never see it. Default: none.
    fn augment(&self, b: ModelBatch, _step: u64) -> Result<ModelBatch> {
        Ok(b)
    }
    /// Whether the model reads images; one that does not gets batches without them
    /// (nothing decoded). Default: it does.
    fn reads_images(&self) -> bool {
        true
    }
}

/// The batches of `order` as `task` reads them: with decoded images, or labels alone.
pub fn task_batches(
    task: &dyn Task,
    ds: &Dataset,
    order: Vec<usize>,
    batch_size: usize,
) -> humain_data::loader::Batches {
    if task.reads_images() {
        ds.batches_in_order(order, batch_size, 2)
    } else {
        ds.label_batches_in_order(order, batch_size, 2)
    }
}

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub epochs: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub weight_decay: f64,
    /// Share of all steps spent warming up.
    pub warmup_frac: f64,
    pub clip_norm: f64,
    pub seed: u64,
    /// Share of the training data held out for validation (the last samples of a seeded
    /// permutation).
    pub val_fraction: f64,
    pub out: PathBuf,
    pub resume: bool,
    /// Print progress to stderr.
    pub verbose: bool,
    /// Progress may redraw one line in place when stderr is a terminal; false when other
    /// jobs write to stderr at the same time (the demo's lanes), where it comes in lines.
    pub in_place: bool,
    /// Stop after this epoch as if interrupted (the schedule still spans `epochs`), so a
    /// later `resume` continues the same run; tests use it.
    pub stop_after: Option<usize>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            epochs: 10,
            batch_size: 32,
            lr: 3e-4,
            weight_decay: 0.01,
            warmup_frac: 0.05,
            clip_norm: 1.0,
            seed: 0,
            val_fraction: 0.1,
            out: PathBuf::from("model.safetensors"),
            resume: false,
            verbose: true,
            in_place: true,
            stop_after: None,
        }
    }
}

/// One row of the loss log.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EpochLog {
    pub epoch: usize,
    pub step: u64,
    pub train_loss: f64,
    pub val_loss: f64,
    pub lr: f64,
    pub seconds: f64,
    /// Training samples per second of the epoch's steps and loads (validation apart).
    pub samples_per_s: f64,
    /// Shares of the epoch's wall time (validation and checkpoints included) spent in the
    /// steps (forward, backward, optimiser) and waiting for the loader's next batch. NaN
    /// when read back from a log written before they were kept.
    pub step_share: f64,
    pub wait_share: f64,
}

pub struct TrainReport {
    pub epochs: Vec<EpochLog>,
    pub best_val: f64,
    pub best_path: PathBuf,
    pub samples_per_second: f64,
}

/// `dir/name.safetensors` -> `dir/name.<suffix>`.
pub fn sibling(out: &Path, suffix: &str) -> PathBuf {
    let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
    out.with_file_name(format!("{stem}.{suffix}"))
}

/// Deterministic train/validation split of 0..n.
pub fn split_indices(n: usize, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..n).collect();
    humain_tensor::Rng::new(seed ^ 0x005E_ED17).shuffle(&mut order);
    let n_val = ((n as f64 * val_fraction).round() as usize).min(n.saturating_sub(1));
    let val = order.split_off(n - n_val);
    (order, val)
}

/// Mean loss over a set of samples, without a graph and with dropout off.
pub fn evaluate_loss(
    task: &dyn Task,
    ds: &Dataset,
    indices: &[usize],
    batch_size: usize,
) -> Result<f64> {
    if indices.is_empty() {
        return Ok(f64::NAN);
    }
    let m = task.module();
    m.eval();
    let mut sum = 0.0;
    let mut n = 0usize;
    for b in task_batches(task, ds, indices.to_vec(), batch_size) {
        let b = task.convert(&b?)?;
        let l = humain_autograd::no_grad(|| task.loss(&b))?
            .0
            .value()
            .item()?;
        sum += l * b.size as f64;
        n += b.size;
    }
    m.train();
    Ok(sum / n.max(1) as f64)
}

/// The loss log's columns.
pub const LOG_HEADER: &str =
    "epoch,step,train_loss,val_loss,lr,seconds,samples_per_s,step_share,loader_wait_share";

fn write_log(path: &Path, rows: &[EpochLog]) -> Result<()> {
    let mut s = String::from(LOG_HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&format!(
            "{},{},{:.6e},{:.6e},{:.6e},{:.2},{:.1},{:.3},{:.3}\n",
            r.epoch,
            r.step,
            r.train_loss,
            r.val_loss,
            r.lr,
            r.seconds,
            r.samples_per_s,
            r.step_share,
            r.wait_share
        ));
    }
    // Atomically, as the checkpoints: a run killed mid-write keeps the previous log.
    humain_nn::safetensors::write_atomic(path, s.as_bytes())
        .map_err(|e| Error::checkpoint(path, format!("cannot write the loss log: {e}")))
}

fn plot_log(path: &Path, title: &str, rows: &[EpochLog]) -> Result<()> {
    let chart = LineChart {
        title: title.to_string(),
        x_label: "epoch".into(),
        y_label: "loss".into(),
        series: vec![
            Series {
                name: "train".into(),
                points: rows
                    .iter()
                    .map(|r| (r.epoch as f64, r.train_loss))
                    .collect(),
            },
            Series {
                name: "validation".into(),
                points: rows.iter().map(|r| (r.epoch as f64, r.val_loss)).collect(),
            },
        ],
        log_y: true,
    };
    chart.save_png(path, 640, 400)
}

/// The largest loss log `--resume` reads back: a row is under 100 bytes, and a run at
/// most 100,000 epochs (10 MB).
pub const MAX_LOG_BYTES: u64 = 64 << 20;

/// Parses the loss log back (for --resume). A missing log, or rows that do not parse, are
/// no rows (the log is written again whole); anything but a regular file of at most
/// [`MAX_LOG_BYTES`] at its path is an error, found before the file is opened (a pipe
/// would block the resume for ever, a device would be read until memory runs out).
fn read_log(path: &Path) -> Result<Vec<EpochLog>> {
    let bytes = match humain_data::files::read_bytes(path, MAX_LOG_BYTES) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => {
            return Err(Error::invalid(format!(
            "--resume: the loss log {} cannot be read back: {e} (remove it to resume without it)",
            path.display()
        )))
        }
    };
    let text = String::from_utf8_lossy(&bytes);
    Ok(text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some(EpochLog {
                epoch: f.first()?.parse().ok()?,
                step: f.get(1)?.parse().ok()?,
                train_loss: f.get(2)?.parse().ok()?,
                val_loss: f.get(3)?.parse().ok()?,
                lr: f.get(4)?.parse().ok()?,
                seconds: f.get(5)?.parse().ok()?,
                // Absent from older logs.
                samples_per_s: f.get(6).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN),
                step_share: f.get(7).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN),
                wait_share: f.get(8).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN),
            })
        })
        .collect())
}

/// Trains `task` on `ds`. Returns the per-epoch log and where the best model is.
pub fn fit(task: &mut (dyn Task + Send), ds: &Dataset, opts: &TrainOptions) -> Result<TrainReport> {
    if rayon::current_thread_index().is_some() {
        return fit_here(task, ds, opts);
    }
    // Called from outside a thread pool (the CLI's main thread): run on a pool of its own,
    // as many threads as the global one. Each parallel op is then a join on a worker, not
    // a job injected into the pool and waited for (a wake-up of the caller per op), and
    // the step's `keep_awake` has the pool's other workers to keep awake. Not the global
    // pool itself: the batch loader's thread decodes on it, and a training loop blocked
    // on the next batch there could leave it no worker to decode with.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .build()
        .map_err(|e| Error::invalid(format!("cannot start the training threads: {e}")))?;
    pool.install(|| fit_here(task, ds, opts))
}

fn fit_here(
    task: &mut (dyn Task + Send),
    ds: &Dataset,
    opts: &TrainOptions,
) -> Result<TrainReport> {
    if opts.epochs == 0 || opts.batch_size == 0 {
        return Err(Error::invalid("epochs and batch size must be at least 1"));
    }
    // A NaN, infinite or absurd rate would only write a NaN "last good" checkpoint.
    if !(opts.lr.is_finite() && opts.lr > 0.0 && opts.lr <= 1.0) {
        return Err(Error::invalid(format!(
            "--lr must be a number in (0, 1], got {}",
            opts.lr
        )));
    }
    if let Some(dir) = opts.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let (train_idx, val_idx) = split_indices(ds.len(), opts.val_fraction, opts.seed);
    if train_idx.is_empty() {
        return Err(Error::invalid(format!(
            "dataset {} has no samples to train on",
            ds.dir().display()
        )));
    }
    let name = task.name();
    let mut all: Vec<usize> = train_idx.clone();
    all.extend(&val_idx);
    task.prepare(ds, &all, opts.batch_size)?;

    let steps_per_epoch = train_idx.len().div_ceil(opts.batch_size) as u64;
    let total = steps_per_epoch * opts.epochs as u64;
    let schedule = LrSchedule::WarmupCosine {
        lr: opts.lr,
        warmup: ((total as f64 * opts.warmup_frac).ceil() as u64).max(1),
        total,
        min_lr: opts.lr * 0.01,
    };
    let params = task.module().trainable_parameters();
    let param_vars: Vec<Var> = params.iter().map(|(_, v)| v.clone()).collect();
    let mut opt = AdamW::new(
        params,
        AdamWConfig {
            lr: opts.lr,
            weight_decay: opts.weight_decay,
            ..Default::default()
        },
    )
    .no_decay(|n, v| v.rank() <= 1 || n.ends_with("embed") || n.contains("token"));

    let (last_path, log_path, png_path) = (
        sibling(&opts.out, "last.safetensors"),
        sibling(&opts.out, "log.csv"),
        sibling(&opts.out, "loss.png"),
    );
    let mut logs: Vec<EpochLog> = Vec::new();
    let mut start_epoch = 0;
    let mut step: u64 = 0;
    let mut best_val = f64::INFINITY;
    if opts.resume {
        // Its header first, its tensors only once their names and shapes fit the model.
        let ck = Checkpoint::open(&last_path)
            .and_then(|f| f.read_for(task.module()))
            .map_err(|e| Error::checkpoint(&last_path, format!("--resume: cannot read it: {e}")))?;
        ck.load_into(task.module(), LoadOptions::default())
            .map_err(|e| Error::checkpoint(&last_path, format!("--resume: {e}")))?;
        ck.restore_optimizer(&mut opt)
            .map_err(|e| Error::checkpoint(&last_path, format!("--resume: {e}")))?;
        let get = |k: &str| {
            ck.metadata.get(k).cloned().ok_or_else(|| {
                Error::checkpoint(&last_path, format!("--resume: no '{k}' in its metadata"))
            })
        };
        let bad = |k: &str, e: std::num::ParseIntError| {
            Error::checkpoint(&last_path, format!("--resume: '{k}' is not a count: {e}"))
        };
        start_epoch = get("epoch")?
            .parse::<usize>()
            .map_err(|e| bad("epoch", e))?;
        step = get("step")?.parse::<u64>().map_err(|e| bad("step", e))?;
        // The state must be one this run could have written: an epoch past the run's, or a
        // step other than that epoch's count, would wrap the schedule or rerun epochs.
        if start_epoch > opts.epochs || step != start_epoch as u64 * steps_per_epoch {
            return Err(Error::checkpoint(
                &last_path,
                format!(
                    "--resume: epoch {start_epoch}, step {step} do not fit this run ({} epochs of {steps_per_epoch} steps; another --epochs, --batch-size or dataset?)",
                    opts.epochs
                ),
            ));
        }
        // A NaN or unreadable best would never be beaten: then any finite loss is better.
        // A best of -inf is no loss this run could have had, and no loss would ever beat
        // it (the best model never saved again): refused.
        best_val = get("best_val")?
            .parse::<f64>()
            .ok()
            .filter(|v| !v.is_nan())
            .unwrap_or(f64::INFINITY);
        if best_val == f64::NEG_INFINITY {
            return Err(Error::checkpoint(
                &last_path,
                "--resume: 'best_val' is -inf, below any validation loss (a loss this run could not have had)",
            ));
        }
        logs = read_log(&log_path)?
            .into_iter()
            .filter(|r| r.epoch <= start_epoch)
            .collect();
        if opts.verbose {
            eprintln!(
                "{name}: resumed from {} after epoch {start_epoch} (step {step})",
                last_path.display()
            );
        }
    }

    // Steps over the whole run, resumed ones included: the bar shows the run, not the epoch.
    let mode = match (opts.verbose, opts.in_place) {
        (false, _) => Mode::Quiet,
        (true, true) => Mode::for_stderr(false),
        (true, false) => Mode::Lines,
    };
    let mut bar = Progress::to(name.to_string(), mode, Box::new(std::io::stderr()));
    bar.resume_at(step as usize);
    let started = Instant::now();
    let mut seen = 0usize;
    let last_epoch = opts.stop_after.unwrap_or(opts.epochs).min(opts.epochs);
    for epoch in start_epoch + 1..=last_epoch {
        let t_epoch = Instant::now();
        let mut order = train_idx.clone();
        humain_tensor::Rng::new(opts.seed.wrapping_add(epoch as u64 * 0x9E37)).shuffle(&mut order);
        let (mut sum, mut count) = (0.0, 0usize);
        // Where the epoch's time goes: waiting for the loader, or in the steps.
        let (mut waited, mut stepped) = (0.0f64, 0.0f64);
        let mut batches = task_batches(task, ds, order, opts.batch_size).enumerate();
        loop {
            let t_wait = Instant::now();
            let Some((i, b)) = batches.next() else {
                break;
            };
            let b = task.convert(&b?)?;
            let t_step = Instant::now();
            waited += (t_step - t_wait).as_secs_f64();
            // The step's thousand-odd parallel ops, without a wake-up each (`humain_nn::WorkScope`).
            let _scope = humain_nn::WorkScope::begin();
            let b = task.augment(b, step)?;
            opt.set_lr(schedule.lr_at(step));
            let (loss, _parts) = task.loss(&b)?;
            let l = loss.value().item()?;
            let mut grads = loss.backward()?;
            let norm = clip_grad_norm(&mut grads, &param_vars, opts.clip_norm)?;
            if !l.is_finite() || !norm.is_finite() {
                return Err(Error::Diverged(format!(
                    "{name}: the loss became {} at epoch {epoch}, step {step} (gradient norm {norm}); stopped. \
                     The last good checkpoint is {} (best: {}). Try a lower --lr.",
                    l,
                    last_path.display(),
                    opts.out.display()
                )));
            }
            opt.step(&grads)?;
            stepped += t_step.elapsed().as_secs_f64();
            step += 1;
            sum += l * b.size as f64;
            count += b.size;
            seen += b.size;
            let rate = seen as f64 / started.elapsed().as_secs_f64().max(1e-9);
            bar.update(
                step as usize,
                total as usize,
                &format!(
                    "epoch {epoch}/{} step {}/{steps_per_epoch}, loss {:.4}, {rate:.0} samples/s",
                    opts.epochs,
                    i + 1,
                    sum / count as f64
                ),
            );
        }
        let train_loss = sum / count.max(1) as f64;
        let samples_per_s = count as f64 / (waited + stepped).max(1e-9);
        let val_loss = if val_idx.is_empty() {
            train_loss
        } else {
            evaluate_loss(task, ds, &val_idx, opts.batch_size)?
        };
        let seconds = t_epoch.elapsed().as_secs_f64();
        let (step_share, wait_share) = (stepped / seconds.max(1e-9), waited / seconds.max(1e-9));
        logs.push(EpochLog {
            epoch,
            step,
            train_loss,
            val_loss,
            lr: opt.lr(),
            seconds,
            samples_per_s,
            step_share,
            wait_share,
        });
        let mut meta = task.metadata();
        meta.insert("epoch".into(), epoch.to_string());
        meta.insert("step".into(), step.to_string());
        let improved = val_loss < best_val;
        if improved {
            best_val = val_loss;
        }
        meta.insert("best_val".into(), best_val.to_string());
        meta.insert("val_loss".into(), val_loss.to_string());
        if improved {
            save_checkpoint(
                &opts.out,
                task.module(),
                &SaveOptions {
                    metadata: meta.clone(),
                    ..Default::default()
                },
            )
            .map_err(|e| Error::checkpoint(&opts.out, format!("cannot save: {e}")))?;
        }
        save_checkpoint(
            &last_path,
            task.module(),
            &SaveOptions {
                metadata: meta,
                optimizer: Some(&opt),
                ..Default::default()
            },
        )
        .map_err(|e| Error::checkpoint(&last_path, format!("cannot save: {e}")))?;
        write_log(&log_path, &logs)?;
        plot_log(&png_path, &format!("{name} loss"), &logs)?;
        bar.message(&format!(
            "{name} epoch {epoch}: train {train_loss:.4}, validation {val_loss:.4}{}; {samples_per_s:.0} samples/s, steps {:.0}% and loader waits {:.0}% of {seconds:.1} s",
            if improved { " (best, saved)" } else { "" },
            100.0 * step_share,
            100.0 * wait_share,
        ));
        let _ = std::io::stderr().flush();
    }
    Ok(TrainReport {
        epochs: logs,
        best_val,
        best_path: opts.out.clone(),
        samples_per_second: seen as f64 / started.elapsed().as_secs_f64().max(1e-9),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loss_log_is_read_back_bounded_and_only_from_a_regular_file() {
        let dir = std::env::temp_dir().join(format!("humain-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("m.log.csv");
        assert!(read_log(&log).unwrap().is_empty());
        std::fs::write(
            &log,
            "epoch,step,train,val,lr,s\n1,4,0.5,0.6,0.001,2.0\nx,\u{0}\n",
        )
        .unwrap();
        let rows = read_log(&log).unwrap();
        assert_eq!((rows.len(), rows[0].epoch, rows[0].step), (1, 1, 4));
        // Garbage bytes are no rows, not an error (the log is written again whole).
        std::fs::write(&log, [0xffu8, 0xfe, b'\n', b'1']).unwrap();
        assert!(read_log(&log).unwrap().is_empty());
        // Larger than any run writes: refused, never read.
        std::fs::File::create(&log)
            .unwrap()
            .set_len(MAX_LOG_BYTES + 1)
            .unwrap();
        let e = read_log(&log).unwrap_err().to_string();
        assert!(e.contains("m.log.csv") && e.contains("more than"), "{e}");
        // A FIFO: refused before it is opened (the open would block).
        std::fs::remove_file(&log).unwrap();
        let made = std::process::Command::new("mkfifo")
            .arg(&log)
            .status()
            .is_ok_and(|s| s.success());
        if made {
            let e = read_log(&log).unwrap_err().to_string();
            assert!(e.contains("not a regular file"), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
