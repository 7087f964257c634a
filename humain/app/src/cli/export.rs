//! `humain export --weights f16|bf16`: a model checkpoint with its weights stored in half
//! precision, for an edge robot's storage and download. The loader widens them back to f32
//! (`LoadOptions::exact_dtype` is off), so every command that takes a model takes the
//! export as it is; only the rounding of the weights differs (docs/edge.md measures it).
//!
//! What is written: every f32 tensor of the model in the chosen dtype and the metadata as
//! it was (the model's config, kind and variant), plus `weights` (the dtype) and
//! `exported_from`. The optimiser's state is left out: an export is for planning, not for
//! resuming training. A tensor that does not fit the dtype (f16 tops out at 65504) stays
//! f32, and the command says which. A model with NaN or infinite weights is refused.

use crate::cli::overwrite::{check_overwrite, FileKind};
use crate::model::bundle::load_model;
use crate::{Error, Result};
use clap::{Args, ValueEnum};
use humain_nn::checkpoint::Checkpoint;
use humain_tensor::{DType, Tensor};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum HalfWeights {
    /// IEEE half: 11 significant bits, up to 65504.
    F16,
    /// bfloat16: 8 significant bits, f32's range.
    Bf16,
}

impl HalfWeights {
    fn dtype(self) -> DType {
        match self {
            HalfWeights::F16 => DType::F16,
            HalfWeights::Bf16 => DType::BF16,
        }
    }
    fn name(self) -> &'static str {
        match self {
            HalfWeights::F16 => "f16",
            HalfWeights::Bf16 => "bf16",
        }
    }
}

/// `humain export --model M --out O --weights f16|bf16`, or `humain export onnx ...`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct ExportArgs {
    #[command(subcommand)]
    pub format: Option<ExportFormat>,
    #[command(flatten)]
    pub half: Option<HalfArgs>,
}

#[derive(clap::Subcommand, Debug)]
pub enum ExportFormat {
    /// A student, odometry student or teacher as an ONNX model, whole or for streaming.
    Onnx(crate::cli::export_onnx::OnnxArgs),
}

/// The half-precision checkpoint export.
#[derive(Args, Debug)]
pub struct HalfArgs {
    /// The checkpoint to export (any model `humain infer` or `humain eval` takes).
    #[arg(long)]
    pub model: PathBuf,
    /// Where to write the export (a new file, or a checkpoint to replace).
    #[arg(long)]
    pub out: PathBuf,
    /// The dtype the weights are stored in.
    #[arg(long, value_enum)]
    pub weights: HalfWeights,
    /// Replace --out even if it is not a checkpoint.
    #[arg(long)]
    pub force: bool,
    #[arg(long)]
    pub json: bool,
}

/// What an export did, for the report line and `--json`.
#[derive(Debug, serde::Serialize)]
pub struct ExportReport {
    pub weights: &'static str,
    pub tensors: usize,
    /// Tensors kept in f32 because the dtype cannot hold them.
    pub kept_f32: Vec<String>,
    /// The files' sizes.
    pub bytes_in: u64,
    pub bytes_out: u64,
    /// The model's tensors alone, in f32 and as exported (the input file may also hold an
    /// optimiser's state, which the export leaves out).
    pub model_bytes_f32: u64,
    pub model_bytes_out: u64,
    /// The largest |w - round(w)| over every weight, and the largest relative to |w|.
    pub max_abs_change: f64,
    pub max_rel_change: f64,
}

pub fn run(a: ExportArgs) -> Result<()> {
    match (a.format, a.half) {
        (Some(ExportFormat::Onnx(o)), _) => crate::cli::export_onnx::run(o),
        (None, Some(h)) => run_half(h),
        (None, None) => Err(Error::invalid(
            "humain export needs --model, --out and --weights f16|bf16, or `export onnx`",
        )),
    }
}

fn run_half(a: HalfArgs) -> Result<()> {
    let report = export(&a)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).expect("plain data")
        );
    } else {
        println!(
            "wrote {} ({} weights): model tensors {} -> {} bytes ({:.0}%), file {} -> {} bytes, {} tensors, largest change {:.2e} ({:.2e} relative){}",
            a.out.display(),
            report.weights,
            report.model_bytes_f32,
            report.model_bytes_out,
            100.0 * report.model_bytes_out as f64 / report.model_bytes_f32.max(1) as f64,
            report.bytes_in,
            report.bytes_out,
            report.tensors,
            report.max_abs_change,
            report.max_rel_change,
            if report.kept_f32.is_empty() {
                String::new()
            } else {
                format!("; kept in f32 (out of range): {}", report.kept_f32.join(", "))
            }
        );
    }
    Ok(())
}

pub fn export(a: &HalfArgs) -> Result<ExportReport> {
    let same = match (a.model.canonicalize(), a.out.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    };
    if same {
        return Err(Error::invalid(format!(
            "--out {} is the model itself: write the export to another file",
            a.out.display()
        )));
    }
    check_overwrite(&a.out, FileKind::Safetensors, a.force, "--out")?;
    // Through the model loader first: what is exported is a model our planner runs, with
    // its header, config and tensors checked.
    load_model(&a.model)?;
    let ck = Checkpoint::load(&a.model)
        .map_err(|e| Error::checkpoint(&a.model, format!("cannot read the model: {e}")))?;
    let dtype = a.weights.dtype();
    let mut tensors: BTreeMap<String, Tensor> = BTreeMap::new();
    let (mut kept_f32, mut max_abs, mut max_rel) = (Vec::new(), 0f64, 0f64);
    let bytes = |t: &Tensor| (t.numel() * t.dtype().size_in_bytes()) as u64;
    let model_bytes_f32: u64 = ck.model.iter().map(|(_, t)| bytes(t)).sum();
    for (name, t) in ck.model.iter() {
        if t.dtype() != DType::F32 {
            tensors.insert(name.clone(), t.clone());
            continue;
        }
        let half = t.to_dtype(dtype);
        let (w, r) = (t.to_vec_f64(), half.to_vec_f64());
        if w.iter().any(|v| !v.is_finite()) {
            return Err(Error::checkpoint(
                &a.model,
                format!(
                    "{name} holds NaN or infinite weights: the model is corrupt, nothing exported"
                ),
            ));
        }
        if r.iter().any(|r| !r.is_finite()) {
            kept_f32.push(name.clone());
            tensors.insert(name.clone(), t.clone());
            continue;
        }
        for (w, r) in w.iter().zip(&r) {
            let d = (w - r).abs();
            max_abs = max_abs.max(d);
            if *w != 0.0 {
                max_rel = max_rel.max(d / w.abs());
            }
        }
        tensors.insert(name.clone(), half);
    }
    let mut meta = ck.metadata.clone();
    meta.insert("weights".into(), a.weights.name().into());
    meta.insert(
        "exported_from".into(),
        a.model
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
    );
    humain_nn::safetensors::save(&a.out, &tensors, &meta)
        .map_err(|e| Error::checkpoint(&a.out, format!("cannot write the export: {e}")))?;
    // And back through the loader: the export must load as the model did.
    load_model(&a.out)?;
    let size = |p: &PathBuf| {
        std::fs::metadata(p)
            .map(|m| m.len())
            .map_err(|e| Error::io(p, e))
    };
    Ok(ExportReport {
        weights: a.weights.name(),
        tensors: tensors.len(),
        kept_f32,
        bytes_in: size(&a.model)?,
        bytes_out: size(&a.out)?,
        model_bytes_f32,
        model_bytes_out: tensors.values().map(bytes).sum(),
        max_abs_change: max_abs,
        max_rel_change: max_rel,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::bundle::student_metadata;
    use crate::model::{ModelConfig, Student};
    use crate::plan::Planner;
    use humain_nn::checkpoint::{save_checkpoint, SaveOptions};
    use humain_nn::{Init, ModuleExt};
    use humain_tensor::Rng;

    /// A fresh directory of this test's own (the ONNX export's tests use it too).
    pub(crate) fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("humain-export-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn save_student(path: &std::path::Path, edit: impl Fn(&Student)) {
        save_student_of(path, &ModelConfig::tiny(), edit)
    }

    /// A student of `c` saved as a checkpoint, after `edit` (to its weights).
    pub(crate) fn save_student_of(
        path: &std::path::Path,
        c: &ModelConfig,
        edit: impl Fn(&Student),
    ) {
        let c = c.clone();
        let s = Student::new(&c, &mut Init::f32(11)).unwrap();
        edit(&s);
        let opts = SaveOptions {
            metadata: student_metadata(&c, 1.0),
            ..Default::default()
        };
        save_checkpoint(path, &s, &opts).unwrap();
    }

    fn plan(path: &std::path::Path) -> Vec<[f32; 2]> {
        let mut p = Planner::from_checkpoint(path).unwrap();
        let s = p.image_size();
        let mut rng = Rng::new(2);
        for _ in 0..p.frames_needed() {
            p.push_frame(&rng.uniform_tensor(&[3, s, s], -2.0, 2.0, DType::F32))
                .unwrap();
        }
        p.plan([2.0, 0.5]).unwrap()
    }

    fn args(model: &std::path::Path, out: &std::path::Path, w: HalfWeights) -> HalfArgs {
        HalfArgs {
            model: model.to_path_buf(),
            out: out.to_path_buf(),
            weights: w,
            force: false,
            json: false,
        }
    }

    #[test]
    fn an_export_is_half_the_size_and_plans_as_the_original_does() {
        let d = scratch("roundtrip");
        let m = d.join("student.safetensors");
        save_student(&m, |_| {});
        let want = plan(&m);
        for (w, tol) in [(HalfWeights::F16, 2e-3), (HalfWeights::Bf16, 2e-2)] {
            let out = d.join(format!("student.{}.safetensors", w.name()));
            let r = export(&args(&m, &out, w)).unwrap();
            // Half, but for the few f64 buffers (BatchNorm's step counters), kept as they
            // are.
            let ratio = r.model_bytes_out as f64 / r.model_bytes_f32 as f64;
            assert!((0.5..0.501).contains(&ratio), "{ratio} {r:?}");
            assert!(r.kept_f32.is_empty(), "{r:?}");
            assert!(r.max_abs_change > 0.0, "the weights were rounded: {r:?}");
            let file = Checkpoint::load(&out).unwrap();
            assert_eq!(file.metadata["weights"], w.name());
            assert!(file
                .model
                .iter()
                .all(|(_, t)| t.dtype() == w.dtype() || t.dtype() == DType::F64));
            let got = plan(&out);
            let worst = got
                .iter()
                .zip(&want)
                .flat_map(|(g, w)| [(g[0] - w[0]).abs(), (g[1] - w[1]).abs()])
                .fold(0f32, f32::max);
            assert!(worst < tol, "{}: {worst}", w.name());
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn out_of_range_weights_stay_f32_and_corrupt_ones_are_refused() {
        let d = scratch("range");
        let m = d.join("big.safetensors");
        let first = |s: &Student| s.entries()[0].1.clone();
        // 1e5 is past f16's 65504.
        save_student(&m, |s| {
            let v = first(s);
            v.set_value(humain_tensor::Tensor::full(v.shape(), 1e5, DType::F32))
                .unwrap();
        });
        let r = export(&args(&m, &d.join("o.safetensors"), HalfWeights::F16)).unwrap();
        assert_eq!(r.kept_f32.len(), 1, "{r:?}");
        // bf16 has f32's range.
        let r = export(&args(&m, &d.join("b.safetensors"), HalfWeights::Bf16)).unwrap();
        assert!(r.kept_f32.is_empty(), "{r:?}");

        let bad = d.join("nan.safetensors");
        save_student(&bad, |s| {
            let v = first(s);
            v.set_value(humain_tensor::Tensor::full(v.shape(), f64::NAN, DType::F32))
                .unwrap();
        });
        let out = d.join("nan.f16.safetensors");
        let e = export(&args(&bad, &out, HalfWeights::F16))
            .unwrap_err()
            .to_string();
        assert!(e.contains("NaN or infinite"), "{e}");
        assert!(!out.exists());

        let before = std::fs::read(&m).unwrap();
        let e = export(&args(&m, &m, HalfWeights::F16))
            .unwrap_err()
            .to_string();
        assert!(e.contains("is the model itself"), "{e}");
        assert_eq!(std::fs::read(&m).unwrap(), before);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
