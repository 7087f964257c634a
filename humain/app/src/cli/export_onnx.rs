//! `humain export onnx`: a student (or an odometry student) as an ONNX model, whole or, with
//! `--streaming`, as the per-frame encoder and the fusion and head (docs/onnx.md).
//!
//! `--reference DATA` also writes, beside each model, our engine's outputs on samples of
//! that dataset (`onnx::reference`), so a runtime can be checked against us.

use crate::cli::overwrite::{check_overwrite, FileKind};
use crate::model::bundle::{load_model, LoadedModel};
use crate::onnx::{self, Part};
use crate::{Error, Result};
use clap::Args;
use std::path::{Path, PathBuf};

/// Most samples a reference file holds: each is T frames of 3 x H x W floats.
pub const MAX_REFERENCE_SAMPLES: usize = 256;

#[derive(Args, Debug)]
pub struct OnnxArgs {
    /// A student or odometry-student checkpoint.
    #[arg(long)]
    pub model: PathBuf,
    /// The ONNX file to write (NAME.onnx). With --streaming, NAME.encoder.onnx and
    /// NAME.fusion.onnx.
    #[arg(long)]
    pub out: PathBuf,
    /// Two models, as a deployment streams frames: the per-frame encoder (frame -> token)
    /// and the fusion and head (the last T tokens + goal -> plan).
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
    let student = match load_model(&a.model)? {
        LoadedModel::Student(s) => s,
        other => {
            return Err(Error::mismatch(format!(
                "{} is a {} model: the ONNX export writes students (and odometry students)",
                a.model.display(),
                other.kind()
            )))
        }
    };
    humain_nn::ModuleExt::prepare(&student);
    let graphs = onnx::student_graphs(&student, a.streaming)?;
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
            &student,
        )?),
        None => None,
    };
    let config = serde_json::to_string(&student.config).expect("config serialises");
    let mut written = Vec::new();
    for (part, g) in graphs {
        let (path, ref_path) = part_paths(&stem, part);
        let (nodes, weights) = (g.node_count(), g.weight_count());
        let metadata = [
            ("model".to_string(), "student".to_string()),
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
            "HumAIN student ({}), exported by humain-rs: see docs/onnx.md for the inputs",
            part.name()
        );
        let bytes = g.into_model(&format!("humain_student_{}", part.name()), &doc, &metadata);
        humain_nn::safetensors::write_atomic(&path, &bytes)
            .map_err(|e| Error::checkpoint(&path, format!("cannot write the ONNX model: {e}")))?;
        let reference = match &batch {
            Some(b) => {
                let tensors = onnx::reference::student_part(&student, part, b)?;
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
