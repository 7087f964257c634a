//! `humain export onnx`: a student, an odometry student or a teacher as an ONNX model,
//! whole or, with `--streaming`, as the per-frame encoder (the teacher's: its backbone) and
//! the rest on cached tokens (docs/onnx.md).
//!
//! `--reference DATA` also writes, beside each model, our engine's outputs on samples of
//! that dataset (`onnx::reference`), so a runtime can be checked against us.

use crate::cli::overwrite::{check_overwrite, FileKind};
use crate::model::bundle::{load_model, LoadedModel};
use crate::onnx::{self, Exportable, Part};
use crate::{Error, Result};
use clap::Args;
use std::path::{Path, PathBuf};

/// Most samples a reference file holds: each is T frames of 3 x H x W floats.
pub const MAX_REFERENCE_SAMPLES: usize = 256;

#[derive(Args, Debug)]
pub struct OnnxArgs {
    /// A student, odometry-student or teacher checkpoint.
    #[arg(long)]
    pub model: PathBuf,
    /// The ONNX file to write (NAME.onnx). With --streaming, NAME.encoder.onnx and
    /// NAME.fusion.onnx.
    #[arg(long)]
    pub out: PathBuf,
    /// Two models, as a deployment streams frames: the per-frame encoder (frame -> token;
    /// the teacher's backbone: frame -> tokens) and the fusion and head (the last T
    /// frames' tokens + goal (+ the teacher's other inputs) -> plan).
    #[arg(long)]
    pub streaming: bool,
    /// A dataset (a split directory) whose samples our outputs are computed on, written
    /// beside each model as NAME[.part].reference.safetensors under the ONNX names.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// How many samples of --reference, spread over the split.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=MAX_REFERENCE_SAMPLES as u64))]
    pub reference_samples: u64,
    /// Replace existing files of another kind.
    #[arg(long)]
    pub force: bool,
    #[arg(long)]
    pub json: bool,
}

/// One file written.
#[derive(Debug, serde::Serialize)]
pub struct OnnxFile {
    pub part: Part,
    pub path: PathBuf,
    pub bytes: u64,
    pub nodes: usize,
    pub weights: usize,
    pub reference: Option<PathBuf>,
}

/// NAME.onnx -> NAME, or a clear error.
fn stem(out: &Path) -> Result<String> {
    let s = out.to_string_lossy();
    match s.strip_suffix(".onnx") {
        Some(stem) if !stem.is_empty() && !stem.ends_with('/') => Ok(stem.to_string()),
        _ => Err(Error::invalid(format!(
            "--out {}: name the ONNX file NAME.onnx",
            out.display()
        ))),
    }
}

fn part_paths(stem: &str, part: Part) -> (PathBuf, PathBuf) {
    let base = match part {
        Part::Whole => stem.to_string(),
        p => format!("{stem}.{}", p.name()),
    };
    (
        PathBuf::from(format!("{base}.onnx")),
        PathBuf::from(format!("{base}.reference.safetensors")),
    )
}

pub fn export(a: &OnnxArgs) -> Result<Vec<OnnxFile>> {
    let stem = stem(&a.out)?;
    let loaded = load_model(&a.model)?;
    let model = match &loaded {
        LoadedModel::Student(s) => Exportable::Student(s),
        LoadedModel::Teacher(t) => Exportable::Teacher(t),
        other => {
            return Err(Error::mismatch(format!(
                "{} is a {} model: the ONNX export writes students, odometry students and teachers",
                a.model.display(),
                other.kind()
            )))
        }
    };
    use humain_nn::ModuleExt;
    let entries = match model {
        Exportable::Student(s) => s.entries(),
        Exportable::Teacher(t) => t.entries(),
    };
    if let Some((name, _, _)) = entries
        .into_iter()
        .find(|(_, v, _)| v.value().to_vec_f64().iter().any(|w| !w.is_finite()))
    {
        return Err(Error::checkpoint(
            &a.model,
            format!("{name} holds NaN or infinite weights: the model is corrupt, nothing exported"),
        ));
    }
    match model {
        Exportable::Student(s) => s.prepare(),
        Exportable::Teacher(t) => t.prepare(),
    }
    let graphs = onnx::graphs(model, a.streaming)?;
    // Every path checked before anything is written.
    for (part, _) in &graphs {
        let (model, reference) = part_paths(&stem, *part);
        check_overwrite(&model, FileKind::Onnx, a.force, "--out")?;
        if a.reference.is_some() {
            check_overwrite(&reference, FileKind::Safetensors, a.force, "--out")?;
        }
    }
    let batch = match &a.reference {
        Some(dir) => Some(onnx::reference::samples(
            dir,
            a.reference_samples as usize,
            model.config(),
        )?),
        None => None,
    };
    let config = serde_json::to_string(model.config()).expect("config serialises");
    let mut written = Vec::new();
    for (part, g) in graphs {
        let (path, ref_path) = part_paths(&stem, part);
        let (nodes, weights) = (g.node_count(), g.weight_count());
        let metadata = [
            ("model".to_string(), model.kind().to_string()),
            ("part".to_string(), part.name().to_string()),
            ("config".to_string(), config.clone()),
            (
                "exported_from".to_string(),
                a.model
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            ),
        ];
        let doc = format!(
            "HumAIN {} ({}), exported by humain-rs: see docs/onnx.md for the inputs",
            model.kind(),
            part.name()
        );
        let name = format!("humain_{}_{}", model.kind(), part.name());
        let bytes = g.into_model(&name, &doc, &metadata);
        humain_nn::safetensors::write_atomic(&path, &bytes)
            .map_err(|e| Error::checkpoint(&path, format!("cannot write the ONNX model: {e}")))?;
        let reference = match &batch {
            Some(b) => {
                let tensors = onnx::reference::part(model, part, b)?;
                let meta = metadata.iter().cloned().collect();
                humain_nn::safetensors::save(&ref_path, &tensors, &meta).map_err(|e| {
                    Error::checkpoint(&ref_path, format!("cannot write the reference: {e}"))
                })?;
                Some(ref_path)
            }
            None => None,
        };
        written.push(OnnxFile {
            part,
            bytes: bytes.len() as u64,
            path,
            nodes,
            weights,
            reference,
        });
    }
    Ok(written)
}

pub fn run(a: OnnxArgs) -> Result<()> {
    let files = export(&a)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&files).expect("plain data")
        );
        return Ok(());
    }
    for f in &files {
        println!(
            "wrote {} ({}: {} nodes, {} weights, {} bytes){}",
            f.path.display(),
            f.part.name(),
            f.nodes,
            f.weights,
            f.bytes,
            f.reference
                .as_ref()
                .map(|r| format!(", our outputs in {}", r.display()))
                .unwrap_or_default()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::export::tests::{save_student_of, scratch};
    use crate::model::backbone::Backbone;
    use crate::model::baselines::{Baseline, BaselineConfig, BaselineKind};
    use crate::model::bundle::{baseline_metadata, teacher_metadata, TeacherModel};
    use crate::model::{ModelConfig, Student, Teacher, Variant};
    use humain_nn::checkpoint::{save_checkpoint, SaveOptions};
    use humain_nn::{Init, ModuleExt};
    use humain_tensor::{DType, Tensor};

    fn args(model: &Path, out: &Path, streaming: bool) -> OnnxArgs {
        OnnxArgs {
            model: model.to_path_buf(),
            out: out.to_path_buf(),
            streaming,
            reference: None,
            reference_samples: 8,
            force: false,
            json: false,
        }
    }

    fn save_student(path: &Path, odometry: bool, edit: impl Fn(&Student)) {
        let mut c = ModelConfig::tiny();
        c.student.odometry = odometry;
        save_student_of(path, &c, edit)
    }

    #[test]
    fn students_export_whole_and_streaming() {
        let d = scratch("parts");
        for odometry in [false, true] {
            let m = d.join(format!("s{odometry}.safetensors"));
            save_student(&m, odometry, |_| {});
            let out = d.join(format!("s{odometry}.onnx"));
            let whole = export(&args(&m, &out, false)).unwrap();
            assert_eq!(whole.len(), 1);
            assert_eq!(whole[0].path, out);
            let parts = export(&args(&m, &out, true)).unwrap();
            let names: Vec<_> = parts.iter().map(|f| f.path.clone()).collect();
            assert_eq!(
                names,
                [
                    d.join(format!("s{odometry}.encoder.onnx")),
                    d.join(format!("s{odometry}.fusion.onnx"))
                ]
            );
            for f in whole.iter().chain(&parts) {
                let bytes = std::fs::read(&f.path).unwrap();
                assert_eq!(bytes.len() as u64, f.bytes);
                // ModelProto's first field, ir_version 8.
                assert_eq!(&bytes[..2], &[0x08, 0x08], "{}", f.path.display());
            }
            // The streaming pair holds the whole model's weights, the encoder the CNN's.
            assert_eq!(parts[0].weights + parts[1].weights, whole[0].weights);
            // The odometry student has the odometry MLP's weights more.
            assert!(whole[0].weights > 0);
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn teachers_export_whole_and_streaming() {
        let d = scratch("teacher");
        let c = ModelConfig::tiny();
        for variant in [Variant::Full, Variant::Vision, Variant::Hum] {
            let t = d.join(format!("{variant:?}.safetensors"));
            let teacher = TeacherModel {
                teacher: Teacher::new(&c, variant, &mut Init::f32(3)).unwrap(),
                backbone: Backbone::new_default(&c, DType::F32).unwrap(),
            };
            let opts = SaveOptions {
                metadata: teacher_metadata(&c, variant),
                ..Default::default()
            };
            save_checkpoint(&t, &teacher, &opts).unwrap();
            let out = d.join(format!("{variant:?}.onnx"));
            let whole = export(&args(&t, &out, false)).unwrap();
            let parts = export(&args(&t, &out, true)).unwrap();
            assert_eq!(parts.len(), 2);
            // The backbone and the teacher on its tokens hold the whole model's weights.
            assert_eq!(parts[0].weights + parts[1].weights, whole[0].weights);
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn what_cannot_be_exported_is_refused_with_a_reason() {
        let d = scratch("refused");
        let m = d.join("s.safetensors");
        save_student(&m, false, |_| {});
        let err = |a: OnnxArgs| export(&a).unwrap_err().to_string();

        let e = err(args(&m, &d.join("s.bin"), false));
        assert!(e.contains("NAME.onnx"), "{e}");

        let g = d.join("gnm.safetensors");
        let mut bc = BaselineConfig::tiny(BaselineKind::Gnm);
        bc.shapes = ModelConfig::tiny();
        let gnm = Baseline::new(&bc, &mut Init::f32(3)).unwrap();
        let opts = SaveOptions {
            metadata: baseline_metadata(&bc),
            ..Default::default()
        };
        save_checkpoint(&g, &gnm, &opts).unwrap();
        let e = err(args(&g, &d.join("g.onnx"), false));
        assert!(e.contains("is a gnm model"), "{e}");

        let bad = d.join("nan.safetensors");
        save_student(&bad, false, |s| {
            let v = s.entries()[0].1.clone();
            v.set_value(Tensor::full(v.shape(), f64::NAN, DType::F32))
                .unwrap();
        });
        let out = d.join("nan.onnx");
        let e = err(args(&bad, &out, false));
        assert!(e.contains("NaN or infinite"), "{e}");
        assert!(!out.exists());

        // Another kind of file in the way is kept, unless --force.
        let png = d.join("picture.onnx");
        std::fs::write(&png, b"\x89PNG\r\n\x1a\n....").unwrap();
        let e = err(args(&m, &png, false));
        assert!(e.contains("--force"), "{e}");
        assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
        let mut forced = args(&m, &png, false);
        forced.force = true;
        export(&forced).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }
}
