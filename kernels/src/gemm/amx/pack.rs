//! Packing for the tile GEMM: f32 operands rounded to bf16 (`vcvtne2ps2bf16`, 32 values per
//! instruction) and laid out as the tiles load them, X row tiles (16 rows of 32 K values)
//! and Y pair tiles (16 rows of K pairs, the "VNNI" layout); see `mod.rs` for the roles.
//! Each layout has a path per operand layout: the contiguous one streams, the transposed
//! one goes through an in-register 16 x 16 transpose, any other through scalar code.

use super::{KC, TILE, TILE_ELEMS, TK};
use crate::gemm::driver::Src;

/// f32 to bfloat16 as `vcvtne2ps2bf16` does it: round to nearest even, NaN stays a
/// (quiet) NaN, subnormal inputs become a zero of their sign.
#[inline(always)]
pub fn to_bf16(x: f32) -> u16 {
    let b = x.to_bits();
    if x.is_nan() {
        return ((b >> 16) | 0x40) as u16;
    }
    if x.is_subnormal() {
        return ((b >> 16) & 0x8000) as u16;
    }
    (b.wrapping_add(0x7FFF + ((b >> 16) & 1)) >> 16) as u16
}

/// bfloat16 back to f32 (exact).
#[inline(always)]
pub fn from_bf16(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// Packs `rows` x `k` of a strided operand into X row tiles: tile t of K step s holds rows
/// t*16.. of the operand, element (r, kk) of the tile at [r][kk]; rows and K past the ends
/// are zero. Element (r, kk) of the operand is `src[r * rs + kk * ks]`.
///
/// # Safety
/// Those elements readable; `out` holds rows.div_ceil(16) * k.div_ceil(32) tiles;
/// AVX512-F, -BW and -BF16 available (as [`super::available`] implies).
pub(super) unsafe fn pack_rows(
    src: *const f32,
    rs: usize,
    ks: usize,
    rows: usize,
    k: usize,
    out: &mut [u16],
) {
    for_each_tile(rows, k, out, |t, s, rn, kn, tile| {
        // SAFETY: tile t, step s covers the rn x kn elements from (16 t, 32 s) on, all
        // readable (this function's contract), and `tile` is its TILE_ELEMS slots of `out`
        // (`for_each_tile`); the vector packers' instructions are available (contract).
        unsafe {
            let p = src.add(t * TILE * rs + s * TK * ks);
            if ks == 1 {
                vec::rows_along_k(p, rs, rn, kn, tile);
            } else if rs == 1 {
                vec::pairs_across(p, ks, rn, kn, tile);
            } else {
                scalar_tile(|r, kk| *p.add(r * rs + kk * ks), rn, kn, tile);
            }
        }
    })
}

/// Packs `k` x `cols` of a strided operand into Y tiles (VNNI pairs): tile t of K step s
/// holds columns t*16.., row r of the tile the pairs (Y[2r][q], Y[2r + 1][q]) for
/// q = 0..16; zero past the ends. Element (kk, q) of the operand is `src[kk * ks + q * cs]`.
///
/// The layout is X's with the roles of the two indices taken by (q, kk) in pairs: tile
/// row r, u32 slot q holds the pair of K indices 2r, 2r + 1 of column q.
///
/// # Safety
/// Those elements readable; `out` holds cols.div_ceil(16) * k.div_ceil(32) tiles;
/// AVX512-F, -BW and -BF16 available.
unsafe fn pack_pairs(
    src: *const f32,
    ks: usize,
    cs: usize,
    cols: usize,
    k: usize,
    out: &mut [u16],
) {
    for_each_tile(cols, k, out, |t, s, qn, kn, tile| {
        // SAFETY: tile t, step s covers the kn x qn elements from (32 s, 16 t) on, all
        // readable (this function's contract; the packers read only kk < kn, q < qn), and
        // `tile` is its TILE_ELEMS slots of `out`; the vector packers' instructions are
        // available (contract).
        unsafe {
            let p = src.add(s * TK * ks + t * TILE * cs);
            if cs == 1 {
                vec::pairs_along_q(|kk| p.add(kk * ks), qn, kn, tile);
            } else if ks == 1 {
                vec::rows_as_pairs(p, cs, qn, kn, tile);
            } else {
                // Slot (r, j) of the tile, j = 2q + half, is element (2r + half, q); an odd
                // K end leaves the last pair's second half past K, which stays zero.
                scalar_tile(
                    |r, j| {
                        let kk = 2 * r + j % 2;
                        if kk < kn {
                            *p.add(kk * ks + (j / 2) * cs)
                        } else {
                            0.0
                        }
                    },
                    TILE.min(kn.div_ceil(2)),
                    2 * qn,
                    tile,
                );
            }
        }
    })
}

/// [`pack_pairs`] for A(q, kk) = `base[offs[kk] + q]` (a convolution's taps, see
/// `implicit.rs`) over a source already rounded to bf16: Y's element (kk, q) is the run of
/// tap kk at column q, and packing only pairs runs up.
///
/// # Safety
/// `offs` holds k offsets and `base[offs[kk] + q]` is readable for q < cols; `out` as for
/// [`pack_pairs`]; AVX512-F, -BW, -VL and -BF16 available.
unsafe fn pack_pairs_koffs(
    base: *const u16,
    offs: *const usize,
    cols: usize,
    k: usize,
    out: &mut [u16],
) {
    for_each_tile(cols, k, out, |t, s, qn, kn, tile| {
        // SAFETY: step s's taps are offs[32 s + kk] for kk < kn <= k - 32 s, and each run
        // base[offs[..] + 16 t + q] is readable for q < qn (this function's contract; the
        // packer reads only kk < kn, q < qn); `tile` is this tile's slots of `out`.
        unsafe {
            let taps = offs.add(s * TK);
            vec::pairs_along_q16(|kk| base.add(*taps.add(kk) + t * TILE), qn, kn, tile);
        }
    })
}

/// Calls `fill(t, s, n, kn, tile)` for every tile of an operand of `lines` lines (rows of X,
/// columns of Y) and K values `k`, in the packed order: line block t (its n <= 16 lines),
/// K step s (its kn <= 32 values), and the tile's place in `out`.
fn for_each_tile(
    lines: usize,
    k: usize,
    out: &mut [u16],
    mut fill: impl FnMut(usize, usize, usize, usize, *mut u16),
) {
    let steps = k.div_ceil(TK);
    for t in 0..lines.div_ceil(TILE) {
        let n = TILE.min(lines - t * TILE);
        for s in 0..steps {
            let tile = out[(t * steps + s) * TILE_ELEMS..][..TILE_ELEMS].as_mut_ptr();
            fill(t, s, n, TK.min(k - s * TK), tile);
        }
    }
}

/// How the tile GEMM reads A: by strides, or one run per K index (an implicit im2col) of
/// a source rounded to bf16 beforehand, or already packed ([`KeptTiles`], read in place).
#[derive(Clone, Copy)]
pub(crate) enum AOperand {
    Strided(Src),
    KOffsets {
        base: *const u16,
        offs: *const usize,
    },
    /// The block of a [`KeptTiles`] packing from row tile `tile` and K index `k0` on.
    Kept {
        tiles: *const u16,
        row_tiles: usize,
        tile: usize,
        k0: usize,
    },
}

// SAFETY: like `Src`, read-only views of data that outlives the product, shared by the
// threads of one GEMM call. `KOffsets` points into the calling thread's `SOURCE16`, so it
// must stay on that thread: `gemm_seq_koffs` runs `gemm_seq_a` itself, never `gemm`
// with more than one thread.
unsafe impl Send for AOperand {}
// SAFETY: as for `Send`, above: shared read-only by the threads of one call.
unsafe impl Sync for AOperand {}

/// Y tiles of a whole A [M, K], packed once to be read in place by every later product by
/// the same A (`gemm_seq_a` skips its packing). K chunk j (KC values from j * KC on) holds,
/// for each of `row_tiles` tiles of 16 rows, its K steps one after another: the layout
/// `gemm_seq_a` packs one chunk into, for all of A's rows at once. `row_tiles` counts four
/// zero tiles past the last row, which a block of four Y tiles starting in the last rows
/// reads (its columns past M are computed and dropped, as in a packed chunk).
pub(crate) struct KeptTiles {
    pub(crate) data: Vec<u16>,
    row_tiles: usize,
}

impl KeptTiles {
    /// Packs A [m, k] (element (i, p) at `a.ptr[i * a.rs + p * a.cs]`).
    ///
    /// # Safety
    /// Those elements readable; AVX512-BF16, -BW and -VL available.
    pub(crate) unsafe fn pack(a: Src, m: usize, k: usize) -> KeptTiles {
        let row_tiles = m.div_ceil(TILE) + 4;
        let full_steps = KC / TK;
        // Every chunk but the last is KC long; the last holds only its own K steps.
        let chunks = k.div_ceil(KC);
        let last_steps = (k - (chunks - 1) * KC).div_ceil(TK);
        let len = ((chunks - 1) * full_steps + last_steps) * row_tiles * TILE_ELEMS;
        let mut data = vec![0u16; len];
        for (j, k0) in (0..k).step_by(KC).enumerate() {
            let kn = KC.min(k - k0);
            let at = j * row_tiles * full_steps * TILE_ELEMS;
            let chunk = &mut data[at..at + row_tiles * kn.div_ceil(TK) * TILE_ELEMS];
            // SAFETY: A's m x kn block from column k0 < k is readable (this function's
            // contract), and `chunk` holds row_tiles >= m.div_ceil(16) tile columns of
            // kn.div_ceil(32) steps; the packers' instructions are available (contract).
            unsafe { AOperand::Strided(a.at(0, k0)).pack(m, kn, chunk) };
        }
        KeptTiles { data, row_tiles }
    }

    /// The whole packed A, for the tile GEMM.
    pub(crate) fn operand(&self) -> AOperand {
        AOperand::Kept {
            tiles: self.data.as_ptr(),
            row_tiles: self.row_tiles,
            tile: 0,
            k0: 0,
        }
    }
}

impl AOperand {
    /// The block of A from row i, column p on.
    /// A kept packing's blocks start at whole row tiles and K chunks: `i` a multiple of 16
    /// (the GEMM's blocks are of 32 rows) and `p` of KC.
    ///
    /// # Safety
    /// Element (i, p) inside A (for offsets: `base + i` and `offs + p` inside their
    /// buffers); for a kept A, i and p multiples of 16 and KC.
    pub(super) unsafe fn at(self, i: usize, p: usize) -> AOperand {
        match self {
            // SAFETY: in bounds by this function's contract.
            AOperand::Strided(a) => AOperand::Strided(unsafe { a.at(i, p) }),
            // SAFETY: in bounds by this function's contract.
            AOperand::KOffsets { base, offs } => unsafe {
                AOperand::KOffsets {
                    base: base.add(i),
                    offs: offs.add(p),
                }
            },
            AOperand::Kept {
                tiles,
                row_tiles,
                tile,
                k0,
            } => {
                debug_assert!(i.is_multiple_of(TILE) && p.is_multiple_of(KC));
                AOperand::Kept {
                    tiles,
                    row_tiles,
                    tile: tile + i / TILE,
                    k0: k0 + p,
                }
            }
        }
    }
    /// Y tiles of A^T for rows [0, rows) and K [0, k) of this block, into `out` (a kept
    /// packing is not packed again: see [`AOperand::kept_tiles`]).
    ///
    /// # Safety
    /// The block's rows x k elements readable; `out` holds rows.div_ceil(16) *
    /// k.div_ceil(32) tiles; AVX512-F, -BW, -VL and -BF16 available.
    pub(super) unsafe fn pack(self, rows: usize, k: usize, out: &mut [u16]) {
        // SAFETY: this function's contract, passed on (A^T's element (kk, q) is A's (q, kk)).
        unsafe {
            match self {
                AOperand::Strided(a) => pack_pairs(a.ptr, a.cs, a.rs, rows, k, out),
                AOperand::KOffsets { base, offs } => pack_pairs_koffs(base, offs, rows, k, out),
                AOperand::Kept { .. } => {}
            }
        }
    }
    /// Where this block's Y tiles (of `k` K values) already are, for a kept packing.
    ///
    /// # Safety
    /// A kept block is one of its packing (from [`AOperand::at`] at whole tiles and
    /// chunks), and `k` its chunk's K values.
    pub(super) unsafe fn kept_tiles(self, k: usize) -> Option<*const u16> {
        match self {
            AOperand::Kept {
                tiles,
                row_tiles,
                tile,
                k0,
            } => {
                let chunk = (k0 / KC) * row_tiles * (KC / TK) * TILE_ELEMS;
                // SAFETY: chunk k0 / KC starts at `chunk` in the packing, and holds
                // row_tiles > tile columns of k.div_ceil(32) steps (this function's
                // contract).
                Some(unsafe { tiles.add(chunk + tile * k.div_ceil(TK) * TILE_ELEMS) })
            }
            _ => None,
        }
    }
}

/// One tile from an element function: slot (r, j) for r < rn, j < jn from `at`, zero
/// elsewhere.
///
/// # Safety
/// `tile` writable for TILE_ELEMS values.
unsafe fn scalar_tile(at: impl Fn(usize, usize) -> f32, rn: usize, jn: usize, tile: *mut u16) {
    for r in 0..TILE {
        for j in 0..TK {
            let v = if r < rn && j < jn {
                to_bf16(at(r, j))
            } else {
                0
            };
            // SAFETY: r * TK + j < TILE * TK = TILE_ELEMS (this function's contract).
            unsafe { *tile.add(r * TK + j) = v };
        }
    }
}

/// The AVX-512 packers: `vcvtne2ps2bf16` rounds 32 floats at once; pairs are interleaved
/// by a 16-bit permute, and tiles built column by column are turned into rows by an
/// in-register 16 x 16 transpose of 32-bit lanes.
pub(super) mod vec {
    use super::{TILE, TK};
    use std::arch::x86_64::*;

    /// 32 bf16: `lo` (16 floats) in the first half, `hi` in the second.
    ///
    /// # Safety
    /// AVX512-F and -BF16 enabled in the calling code.
    #[inline(always)]
    unsafe fn cvt2(lo: __m512, hi: __m512) -> __m512i {
        // SAFETY: register-only; the instructions are enabled (this function's contract);
        // `__m512bh` and `__m512i` are both 64 plain bytes.
        unsafe { std::mem::transmute(_mm512_cvtne2ps_pbh(hi, lo)) }
    }

    /// [a0..a15, b0..b15] (u16) to [a0, b0, a1, b1, ...]: sixteen (a, b) pairs.
    ///
    /// # Safety
    /// AVX512-F and -BW enabled in the calling code.
    #[inline(always)]
    unsafe fn interleave(v: __m512i) -> __m512i {
        const IDX: [u16; 32] = {
            let mut x = [0u16; 32];
            let mut i = 0;
            while i < 16 {
                x[2 * i] = i as u16;
                x[2 * i + 1] = 16 + i as u16;
                i += 1;
            }
            x
        };
        // SAFETY: IDX is 32 u16 = 64 bytes, the one vector loaded; the instructions are
        // enabled (this function's contract).
        unsafe { _mm512_permutexvar_epi16(_mm512_loadu_si512(IDX.as_ptr() as *const _), v) }
    }

    /// The first n of 16 floats from p (zero beyond; with n = 0 nothing is read).
    ///
    /// # Safety
    /// AVX-512F enabled in the calling code; `p[..min(n, 16)]` readable.
    #[inline(always)]
    unsafe fn load(p: *const f32, n: usize) -> __m512 {
        // SAFETY: with n >= 16 the 16 floats at p are readable, else the mask keeps only the
        // first n, and masked-off lanes are not read (this function's contract).
        unsafe {
            if n >= 16 {
                _mm512_loadu_ps(p)
            } else {
                _mm512_maskz_loadu_ps(((1u32 << n) - 1) as u16, p)
            }
        }
    }

    /// Row tiles with K contiguous: row r is 32 floats from p + r * rs.
    ///
    /// # Safety
    /// AVX512-F, -BW and -BF16 available; `p[r * rs + kk]` readable for r < rn <= 16,
    /// kk < kn <= 32; `tile` writable for TILE_ELEMS values.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn rows_along_k(p: *const f32, rs: usize, rn: usize, kn: usize, tile: *mut u16) {
        for r in 0..TILE {
            let v = if r < rn {
                // SAFETY: r < rn: row r's first kn values are readable, and `load` reads
                // only those (the second half's pointer is only offset, by wrapping_add).
                unsafe {
                    let q = p.add(r * rs);
                    cvt2(load(q, kn), load(q.wrapping_add(16), kn.saturating_sub(16)))
                }
            } else {
                _mm512_setzero_si512()
            };
            // SAFETY: tile row r < 16 is 32 u16 (64 bytes) inside `tile`.
            unsafe { _mm512_storeu_si512(tile.add(r * TK) as *mut _, v) };
        }
    }

    /// Row tiles with the rows contiguous (K strided by ks): the values of K indices 2j and
    /// 2j + 1 across the 16 rows make 16 pairs, u32 column j of the tile; the 16 columns
    /// are transposed in registers into the tile's rows.
    ///
    /// # Safety
    /// AVX512-F, -BW and -BF16 available; `p[r + kk * ks]` readable for r < rn <= 16,
    /// kk < kn <= 32; `tile` writable for TILE_ELEMS values.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn pairs_across(p: *const f32, ks: usize, rn: usize, kn: usize, tile: *mut u16) {
        let mut cols = [_mm512_setzero_si512(); 16];
        for (j, col) in cols.iter_mut().enumerate() {
            let (k0, k1) = (2 * j, 2 * j + 1);
            if k0 >= kn {
                break;
            }
            // SAFETY: K indices k0 (and k1 if < kn) are below kn, and `load` reads only
            // their first rn values (this function's contract); the instructions are
            // enabled here.
            unsafe {
                let a = load(p.add(k0 * ks), rn);
                let b = if k1 < kn {
                    load(p.add(k1 * ks), rn)
                } else {
                    _mm512_setzero_ps()
                };
                *col = interleave(cvt2(a, b));
            }
        }
        // SAFETY: register-only; AVX-512F is enabled here.
        unsafe { transpose16(&mut cols) };
        for (r, row) in cols.iter().enumerate() {
            // SAFETY: tile row r < 16 is 64 bytes inside `tile`.
            unsafe { _mm512_storeu_si512(tile.add(r * TK) as *mut _, *row) };
        }
    }

    /// Transposes a 16 x 16 matrix of u32 held as 16 rows: in four rounds of shuffles
    /// (pairs of lanes, quads, 128-bit blocks twice), each of 16 instructions.
    ///
    /// # Safety
    /// AVX-512F enabled in the calling code.
    #[inline(always)]
    pub(super) unsafe fn transpose16(m: &mut [__m512i; 16]) {
        // SAFETY: register-only shuffles and casts; AVX-512F is enabled (this function's contract).
        unsafe {
            let mut r = [_mm512_setzero_ps(); 16];
            for (d, s) in r.iter_mut().zip(m.iter()) {
                *d = _mm512_castsi512_ps(*s);
            }
            let mut t = [_mm512_setzero_ps(); 16];
            for i in 0..8 {
                t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
                t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
            }
            for i in 0..4 {
                let b = 4 * i;
                r[b] = _mm512_shuffle_ps::<0x44>(t[b], t[b + 2]);
                r[b + 1] = _mm512_shuffle_ps::<0xEE>(t[b], t[b + 2]);
                r[b + 2] = _mm512_shuffle_ps::<0x44>(t[b + 1], t[b + 3]);
                r[b + 3] = _mm512_shuffle_ps::<0xEE>(t[b + 1], t[b + 3]);
            }
            for h in 0..2 {
                let b = 8 * h;
                for i in 0..4 {
                    t[b + i] = _mm512_shuffle_f32x4::<0x88>(r[b + i], r[b + 4 + i]);
                    t[b + 4 + i] = _mm512_shuffle_f32x4::<0xDD>(r[b + i], r[b + 4 + i]);
                }
            }
            for i in 0..8 {
                r[i] = _mm512_shuffle_f32x4::<0x88>(t[i], t[8 + i]);
                r[8 + i] = _mm512_shuffle_f32x4::<0xDD>(t[i], t[8 + i]);
            }
            for (d, s) in m.iter_mut().zip(r.iter()) {
                *d = _mm512_castps_si512(*s);
            }
        }
    }

    /// Pair tiles with the columns contiguous: row r pairs K indices 2r and 2r + 1, each
    /// a run of 16 columns starting at `run(kk)`.
    ///
    /// # Safety
    /// AVX512-F, -BW and -BF16 available; `run(kk)[..qn]` readable for kk < kn <= 32,
    /// qn <= 16; `tile` writable for TILE_ELEMS values.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn pairs_along_q(
        run: impl Fn(usize) -> *const f32,
        qn: usize,
        kn: usize,
        tile: *mut u16,
    ) {
        for r in 0..TILE {
            let (k0, k1) = (2 * r, 2 * r + 1);
            // SAFETY: runs k0 and k1 are read only when below kn, and only their first qn
            // values (this function's contract); tile row r < 16 is 64 bytes inside `tile`;
            // the instructions are enabled here.
            unsafe {
                let a = if k0 < kn {
                    load(run(k0), qn)
                } else {
                    _mm512_setzero_ps()
                };
                let b = if k1 < kn {
                    load(run(k1), qn)
                } else {
                    _mm512_setzero_ps()
                };
                _mm512_storeu_si512(tile.add(r * TK) as *mut _, interleave(cvt2(a, b)));
            }
        }
    }

    /// dst[i] = bf16(src[i]) for i < n.
    ///
    /// # Safety
    /// AVX512-F, -BW and -BF16 available; `src[..n]` readable, `dst[..n]` writable.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn round_all(src: *const f32, n: usize, dst: *mut u16) {
        let mut i = 0;
        while i + 32 <= n {
            // SAFETY: i + 32 <= n: src[i..i + 32] readable and dst[i..i + 32] writable
            // (this function's contract).
            unsafe {
                let v = cvt2(
                    _mm512_loadu_ps(src.add(i)),
                    _mm512_loadu_ps(src.add(i + 16)),
                );
                _mm512_storeu_si512(dst.add(i) as *mut _, v);
            }
            i += 32;
        }
        if i < n {
            let r = n - i;
            let mask = if r >= 32 { u32::MAX } else { (1u32 << r) - 1 };
            // SAFETY: r = n - i < 32 values left: `load` reads only the first r (the
            // second half's pointer only offset, by wrapping_add), and the store's mask
            // keeps only dst[i..n]; masked-off lanes are not accessed.
            unsafe {
                let v = cvt2(
                    load(src.add(i), r),
                    load(src.wrapping_add(i + 16), r.saturating_sub(16)),
                );
                _mm512_mask_storeu_epi16(dst.add(i) as *mut _, mask, v);
            }
        }
    }

    /// A row tile of a convolution's weights with K reordered (tap, channel): row r is
    /// output channel r (from `row0 + r * cs`), K value j channel j of this step, at
    /// `row0 + r * cs + j * cstride`; rows from rn on and channels from cn on are zero.
    /// Rows of `width` values (32, or 16 for half steps). Gathered 16 at a time: the
    /// channels of one tap are `cstride` (the tap count) apart.
    ///
    /// # Safety
    /// AVX512-F, -BW and -BF16 available; `row0[r * cs + j * cstride]` readable for
    /// r < rn <= 16, j < cn <= width; `tile` writable for 16 rows of `width` <= 32 values.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn gathered_rows(
        row0: *const f32,
        cs: usize,
        cstride: i32,
        rn: usize,
        cn: usize,
        width: usize,
        tile: *mut u16,
    ) {
        let idx = _mm512_mullo_epi32(
            _mm512_set1_epi32(cstride),
            _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
        );
        let mask = |n: usize| {
            if n >= 16 {
                0xFFFF
            } else {
                ((1u32 << n) - 1) as u16
            }
        };
        let (m0, m1) = (mask(cn), mask(cn.saturating_sub(16)));
        let zero = _mm512_setzero_ps();
        let row_mask = if width >= TK {
            u32::MAX
        } else {
            (1u32 << width) - 1
        };
        for r in 0..TILE {
            let v = if r < rn {
                // SAFETY: r < rn: the gathers read channels j < cn of row r only (lanes
                // past cn are masked off, and not read), at p + j * cstride, all readable
                // (this function's contract); the second half's base is channel 16 < cn.
                unsafe {
                    let p = row0.add(r * cs);
                    let lo = _mm512_mask_i32gather_ps::<4>(zero, m0, idx, p);
                    let hi = if m1 == 0 {
                        zero
                    } else {
                        let q = p.offset(16 * cstride as isize);
                        _mm512_mask_i32gather_ps::<4>(zero, m1, idx, q)
                    };
                    cvt2(lo, hi)
                }
            } else {
                _mm512_setzero_si512()
            };
            // SAFETY: tile row r < 16: the mask keeps its `width` u16, inside `tile`.
            unsafe { _mm512_mask_storeu_epi16(tile.add(r * width) as *mut _, row_mask, v) };
        }
    }

    /// One stride phase of two channels' images, paired (`conv.rs`): for rq < hq and
    /// cq < wq, dst[2 (rq wq + cq) + h] = bf16(x_h[r][c]) with r = rq sh + row0 and
    /// c = cq sw + col0 where that pixel lies in [0, h) x [0, w), zero elsewhere (the
    /// padding); `b` None is a zero channel. `sw` is 1 or 2 (stride 2 loads 32 columns and
    /// keeps the even ones). Column chunk by chunk, so each chunk's masks are worked out
    /// once for all rows.
    ///
    /// # Safety
    /// AVX512-F, -BW and -BF16 available; `a` (and `b` if Some) readable for h * w values;
    /// `dst` writable for 2 * hq * wq values; `sw` 1 or 2.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn pair_phase_plane(
        a: *const f32,
        b: Option<*const f32>,
        (h, w): (usize, usize),
        (sh, sw): (usize, usize),
        (row0, col0): (isize, isize),
        (hq, wq): (usize, usize),
        dst: *mut u16,
    ) {
        const EVEN: [i32; 16] = [0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30];
        // SAFETY: EVEN is 16 i32 = 64 bytes, the one vector loaded.
        let even = unsafe { _mm512_loadu_si512(EVEN.as_ptr() as *const _) };
        // Lanes l < 16 with 0 <= start + l < w.
        let inside = |start: isize| -> u16 {
            let lo = (-start).clamp(0, 16);
            let hi = (w as isize - start).clamp(0, 16);
            if hi <= lo {
                0
            } else {
                (((1u32 << hi) - 1) & !((1u32 << lo) - 1)) as u16
            }
        };
        let mut cq = 0;
        while cq < wq {
            let start = (cq * sw) as isize + col0;
            let (m_lo, m_hi) = (inside(start), inside(start + 16));
            let r = (wq - cq).min(16);
            let store = if r == 16 {
                u32::MAX
            } else {
                (1u32 << (2 * r)) - 1
            };
            // Masked-off lanes are not read, so a pointer may point before its row.
            // SAFETY: (each call) `row` is the start of a source row of w values, and
            // the masks keep exactly the lanes l with 0 <= start + l < w (resp. start + 16
            // + l), so only that row is read; the pointers are only offset, by
            // wrapping_offset.
            let load = |row: *const f32| -> __m512 {
                // SAFETY: see above.
                let lo = unsafe { _mm512_maskz_loadu_ps(m_lo, row.wrapping_offset(start)) };
                if sw == 1 {
                    return lo;
                }
                // SAFETY: see above.
                let hi = unsafe { _mm512_maskz_loadu_ps(m_hi, row.wrapping_offset(start + 16)) };
                _mm512_permutex2var_ps(lo, even, hi)
            };
            for rq in 0..hq {
                let ir = (rq * sh) as isize + row0;
                let v = if ir >= 0 && (ir as usize) < h {
                    let at = ir as usize * w;
                    // SAFETY: 0 <= ir < h: `at` is the start of row ir of the h x w planes
                    // (this function's contract); the instructions are enabled here.
                    unsafe {
                        let vb = match b {
                            Some(b) => load(b.add(at)),
                            None => _mm512_setzero_ps(),
                        };
                        interleave(cvt2(load(a.add(at)), vb))
                    }
                } else {
                    _mm512_setzero_si512()
                };
                // SAFETY: rq < hq, cq < wq: the mask keeps the 2 * min(wq - cq, 16) values
                // from 2 (rq wq + cq) on, inside `dst`'s 2 hq wq (this function's contract).
                unsafe {
                    _mm512_mask_storeu_epi16(dst.add(2 * (rq * wq + cq)) as *mut _, store, v)
                };
            }
            cq += 16;
        }
    }

    /// [`pairs_along_q`] over runs already in bf16: row r pairs the runs of K indices 2r
    /// and 2r + 1, 16 columns each, from `run(kk)`.
    ///
    /// # Safety
    /// AVX512-F, -BW, -VL and -BF16 available; `run(kk)[..qn]` readable for kk < kn <= 32,
    /// qn <= 16; `tile` writable for TILE_ELEMS values.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub unsafe fn pairs_along_q16(
        run: impl Fn(usize) -> *const u16,
        qn: usize,
        kn: usize,
        tile: *mut u16,
    ) {
        let mask = if qn >= 16 {
            0xFFFF
        } else {
            ((1u32 << qn) - 1) as u16
        };
        for r in 0..TILE {
            let (k0, k1) = (2 * r, 2 * r + 1);
            // SAFETY: runs k0 and k1 are read only when below kn, and the mask keeps their
            // first qn values (this function's contract); tile row r < 16 is 64 bytes inside
            // `tile`; the instructions are enabled here.
            unsafe {
                let a = if k0 < kn {
                    _mm256_maskz_loadu_epi16(mask, run(k0) as *const _)
                } else {
                    _mm256_setzero_si256()
                };
                let b = if k1 < kn {
                    _mm256_maskz_loadu_epi16(mask, run(k1) as *const _)
                } else {
                    _mm256_setzero_si256()
                };
                let both = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(a), b);
                _mm512_storeu_si512(tile.add(r * TK) as *mut _, interleave(both));
            }
        }
    }

    /// Pair tiles with K contiguous: column q's 32 K values are 16 pairs already in
    /// order, u32 column q of the tile; transposed in registers into the tile's rows.
    ///
    /// # Safety
    /// AVX512-F, -BW and -BF16 available; `p[q * cs + kk]` readable for q < qn <= 16,
    /// kk < kn <= 32; `tile` writable for TILE_ELEMS values.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn rows_as_pairs(p: *const f32, cs: usize, qn: usize, kn: usize, tile: *mut u16) {
        let mut cols = [_mm512_setzero_si512(); 16];
        for (q, col) in cols.iter_mut().enumerate().take(qn) {
            // SAFETY: q < qn: column q's first kn values are readable, and `load` reads only
            // those (the second half's pointer only offset, by wrapping_add).
            unsafe {
                let c = p.add(q * cs);
                *col = cvt2(load(c, kn), load(c.wrapping_add(16), kn.saturating_sub(16)));
            }
        }
        // SAFETY: register-only; AVX-512F is enabled here.
        unsafe { transpose16(&mut cols) };
        for (r, row) in cols.iter().enumerate() {
            // SAFETY: tile row r < 16 is 64 bytes inside `tile`.
            unsafe { _mm512_storeu_si512(tile.add(r * TK) as *mut _, *row) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The packers' instructions (AVX512-BF16, -BW, -VL), which machines without AMX may
    /// have too.
    fn vector_packers_run_here() -> bool {
        std::arch::is_x86_feature_detected!("avx512bf16")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512vl")
    }

    #[test]
    fn bf16_rounds_to_nearest_even() {
        // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: ties go to the even mantissa (1).
        assert_eq!(to_bf16(1.0 + 1.0 / 256.0), 0x3F80);
        // 1 + 3 * 2^-8 is halfway between 1 + 2^-7 and 1 + 2^-6: up to the even one.
        assert_eq!(to_bf16(1.0 + 3.0 / 256.0), 0x3F82);
        // Just above halfway rounds up.
        assert_eq!(to_bf16(f32::from_bits(0x3F80_8001)), 0x3F81);
        assert_eq!(from_bf16(to_bf16(-2.5)), -2.5);
        assert_eq!(from_bf16(to_bf16(f32::INFINITY)), f32::INFINITY);
        assert!(from_bf16(to_bf16(f32::NAN)).is_nan());
        // The largest finite f32 rounds to infinity, as round-to-nearest must.
        assert_eq!(from_bf16(to_bf16(f32::MAX)), f32::INFINITY);
    }

    /// A rows x k operand in three layouts: K contiguous, rows contiguous, and neither
    /// (every other element of a wider buffer); element (r, kk) = value(r, kk).
    fn layouts(
        rows: usize,
        k: usize,
        value: impl Fn(usize, usize) -> f32,
    ) -> Vec<(Vec<f32>, usize, usize)> {
        let mut out = Vec::new();
        for (rs, ks, len) in [
            (k, 1, rows * k),
            (1, rows, rows * k),
            (2 * k, 2, 2 * rows * k),
        ] {
            let mut v = vec![f32::NAN; len];
            for r in 0..rows {
                for kk in 0..k {
                    v[r * rs + kk * ks] = value(r, kk);
                }
            }
            out.push((v, rs, ks));
        }
        out
    }

    #[test]
    fn packing_puts_each_element_in_its_tile_slot() {
        if !vector_packers_run_here() {
            return;
        }
        // Tails in both directions (20 = 16 + 4 rows, 45 = 32 + 13 K, odd) and a value
        // per element that bf16 keeps exactly (small integers plus halves).
        let (rows, k) = (20usize, 45usize);
        let value =
            |r: usize, kk: usize| (r * 8 + kk % 8) as f32 + if kk >= 32 { 0.5 } else { 0.0 };
        let steps = k.div_ceil(TK);
        let tiles = rows.div_ceil(TILE) * steps;
        for (src, rs, ks) in layouts(rows, k, value) {
            // As X (rows of K): slot (r, kk) of tile (t, s) is element (16t + r, 32s + kk).
            let mut out = vec![7u16; tiles * TILE_ELEMS];
            // SAFETY: src holds rows x k at strides (rs, ks); out holds every tile.
            unsafe { pack_rows(src.as_ptr(), rs, ks, rows, k, &mut out) };
            for t in 0..rows.div_ceil(TILE) {
                for st in 0..steps {
                    for r in 0..TILE {
                        for kk in 0..TK {
                            let (row, col) = (t * TILE + r, st * TK + kk);
                            let want = if row < rows && col < k {
                                to_bf16(value(row, col))
                            } else {
                                0
                            };
                            let got = out[(t * steps + st) * TILE_ELEMS + r * TK + kk];
                            assert_eq!(got, want, "X strides ({rs}, {ks}): element ({row}, {col})");
                        }
                    }
                }
            }
            // The same buffer read as Y, K x cols with element (kk, q) = value(q, kk): slot
            // (r, 2q + half) of tile (t, s) is K index 32s + 2r + half of column 16t + q.
            let mut pairs = vec![7u16; tiles * TILE_ELEMS];
            // SAFETY: the same buffer read as k x rows at strides (ks, rs); pairs holds every tile.
            unsafe { pack_pairs(src.as_ptr(), ks, rs, rows, k, &mut pairs) };
            for t in 0..rows.div_ceil(TILE) {
                for st in 0..steps {
                    for r in 0..TILE {
                        for q in 0..TILE {
                            for half in 0..2 {
                                let (kk, col) = (st * TK + 2 * r + half, t * TILE + q);
                                let want = if kk < k && col < rows {
                                    to_bf16(value(col, kk))
                                } else {
                                    0
                                };
                                let got =
                                    pairs[(t * steps + st) * TILE_ELEMS + r * TK + 2 * q + half];
                                assert_eq!(
                                    got, want,
                                    "Y strides ({ks}, {rs}): element ({kk}, {col})"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn transpose16_transposes() {
        if !vector_packers_run_here() {
            return;
        }
        use std::arch::x86_64::*;
        // SAFETY: (all of this test's intrinsics) AVX-512F is present (checked above), and every
        // load and store reads or writes 16 u32 inside a live buffer of that many or more.
        let mut m = [unsafe { _mm512_setzero_si512() }; 16];
        let src: Vec<u32> = (0..256).collect();
        for (i, row) in m.iter_mut().enumerate() {
            // SAFETY: as above.
            *row = unsafe { _mm512_loadu_si512(src[i * 16..].as_ptr() as *const _) };
        }
        #[target_feature(enable = "avx512f")]
        fn run(m: &mut [__m512i; 16]) {
            // SAFETY: compiled with AVX-512F, all transpose16 needs.
            unsafe { vec::transpose16(m) }
        }
        // SAFETY: as above.
        unsafe { run(&mut m) };
        for (i, row) in m.iter().enumerate() {
            let mut out = [0u32; 16];
            // SAFETY: as above.
            unsafe { _mm512_storeu_si512(out.as_mut_ptr() as *mut _, *row) };
            for (j, &v) in out.iter().enumerate() {
                assert_eq!(v, (j * 16 + i) as u32, "({i}, {j})");
            }
        }
    }

    #[test]
    fn vector_rounding_matches_the_scalar_one() {
        if !vector_packers_run_here() {
            return;
        }
        // Ties, near-ties, signed zeros, subnormals, infinities, NaN, overflow to infinity.
        let specials = [
            1.0 + 1.0 / 256.0,
            1.0 + 3.0 / 256.0,
            f32::from_bits(0x3F80_8001),
            -0.0,
            0.0,
            f32::from_bits(1),
            -f32::from_bits(0x007F_FFFF),
            f32::MIN_POSITIVE,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            f32::MAX,
            -f32::MAX,
            1.0e-30,
            1.234_567_8,
            -65504.0,
        ];
        let mut src = [0f32; 32];
        for (i, x) in src.iter_mut().enumerate() {
            *x = specials[i % specials.len()] * if i >= 16 { -1.0 } else { 1.0 };
        }
        let mut tile = vec![0u16; TILE_ELEMS];
        // SAFETY: the vector packers run here (checked above); src holds TK values at
        // stride 1 and the tile holds TILE_ELEMS.
        unsafe { vec::rows_along_k(src.as_ptr(), 0, 1, TK, tile.as_mut_ptr()) };
        for (i, &x) in src.iter().enumerate() {
            let (got, want) = (tile[i], to_bf16(x));
            if x.is_nan() {
                assert!(from_bf16(got).is_nan() && from_bf16(want).is_nan(), "{x}");
            } else {
                assert_eq!(got, want, "{x:e} ({:#x})", x.to_bits());
            }
        }
    }
}
