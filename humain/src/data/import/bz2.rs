//! A decoder of bzip2 streams, as rosbag's `bz2` chunk compression writes them.
//!
//! Written from descriptions of the bzip2 format (stream header `BZh1`-`BZh9`, blocks of
//! Huffman-coded MTF/RLE2 symbols over the Burrows-Wheeler transform of run-length (RLE1)
//! encoded data, end-of-stream marker). Block and stream CRCs are verified. Obsolete
//! "randomised" blocks are refused. Output is capped at a limit given by the caller (the
//! chunk's declared uncompressed size); every count read from the stream is checked before
//! it is used, so corrupt input is an error, never a panic.

const BLOCK_MAGIC: u64 = 0x3141_5926_5359;
const END_MAGIC: u64 = 0x1772_4538_5090;

struct Bits<'a> {
    data: &'a [u8],
    /// Position in bits.
    pos: usize,
}

impl Bits<'_> {
    fn bit(&mut self) -> Result<u32, String> {
        let byte = self.pos / 8;
        if byte >= self.data.len() {
            return Err("bz2: truncated stream".into());
        }
        let b = (self.data[byte] >> (7 - self.pos % 8)) & 1;
        self.pos += 1;
        Ok(b as u32)
    }

    fn bits(&mut self, n: u32) -> Result<u64, String> {
        let mut v = 0u64;
        for _ in 0..n {
            v = (v << 1) | self.bit()? as u64;
        }
        Ok(v)
    }

    /// The next 24 bits without consuming them (zeros past the end of the data).
    fn peek24(&self) -> u32 {
        let byte = self.pos / 8;
        let mut w = 0u32;
        for k in 0..4 {
            w = (w << 8) | *self.data.get(byte + k).unwrap_or(&0) as u32;
        }
        (w << (self.pos % 8)) >> 8
    }

    fn skip(&mut self, n: usize) -> Result<(), String> {
        if self.pos + n > self.data.len() * 8 {
            return Err("bz2: truncated stream".into());
        }
        self.pos += n;
        Ok(())
    }
}

fn crc_table() -> [u32; 256] {
    let mut t = [0u32; 256];
    for (i, e) in t.iter_mut().enumerate() {
        let mut c = (i as u32) << 24;
        for _ in 0..8 {
            c = if c & 0x8000_0000 != 0 {
                (c << 1) ^ 0x04C1_1DB7
            } else {
                c << 1
            };
        }
        *e = c;
    }
    t
}

/// Decompress `data` (one or more concatenated bzip2 streams), producing at most `limit`
/// bytes.
pub fn decompress(data: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    let crc = crc_table();
    let mut out = Vec::with_capacity(limit.min(1 << 26));
    let mut r = Bits { data, pos: 0 };
    loop {
        let start = r.pos / 8;
        let h = data
            .get(start..start + 4)
            .ok_or("bz2: truncated stream header")?;
        if &h[..3] != b"BZh" || !(b'1'..=b'9').contains(&h[3]) {
            return Err(format!("bz2: no stream header at byte {start}"));
        }
        let max_block = (h[3] - b'0') as usize * 100_000;
        r.pos += 32;
        let mut combined = 0u32;
        loop {
            let magic = r.bits(48)?;
            if magic == END_MAGIC {
                let want = r.bits(32)? as u32;
                if want != combined {
                    return Err("bz2: stream CRC mismatch".into());
                }
                r.pos = r.pos.div_ceil(8) * 8;
                break;
            }
            if magic != BLOCK_MAGIC {
                return Err(format!("bz2: bad block magic near byte {}", r.pos / 8));
            }
            let block_crc = r.bits(32)? as u32;
            let before = out.len();
            block(&mut r, max_block, &mut out, limit)?;
            let mut c = 0xffff_ffffu32;
            for &b in &out[before..] {
                c = (c << 8) ^ crc[((c >> 24) as u8 ^ b) as usize];
            }
            if !c != block_crc {
                return Err("bz2: block CRC mismatch".into());
            }
            combined = combined.rotate_left(1) ^ block_crc;
        }
        if r.pos / 8 >= data.len() {
            return Ok(out);
        }
    }
}

/// A canonical Huffman code of one table.
struct Code {
    /// Symbols ordered by (length, symbol).
    perm: Vec<u16>,
    /// Per length 1..=20: first code, count, index into `perm`.
    first: [u32; 21],
    count: [u32; 21],
    start: [u32; 21],
    min_len: usize,
}

impl Code {
    fn new(lens: &[u8]) -> Code {
        let mut count = [0u32; 21];
        for &l in lens {
            count[l as usize] += 1;
        }
        let mut perm = Vec::with_capacity(lens.len());
        for l in 1..=20u8 {
            for (s, &sl) in lens.iter().enumerate() {
                if sl == l {
                    perm.push(s as u16);
                }
            }
        }
        let (mut first, mut start) = ([0u32; 21], [0u32; 21]);
        let (mut code, mut idx) = (0u32, 0u32);
        for l in 1..=20 {
            first[l] = code;
            start[l] = idx;
            code = (code + count[l]) << 1;
            idx += count[l];
        }
        let min_len = (1..=20).find(|&l| count[l] > 0).unwrap_or(1);
        Code {
            perm,
            first,
            count,
            start,
            min_len,
        }
    }

    fn decode(&self, r: &mut Bits) -> Result<u16, String> {
        let v = r.peek24();
        for l in self.min_len..=20 {
            let code = v >> (24 - l);
            if code >= self.first[l] && code - self.first[l] < self.count[l] {
                r.skip(l)?;
                return Ok(self.perm[(self.start[l] + code - self.first[l]) as usize]);
            }
        }
        Err("bz2: invalid Huffman code".into())
    }
}

fn block(r: &mut Bits, max_block: usize, out: &mut Vec<u8>, limit: usize) -> Result<(), String> {
    if r.bit()? != 0 {
        return Err("bz2: randomised blocks (bzip2 < 0.9.5) are not supported".into());
    }
    let orig_ptr = r.bits(24)? as usize;
    // Symbol map: which byte values occur.
    let used16 = r.bits(16)?;
    let mut seq = Vec::with_capacity(256);
    for i in 0..16 {
        if used16 & (0x8000 >> i) != 0 {
            let u = r.bits(16)?;
            for j in 0..16 {
                if u & (0x8000 >> j) != 0 {
                    seq.push((i * 16 + j) as u8);
                }
            }
        }
    }
    if seq.is_empty() {
        return Err("bz2: block uses no symbols".into());
    }
    let alpha = seq.len() + 2;
    let n_groups = r.bits(3)? as usize;
    if !(2..=6).contains(&n_groups) {
        return Err(format!("bz2: {n_groups} Huffman tables (must be 2 to 6)"));
    }
    let n_sel = r.bits(15)? as usize;
    if n_sel == 0 {
        return Err("bz2: no selectors".into());
    }
    let mut mtf_groups: Vec<u8> = (0..n_groups as u8).collect();
    let mut selectors = Vec::with_capacity(n_sel);
    for _ in 0..n_sel {
        let mut j = 0usize;
        while r.bit()? == 1 {
            j += 1;
            if j >= n_groups {
                return Err("bz2: selector out of range".into());
            }
        }
        let g = mtf_groups.remove(j);
        mtf_groups.insert(0, g);
        selectors.push(g);
    }
    let mut codes = Vec::with_capacity(n_groups);
    for _ in 0..n_groups {
        let mut lens = vec![0u8; alpha];
        let mut cur = r.bits(5)? as i32;
        for l in lens.iter_mut() {
            loop {
                if !(1..=20).contains(&cur) {
                    return Err("bz2: Huffman code length out of range".into());
                }
                if r.bit()? == 0 {
                    break;
                }
                if r.bit()? == 0 {
                    cur += 1;
                } else {
                    cur -= 1;
                }
            }
            *l = cur as u8;
        }
        codes.push(Code::new(&lens));
    }
    // Symbols -> BWT last column.
    let eob = (alpha - 1) as u16;
    let mut mtf: Vec<u8> = seq.clone();
    let mut ll: Vec<u8> = Vec::new();
    let mut counts = [0u32; 256];
    let (mut sel_i, mut left) = (0usize, 0usize);
    let mut run: usize = 0;
    let mut run_weight: usize = 1;
    loop {
        if left == 0 {
            if sel_i >= selectors.len() {
                return Err("bz2: ran out of selectors".into());
            }
            sel_i += 1;
            left = 50;
        }
        left -= 1;
        let sym = codes[selectors[sel_i - 1] as usize].decode(r)?;
        if sym <= 1 {
            run += run_weight << sym;
            run_weight <<= 1;
            if run > max_block {
                return Err("bz2: run longer than the block".into());
            }
            continue;
        }
        if run > 0 {
            if ll.len() + run > max_block {
                return Err("bz2: block larger than its declared size".into());
            }
            let b = mtf[0];
            counts[b as usize] += run as u32;
            ll.resize(ll.len() + run, b);
            run = 0;
            run_weight = 1;
        }
        if sym == eob {
            break;
        }
        let idx = (sym - 1) as usize;
        if idx >= mtf.len() {
            return Err("bz2: MTF index out of range".into());
        }
        let b = mtf[idx];
        mtf.copy_within(0..idx, 1);
        mtf[0] = b;
        if ll.len() >= max_block {
            return Err("bz2: block larger than its declared size".into());
        }
        counts[b as usize] += 1;
        ll.push(b);
    }
    let n = ll.len();
    if orig_ptr >= n {
        return Err("bz2: BWT origin pointer outside the block".into());
    }
    // Inverse BWT: tt[k] = (source index << 8) | byte.
    let mut cf = [0u32; 256];
    let mut sum = 0u32;
    for (c, &k) in cf.iter_mut().zip(counts.iter()) {
        *c = sum;
        sum += k;
    }
    let mut tt: Vec<u32> = ll.iter().map(|&b| b as u32).collect();
    for i in 0..n {
        let b = (tt[i] & 0xff) as usize;
        let k = cf[b] as usize;
        tt[k] |= (i as u32) << 8;
        cf[b] += 1;
    }
    // Walk the permutation and undo RLE1 (4 equal bytes, then a count of more copies).
    let mut pos = (tt[orig_ptr] >> 8) as usize;
    let (mut last, mut same) = (None::<u8>, 0u32);
    for _ in 0..n {
        let v = tt[pos];
        let b = (v & 0xff) as u8;
        pos = (v >> 8) as usize;
        if same == 4 {
            if b as usize > limit - out.len() {
                return Err(format!("bz2: output exceeds the declared {limit} bytes"));
            }
            let c = last.unwrap();
            out.resize(out.len() + b as usize, c);
            same = 0;
            last = None;
            continue;
        }
        if last == Some(b) {
            same += 1;
        } else {
            last = Some(b);
            same = 1;
        }
        if out.len() >= limit {
            return Err(format!("bz2: output exceeds the declared {limit} bytes"));
        }
        out.push(b);
    }
    Ok(())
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

    /// The payload of make_bz2.py.
    fn payload() -> Vec<u8> {
        let mut v: Vec<u8> = (0..1300)
            .flat_map(|i| {
                format!(
                    "line {i}: the robot keeps to the right of pedestrian {}\n",
                    i % 7
                )
                .into_bytes()
            })
            .collect();
        v.extend(std::iter::repeat_n(b'z', 1000)); // long runs (RLE1 and RUNA/RUNB)
        v.extend((0..=255u8).cycle().take(3000)); // every byte value
        v
    }

    #[test]
    fn python_bz2_streams() {
        for (name, copies) in [("bz2_level9.bz2", 1), ("bz2_level1.bz2", 2)] {
            let want = payload().repeat(copies);
            let got = decompress(&fixture(name), want.len()).unwrap();
            assert_eq!(got.len(), want.len(), "{name}");
            assert_eq!(got, want, "{name}");
            let e = decompress(&fixture(name), want.len() - 1).unwrap_err();
            assert!(e.contains("exceeds") || e.contains("larger"), "{e}");
        }
        assert_eq!(decompress(&fixture("bz2_empty.bz2"), 0).unwrap(), b"");
    }

    #[test]
    fn corrupt_streams_are_errors() {
        let f = fixture("bz2_level9.bz2");
        let n = payload().len();
        assert!(decompress(&f[..f.len() / 2], n)
            .unwrap_err()
            .contains("truncated"));
        let mut b = f.clone();
        b[100] ^= 0x10;
        assert!(decompress(&b, n).is_err());
        assert!(decompress(b"BZh0", n).unwrap_err().contains("header"));
    }

    proptest! {
        #[test]
        fn corrupted_streams_never_panic(
            edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        ) {
            let mut b = fixture("bz2_level1.bz2");
            for (at, byte) in edits {
                let n = b.len();
                b[at % n] = byte;
            }
            let _ = decompress(&b, 400_000);
        }

        #[test]
        fn random_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..200)) {
            let mut s = b"BZh9".to_vec();
            s.extend(b);
            let _ = decompress(&s, 100_000);
        }
    }
}
