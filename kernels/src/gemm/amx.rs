//! f32 GEMM through the AMX tile unit in bf16: C = alpha A B + beta C with A and B rounded
//! to bfloat16 (round to nearest even) and every product summed in f32.
//!
//! Opt-in (see `precision.rs`): the default f32 path rounds nothing. The tile unit of a
//! Sapphire Rapids core does a 16 x 16 x 32 bf16 product per instruction, about 16 times
//! the f32 FMA rate of AVX-512; bf16 keeps f32's exponent range and 8 bits of mantissa, the
//! same trade as PyTorch's `set_float32_matmul_precision("medium")`.
//!
//! Tile roles. `tdpbf16ps T, X, Y` does T[p][q] += sum_k X[p][k] Y[k][q] with X a tile of
//! 16 rows of 32 bf16 (K along the row) and Y in the "VNNI" layout: row r holds the pairs
//! (Y[2r][q], Y[2r + 1][q]) for q = 0..16. T's rows are 16 contiguous f32. We want C's unit
//! stride (the driver's M after `gemm_raw`'s transposition) along T's rows, so the tiles
//! compute C^T: X = B^T (p = column j of C), Y = A^T (q = row i of C), T[j][i] = C[i][j].
//!
//! Loops (BLIS order, block sizes for a 2 MB L2 and 48 KB L1): for each chunk of QC rows
//! of C and KC of K, A^T is packed once into VNNI tiles; for each chunk of PC columns of C,
//! B^T into row tiles; then every 32 x 32 block of C is 2 x 2 tiles accumulated over the
//! chunk's K, stored to a scratch block and added into C with alpha and beta.
//!
//! Linux lends the tile state to a process only on request (`arch_prctl`), made once.

use super::driver::{Dst, Src};
use std::arch::asm;
use std::sync::OnceLock;

/// Rows (and bf16 pairs of K) per tile.
const TILE: usize = 16;
/// K per tile step: 32 bf16 = one 64-byte tile row.
const TK: usize = 32;
/// bf16 elements in one packed tile (16 rows x 32).
const TILE_ELEMS: usize = TILE * TK;
/// C rows (A^T columns) packed per chunk: 512 x KC bf16 = 512 KB, in L2.
const QC: usize = 512;
/// C columns (B^T rows) packed per chunk: 128 x KC bf16 = 128 KB.
const PC: usize = 128;
/// K per chunk; partial sums of longer products are added into C in f32.
const KC: usize = 512;

/// Whether this CPU and kernel run AMX-BF16 tiles for this process (asked once).
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
        let (amx_bf16, amx_tile) = (leaf7.edx >> 22 & 1 == 1, leaf7.edx >> 24 & 1 == 1);
        // The packers round with AVX512-BF16 and move 16-bit lanes with AVX512-BW and -VL.
        amx_bf16
            && amx_tile
            && std::arch::is_x86_feature_detected!("avx512bf16")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && request_tile_permission()
    })
}

/// `arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`: Linux's permission for this
/// process's threads to use the tile data registers. False when refused or not Linux.
fn request_tile_permission() -> bool {
    #[cfg(target_os = "linux")]
    {
        const SYS_ARCH_PRCTL: i64 = 158;
        const ARCH_REQ_XCOMP_PERM: u64 = 0x1023;
        const XFEATURE_XTILEDATA: u64 = 18;
        let ret: i64;
        // SAFETY: a plain system call with two integer arguments; it touches no memory of
        // ours, and the kernel clobbers only rcx and r11, declared.
        unsafe {
            asm!(
                "syscall",
                inlateout("rax") SYS_ARCH_PRCTL => ret,
                in("rdi") ARCH_REQ_XCOMP_PERM,
                in("rsi") XFEATURE_XTILEDATA,
                lateout("rcx") _,
                lateout("r11") _,
                options(nostack)
            );
        }
        ret == 0
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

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

/// The tile configuration: palette 1, all eight tiles 16 rows of 64 bytes.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

const fn full_tiles() -> TileConfig {
    let mut b = [0u8; 64];
    b[0] = 1;
    let mut t = 0;
    while t < 8 {
        b[16 + 2 * t] = 64; // bytes per row (u16, little end)
        b[48 + t] = TILE as u8; // rows
        t += 1;
    }
    TileConfig(b)
}
static CONFIG: TileConfig = full_tiles();

/// Packs `rows` x `k` of a strided operand into X row tiles: tile t of K step s holds rows
/// t*16.. of the operand, element (r, kk) of the tile at [r][kk]; rows and K past the ends
/// are zero. Element (r, kk) of the operand is `src[r * rs + kk * ks]`.
///
/// # Safety
/// Those elements readable; `out` holds rows.div_ceil(16) * k.div_ceil(32) tiles.
unsafe fn pack_rows(src: *const f32, rs: usize, ks: usize, rows: usize, k: usize, out: &mut [u16]) {
    let steps = k.div_ceil(TK);
    for t in 0..rows.div_ceil(TILE) {
        let rn = TILE.min(rows - t * TILE);
        for s in 0..steps {
            let tile = out[(t * steps + s) * TILE_ELEMS..][..TILE_ELEMS].as_mut_ptr();
            let kn = TK.min(k - s * TK);
            let p = src.add(t * TILE * rs + s * TK * ks);
            if ks == 1 {
                vec::rows_along_k(p, rs, rn, kn, tile);
            } else if rs == 1 {
                vec::pairs_across(p, ks, rn, kn, tile);
            } else {
                scalar_tile(|r, kk| *p.add(r * rs + kk * ks), rn, kn, tile);
            }
        }
    }
}

/// Packs `k` x `cols` of a strided operand into Y tiles (VNNI pairs): tile t of K step s
/// holds columns t*16.., row r of the tile the pairs (Y[2r][q], Y[2r + 1][q]) for
/// q = 0..16; zero past the ends. Element (kk, q) of the operand is `src[kk * ks + q * cs]`.
///
/// The layout is X's with the roles of the two indices taken by (q, kk) in pairs: tile
/// row r, u32 slot q holds the pair of K indices 2r, 2r + 1 of column q.
///
/// # Safety
/// Those elements readable; `out` holds cols.div_ceil(16) * k.div_ceil(32) tiles.
unsafe fn pack_pairs(
    src: *const f32,
    ks: usize,
    cs: usize,
    cols: usize,
    k: usize,
    out: &mut [u16],
) {
    let steps = k.div_ceil(TK);
    for t in 0..cols.div_ceil(TILE) {
        let qn = TILE.min(cols - t * TILE);
        for s in 0..steps {
            let tile = out[(t * steps + s) * TILE_ELEMS..][..TILE_ELEMS].as_mut_ptr();
            let kn = TK.min(k - s * TK);
            let p = src.add(s * TK * ks + t * TILE * cs);
            if cs == 1 {
                vec::pairs_along_q(|kk| p.add(kk * ks), qn, kn, tile);
            } else if ks == 1 {
                vec::rows_as_pairs(p, cs, qn, kn, tile);
            } else {
                // Slot (r, j) of the tile, j = 2q + half, is element (2r + half, q); an odd K
                // end leaves the last pair's second half past K, which stays zero.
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
    }
}

/// [`pack_pairs`] for A(q, kk) = `base[offs[kk] + q]` (a convolution's taps, see
/// `implicit.rs`) over a source already rounded to bf16: Y's element (kk, q) is the run of
/// tap kk at column q, and packing only pairs runs up.
///
/// # Safety
/// `offs` holds k offsets and `base[offs[kk] + q]` is readable for q < cols.
unsafe fn pack_pairs_koffs(
    base: *const u16,
    offs: *const usize,
    cols: usize,
    k: usize,
    out: &mut [u16],
) {
    let steps = k.div_ceil(TK);
    for t in 0..cols.div_ceil(TILE) {
        let qn = TILE.min(cols - t * TILE);
        for s in 0..steps {
            let tile = out[(t * steps + s) * TILE_ELEMS..][..TILE_ELEMS].as_mut_ptr();
            let kn = TK.min(k - s * TK);
            let taps = offs.add(s * TK);
            vec::pairs_along_q16(|kk| base.add(*taps.add(kk) + t * TILE), qn, kn, tile);
        }
    }
}

/// How the tile GEMM reads A: by strides, or one run per K index (an implicit im2col) of
/// a source rounded to bf16 beforehand.
#[derive(Clone, Copy)]
pub(crate) enum AOperand {
    Strided(Src),
    KOffsets {
        base: *const u16,
        offs: *const usize,
    },
}

impl AOperand {
    /// The block of A from row i, column p on.
    unsafe fn at(self, i: usize, p: usize) -> AOperand {
        match self {
            AOperand::Strided(a) => AOperand::Strided(a.at(i, p)),
            AOperand::KOffsets { base, offs } => AOperand::KOffsets {
                base: base.add(i),
                offs: offs.add(p),
            },
        }
    }
    /// Y tiles of A^T for rows [0, rows) and K [0, k) of this block.
    unsafe fn pack(self, rows: usize, k: usize, out: &mut [u16]) {
        match self {
            AOperand::Strided(a) => pack_pairs(a.ptr, a.cs, a.rs, rows, k, out),
            AOperand::KOffsets { base, offs } => pack_pairs_koffs(base, offs, rows, k, out),
        }
    }
}

/// One tile from an element function: slot (r, j) for r < rn, j < jn from `at`, zero
/// elsewhere.
unsafe fn scalar_tile(at: impl Fn(usize, usize) -> f32, rn: usize, jn: usize, tile: *mut u16) {
    for r in 0..TILE {
        for j in 0..TK {
            *tile.add(r * TK + j) = if r < rn && j < jn {
                to_bf16(at(r, j))
            } else {
                0
            };
        }
    }
}

/// The AVX-512 packers: `vcvtne2ps2bf16` rounds 32 floats at once; pairs are interleaved
/// by a 16-bit permute and columns written by 32-bit scatters.
mod vec {
    use super::{TILE, TK};
    use std::arch::x86_64::*;

    /// 32 bf16: `lo` (16 floats) in the first half, `hi` in the second.
    #[inline(always)]
    unsafe fn cvt2(lo: __m512, hi: __m512) -> __m512i {
        std::mem::transmute(_mm512_cvtne2ps_pbh(hi, lo))
    }

    /// [a0..a15, b0..b15] (u16) to [a0, b0, a1, b1, ...]: sixteen (a, b) pairs.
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
        _mm512_permutexvar_epi16(_mm512_loadu_si512(IDX.as_ptr() as *const _), v)
    }

    /// The first n of 16 floats from p (zero beyond; with n = 0 nothing is read).
    #[inline(always)]
    unsafe fn load(p: *const f32, n: usize) -> __m512 {
        if n >= 16 {
            _mm512_loadu_ps(p)
        } else {
            _mm512_maskz_loadu_ps(((1u32 << n) - 1) as u16, p)
        }
    }

    /// Row tiles with K contiguous: row r is 32 floats from p + r * rs.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn rows_along_k(p: *const f32, rs: usize, rn: usize, kn: usize, tile: *mut u16) {
        for r in 0..TILE {
            let v = if r < rn {
                let q = p.add(r * rs);
                cvt2(load(q, kn), load(q.wrapping_add(16), kn.saturating_sub(16)))
            } else {
                _mm512_setzero_si512()
            };
            _mm512_storeu_si512(tile.add(r * TK) as *mut _, v);
        }
    }

    /// Row tiles with the rows contiguous (K strided by ks): the values of K indices 2j and
    /// 2j + 1 across the 16 rows make 16 pairs, u32 column j of the tile; the 16 columns
    /// are transposed in registers into the tile's rows.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn pairs_across(p: *const f32, ks: usize, rn: usize, kn: usize, tile: *mut u16) {
        let mut cols = [_mm512_setzero_si512(); 16];
        for (j, col) in cols.iter_mut().enumerate() {
            let (k0, k1) = (2 * j, 2 * j + 1);
            if k0 >= kn {
                break;
            }
            let a = load(p.add(k0 * ks), rn);
            let b = if k1 < kn {
                load(p.add(k1 * ks), rn)
            } else {
                _mm512_setzero_ps()
            };
            *col = interleave(cvt2(a, b));
        }
        transpose16(&mut cols);
        for (r, row) in cols.iter().enumerate() {
            _mm512_storeu_si512(tile.add(r * TK) as *mut _, *row);
        }
    }

    /// Transposes a 16 x 16 matrix of u32 held as 16 rows: in four rounds of shuffles
    /// (pairs of lanes, quads, 128-bit blocks twice), each of 16 instructions.
    #[inline(always)]
    pub(super) unsafe fn transpose16(m: &mut [__m512i; 16]) {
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

    /// Pair tiles with the columns contiguous: row r pairs K indices 2r and 2r + 1, each
    /// a run of 16 columns starting at `run(kk)`.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn pairs_along_q(
        run: impl Fn(usize) -> *const f32,
        qn: usize,
        kn: usize,
        tile: *mut u16,
    ) {
        for r in 0..TILE {
            let (k0, k1) = (2 * r, 2 * r + 1);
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

    /// dst[i] = bf16(src[i]) for i < n.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn round_all(src: *const f32, n: usize, dst: *mut u16) {
        let mut i = 0;
        while i + 32 <= n {
            let v = cvt2(
                _mm512_loadu_ps(src.add(i)),
                _mm512_loadu_ps(src.add(i + 16)),
            );
            _mm512_storeu_si512(dst.add(i) as *mut _, v);
            i += 32;
        }
        if i < n {
            let r = n - i;
            let v = cvt2(
                load(src.add(i), r),
                load(src.wrapping_add(i + 16), r.saturating_sub(16)),
            );
            let mask = if r >= 32 { u32::MAX } else { (1u32 << r) - 1 };
            _mm512_mask_storeu_epi16(dst.add(i) as *mut _, mask, v);
        }
    }

    /// [`pairs_along_q`] over runs already in bf16: row r pairs the runs of K indices 2r
    /// and 2r + 1, 16 columns each, from `run(kk)`.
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

    /// Pair tiles with K contiguous: column q's 32 K values are 16 pairs already in
    /// order, u32 column q of the tile; transposed in registers into the tile's rows.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn rows_as_pairs(p: *const f32, cs: usize, qn: usize, kn: usize, tile: *mut u16) {
        let mut cols = [_mm512_setzero_si512(); 16];
        for (q, col) in cols.iter_mut().enumerate().take(qn) {
            let c = p.add(q * cs);
            *col = cvt2(load(c, kn), load(c.wrapping_add(16), kn.saturating_sub(16)));
        }
        transpose16(&mut cols);
        for (r, row) in cols.iter().enumerate() {
            _mm512_storeu_si512(tile.add(r * TK) as *mut _, *row);
        }
    }
}

/// Scratch for one block of T: 32 x 32 (row stride 32 f32) or 16 x 64 (row stride 64).
#[repr(C, align(64))]
struct Block([f32; 32 * 32]);

/// T[32 x 32] = X rows (two tiles from `x`) times Y columns (two tiles from `y`) over
/// `steps` K steps, stored into `out`. Consecutive K steps of one tile are 1 KB apart.
///
/// # Safety
/// AMX available and configured with `CONFIG` on this thread; `x` and `y` hold two tile
/// columns of `steps` tiles each, `x1 = x + steps` tiles, likewise `y1`.
unsafe fn block_2x2(
    x0: *const u16,
    x1: *const u16,
    y0: *const u16,
    y1: *const u16,
    steps: usize,
    out: &mut Block,
) {
    asm!(
        "tilezero tmm0",
        "tilezero tmm1",
        "tilezero tmm2",
        "tilezero tmm3"
    );
    for s in 0..steps {
        let o = s * TILE_ELEMS;
        asm!(
            "tileloadd tmm4, [{x0} + {st}*1]",
            "tileloadd tmm5, [{x1} + {st}*1]",
            "tileloadd tmm6, [{y0} + {st}*1]",
            "tileloadd tmm7, [{y1} + {st}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            x0 = in(reg) x0.add(o),
            x1 = in(reg) x1.add(o),
            y0 = in(reg) y0.add(o),
            y1 = in(reg) y1.add(o),
            st = in(reg) 64usize,
            options(nostack, readonly)
        );
    }
    let p = out.0.as_mut_ptr();
    asm!(
        "tilestored [{p} + {st}*1], tmm0",
        "tilestored [{p1} + {st}*1], tmm1",
        "tilestored [{p2} + {st}*1], tmm2",
        "tilestored [{p3} + {st}*1], tmm3",
        p = in(reg) p,
        p1 = in(reg) p.add(16),
        p2 = in(reg) p.add(16 * 32),
        p3 = in(reg) p.add(16 * 32 + 16),
        st = in(reg) 128usize,
        options(nostack)
    );
}

/// T[16 x 64] = one X tile row (from `x`) times four Y tile columns (`y`, `y + steps`,
/// `y + 2 steps`, `y + 3 steps` tiles), stored into `out` with row stride 64: for a C with
/// at most 16 columns left (a convolution with 16 output channels), where a 2 x 2 block
/// would spend half its products on a zero tile. Four accumulators, the X tile and three
/// Y tiles fill the eight tile registers; the fourth Y tile reuses the first's register.
///
/// # Safety
/// As [`block_2x2`], with four Y tile columns of `steps` tiles each.
unsafe fn block_1x4(x: *const u16, y: *const u16, steps: usize, out: &mut Block) {
    asm!(
        "tilezero tmm0",
        "tilezero tmm1",
        "tilezero tmm2",
        "tilezero tmm3"
    );
    let col = steps * TILE_ELEMS;
    for s in 0..steps {
        let o = s * TILE_ELEMS;
        asm!(
            "tileloadd tmm4, [{x} + {st}*1]",
            "tileloadd tmm5, [{y0} + {st}*1]",
            "tileloadd tmm6, [{y1} + {st}*1]",
            "tileloadd tmm7, [{y2} + {st}*1]",
            "tdpbf16ps tmm0, tmm4, tmm5",
            "tdpbf16ps tmm1, tmm4, tmm6",
            "tdpbf16ps tmm2, tmm4, tmm7",
            "tileloadd tmm5, [{y3} + {st}*1]",
            "tdpbf16ps tmm3, tmm4, tmm5",
            x = in(reg) x.add(o),
            y0 = in(reg) y.add(o),
            y1 = in(reg) y.add(o + col),
            y2 = in(reg) y.add(o + 2 * col),
            y3 = in(reg) y.add(o + 3 * col),
            st = in(reg) 64usize,
            options(nostack, readonly)
        );
    }
    let p = out.0.as_mut_ptr();
    asm!(
        "tilestored [{p} + {st}*1], tmm0",
        "tilestored [{p1} + {st}*1], tmm1",
        "tilestored [{p2} + {st}*1], tmm2",
        "tilestored [{p3} + {st}*1], tmm3",
        p = in(reg) p,
        p1 = in(reg) p.add(16),
        p2 = in(reg) p.add(32),
        p3 = in(reg) p.add(48),
        st = in(reg) 256usize,
        options(nostack)
    );
}

/// C[q][p] = alpha T[p][q] + beta C[q][p] for p < pm, q < qm, with T[p][q] at
/// `t[p * ld + q]` and C's element (q, p) at `corner[q * rs + p * cs]`; beta == 0 writes
/// without reading. With rs == 1 (the usual case after `gemm_raw`'s transposition) each p
/// is a few 16-float vectors.
///
/// # Safety
/// `t` readable and those elements of C writable; AVX-512F available.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn write_block(
    t: *const f32,
    ld: usize,
    pm: usize,
    qm: usize,
    alpha: f32,
    beta: f32,
    corner: *mut f32,
    rs: usize,
    cs: usize,
) {
    use std::arch::x86_64::*;
    if rs == 1 {
        let (va, vb) = (_mm512_set1_ps(alpha), _mm512_set1_ps(beta));
        for p in 0..pm {
            let (src, dst) = (t.add(p * ld), corner.add(p * cs));
            for h in 0..qm.div_ceil(16) {
                let n = qm.saturating_sub(16 * h).min(16);
                if n == 0 {
                    break;
                }
                let mask = if n == 16 {
                    0xFFFF
                } else {
                    ((1u32 << n) - 1) as u16
                };
                let v = _mm512_mul_ps(va, _mm512_loadu_ps(src.add(16 * h)));
                let out = if beta == 0.0 {
                    v
                } else {
                    _mm512_fmadd_ps(vb, _mm512_maskz_loadu_ps(mask, dst.add(16 * h)), v)
                };
                _mm512_mask_storeu_ps(dst.add(16 * h), mask, out);
            }
        }
        return;
    }
    for p in 0..pm {
        for q in 0..qm {
            let d = corner.add(q * rs + p * cs);
            let v = alpha * *t.add(p * ld + q);
            *d = if beta == 0.0 { v } else { v + beta * *d };
        }
    }
}

thread_local! {
    /// The bf16 copy of an offset-run GEMM's source.
    static SOURCE16: std::cell::RefCell<Vec<u16>> = const { std::cell::RefCell::new(Vec::new()) };
    static PACKS: std::cell::RefCell<(Vec<u16>, Vec<u16>)> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// C[m x n] = alpha A B + beta C on this thread, A and B rounded to bf16. m, n, k > 0.
///
/// # Safety
/// [`available`] is true; the views are valid for m, n, k and C overlaps neither A nor B.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_seq(
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: Src,
    b: Src,
    beta: f32,
    c: Dst,
) {
    gemm_seq_a(m, n, k, alpha, AOperand::Strided(a), b, beta, c)
}

/// [`gemm_seq`] with A(i, p) = `a_base[offs[p] + i]` (see `implicit.rs`).
///
/// # Safety
/// [`available`] is true; `offs` holds k offsets with `a_base[offs[p] + i]` readable for
/// i < m; B and C as for [`gemm_seq`].
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_seq_koffs(
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a_base: *const f32,
    offs: *const usize,
    b: Src,
    beta: f32,
    c: Dst,
) {
    // A 3 x 3 convolution reads each input value through nine taps: round the source
    // (everything the runs reach) to bf16 once, not once per tap.
    let extent = std::slice::from_raw_parts(offs, k)
        .iter()
        .max()
        .map_or(0, |&o| o + m);
    SOURCE16.with(|src| {
        let mut src = src.borrow_mut();
        src.resize(extent, 0);
        vec::round_all(a_base, extent, src.as_mut_ptr());
        let a = AOperand::KOffsets {
            base: src.as_ptr(),
            offs,
        };
        gemm_seq_a(m, n, k, alpha, a, b, beta, c)
    })
}

#[allow(clippy::too_many_arguments)]
unsafe fn gemm_seq_a(
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: AOperand,
    b: Src,
    beta: f32,
    c: Dst,
) {
    asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack, readonly));
    PACKS.with(|packs| {
        let (ya, xb) = &mut *packs.borrow_mut();
        let mut block = Block([0.0; 32 * 32]);
        for q0 in (0..m).step_by(QC) {
            let qn = QC.min(m - q0);
            let qt = qn.div_ceil(64) * 4; // Y tiles, a multiple of four (see block_1x4)
            for k0 in (0..k).step_by(KC) {
                let kn = KC.min(k - k0);
                let steps = kn.div_ceil(TK);
                let beta_here = if k0 == 0 { beta } else { 1.0 };
                // A^T: element (kk, q) = A[q0 + q][k0 + kk].
                ya.resize(qt * steps * TILE_ELEMS, 0);
                a.at(q0, k0).pack(qn, kn, ya);
                ya[qn.div_ceil(TILE) * steps * TILE_ELEMS..].fill(0);
                for p0 in (0..n).step_by(PC) {
                    let pn = PC.min(n - p0);
                    let pt = pn.div_ceil(32) * 2;
                    // B^T: element (p, kk) = B[k0 + kk][p0 + p].
                    xb.resize(pt * steps * TILE_ELEMS, 0);
                    pack_rows(b.ptr.add(k0 * b.rs + p0 * b.cs), b.cs, b.rs, pn, kn, xb);
                    xb[pn.div_ceil(TILE) * steps * TILE_ELEMS..].fill(0);
                    for pb in (0..pn).step_by(32) {
                        let x0 = xb.as_ptr().add((pb / TILE) * steps * TILE_ELEMS);
                        let x1 = x0.add(steps * TILE_ELEMS);
                        let pm = 32.min(pn - pb);
                        if pm <= TILE {
                            // One X tile left: blocks of 16 x 64.
                            for qb in (0..qn).step_by(64) {
                                let y0 = ya.as_ptr().add((qb / TILE) * steps * TILE_ELEMS);
                                block_1x4(x0, y0, steps, &mut block);
                                let qm = 64.min(qn - qb);
                                let corner = c.ptr.add((p0 + pb) * c.cs + (q0 + qb) * c.rs);
                                write_block(
                                    block.0.as_ptr(),
                                    64,
                                    pm,
                                    qm,
                                    alpha,
                                    beta_here,
                                    corner,
                                    c.rs,
                                    c.cs,
                                );
                            }
                            continue;
                        }
                        for qb in (0..qn).step_by(32) {
                            let y0 = ya.as_ptr().add((qb / TILE) * steps * TILE_ELEMS);
                            let y1 = y0.add(steps * TILE_ELEMS);
                            block_2x2(x0, x1, y0, y1, steps, &mut block);
                            // T[p][q] is C[q0 + qb + q][p0 + pb + p].
                            let qm = 32.min(qn - qb);
                            let corner = c.ptr.add((p0 + pb) * c.cs + (q0 + qb) * c.rs);
                            write_block(
                                block.0.as_ptr(),
                                32,
                                pm,
                                qm,
                                alpha,
                                beta_here,
                                corner,
                                c.rs,
                                c.cs,
                            );
                        }
                    }
                }
            }
        }
    });
    asm!("tilerelease", options(nostack));
}

/// [`gemm_seq`] on `t` threads: C cut into a grid of blocks of whole 32 x 32 tiles.
///
/// # Safety
/// As [`gemm_seq`], and C's elements pairwise distinct.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm(
    t: usize,
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: Src,
    b: Src,
    beta: f32,
    c: Dst,
) {
    #[cfg(feature = "threads")]
    if t > 1 {
        use rayon::prelude::*;
        let (tm, tn) = super::driver::grid(m, n, 32, 32, t);
        if tm * tn > 1 {
            let bm = m.div_ceil(32).div_ceil(tm) * 32;
            let bn = n.div_ceil(32).div_ceil(tn) * 32;
            (0..tm * tn).into_par_iter().for_each(|task| {
                let (i0, j0) = ((task / tn) * bm, (task % tn) * bn);
                if i0 >= m || j0 >= n {
                    return;
                }
                // SAFETY: disjoint blocks of an injective C; A and B read-only.
                unsafe {
                    gemm_seq(
                        bm.min(m - i0),
                        bn.min(n - j0),
                        k,
                        alpha,
                        a.at(i0, 0),
                        b.at(0, j0),
                        beta,
                        c.at(i0, j0),
                    )
                }
            });
            return;
        }
    }
    let _ = t;
    gemm_seq(m, n, k, alpha, a, b, beta, c)
}

#[cfg(test)]
mod tests {
    use super::*;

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
        if !available() {
            return; // the packers use AVX512-BF16, which only AMX machines are sure to have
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
        if !available() {
            return;
        }
        use std::arch::x86_64::*;
        let mut m = [unsafe { _mm512_setzero_si512() }; 16];
        let src: Vec<u32> = (0..256).collect();
        for (i, row) in m.iter_mut().enumerate() {
            *row = unsafe { _mm512_loadu_si512(src[i * 16..].as_ptr() as *const _) };
        }
        #[target_feature(enable = "avx512f")]
        unsafe fn run(m: &mut [__m512i; 16]) {
            vec::transpose16(m)
        }
        unsafe { run(&mut m) };
        for (i, row) in m.iter().enumerate() {
            let mut out = [0u32; 16];
            unsafe { _mm512_storeu_si512(out.as_mut_ptr() as *mut _, *row) };
            for (j, &v) in out.iter().enumerate() {
                assert_eq!(v, (j * 16 + i) as u32, "({i}, {j})");
            }
        }
    }

    #[test]
    fn vector_rounding_matches_the_scalar_one() {
        if !available() {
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
