//! Writing the dataset's files: its JSON (manifest, index) and its PNG frames.

use crate::{Error, Result};
use serde::Serialize;
use std::path::Path;

/// Makes `out` ready for a new dataset: refuses one that already holds a dataset (its
/// manifest), then creates it and its `episodes/` directory. The generator and the
/// importers both start here.
pub fn create_dataset_dir(out: &Path) -> Result<()> {
    if out.join(crate::format::MANIFEST_FILE).exists() {
        return Err(Error::invalid(format!(
            "{} already holds a dataset (manifest.json); remove it or choose another --out",
            out.display()
        )));
    }
    let episodes = out.join("episodes");
    std::fs::create_dir_all(&episodes).map_err(|e| Error::io(&episodes, e))
}

/// Writes `v` as pretty JSON with a trailing newline.
pub fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v)
        .map_err(|e| Error::format(path, format!("cannot serialise: {e}")))?;
    std::fs::write(path, s + "\n").map_err(|e| Error::io(path, e))
}

/// Writes an RGB8 PNG (encoded in memory, then written with one call).
pub fn write_png(path: &Path, rgb: &[u8], w: usize, h: usize) -> Result<()> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut bytes = Vec::with_capacity(w * h * 2);
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Sub)
        .write_image(rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::format(path, format!("cannot encode a {w}x{h} PNG: {e}")))?;
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}
