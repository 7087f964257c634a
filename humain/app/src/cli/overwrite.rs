//! What a command may write over: a file it is about to write that already exists must be
//! of the kind it writes (a checkpoint over a checkpoint, a PNG over a PNG, a score table
//! over a score table), unless `--force` says otherwise. So `data show --out
//! model.safetensors` cannot turn a checkpoint into a picture, nor `train --out
//! data/manifest.json` a dataset into a checkpoint.

use crate::{Error, Result};
use std::io::Read;
use std::path::Path;

/// The kinds of file the commands write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileKind {
    Png,
    Safetensors,
    /// `humain eval --per-sample`'s CSV.
    ScoresCsv,
    /// An ONNX model (`humain export onnx`).
    Onnx,
}

impl FileKind {
    fn name(self) -> &'static str {
        match self {
            FileKind::Png => "a PNG image",
            FileKind::Safetensors => "a safetensors checkpoint",
            FileKind::ScoresCsv => "a per-sample score table",
            FileKind::Onnx => "an ONNX model",
        }
    }
    /// Whether the first bytes of a file are of this kind.
    fn matches(self, head: &[u8]) -> bool {
        match self {
            FileKind::Png => head.starts_with(b"\x89PNG\r\n\x1a\n"),
            // An 8-byte little-endian header length, then the JSON header.
            FileKind::Safetensors => head.len() >= 9 && head[8] == b'{',
            FileKind::ScoresCsv => head.starts_with(b"method,sample,"),
            // A ModelProto's first field: ir_version (field 1, a varint), as we write it.
            FileKind::Onnx => head.first() == Some(&0x08),
        }
    }
}

/// Refuses to write `kind` to `path` over an existing file of another kind (or a
/// directory), unless `force`. A missing file, or one of the same kind, passes.
pub fn check_overwrite(path: &Path, kind: FileKind, force: bool, option: &str) -> Result<()> {
    let md = match std::fs::metadata(path) {
        Ok(md) => md,
        Err(_) => return Ok(()),
    };
    if md.is_dir() {
        return Err(Error::invalid(format!(
            "{option} {} is a directory; give a file path",
            path.display()
        )));
    }
    if force {
        return Ok(());
    }
    // A pipe, a socket or a device is no file of any kind this writes, and opening a pipe
    // to look at its first bytes would block until something writes to it.
    if !md.is_file() {
        return Err(Error::invalid(format!(
            "{option} {} exists and is not a regular file (a device, a pipe or a socket): refusing to write over it (--force to replace it)",
            path.display()
        )));
    }
    let mut head = [0u8; 16];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut head))
        .unwrap_or(0);
    if md.len() == 0 || kind.matches(&head[..n]) {
        return Ok(());
    }
    Err(Error::invalid(format!(
        "{option} {} exists and is not {}: refusing to write over it (--force to replace it)",
        path.display(),
        kind.name()
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_file_of_the_same_kind_is_written_over_without_force() {
        let dir = std::env::temp_dir().join(format!("humain-overwrite-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join("a.png");
        let ckpt = dir.join("m.safetensors");
        let csv = dir.join("s.csv");
        let text = dir.join("manifest.json");
        std::fs::write(&png, b"\x89PNG\r\n\x1a\n....").unwrap();
        std::fs::write(&ckpt, b"\x10\0\0\0\0\0\0\0{\"a\":1}").unwrap();
        std::fs::write(&csv, b"method,sample,ade\n").unwrap();
        std::fs::write(&text, b"{\"format\": \"humain-dataset\"}").unwrap();
        let ok = |p: &Path, k| check_overwrite(p, k, false, "--out").is_ok();
        assert!(ok(&png, FileKind::Png) && ok(&ckpt, FileKind::Safetensors));
        assert!(ok(&csv, FileKind::ScoresCsv) && ok(&dir.join("new.png"), FileKind::Png));
        let e = check_overwrite(&ckpt, FileKind::Png, false, "--out")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("m.safetensors exists and is not a PNG image") && e.contains("--force"),
            "{e}"
        );
        assert!(!ok(&text, FileKind::Safetensors) && !ok(&png, FileKind::ScoresCsv));
        assert!(check_overwrite(&text, FileKind::Safetensors, true, "--out").is_ok());
        let e = check_overwrite(&dir, FileKind::Png, true, "--out")
            .unwrap_err()
            .to_string();
        assert!(e.contains("is a directory"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_pipe_or_a_device_is_refused_without_being_opened() {
        let dir =
            std::env::temp_dir().join(format!("humain-overwrite-fifo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("m.last.safetensors");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .is_ok_and(|s| s.success());
        let mut specials = vec![];
        if made {
            specials.push(fifo);
        }
        if Path::new("/dev/zero").exists() {
            specials.push(Path::new("/dev/zero").to_path_buf());
        }
        for p in specials {
            // Opening the FIFO to read its first bytes would block this test for ever.
            let e = check_overwrite(&p, FileKind::Safetensors, false, "--out")
                .unwrap_err()
                .to_string();
            assert!(e.contains("is not a regular file"), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
