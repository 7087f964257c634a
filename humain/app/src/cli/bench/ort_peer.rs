//! ONNX Runtime as the peer of `humain bench infer --onnx-runtime PYTHON`: the benchmark's
//! own student (the same weights we time) is exported to ONNX, whole and for streaming, and
//! `peers/ort_peer.py` times ONNX Runtime on it in a child process with the same threads,
//! runs and warm-up. Its JSON comes back beside ours, and the ratios are ours / theirs.

use crate::model::Student;
use crate::onnx;
use crate::{Error, Result};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The peer's script, carried in the binary so that it runs from any directory.
const SCRIPT: &str = include_str!("../../../peers/ort_peer.py");

/// A scratch directory removed when dropped.
struct Scratch(PathBuf);
impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes `s` as student.onnx, student.encoder.onnx and student.fusion.onnx in `dir`.
fn write_models(s: &Student, dir: &Path) -> Result<()> {
    for streaming in [false, true] {
        for (part, g) in onnx::graphs(onnx::Exportable::Student(s), streaming)? {
            let name = match part {
                onnx::Part::Whole => "student.onnx".to_string(),
                p => format!("student.{}.onnx", p.name()),
            };
            let path = dir.join(name);
            let bytes = g.into_model("humain_student_bench", "bench", &[]);
            std::fs::write(&path, bytes).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}

/// ONNX Runtime's timings (the peer script's JSON).
pub fn time_student(
    python: &Path,
    s: &Student,
    batch: usize,
    threads: usize,
    runs: usize,
    warmup: usize,
) -> Result<Value> {
    let dir = std::env::temp_dir().join(format!("humain-ort-peer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let scratch = Scratch(dir);
    write_models(s, &scratch.0)?;
    let script = scratch.0.join("ort_peer.py");
    std::fs::write(&script, SCRIPT).map_err(|e| Error::io(&script, e))?;
    let out = Command::new(python)
        .arg(&script)
        .args(["--dir", &scratch.0.to_string_lossy()])
        .args(["--threads", &threads.to_string()])
        .args(["--runs", &runs.to_string()])
        .args(["--warmup", &warmup.to_string()])
        .args(["--batch", &batch.to_string()])
        .output()
        .map_err(|e| {
            Error::invalid(format!(
                "--onnx-runtime {}: cannot run it: {e}",
                python.display()
            ))
        })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("no message");
        return Err(Error::invalid(format!(
            "--onnx-runtime {}: the ONNX Runtime peer failed ({last}); it needs numpy and onnxruntime (pip install numpy onnxruntime)",
            python.display()
        )));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| {
        Error::invalid(format!(
            "--onnx-runtime {}: the peer printed no JSON ({e})",
            python.display()
        ))
    })
}
