//! The compressed chunks of ROS 1 bags (`compression=lz4` and `compression=bz2`), decoded by
//! well-kept pure-Rust crates: `lz4_flex` (the LZ4 frame format roslz4 writes: linked or
//! independent blocks, block and content checksums, concatenated frames) and `bzip2` on its
//! pure-Rust backend (`libbz2-rs-sys`; concatenated streams, every block's CRC checked).
//!
//! The one rule of our own: the output is capped at a limit the caller gives (the chunk's
//! declared uncompressed size), and reading stops one byte past it, so a small hostile
//! input cannot expand without bound (a decompression bomb costs `limit` bytes at most).

use std::io::Read;

/// Appends what `dec` decodes to `out`, which may hold at most `limit` bytes in all; more
/// than that is an error naming `what`.
fn read_capped(
    mut dec: impl Read,
    out: &mut Vec<u8>,
    limit: usize,
    what: &str,
) -> Result<(), String> {
    let left = limit.saturating_sub(out.len());
    out.reserve(left.min(1 << 26));
    (&mut dec)
        .take(left as u64 + 1)
        .read_to_end(out)
        .map_err(|e| format!("{what}: {e}"))?;
    if out.len() > limit {
        return Err(format!(
            "{what}: the data decompresses to more than the {limit} bytes declared"
        ));
    }
    Ok(())
}

/// The magic number that starts every LZ4 frame (skippable frames are refused).
const LZ4_MAGIC: [u8; 4] = 0x184D_2204u32.to_le_bytes();

/// Decompresses `data` (one or more LZ4 frames), producing at most `limit` bytes.
///
/// `lz4_flex`'s decoder reads one frame and stops, so the frames are walked here: each must
/// start with the magic number, and the decoder reads exactly its frame from the slice.
pub fn lz4_frames(data: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    let mut rest = data;
    let mut out = Vec::new();
    loop {
        if rest.len() < 4 || rest[..4] != LZ4_MAGIC {
            let at = data.len() - rest.len();
            return Err(format!("lz4: no frame magic at byte {at}"));
        }
        read_capped(
            lz4_flex::frame::FrameDecoder::new(&mut rest),
            &mut out,
            limit,
            "lz4",
        )?;
        if rest.is_empty() {
            return Ok(out);
        }
    }
}

/// Decompresses `data` (one or more concatenated bzip2 streams), producing at most `limit`
/// bytes.
pub fn bz2_streams(data: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    if data.is_empty() {
        return Err("bz2: no stream".into());
    }
    let mut out = Vec::new();
    read_capped(
        bzip2::read::MultiBzDecoder::new(data),
        &mut out,
        limit,
        "bz2",
    )?;
    Ok(out)
}

/// `data` as an LZ4 frame (independent blocks, content checksum): what a bag writer puts in
/// an `lz4` chunk.
pub fn lz4_frame_of(data: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let info = lz4_flex::frame::FrameInfo::new().content_checksum(true);
    let mut enc = lz4_flex::frame::FrameEncoder::with_frame_info(info, Vec::new());
    enc.write_all(data).expect("writing to memory");
    enc.finish().expect("writing to memory")
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn fixture(name: &str) -> Vec<u8> {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/import")
            .join(name);
        std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }

    /// The payload of make_lz4.py, and the start of make_bz2.py's.
    fn lines() -> Vec<u8> {
        (0..1300)
            .flat_map(|i| {
                format!(
                    "line {i}: the robot keeps to the right of pedestrian {}\n",
                    i % 7
                )
                .into_bytes()
            })
            .collect()
    }

    /// The payload of make_bz2.py.
    fn bz2_payload() -> Vec<u8> {
        let mut v = lines();
        v.extend(std::iter::repeat_n(b'z', 1000)); // long runs (RLE1 and RUNA/RUNB)
        v.extend((0..=255u8).cycle().take(3000)); // every byte value
        v
    }

    #[test]
    fn python_lz4_frames_decode_and_a_smaller_limit_is_an_error() {
        let want = lines();
        for name in ["lz4_linked.lz4", "lz4_independent.lz4"] {
            assert_eq!(
                lz4_frames(&fixture(name), want.len()).unwrap(),
                want,
                "{name}"
            );
            let e = lz4_frames(&fixture(name), want.len() - 1).unwrap_err();
            assert!(e.contains("more than the"), "{e}");
        }
    }

    #[test]
    fn our_frames_round_trip_and_concatenate() {
        let data = lines();
        let f = lz4_frame_of(&data);
        assert!(
            f.len() < data.len() / 2,
            "compressed: {} of {}",
            f.len(),
            data.len()
        );
        assert_eq!(lz4_frames(&f, data.len()).unwrap(), data);
        assert_eq!(lz4_frames(&lz4_frame_of(b""), 0).unwrap(), b"");
        let mut two = lz4_frame_of(b"ab");
        two.extend(lz4_frame_of(b"cd"));
        assert_eq!(lz4_frames(&two, 4).unwrap(), b"abcd");
    }

    #[test]
    fn corrupt_lz4_is_an_error() {
        let f = fixture("lz4_linked.lz4");
        let n = lines().len();
        let mut b = f.clone();
        let last = b.len() - 1;
        b[last] ^= 1; // the content checksum
        assert!(lz4_frames(&b, n).is_err());
        assert!(lz4_frames(&f[..f.len() / 2], n).is_err(), "truncated");
        let mut b = f.clone();
        b[4] ^= 0x08; // the frame descriptor, under its header checksum
        assert!(lz4_frames(&b, n).is_err());
        assert!(lz4_frames(b"\0\0\0\0", n).is_err(), "bad magic");
        assert!(lz4_frames(b"", n).is_err());
    }

    #[test]
    fn python_bz2_streams_decode_and_a_smaller_limit_is_an_error() {
        for (name, copies) in [("bz2_level9.bz2", 1), ("bz2_level1.bz2", 2)] {
            let want = bz2_payload().repeat(copies);
            let got = bz2_streams(&fixture(name), want.len()).unwrap();
            assert_eq!(got, want, "{name}");
            let e = bz2_streams(&fixture(name), want.len() - 1).unwrap_err();
            assert!(e.contains("more than the"), "{e}");
        }
        assert_eq!(bz2_streams(&fixture("bz2_empty.bz2"), 0).unwrap(), b"");
    }

    #[test]
    fn corrupt_bz2_is_an_error() {
        let f = fixture("bz2_level9.bz2");
        let n = bz2_payload().len();
        assert!(bz2_streams(&f[..f.len() / 2], n).is_err(), "truncated");
        let mut b = f.clone();
        b[100] ^= 0x10;
        assert!(
            bz2_streams(&b, n).is_err(),
            "a flipped bit fails the block CRC"
        );
        assert!(bz2_streams(b"BZh0", n).is_err(), "bad header");
        assert!(bz2_streams(b"", n).is_err());
    }

    #[test]
    fn a_bomb_costs_the_limit_at_most() {
        let zeros = vec![0u8; 8 << 20];
        let f = lz4_frame_of(&zeros);
        assert!(f.len() < 64 << 10, "8 MiB of zeros in {} bytes", f.len());
        let e = lz4_frames(&f, 1 << 16).unwrap_err();
        assert!(e.contains("more than the 65536 bytes"), "{e}");
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(256),
            ..ProptestConfig::default()
        })]

        #[test]
        fn corrupted_lz4_never_panics(
            which in 0usize..2,
            edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        ) {
            let mut b = fixture(["lz4_linked.lz4", "lz4_independent.lz4"][which]);
            for (at, byte) in edits {
                let n = b.len();
                b[at % n] = byte;
            }
            let _ = lz4_frames(&b, 100_000);
        }

        #[test]
        fn random_lz4_never_panics(b in proptest::collection::vec(any::<u8>(), 0..200)) {
            let mut s = 0x184D_2204u32.to_le_bytes().to_vec();
            s.extend(b);
            let _ = lz4_frames(&s, 10_000);
        }

        #[test]
        fn corrupted_bz2_never_panics(
            edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        ) {
            let mut b = fixture("bz2_level1.bz2");
            for (at, byte) in edits {
                let n = b.len();
                b[at % n] = byte;
            }
            let _ = bz2_streams(&b, 400_000);
        }

        #[test]
        fn random_bz2_never_panics(b in proptest::collection::vec(any::<u8>(), 0..200)) {
            let mut s = b"BZh9".to_vec();
            s.extend(b);
            let _ = bz2_streams(&s, 100_000);
        }
    }
}
