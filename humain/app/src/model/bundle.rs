//! Self-contained checkpoints: a teacher file carries its frozen backbone (under
//! `backbone.`) and its configuration; a student file carries its configuration; a
//! baseline file (GNM, ViNT, NoMaD) its kind and configuration; an HST file its
//! configuration with the MPC settings that plan from it. Each rebuilds its model from the
//! file alone.

use super::backbone::Backbone;
use super::baselines::{Baseline, BaselineConfig};
use super::batch::ModelBatch;
use super::config::{ModelConfig, Variant};
use super::hst::{Hst, HstConfig};
use super::student::Student;
use super::teacher::{Teacher, TeacherInput, TeacherOutput};
use crate::{Error, Result};
use humain_autograd::Var;
use humain_nn::{Checkpoint, Init, LoadOptions, Module, ModuleExt, Visitor};
use humain_tensor::{DType, Tensor};
use std::collections::BTreeMap;
use std::path::Path;

/// The teacher with the backbone that feeds it.
pub struct TeacherModel {
    pub teacher: Teacher,
    pub backbone: Backbone,
}

impl Module for TeacherModel {
    fn visit(&self, v: &mut Visitor<'_>) {
        self.teacher.visit(v);
        v.child("backbone", &self.backbone);
    }
}

/// Backbone tokens of a batch's frames: [B, T, N, Dv].
pub fn visual_tokens(backbone: &Backbone, b: &ModelBatch, c: &ModelConfig) -> Result<Tensor> {
    let tok = backbone.tokens(&b.frames())?;
    let s = tok.shape().to_vec();
    tok.reshape(&[b.size, c.t_obs, s[1], s[2]])
        .map_err(Error::from)
}

/// The teacher's inputs for a batch, given its visual tokens.
pub fn teacher_input(b: &ModelBatch, vis: Tensor) -> TeacherInput {
    TeacherInput {
        vis: Var::constant(vis),
        robot: Var::constant(b.robot.clone()),
        goal: Var::constant(b.goal.clone()),
        keypoints: Var::constant(b.keypoints.clone()),
        pos: Var::constant(b.pos.clone()),
        facing: Var::constant(b.facing.clone()),
        present: b.present.clone(),
    }
}

/// Runs the teacher (with the backbone) on a batch.
pub fn run_teacher(m: &TeacherModel, b: &ModelBatch) -> Result<TeacherOutput> {
    let vis = visual_tokens(&m.backbone, b, &m.teacher.config)?;
    m.teacher
        .forward(&teacher_input(b, vis))
        .map_err(Error::from)
}

/// A model read from a checkpoint. (One value per loaded model: the teacher's size is no
/// reason to box it.)
#[allow(clippy::large_enum_variant)]
pub enum LoadedModel {
    Teacher(TeacherModel),
    Student(Student),
    Baseline(Baseline),
    /// The human forecaster of HST + MPC, planned from by `mpc`.
    Hst(Hst),
}

impl LoadedModel {
    /// The configuration whose shapes (frames, horizon, humans, image size) the model takes.
    pub fn config(&self) -> &ModelConfig {
        match self {
            LoadedModel::Teacher(t) => &t.teacher.config,
            LoadedModel::Student(s) => &s.config,
            LoadedModel::Baseline(b) => &b.config().shapes,
            LoadedModel::Hst(h) => &h.config.shapes,
        }
    }
    /// "teacher", "student", "hst", or the baseline's kind.
    pub fn kind(&self) -> &'static str {
        match self {
            LoadedModel::Teacher(_) => "teacher",
            LoadedModel::Student(_) => "student",
            LoadedModel::Baseline(b) => b.config().kind.name(),
            LoadedModel::Hst(_) => "hst",
        }
    }
}

/// A checkpoint's metadata: `model` (its kind), `config` (the data's shapes, which every
/// kind has) and the kind's own entries.
fn metadata(model: &str, shapes: &ModelConfig, own: &[(&str, String)]) -> BTreeMap<String, String> {
    let mut m: BTreeMap<String, String> = own
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    m.insert("model".into(), model.into());
    m.insert("config".into(), json(shapes));
    m
}

fn json(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).expect("config serialises")
}

pub fn teacher_metadata(c: &ModelConfig, variant: Variant) -> BTreeMap<String, String> {
    let variant = serde_json::to_value(variant)
        .unwrap()
        .as_str()
        .unwrap_or("full")
        .to_string();
    metadata("teacher", c, &[("variant", variant)])
}

pub fn student_metadata(c: &ModelConfig, lambda: f64) -> BTreeMap<String, String> {
    metadata("student", c, &[("lambda", lambda.to_string())])
}

pub fn baseline_metadata(c: &BaselineConfig) -> BTreeMap<String, String> {
    metadata(
        "baseline",
        &c.shapes,
        &[("kind", c.kind.name().into()), ("baseline", json(c))],
    )
}

pub fn hst_metadata(c: &HstConfig) -> BTreeMap<String, String> {
    metadata("hst", &c.shapes, &[("hst", json(c))])
}

/// Reads a checkpoint and rebuilds its model from the metadata, loading every tensor
/// strictly (any missing, unexpected or mis-shaped tensor is reported).
pub fn load_model(path: &Path) -> Result<LoadedModel> {
    // The header first: the model is built from its metadata, and the tensors read only
    // once the header's names and shapes fit it (`CheckpointFile::read_for`).
    let file = Checkpoint::open(path)
        .map_err(|e| Error::checkpoint(path, format!("cannot read the model: {e}")))?;
    let meta = |k: &str| {
        file.metadata().get(k).cloned().ok_or_else(|| {
            Error::checkpoint(
                path,
                format!("not a humain model checkpoint (no '{k}' in its metadata)"),
            )
        })
    };
    let config: ModelConfig = serde_json::from_str(&meta("config")?)
        .map_err(|e| Error::checkpoint(path, format!("bad config metadata: {e}")))?;
    // Before anything is built from it: the sizes are bounded (`ModelConfig::validate`).
    config
        .validate()
        .map_err(|e| Error::checkpoint(path, format!("its config metadata: {e}")))?;
    // A kind's own configuration, under its name.
    fn parse<T: serde::de::DeserializeOwned>(path: &Path, key: &str, text: &str) -> Result<T> {
        serde_json::from_str(text)
            .map_err(|e| Error::checkpoint(path, format!("bad {key} metadata: {e}")))
    }
    let mut init = Init::new(0, DType::F32);
    let err = |e: humain_tensor::Error| Error::checkpoint(path, e.to_string());
    let load_into = |m: &dyn Module| -> Result<()> {
        let ck = file.read_for(m).map_err(err)?;
        ck.load_into(m, LoadOptions::default()).map_err(err)?;
        Ok(())
    };
    let model = match meta("model")?.as_str() {
        "teacher" => {
            let variant = Variant::parse(&meta("variant")?)?;
            let m = TeacherModel {
                teacher: Teacher::new(&config, variant, &mut init).map_err(err)?,
                backbone: Backbone::new_default(&config, DType::F32).map_err(err)?,
            };
            load_into(&m)?;
            LoadedModel::Teacher(m)
        }
        "student" => {
            let s = Student::new(&config, &mut init).map_err(err)?;
            load_into(&s)?;
            LoadedModel::Student(s)
        }
        "baseline" => {
            let c: BaselineConfig = parse(path, "baseline", &meta("baseline")?)?;
            c.validate()
                .map_err(|e| Error::checkpoint(path, e.to_string()))?;
            let b = Baseline::new(&c, &mut init).map_err(err)?;
            load_into(&b)?;
            LoadedModel::Baseline(b)
        }
        "hst" => {
            let c: HstConfig = parse(path, "hst", &meta("hst")?)?;
            c.validate()
                .map_err(|e| Error::checkpoint(path, e.to_string()))?;
            let h = Hst::new(&c, &mut init).map_err(err)?;
            load_into(&h)?;
            LoadedModel::Hst(h)
        }
        other => {
            return Err(Error::checkpoint(
                path,
                format!("unknown model kind '{other}'"),
            ))
        }
    };
    // Every loaded model runs inference (a planner, an evaluation, a distilling teacher):
    // eval mode, and its layers keep their weights' packings (`ModuleExt::prepare`).
    match &model {
        LoadedModel::Teacher(t) => t.prepare(),
        LoadedModel::Student(s) => s.prepare(),
        LoadedModel::Baseline(b) => b.prepare(),
        LoadedModel::Hst(h) => h.prepare(),
    }
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;
    use humain_nn::{save_checkpoint, SaveOptions};

    #[test]
    fn a_checkpoint_whose_config_asks_for_terabytes_is_refused_before_building() {
        let dir = std::env::temp_dir().join(format!("humain-bundle-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.safetensors");
        let c = ModelConfig::tiny();
        let s = Student::new(&c, &mut Init::f32(0)).unwrap();
        let mut huge = c.clone();
        huge.student.dim = 1 << 20;
        huge.t_obs = 1_000_000_000;
        let metadata = student_metadata(&huge, 1.0);
        save_checkpoint(
            &path,
            &s,
            &SaveOptions {
                metadata,
                ..Default::default()
            },
        )
        .unwrap();
        let e = match load_model(&path) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("a hostile config loaded"),
        };
        assert!(e.contains("student.dim 1048576 is outside 1..=4096"), "{e}");
        assert!(e.contains("s.safetensors"), "{e}");
        // The same file with its true config loads.
        let metadata = student_metadata(&c, 1.0);
        save_checkpoint(
            &path,
            &s,
            &SaveOptions {
                metadata,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(matches!(
            load_model(&path).unwrap(),
            LoadedModel::Student(_)
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
