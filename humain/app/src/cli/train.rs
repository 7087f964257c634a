//! `humain train teacher|student|baseline`: fits a model on a dataset, with checkpoints,
//! resume, validation, a loss log and its plot (see `train::fit`).

use crate::model::baselines::{BaselineConfig, BaselineKind};
use crate::model::bundle::{load_model, LoadedModel};
use crate::model::{ModelConfig, Variant};
use crate::train::baseline::BaselineTask;
use crate::train::distill::StudentTask;
use crate::train::fit::{fit, Task, TrainOptions, TrainReport};
use crate::train::teacher::TeacherTask;
use crate::{Error, Result};
use clap::{Args, Subcommand};
use humain_data::Dataset;
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum TrainCommand {
    /// Train the Oracle Teacher on privileged inputs.
    Teacher(TeacherArgs),
    /// Distill a trained teacher into the vision-only student (--lambda 0: no distillation;
    /// --odometry: a student that gets the robot's odometry too).
    Student(StudentArgs),
    /// Train one of the paper's image-goal baselines: GNM, ViNT or NoMaD.
    Baseline(BaselineArgs),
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
    #[arg(long, default_value_t = 10)]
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
    /// Threads for training (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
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

impl Common {
    pub fn options(&self) -> TrainOptions {
        TrainOptions {
            epochs: self.epochs,
            batch_size: self.batch_size,
            lr: self.lr,
            seed: self.seed,
            out: self.out.clone(),
            resume: self.resume,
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
    let r = fit(&mut task, &ds, &a.common.options())?;
    summary("teacher", &r);
    Ok(r)
}

pub fn train_student(a: &StudentArgs) -> Result<TrainReport> {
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
    let r = fit(&mut task, &ds, &a.common.options())?;
    summary(&task.name(), &r);
    Ok(r)
}

pub fn train_baseline(a: &BaselineArgs) -> Result<TrainReport> {
    let kind = BaselineKind::parse(&a.kind)?;
    let config = BaselineConfig::resolve(kind, &a.config)?;
    let ds = Dataset::open(&a.common.data)?;
    let mut task = BaselineTask::new(&config, a.common.seed)?;
    task.augment = !a.no_augment;
    let r = fit(&mut task, &ds, &a.common.options())?;
    summary(kind.name(), &r);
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
    }
}
