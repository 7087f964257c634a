//! `humain train teacher|student|baseline|hst`: fits a model on a dataset, with checkpoints,
//! resume, validation, a loss log and its plot (see `train::fit`).

use crate::model::baselines::{BaselineConfig, BaselineKind};
use crate::model::bundle::{load_model, LoadedModel};
use crate::model::hst::HstConfig;
use crate::model::{ModelConfig, Variant};
use crate::mpc::MpcConfig;
use crate::train::baseline::BaselineTask;
use crate::train::distill::StudentTask;
use crate::train::fit::{fit, sibling, Task, TrainOptions, TrainReport};
use crate::train::hst::HstTask;
use crate::train::teacher::TeacherTask;
use crate::{Error, Result};
use clap::{Args, Subcommand};
use humain_data::Dataset;
use humain_schema::limits::{MAX_EPOCHS, MAX_THREADS};
use std::path::{Path, PathBuf};

#[derive(Subcommand, Debug)]
pub enum TrainCommand {
    /// Train the Oracle Teacher on privileged inputs.
    Teacher(TeacherArgs),
    /// Distill a trained teacher into the vision-only student (--lambda 0: no distillation;
    /// --odometry: a student that gets the robot's odometry too).
    Student(StudentArgs),
    /// Train one of the paper's image-goal baselines: GNM, ViNT or NoMaD.
    Baseline(BaselineArgs),
    /// Train the Human Scene Transformer forecaster of the HST + MPC baseline (its
    /// checkpoint carries the MPC settings it plans with).
    Hst(HstArgs),
}

#[derive(Args, Debug)]
pub struct HstArgs {
    #[command(flatten)]
    pub common: Common,
    /// tiny, base, or a JSON file of HST's configuration (docs/hst_mpc.md).
    #[arg(long, default_value = "base")]
    pub config: String,
    /// A JSON file of MPC settings to keep in the checkpoint instead of the defaults.
    #[arg(long)]
    pub mpc_config: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct BaselineArgs {
    #[command(flatten)]
    pub common: Common,
    /// gnm, vint or nomad.
    #[arg(long)]
    pub kind: String,
    /// tiny, base, or a JSON file of the baseline's configuration (docs/baselines.md).
    #[arg(long, default_value = "base")]
    pub config: String,
    /// Train without the augmentation of the frames and the goal image.
    #[arg(long)]
    pub no_augment: bool,
}

#[derive(Args, Debug, Clone)]
pub struct Common {
    /// Dataset directory (from `humain gen` or an importer).
    #[arg(long)]
    pub data: PathBuf,
    /// Where the best model goes (a .safetensors file); siblings hold the last checkpoint,
    /// the loss log and its plot.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 10, value_parser = crate::cli::count_in(1..=MAX_EPOCHS))]
    pub epochs: usize,
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    #[arg(long, default_value_t = 3e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Continue from the last checkpoint beside --out.
    #[arg(long)]
    pub resume: bool,
    /// Threads for training (default: all cores; 0 is one).
    #[arg(long, value_parser = crate::cli::count_in(0..=MAX_THREADS))]
    pub threads: Option<usize>,
    /// Write over --out (and its siblings) even if they are not checkpoints (or a PNG).
    #[arg(long)]
    pub force: bool,
    /// Other work writes to stderr at the same time (the demo's lanes): progress comes in
    /// lines, never redrawn in place. Not a flag.
    #[arg(skip)]
    pub shared_stderr: bool,
}

#[derive(Args, Debug)]
pub struct TeacherArgs {
    #[command(flatten)]
    pub common: Common,
    /// full, vision or hum (the paper's ablations).
    #[arg(long, default_value = "full")]
    pub variant: String,
    /// tiny, base, or a JSON file.
    #[arg(long, default_value = "base")]
    pub config: String,
    /// Frozen backbone weights: a safetensors file with Hugging Face `Dinov2Model` names
    /// (optionally prefixed `backbone.` or `dinov2.`; see docs/models.md). Default: the
    /// seeded random frozen ViT.
    #[arg(long)]
    pub backbone: Option<PathBuf>,
    /// Keep the backbone tokens on disk beside the dataset (DIR/cache/), keyed by the
    /// backbone's weights, so later teacher runs on the same data skip the ViT.
    #[arg(long)]
    pub token_cache: bool,
    /// How the backbone tokens are stored while training (in a file, docs/scale.md): f32,
    /// or f16 for half the disk and page cache.
    #[arg(long, default_value = "f32", value_parser = ["f32", "f16"])]
    pub token_dtype: String,
}

#[derive(Args, Debug)]
pub struct StudentArgs {
    #[command(flatten)]
    pub common: Common,
    /// The trained teacher (its configuration is the student's too).
    #[arg(long)]
    pub teacher: Option<PathBuf>,
    /// Weight of the distillation loss; 0 trains without the teacher.
    #[arg(long, default_value_t = 1.0)]
    pub lambda: f64,
    /// Configuration when training without a teacher (lambda 0): tiny, base or a file.
    #[arg(long)]
    pub config: Option<String>,
    /// Train without the photometric jitter of the student's images.
    #[arg(long)]
    pub no_augment: bool,
    /// Not the paper's student: give it the robot's odometry too (the T observed poses,
    /// `StudentConfig::odometry`; docs/models.md says why). Deploy it with
    /// `humain infer --odometry`. A configuration with `"odometry": true` has it already.
    #[arg(long)]
    pub odometry: bool,
}

/// The files training writes for `--out`: the best model and its siblings (`train::fit`).
fn outputs(out: &Path) -> Vec<PathBuf> {
    let mut v = vec![out.to_path_buf()];
    v.extend(["last.safetensors", "log.csv", "loss.png"].map(|s| sibling(out, s)));
    v
}

/// `p` with its directory resolved (symlinks, `..`), the file itself possibly not there yet.
fn resolved(p: &Path) -> PathBuf {
    let dir = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match (dir.canonicalize(), p.file_name()) {
        (Ok(d), Some(f)) => d.join(f),
        _ => p.to_path_buf(),
    }
}

impl Common {
    /// Refuses an `--out` whose files would land on one of the run's inputs: inside the
    /// dataset directory, or on a model file it reads (`--teacher`).
    pub fn check_out(&self, inputs: &[&Path]) -> Result<()> {
        let data = self
            .data
            .canonicalize()
            .unwrap_or_else(|_| self.data.clone());
        for o in outputs(&self.out) {
            let r = resolved(&o);
            if r.starts_with(&data) {
                return Err(Error::invalid(format!(
                    "--out {}: training would write {} inside the dataset {}; put it elsewhere",
                    self.out.display(),
                    o.display(),
                    self.data.display()
                )));
            }
            for i in inputs {
                if r == resolved(i) {
                    return Err(Error::invalid(format!(
                        "--out {}: training would write {} over its input {}",
                        self.out.display(),
                        o.display(),
                        i.display()
                    )));
                }
            }
        }
        // The best and the last checkpoints over checkpoints only, the plot over a PNG.
        use super::overwrite::{check_overwrite, FileKind};
        check_overwrite(&self.out, FileKind::Safetensors, self.force, "--out")?;
        let last = sibling(&self.out, "last.safetensors");
        check_overwrite(&last, FileKind::Safetensors, self.force, "--out")?;
        check_overwrite(
            &sibling(&self.out, "loss.png"),
            FileKind::Png,
            self.force,
            "--out",
        )?;
        Ok(())
    }

    /// Where a run's scratch files (its caches) go: beside `--out`, on the disk the user
    /// chose for the run's files (a temporary directory may be in RAM).
    pub fn scratch_dir(&self) -> PathBuf {
        match self.out.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        }
    }

    pub fn options(&self) -> TrainOptions {
        TrainOptions {
            epochs: self.epochs,
            batch_size: self.batch_size,
            lr: self.lr,
            seed: self.seed,
            out: self.out.clone(),
            resume: self.resume,
            in_place: !self.shared_stderr,
            ..Default::default()
        }
    }
}

fn summary(name: &str, r: &TrainReport) {
    if let Some(last) = r.epochs.last() {
        eprintln!(
            "{name}: {} epochs, final train loss {:.4}, best validation loss {:.4} -> {} ({:.0} samples/s)",
            last.epoch, last.train_loss, r.best_val, r.best_path.display(), r.samples_per_second
        );
    }
}

pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    match threads {
        None => Ok(f()),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n.max(1))
                .build()
                .map_err(|e| Error::invalid(format!("cannot start {n} threads: {e}")))?;
            Ok(pool.install(f))
        }
    }
}

pub fn train_teacher(a: &TeacherArgs) -> Result<TrainReport> {
    let backbone: Vec<&Path> = a.backbone.iter().map(|p| p.as_path()).collect();
    a.common.check_out(&backbone)?;
    let ds = Dataset::open(&a.common.data)?;
    let config = ModelConfig::resolve(&a.config)?;
    let variant = Variant::parse(&a.variant)?;
    let mut task = match &a.backbone {
        None => TeacherTask::new(&config, variant, a.common.seed)?,
        Some(p) => {
            let b = crate::model::backbone::Backbone::from_safetensors(
                &config,
                p,
                humain_tensor::DType::F32,
            )?;
            TeacherTask::with_backbone(&config, variant, a.common.seed, b)?
        }
    };
    task.disk_cache = a.token_cache;
    task.token_dtype = crate::train::cache::RowDtype::parse(&a.token_dtype)?;
    task.scratch_dir = a.common.scratch_dir();
    let r = fit(&mut task, &ds, &a.common.options())?;
    summary("teacher", &r);
    Ok(r)
}

pub fn train_student(a: &StudentArgs) -> Result<TrainReport> {
    let teacher: Vec<&Path> = a.teacher.iter().map(|p| p.as_path()).collect();
    a.common.check_out(&teacher)?;
    let ds = Dataset::open(&a.common.data)?;
    let teacher = match &a.teacher {
        Some(p) => match load_model(p)? {
            LoadedModel::Teacher(t) => Some(t),
            other => {
                return Err(Error::invalid(format!(
                    "--teacher {} is a {} checkpoint, not a teacher",
                    p.display(),
                    other.kind()
                )))
            }
        },
        None => None,
    };
    let mut config = match (&teacher, &a.config) {
        (Some(t), None) => t.teacher.config.clone(),
        (Some(t), Some(c)) => {
            let c = ModelConfig::resolve(c)?;
            if c.teacher.dim != t.teacher.config.teacher.dim {
                return Err(Error::mismatch(
                    "--config's latent width differs from the teacher's",
                ));
            }
            c
        }
        (None, Some(c)) => ModelConfig::resolve(c)?,
        (None, None) => {
            return Err(Error::invalid(
                "give --teacher FILE (or --config with --lambda 0)",
            ))
        }
    };
    config.student.odometry |= a.odometry;
    let mut task = StudentTask::new(&config, teacher, a.lambda, a.common.seed)?;
    task.augment = !a.no_augment;
    task.scratch_dir = a.common.scratch_dir();
    let r = fit(&mut task, &ds, &a.common.options())?;
    summary(&task.name(), &r);
    Ok(r)
}

pub fn train_baseline(a: &BaselineArgs) -> Result<TrainReport> {
    let kind = BaselineKind::parse(&a.kind)?;
    let config = BaselineConfig::resolve(kind, &a.config)?;
    a.common.check_out(&[])?;
    let ds = Dataset::open(&a.common.data)?;
    let mut task = BaselineTask::new(&config, a.common.seed)?;
    task.augment = !a.no_augment;
    let r = fit(&mut task, &ds, &a.common.options())?;
    summary(kind.name(), &r);
    Ok(r)
}

pub fn train_hst(a: &HstArgs) -> Result<TrainReport> {
    let mut config = HstConfig::resolve(&a.config)?;
    if let Some(p) = &a.mpc_config {
        config.mpc = MpcConfig::from_file(p)?;
    }
    a.common.check_out(&[])?;
    let ds = Dataset::open(&a.common.data)?;
    let mut task = HstTask::new(&config, a.common.seed)?;
    let r = fit(&mut task, &ds, &a.common.options())?;
    summary("hst", &r);
    Ok(r)
}

pub fn run(cmd: TrainCommand) -> Result<()> {
    match cmd {
        TrainCommand::Teacher(a) => {
            with_threads(a.common.threads, || train_teacher(&a))?.map(|_| ())
        }
        TrainCommand::Student(a) => {
            with_threads(a.common.threads, || train_student(&a))?.map(|_| ())
        }
        TrainCommand::Baseline(a) => {
            with_threads(a.common.threads, || train_baseline(&a))?.map(|_| ())
        }
        TrainCommand::Hst(a) => with_threads(a.common.threads, || train_hst(&a))?.map(|_| ()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_out_on_an_input_or_inside_the_dataset_is_refused() {
        let dir = std::env::temp_dir().join(format!("humain-out-{}", std::process::id()));
        let data = dir.join("data");
        std::fs::create_dir_all(&data).unwrap();
        let teacher = dir.join("t.safetensors");
        std::fs::write(&teacher, b"x").unwrap();
        let common = |out: PathBuf| Common {
            data: data.clone(),
            out,
            epochs: 1,
            batch_size: 1,
            lr: 1e-3,
            seed: 0,
            resume: false,
            threads: None,
            force: false,
            shared_stderr: false,
        };
        let e = common(teacher.clone())
            .check_out(&[&teacher])
            .unwrap_err()
            .to_string();
        assert!(e.contains("over its input"), "{e}");
        // Through `..`, and a sibling landing on the input (t.safetensors's log is t.log.csv).
        let roundabout = data.join("..").join("t.safetensors");
        assert!(common(roundabout).check_out(&[&teacher]).is_err());
        let log = dir.join("t.log.csv");
        assert!(common(dir.join("t.safetensors"))
            .check_out(&[&log])
            .is_err());
        let e = common(data.join("manifest.json"))
            .check_out(&[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("inside the dataset"), "{e}");
        common(dir.join("student.safetensors"))
            .check_out(&[&teacher])
            .unwrap();
        // An existing file that is not a checkpoint is not written over without --force.
        let notes = dir.join("notes.txt");
        std::fs::write(&notes, b"my notes").unwrap();
        let e = common(notes.clone())
            .check_out(&[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("notes.txt exists and is not a safetensors checkpoint"),
            "{e}"
        );
        Common {
            force: true,
            ..common(notes)
        }
        .check_out(&[])
        .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
