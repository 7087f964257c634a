//! A decoder of the LZ4 frame format, as rosbag's `lz4` chunk compression (roslz4) writes it.
//!
//! Written from the LZ4 frame and block format descriptions (lz4_Frame_format.md,
//! lz4_Block_format.md). Supports linked and independent blocks, stored (uncompressed)
//! blocks, optional content size, block checksums and content checksum (all checksums are
//! verified with our own xxHash32), and several concatenated frames. Dictionaries and
//! skippable frames are refused. The output is capped at a limit given by the caller (the
//! chunk's declared uncompressed size), so a small hostile input cannot expand without
//! bound.

const MAGIC: u32 = 0x184D_2204;

/// Decompress `data` (one or more LZ4 frames), producing at most `limit` bytes.
pub fn decompress_frames(data: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(limit.min(1 << 26));
    let mut p = 0usize;
    loop {
        p = frame(data, p, &mut out, limit)?;
        if p == data.len() {
            return Ok(out);
        }
    }
}

fn get<'a>(data: &'a [u8], p: usize, n: usize, what: &str) -> Result<&'a [u8], String> {
    if n > data.len().saturating_sub(p) {
        return Err(format!("lz4: truncated {what} at byte {p}"));
    }
    Ok(&data[p..p + n])
}

fn u32_at(data: &[u8], p: usize, what: &str) -> Result<u32, String> {
    Ok(u32::from_le_bytes(
        get(data, p, 4, what)?.try_into().unwrap(),
    ))
}

/// Decode one frame starting at `p`; returns the position after it.
fn frame(data: &[u8], mut p: usize, out: &mut Vec<u8>, limit: usize) -> Result<usize, String> {
    let magic = u32_at(data, p, "frame magic")?;
    if magic != MAGIC {
        return Err(format!("lz4: bad frame magic 0x{magic:08x} at byte {p}"));
    }
    p += 4;
    let desc_start = p;
    let d = get(data, p, 2, "frame descriptor")?;
    let (flg, bd) = (d[0], d[1]);
    p += 2;
    if flg >> 6 != 1 {
        return Err(format!("lz4: unsupported frame version {}", flg >> 6));
    }
    if flg & 0x02 != 0 || bd & 0x8f != 0 {
        return Err("lz4: reserved bits set in the frame descriptor".into());
    }
    let block_checksum = flg & 0x10 != 0;
    let has_size = flg & 0x08 != 0;
    let content_checksum = flg & 0x04 != 0;
    if flg & 0x01 != 0 {
        return Err("lz4: frames with a dictionary are not supported".into());
    }
    let max_block = match (bd >> 4) & 7 {
        4 => 64 << 10,
        5 => 256 << 10,
        6 => 1 << 20,
        7 => 4 << 20,
        m => return Err(format!("lz4: bad block maximum size code {m}")),
    };
    let mut content_size = None;
    if has_size {
        let b = get(data, p, 8, "content size")?;
        content_size = Some(u64::from_le_bytes(b.try_into().unwrap()));
        p += 8;
    }
    let hc = get(data, p, 1, "header checksum")?[0];
    let want = ((xxh32(&data[desc_start..p], 0) >> 8) & 0xff) as u8;
    if hc != want {
        return Err(format!("lz4: frame header checksum mismatch at byte {p}"));
    }
    p += 1;
    let frame_out_start = out.len();
    loop {
        let word = u32_at(data, p, "block size")?;
        p += 4;
        if word == 0 {
            break;
        }
        let stored = word & 0x8000_0000 != 0;
        let size = (word & 0x7fff_ffff) as usize;
        if size > max_block {
            return Err(format!(
                "lz4: block of {size} bytes exceeds the frame's maximum {max_block}"
            ));
        }
        let block = get(data, p, size, "block")?;
        let block_at = p;
        p += size;
        if block_checksum {
            let c = u32_at(data, p, "block checksum")?;
            if c != xxh32(block, 0) {
                return Err(format!(
                    "lz4: block checksum mismatch (block at byte {block_at})"
                ));
            }
            p += 4;
        }
        if stored {
            if block.len() > limit - out.len() {
                return Err(format!("lz4: output exceeds the declared {limit} bytes"));
            }
            out.extend_from_slice(block);
        } else {
            decode_block(block, out, limit)
                .map_err(|e| format!("{e} (block at byte {block_at})"))?;
        }
    }
    if let Some(n) = content_size {
        if (out.len() - frame_out_start) as u64 != n {
            return Err(format!(
                "lz4: frame says {n} bytes of content, decoded {}",
                out.len() - frame_out_start
            ));
        }
    }
    if content_checksum {
        let c = u32_at(data, p, "content checksum")?;
        if c != xxh32(&out[frame_out_start..], 0) {
            return Err("lz4: content checksum mismatch".into());
        }
        p += 4;
    }
    Ok(p)
}

/// Decode one compressed block, appending to `out` (earlier output is the window that
/// matches of linked blocks may refer to).
fn decode_block(b: &[u8], out: &mut Vec<u8>, limit: usize) -> Result<(), String> {
    let mut p = 0usize;
    let len_ext = |p: &mut usize, mut n: usize| -> Result<usize, String> {
        if n == 15 {
            loop {
                let x = *b.get(*p).ok_or("lz4: block ends inside a length")?;
                *p += 1;
                n += x as usize;
                if x != 255 {
                    break;
                }
            }
        }
        Ok(n)
    };
    while p < b.len() {
        let token = b[p];
        p += 1;
        let lit = len_ext(&mut p, (token >> 4) as usize)?;
        if lit > b.len() - p {
            return Err("lz4: literals run past the end of the block".into());
        }
        if lit > limit - out.len() {
            return Err(format!("lz4: output exceeds the declared {limit} bytes"));
        }
        out.extend_from_slice(&b[p..p + lit]);
        p += lit;
        if p == b.len() {
            break; // the last sequence has literals only
        }
        if b.len() - p < 2 {
            return Err("lz4: block ends inside a match offset".into());
        }
        let offset = u16::from_le_bytes([b[p], b[p + 1]]) as usize;
        p += 2;
        if offset == 0 || offset > out.len() {
            return Err(format!(
                "lz4: match offset {offset} reaches before the start of the output"
            ));
        }
        let mlen = len_ext(&mut p, (token & 15) as usize)? + 4;
        if mlen > limit - out.len() {
            return Err(format!("lz4: output exceeds the declared {limit} bytes"));
        }
        let start = out.len() - offset;
        if offset >= mlen {
            out.extend_from_within(start..start + mlen);
        } else {
            for k in 0..mlen {
                let c = out[start + k];
                out.push(c);
            }
        }
    }
    Ok(())
}

const P1: u32 = 2_654_435_761;
const P2: u32 = 2_246_822_519;
const P3: u32 = 3_266_489_917;
const P4: u32 = 668_265_263;
const P5: u32 = 374_761_393;

/// xxHash32 of `data`.
pub fn xxh32(data: &[u8], seed: u32) -> u32 {
    let lane = |b: &[u8]| u32::from_le_bytes(b[..4].try_into().unwrap());
    let round = |v: u32, x: u32| {
        v.wrapping_add(x.wrapping_mul(P2))
            .rotate_left(13)
            .wrapping_mul(P1)
    };
    let mut rest = data;
    let mut h = if data.len() >= 16 {
        let mut v = [
            seed.wrapping_add(P1).wrapping_add(P2),
            seed.wrapping_add(P2),
            seed,
            seed.wrapping_sub(P1),
        ];
        while rest.len() >= 16 {
            for (k, vk) in v.iter_mut().enumerate() {
                *vk = round(*vk, lane(&rest[4 * k..]));
            }
            rest = &rest[16..];
        }
        v[0].rotate_left(1)
            .wrapping_add(v[1].rotate_left(7))
            .wrapping_add(v[2].rotate_left(12))
            .wrapping_add(v[3].rotate_left(18))
    } else {
        seed.wrapping_add(P5)
    };
    h = h.wrapping_add(data.len() as u32);
    while rest.len() >= 4 {
        h = h
            .wrapping_add(lane(rest).wrapping_mul(P3))
            .rotate_left(17)
            .wrapping_mul(P4);
        rest = &rest[4..];
    }
    for &c in rest {
        h = h
            .wrapping_add((c as u32).wrapping_mul(P5))
            .rotate_left(11)
            .wrapping_mul(P1);
    }
    h ^= h >> 15;
    h = h.wrapping_mul(P2);
    h ^= h >> 13;
    h = h.wrapping_mul(P3);
    h ^= h >> 16;
    h
}

/// An LZ4 frame of stored (uncompressed) blocks: valid LZ4 that any decoder reads. Used by
/// tests and by tools that must write an `lz4` chunk without a compressor.
pub fn frame_stored(data: &[u8]) -> Vec<u8> {
    let mut out = MAGIC.to_le_bytes().to_vec();
    let desc = [0x40 | 0x20 | 0x04, 0x40]; // version 1, independent, content checksum; 64 KB
    out.extend(desc);
    out.push(((xxh32(&desc, 0) >> 8) & 0xff) as u8);
    for block in data.chunks(64 << 10) {
        out.extend((block.len() as u32 | 0x8000_0000).to_le_bytes());
        out.extend(block);
    }
    out.extend(0u32.to_le_bytes());
    out.extend(xxh32(data, 0).to_le_bytes());
    out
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

    /// The payload of make_lz4.py.
    fn payload() -> Vec<u8> {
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

    #[test]
    fn xxh32_known_values() {
        // Reference values of the xxHash32 specification's test vectors.
        assert_eq!(xxh32(b"", 0), 0x02CC_5D05);
        assert_eq!(xxh32(b"a", 0), 0x550D_7456);
        assert_eq!(xxh32(b"abc", 0), 0x32D1_53FF);
        assert_eq!(
            xxh32(b"Nobody inspects the spammish repetition", 0),
            0xE229_3B2F
        );
    }

    #[test]
    fn python_lz4_frames() {
        let want = payload();
        for name in ["lz4_linked.lz4", "lz4_independent.lz4"] {
            let got = decompress_frames(&fixture(name), want.len()).unwrap();
            assert_eq!(got, want, "{name}");
            // A limit below the real size is an error, not a bigger allocation.
            let e = decompress_frames(&fixture(name), want.len() - 1).unwrap_err();
            assert!(e.contains("exceeds"), "{e}");
        }
    }

    #[test]
    fn stored_frames_round_trip() {
        let data = payload();
        assert_eq!(
            decompress_frames(&frame_stored(&data), data.len()).unwrap(),
            data
        );
        assert_eq!(decompress_frames(&frame_stored(b""), 0).unwrap(), b"");
        let mut two = frame_stored(b"ab");
        two.extend(frame_stored(b"cd"));
        assert_eq!(decompress_frames(&two, 4).unwrap(), b"abcd");
    }

    #[test]
    fn corrupt_frames_are_errors() {
        let f = fixture("lz4_linked.lz4");
        let n = payload().len();
        let mut b = f.clone();
        let last = b.len() - 1;
        b[last] ^= 1;
        assert!(decompress_frames(&b, n)
            .unwrap_err()
            .contains("content checksum"));
        assert!(decompress_frames(&f[..f.len() / 2], n)
            .unwrap_err()
            .contains("truncated"));
        let mut b = f.clone();
        b[4] ^= 0x08;
        assert!(decompress_frames(&b, n)
            .unwrap_err()
            .contains("header checksum"));
        assert!(decompress_frames(b"\0\0\0\0", n)
            .unwrap_err()
            .contains("magic"));
    }

    proptest! {
        #[test]
        fn corrupted_frames_never_panic(
            which in 0usize..2,
            edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        ) {
            let mut b = fixture(["lz4_linked.lz4", "lz4_independent.lz4"][which]);
            for (at, byte) in edits {
                let n = b.len();
                b[at % n] = byte;
            }
            let _ = decompress_frames(&b, 100_000);
        }

        #[test]
        fn random_blocks_never_panic(b in proptest::collection::vec(any::<u8>(), 0..200)) {
            let mut out = Vec::new();
            let _ = decode_block(&b, &mut out, 10_000);
        }
    }
}
