//! Bounded reads of the small files every side of the project opens (configs, text, pickles,
//! images): only regular files, at most a given size, so a device or an endless file is
//! refused instead of read until memory runs out. Here rather than in `import`, so that an
//! edge build without the importers still has them.

/// The largest text or pickle file read (configs, tracks, sidecars, trajectory pickles),
/// and the largest source image: far above real ones.
pub const MAX_TEXT_BYTES: u64 = 1 << 30;
pub const MAX_IMAGE_BYTES: u64 = 64 << 20;

/// A regular file of at most `max` bytes (`humain_safetensors::read_regular_file`).
pub fn read_bytes(path: &std::path::Path, max: u64) -> std::io::Result<Vec<u8>> {
    humain_safetensors::read_regular_file(path, max)
}

/// Reads exactly `buf.len()` bytes at offset `at`, without moving a shared cursor (pread
/// on Unix): the episode reader and the training caches read parts of files this way.
pub fn read_exact_at(f: &std::fs::File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    #[cfg(unix)]
    return std::os::unix::fs::FileExt::read_exact_at(f, buf, at);
    #[cfg(not(unix))]
    {
        use std::io::{Read, Seek, SeekFrom};
        let mut f = f;
        f.seek(SeekFrom::Start(at))?;
        f.read_exact(buf)
    }
}

/// Writes all of `buf` at offset `at` (pwrite on Unix).
pub fn write_all_at(f: &std::fs::File, buf: &[u8], at: u64) -> std::io::Result<()> {
    #[cfg(unix)]
    return std::os::unix::fs::FileExt::write_all_at(f, buf, at);
    #[cfg(not(unix))]
    {
        use std::io::{Seek, SeekFrom, Write};
        let mut f = f;
        f.seek(SeekFrom::Start(at))?;
        f.write_all(buf)
    }
}

/// A regular file of at most `max` bytes, as UTF-8 text.
pub fn read_text(path: &std::path::Path, max: u64) -> std::io::Result<String> {
    let bytes = humain_safetensors::read_regular_file(path, max)?;
    String::from_utf8(bytes).map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}
