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
//! B^T into row tiles (`pack.rs`); then every 32 x 32 block of C is 2 x 2 tiles (16 x 64 as
//! 1 x 4 where at most 16 columns are left) accumulated over the chunk's K, stored to a
//! scratch block and added into C with alpha and beta.
//!
//! Linux lends the tile state to a process only on request (`arch_prctl`), made once.

mod conv;
mod pack;

use super::driver::{Dst, Src};
pub(crate) use conv::ConvTiles;
pub use pack::{from_bf16, to_bf16};
use pack::{pack_rows, vec};
pub(crate) use pack::{AOperand, KeptTiles};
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

/// A tile configuration for `ldtilecfg`: the palette, then each tile's bytes per row and
/// rows.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

/// Palette 1 with tile t of `rows[t]` rows of `bytes[t]` bytes.
const fn tiles(rows: [u8; 8], bytes: [u8; 8]) -> TileConfig {
    let mut b = [0u8; 64];
    b[0] = 1;
    let mut t = 0;
    while t < 8 {
        b[16 + 2 * t] = bytes[t]; // bytes per row (u16, little end)
        b[48 + t] = rows[t];
        t += 1;
    }
    TileConfig(b)
}
/// Every tile 16 rows of 64 bytes: K steps of 32.
static CONFIG: TileConfig = tiles([16; 8], [64; 8]);
/// K steps of 16 (a convolution of 16 channels, `conv.rs`): X tiles 16 rows of 32 bytes,
/// Y tiles 8 pair rows, for the registers of [`block_2x2`] (X tmm4-5, Y tmm6-7) and of
/// [`block_1x4`] (X tmm4, Y tmm5-7).
static HALF_2X2: TileConfig = tiles(
    [16, 16, 16, 16, 16, 16, 8, 8],
    [64, 64, 64, 64, 32, 32, 64, 64],
);
static HALF_1X4: TileConfig = tiles(
    [16, 16, 16, 16, 16, 8, 8, 8],
    [64, 64, 64, 64, 32, 64, 64, 64],
);

/// Where a block's X tiles are: K steps `step` bytes apart, rows `stride` bytes apart
/// (the packed weights: 1 KB steps of 64-byte rows, or 512-byte steps of 32-byte rows
/// under a half configuration).
#[derive(Clone, Copy)]
struct XTiles {
    step: usize,
    stride: usize,
}

/// X tiles of full K steps.
const X_FULL: XTiles = XTiles {
    step: TILE_ELEMS * 2,
    stride: TK * 2,
};

/// Scratch for one block of T: 32 x 32 (row stride 32 f32) or 16 x 64 (row stride 64).
#[repr(C, align(64))]
struct Block([f32; 32 * 32]);

/// Where a block's Y tiles are: K step s of the first tile column at `base + offs[s]`
/// (bytes), each later column `next` bytes on, rows `stride` bytes apart. The GEMM's packed
/// tiles are `LINEAR` steps of 1 KB with 64-byte rows; a direct convolution's
/// (`conv.rs`) are read in place from its channel-paired image.
#[derive(Clone, Copy)]
struct YTiles {
    base: *const u8,
    offs: *const usize,
    stride: usize,
    next: usize,
}

/// Byte offsets of consecutive packed tiles: the K steps of one packed chunk.
static LINEAR: [usize; KC / TK] = {
    let mut o = [0usize; KC / TK];
    let mut s = 0;
    while s < KC / TK {
        o[s] = s * TILE_ELEMS * 2;
        s += 1;
    }
    o
};

impl YTiles {
    /// The packed tiles from `first` on: `steps` K steps of 1 KB, columns `steps` tiles apart.
    fn packed(first: *const u16, steps: usize) -> YTiles {
        debug_assert!(steps <= LINEAR.len());
        YTiles {
            base: first as *const u8,
            offs: LINEAR.as_ptr(),
            stride: 2 * TK,
            next: steps * TILE_ELEMS * 2,
        }
    }
}

/// T[32 x 32] = X rows (two tiles from `x0`, `x1`) times Y columns (two tiles of `y`) over
/// `steps` K steps, stored into `out`; the X tiles' steps and rows as `xt` says.
///
/// One `asm!` block from the zeroing to the store, declaring every tile register it uses:
/// tile registers hold nothing the compiler knows of across blocks.
///
/// # Safety
/// AMX available and configured on this thread with `CONFIG`, or `HALF_2X2` for half K
/// steps; `x0`, `x1` each hold `steps` >= 1 tiles `xt.step` bytes apart, and `y` `steps`
/// readable steps of two columns.
unsafe fn block_2x2(
    x0: *const u16,
    x1: *const u16,
    xt: XTiles,
    y: YTiles,
    steps: usize,
    out: &mut Block,
) {
    debug_assert!(steps >= 1);
    let p = out.0.as_mut_ptr();
    // SAFETY: AMX is configured on this thread with tiles of the shapes used (this
    // function's contract). The loop runs `steps` >= 1 times, each loading one X tile from
    // x0 and x1 and the two Y tiles of one step, all readable by the contract, and
    // advancing by whole steps. The stores write 16 rows of 2 x 64 bytes at 128-byte
    // strides from `p` and from `p2` (row 16): exactly the 32 x 32 f32 of `out`. Every tile
    // register and scratch register used is declared.
    unsafe {
        asm!(
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            "2:",
            "tileloadd tmm4, [{x0} + {xst}*1]",
            "tileloadd tmm5, [{x1} + {xst}*1]",
            "mov {t}, qword ptr [{yo}]",
            "add {t}, {yb}",
            "tileloadd tmm6, [{t} + {yst}*1]",
            "add {t}, {ynx}",
            "tileloadd tmm7, [{t} + {yst}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            "add {x0}, {xs}",
            "add {x1}, {xs}",
            "add {yo}, 8",
            "dec {n}",
            "jnz 2b",
            "tilestored [{p} + {ost}*1], tmm0",
            "tilestored [{p} + {ost}*1 + 64], tmm1",
            "tilestored [{p2} + {ost}*1], tmm2",
            "tilestored [{p2} + {ost}*1 + 64], tmm3",
            x0 = inout(reg) x0 => _,
            x1 = inout(reg) x1 => _,
            yo = inout(reg) y.offs => _,
            yb = in(reg) y.base,
            ynx = in(reg) y.next,
            yst = in(reg) y.stride,
            t = out(reg) _,
            n = inout(reg) steps => _,
            p = in(reg) p,
            p2 = in(reg) p.add(16 * 32),
            xst = in(reg) xt.stride,
            xs = in(reg) xt.step,
            ost = in(reg) 128usize,
            out("tmm0") _,
            out("tmm1") _,
            out("tmm2") _,
            out("tmm3") _,
            out("tmm4") _,
            out("tmm5") _,
            out("tmm6") _,
            out("tmm7") _,
            options(nostack)
        )
    };
}

/// T[16 x 64] = one X tile row (from `x`) times four Y tile columns of `y`, stored into
/// `out` with row stride 64: for a C with at most 16 columns left (a convolution with 16
/// output channels), where a 2 x 2 block would spend half its products on a zero tile.
/// Four accumulators, the X tile and three Y tiles fill the eight tile registers; the
/// fourth Y tile reuses the first's register.
///
/// # Safety
/// As [`block_2x2`] (`HALF_1X4` for half K steps), with `y` of four columns.
unsafe fn block_1x4(x: *const u16, xt: XTiles, y: YTiles, steps: usize, out: &mut Block) {
    debug_assert!(steps >= 1);
    let p = out.0.as_mut_ptr();
    // SAFETY: AMX is configured on this thread with tiles of the shapes used (this
    // function's contract). The loop runs `steps` >= 1 times, each loading one X tile from
    // x and the four Y tiles of one step, all readable by the contract, and advancing by
    // whole steps. The stores write 16 rows of 4 x 64 bytes at 256-byte strides from `p`:
    // exactly the 16 x 64 f32 of `out`. Every tile register and scratch register used is
    // declared.
    unsafe {
        asm!(
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            "2:",
            "tileloadd tmm4, [{x} + {xst}*1]",
            "mov {t}, qword ptr [{yo}]",
            "add {t}, {yb}",
            "tileloadd tmm5, [{t} + {yst}*1]",
            "add {t}, {ynx}",
            "tileloadd tmm6, [{t} + {yst}*1]",
            "add {t}, {ynx}",
            "tileloadd tmm7, [{t} + {yst}*1]",
            "tdpbf16ps tmm0, tmm4, tmm5",
            "tdpbf16ps tmm1, tmm4, tmm6",
            "tdpbf16ps tmm2, tmm4, tmm7",
            "add {t}, {ynx}",
            "tileloadd tmm5, [{t} + {yst}*1]",
            "tdpbf16ps tmm3, tmm4, tmm5",
            "add {x}, {xs}",
            "add {yo}, 8",
            "dec {n}",
            "jnz 2b",
            "tilestored [{p} + {ost}*1], tmm0",
            "tilestored [{p} + {ost}*1 + 64], tmm1",
            "tilestored [{p} + {ost}*1 + 128], tmm2",
            "tilestored [{p} + {ost}*1 + 192], tmm3",
            x = inout(reg) x => _,
            yo = inout(reg) y.offs => _,
            yb = in(reg) y.base,
            ynx = in(reg) y.next,
            yst = in(reg) y.stride,
            t = out(reg) _,
            n = inout(reg) steps => _,
            p = in(reg) p,
            xst = in(reg) xt.stride,
            xs = in(reg) xt.step,
            ost = in(reg) 256usize,
            out("tmm0") _,
            out("tmm1") _,
            out("tmm2") _,
            out("tmm3") _,
            out("tmm4") _,
            out("tmm5") _,
            out("tmm6") _,
            out("tmm7") _,
            options(nostack)
        )
    };
}

/// C[q][p] = alpha T[p][q] + beta C[q][p] for p < pm, q < qm, with T[p][q] at
/// `t[p * ld + q]` and C's element (q, p) at `corner[q * rs + p * cs]`; beta == 0 writes
/// without reading. With rs == 1 (the usual case after `gemm_raw`'s transposition) each p
/// is a few 16-float vectors.
///
/// # Safety
/// `t[p * ld + q]` readable for p < pm and q < qm rounded up to 16 when rs == 1 (a
/// full-width load), else q < qm; those elements of C readable and writable; AVX-512F
/// available.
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
            // SAFETY: p < pm: row p of T and column p of C's block (this function's
            // contract).
            let (src, dst) = unsafe { (t.add(p * ld), corner.add(p * cs)) };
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
                // SAFETY: 16 h < qm: T's 16 values from q = 16 h are readable (row p holds
                // qm rounded up to 16), and the mask keeps C's n = min(qm - 16 h, 16)
                // elements from there, all inside the block; masked-off lanes are not
                // accessed.
                unsafe {
                    let v = _mm512_mul_ps(va, _mm512_loadu_ps(src.add(16 * h)));
                    let out = if beta == 0.0 {
                        v
                    } else {
                        _mm512_fmadd_ps(vb, _mm512_maskz_loadu_ps(mask, dst.add(16 * h)), v)
                    };
                    _mm512_mask_storeu_ps(dst.add(16 * h), mask, out);
                }
            }
        }
        return;
    }
    for p in 0..pm {
        for q in 0..qm {
            // SAFETY: p < pm, q < qm: an element of T and of C's block (this function's
            // contract).
            unsafe {
                let d = corner.add(q * rs + p * cs);
                let v = alpha * *t.add(p * ld + q);
                *d = if beta == 0.0 { v } else { v + beta * *d };
            }
        }
    }
}

/// [`gemm_seq_a`] with A(i, p) = `a_base[offs[p] + i]` (see `implicit.rs`).
///
/// # Safety
/// [`available`] is true; `offs` holds k offsets and all of `a_base[0 .. max(offs) + m)` is
/// readable (the whole source is rounded to bf16 first, gaps between runs included); B
/// and C as for [`gemm_seq_a`].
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
    // SAFETY: `offs` holds k offsets (this function's contract).
    let extent = unsafe { std::slice::from_raw_parts(offs, k) }
        .iter()
        .max()
        .map_or(0, |&o| o + m);
    crate::scratch::with(&crate::scratch::AMX_SOURCE, |src| {
        crate::scratch::fit(src, extent, 0);
        // SAFETY: `a_base[..extent]` is readable (this function's contract) and `src` was
        // just made to hold `extent` values; `available` implies the AVX512-BF16/BW packers'
        // instructions.
        unsafe { vec::round_all(a_base, extent, src.as_mut_ptr()) };
        let a = AOperand::KOffsets {
            base: src.as_ptr(),
            offs,
        };
        // SAFETY: A is now the bf16 copy, with every offs[p] + i < extent inside it, and
        // stays on this thread (`gemm_seq_a`, never `gemm`); B and C by this function's
        // contract.
        unsafe { gemm_seq_a(m, n, k, alpha, a, b, beta, c) }
    })
}

/// C[m x n] = alpha A B + beta C on this thread, A and B rounded to bf16. m, n, k > 0.
///
/// # Safety
/// [`available`] is true; the views are valid for m, n, k and C overlaps neither A nor B;
/// a kept A is a packing of an A [m, k] whose values are still those packed.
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
    // SAFETY: AMX is available and this thread may use its tiles (`available`, this
    // function's contract); CONFIG is a valid 64-byte palette-1 configuration.
    unsafe { asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack, readonly)) };
    // Released however this returns (a panic included), so the thread does not keep the
    // tile state, which makes every context switch save it.
    let _release = TileRelease;
    crate::scratch::with(&crate::scratch::AMX_PANELS, |packs| {
        let (ya, xb) = packs;
        let mut block = Block([0.0; 32 * 32]);
        for q0 in (0..m).step_by(QC) {
            let qn = QC.min(m - q0);
            let qt = qn.div_ceil(64) * 4; // Y tiles, a multiple of four (see block_1x4)
            for k0 in (0..k).step_by(KC) {
                let kn = KC.min(k - k0);
                let steps = kn.div_ceil(TK);
                let beta_here = if k0 == 0 { beta } else { 1.0 };
                // A^T: element (kk, q) = A[q0 + q][k0 + kk].
                // SAFETY: q0 < m, k0 < k: element (q0, k0) of A; q0 is a multiple of QC and
                // k0 of KC, as a kept A's blocks need.
                let a_here = unsafe { a.at(q0, k0) };
                // SAFETY: a kept A is a packing of all of A [m, k] (this function's
                // contract), which holds the tiles of this block's qn rows and kn K values.
                let y_tiles = match unsafe { a_here.kept_tiles(kn) } {
                    Some(kept) => kept,
                    None => {
                        crate::scratch::fit(ya, qt * steps * TILE_ELEMS, 0);
                        // SAFETY: the block's qn x kn values of A are readable (this
                        // function's contract) and `ya` holds qt >= qn.div_ceil(16) tile
                        // columns of `steps` tiles; the packers' instructions come with
                        // `available`.
                        unsafe { a_here.pack(qn, kn, ya) };
                        ya[qn.div_ceil(TILE) * steps * TILE_ELEMS..qt * steps * TILE_ELEMS].fill(0);
                        ya.as_ptr()
                    }
                };
                for p0 in (0..n).step_by(PC) {
                    let pn = PC.min(n - p0);
                    let pt = pn.div_ceil(32) * 2;
                    // B^T: element (p, kk) = B[k0 + kk][p0 + p].
                    crate::scratch::fit(xb, pt * steps * TILE_ELEMS, 0);
                    // SAFETY: B's block of kn x pn values from (k0, p0) is readable (this
                    // function's contract), and `xb` holds pt >= pn.div_ceil(16) tile rows
                    // of `steps` tiles; the packers' instructions come with `available`.
                    unsafe { pack_rows(b.ptr.add(k0 * b.rs + p0 * b.cs), b.cs, b.rs, pn, kn, xb) };
                    xb[pn.div_ceil(TILE) * steps * TILE_ELEMS..pt * steps * TILE_ELEMS].fill(0);
                    for pb in (0..pn).step_by(32) {
                        // SAFETY: pb < pn: tile row pb / 16 < pt of the packed B^T.
                        let x0 = unsafe { xb.as_ptr().add((pb / TILE) * steps * TILE_ELEMS) };
                        let pm = 32.min(pn - pb);
                        // One X tile left: blocks of 16 x 64, else of 32 x 32.
                        let wide = pm <= TILE;
                        let width = if wide { 64 } else { 32 };
                        for qb in (0..qn).step_by(width) {
                            // SAFETY: the tiles are configured (CONFIG, above). X: tile rows
                            // pb / 16 and, for a 2 x 2 block (pm > 16), the next, both < pt
                            // (zero-filled past pn). Y: tile columns qb / 16 .. + 2 (or + 4
                            // when wide) of `steps` steps each, < qt, a multiple of four, in
                            // the packing or in a kept A (whose row tiles count four zero
                            // tiles past the last row), zero past qn.
                            unsafe {
                                let y0 = y_tiles.add((qb / TILE) * steps * TILE_ELEMS);
                                let y = YTiles::packed(y0, steps);
                                if wide {
                                    block_1x4(x0, X_FULL, y, steps, &mut block);
                                } else {
                                    let x1 = x0.add(steps * TILE_ELEMS);
                                    block_2x2(x0, x1, X_FULL, y, steps, &mut block);
                                }
                            }
                            // T[p][q] is C[q0 + qb + q][p0 + pb + p].
                            let qm = width.min(qn - qb);
                            let t = block.0.as_ptr();
                            // SAFETY: C's elements (q0 + qb + q, p0 + pb + p) for q < qm,
                            // p < pm are inside C [m, n] (this function's contract); T holds
                            // pm rows of `width` >= qm rounded up to 16; AVX-512F comes with
                            // `available`.
                            unsafe {
                                let corner = c.ptr.add((p0 + pb) * c.cs + (q0 + qb) * c.rs);
                                write_block(t, width, pm, qm, alpha, beta_here, corner, c.rs, c.cs);
                            }
                        }
                    }
                }
            }
        }
    });
}

/// Releases this thread's tile state when dropped.
struct TileRelease;

impl Drop for TileRelease {
    fn drop(&mut self) {
        // SAFETY: only made after `ldtilecfg` on AMX hardware; `tilerelease` just returns
        // the tiles to their initial state.
        unsafe { asm!("tilerelease", options(nostack)) }
    }
}

/// C[m x n] = alpha A B + beta C, A and B rounded to bf16 (A by strides, or a kept
/// packing of it), on `t` threads: C cut into a grid of blocks of whole 32 x 32 tiles.
///
/// # Safety
/// As [`gemm_seq_a`], and C's elements pairwise distinct.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm(
    t: usize,
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: AOperand,
    b: Src,
    beta: f32,
    c: Dst,
) {
    #[cfg(feature = "threads")]
    if t > 1 {
        let (tm, tn) = super::driver::grid(m, n, 32, 32, t);
        if tm * tn > 1 {
            super::driver::for_each_block(m, n, 32, 32, tm, tn, |i0, j0, mm, nn| {
                // SAFETY: disjoint blocks of an injective C; A and B read-only; the blocks
                // start at whole tiles (i0 a multiple of 32), as a kept A needs.
                unsafe {
                    gemm_seq_a(
                        mm,
                        nn,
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
    // SAFETY: this function's contract, passed on.
    unsafe { gemm_seq_a(m, n, k, alpha, a, b, beta, c) }
}
