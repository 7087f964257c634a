//! The NEON microkernel (aarch64): an 8 x 12 register tile of C (MR = 8, NR = 12).
//!
//! Why 8 x 12: aarch64 has 32 vector registers of 4 f32. 2 x 12 = 24 accumulators + 2 for
//! the A column + 3 holding the step's 12 values of B = 29 registers, none spilled. Each B
//! value is used in place by `fmla v.4s, a.4s, b.s[lane]` (multiply by element), so B needs
//! no broadcasts: per K step 2 + 3 vector loads feed 24 FMAs. A Cortex-A76 / A78 / Neoverse
//! core issues two 128-bit FMAs per cycle with 4 cycles latency, so 8 accumulators in flight
//! would do; 24 leave slack for the loads. This is the shape BLIS and OpenBLAS chose for
//! ARMv8 cores of this class; 16 x 6 has fewer flops per loaded value (4.4 against 4.8).
//!
//! Vectors run along M, as in the x86 kernels (the driver transposes a row-major C so that
//! holds); every edge size (1 or 2 vectors, 1..=12 columns) is its own monomorphised tile.

// Index loops over the register tile read as the math does (acc[j][v] += a[v] * b[j]).
#![allow(clippy::needless_range_loop)]

#[cfg(target_arch = "aarch64")]
use std::arch::aarch64::*;

pub const MR: usize = 8;
pub const NR: usize = 12;

/// acc[j][v] += a[v] * b[j] for the columns j < NC, B's values held as three vectors of four
/// (`b[j / 4]`, lane `j % 4`). The lane of `vfmaq_laneq_f32` must be a constant, hence the
/// macro spelling out all twelve; `j < NC` is a constant too, so unused columns vanish.
#[cfg(target_arch = "aarch64")]
macro_rules! fma_columns {
    ($acc:ident, $a:ident, $b:ident, $nc:ident, $mv:ident; $(($j:literal, $q:literal, $l:literal)),*) => {
        $(
            if $j < $nc {
                for v in 0..$mv {
                    $acc[$j][v] = vfmaq_laneq_f32::<$l>($acc[$j][v], $a[v], $b[$q]);
                }
            }
        )*
    };
}

/// One tile: C[0..m, 0..NC] = alpha * Apanel * Bpanel + beta * C (beta == 0: overwrite).
/// `pa` is a packed A panel (K steps of MR); `pb` a packed B panel (K steps of NR) when
/// PACKED_B, else B itself with unit K stride and column stride `ldb`.
///
/// # Safety
/// `pa` must hold k * MR elements; with PACKED_B `pb` must hold k * NR elements, else
/// `pb[p + j * ldb]` be readable for p < k, j < NC; C must be readable and writable for
/// i < m <= 4 * MV, j < NC at `c[i * rs_c + j * cs_c]`.
#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<const MV: usize, const NC: usize, const PACKED_B: bool>(
    k: usize,
    pa: *const f32,
    pb: *const f32,
    ldb: usize,
    c: *mut f32,
    rs_c: usize,
    cs_c: usize,
    m: usize,
    alpha: f32,
    beta: f32,
) {
    let zero = vdupq_n_f32(0.0);
    let mut acc = [[zero; MV]; NC];
    let mut pa = pa;
    let mut pb = pb;
    for _ in 0..k {
        // SAFETY: one of the k K steps: `pa` is at the panel's step (MR values, readable);
        // with PACKED_B `pb` is at the packed panel's step (NR values, readable), else B's
        // step p has NC values ldb apart (this function's contract); the pointers move on.
        unsafe {
            let mut a = [zero; MV];
            for v in 0..MV {
                a[v] = vld1q_f32(pa.add(v * 4));
            }
            let b = if PACKED_B {
                [vld1q_f32(pb), vld1q_f32(pb.add(4)), vld1q_f32(pb.add(8))]
            } else {
                // Gathered into a zeroed step: only NC columns of B exist.
                let mut step = [0f32; NR];
                for j in 0..NC {
                    step[j] = *pb.add(j * ldb);
                }
                [
                    vld1q_f32(step.as_ptr()),
                    vld1q_f32(step.as_ptr().add(4)),
                    vld1q_f32(step.as_ptr().add(8)),
                ]
            };
            fma_columns!(acc, a, b, NC, MV;
                (0, 0, 0), (1, 0, 1), (2, 0, 2), (3, 0, 3),
                (4, 1, 0), (5, 1, 1), (6, 1, 2), (7, 1, 3),
                (8, 2, 0), (9, 2, 1), (10, 2, 2), (11, 2, 3));
            pa = pa.add(MR);
            pb = pb.add(if PACKED_B { NR } else { 1 });
        }
    }

    if rs_c == 1 && m == 4 * MV {
        // Whole vectors of a contiguous column: load and store them directly.
        let va = vdupq_n_f32(alpha);
        for j in 0..NC {
            // SAFETY: column j < NC of C, rows 0..m = 4 * MV, readable and writable at unit
            // stride (this function's contract).
            unsafe {
                let col = c.add(j * cs_c);
                for v in 0..MV {
                    let mut r = vmulq_f32(va, acc[j][v]);
                    if beta != 0.0 {
                        r = vfmaq_n_f32(r, vld1q_f32(col.add(v * 4)), beta);
                    }
                    vst1q_f32(col.add(v * 4), r);
                }
            }
        }
    } else {
        // A partial tile or a strided C: through a buffer, element by element.
        let mut buf = [0f32; MR * NR];
        for j in 0..NC {
            for v in 0..MV {
                // SAFETY: j * MR + v * 4 + 4 <= NC * MR <= MR * NR, inside `buf`.
                unsafe { vst1q_f32(buf.as_mut_ptr().add(j * MR + v * 4), acc[j][v]) };
            }
        }
        // SAFETY: C is readable and writable for i < m, j < NC (this function's contract).
        unsafe { super::micro_scalar::store_strided(&buf, MR, m, NC, c, rs_c, cs_c, alpha, beta) };
    }
}

/// Runs the kernel specialised for this edge: m <= MR rows, n <= NR columns.
///
/// # Safety
/// 1 <= m <= MR, 1 <= n <= NR; `pa` holds k * MR elements, and when `lda != 0` is writable,
/// with A's panel readable at `a_src[i + p * lda]` for i < MR, p < k; when `ldb == 0` `pb`
/// holds a packed panel of k * NR elements, else `pb[p + j * ldb]` is readable for p < k,
/// j < n; C is readable and writable at `c[i * rs_c + j * cs_c]` for i < m, j < n.
#[cfg(target_arch = "aarch64")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn run(
    k: usize,
    pa: *const f32,
    a_src: *const f32,
    lda: usize,
    pb: *const f32,
    ldb: usize,
    c: *mut f32,
    rs_c: usize,
    cs_c: usize,
    m: usize,
    n: usize,
    alpha: f32,
    beta: f32,
) {
    // This kernel's `Kernel` never asks for fused packing; honour it anyway by copying.
    if lda != 0 {
        // SAFETY: A's panel and `pa` as this function's contract states them.
        unsafe { super::pack::copy_a_panel::<MR>(k, a_src, lda, pa as *mut f32) };
    }
    macro_rules! by_n {
        ($mv:literal, $pk:literal) => {
            // SAFETY: NEON is aarch64's baseline; the caller guarantees the panels and C for
            // this m x n tile (this function's contract); `$mv` vectors cover m (m > 4 picks
            // 2), and the n-column tile reads and writes only n <= NR columns.
            unsafe {
                match n {
                    1 => tile::<$mv, 1, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    2 => tile::<$mv, 2, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    3 => tile::<$mv, 3, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    4 => tile::<$mv, 4, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    5 => tile::<$mv, 5, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    6 => tile::<$mv, 6, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    7 => tile::<$mv, 7, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    8 => tile::<$mv, 8, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    9 => tile::<$mv, 9, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    10 => tile::<$mv, 10, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    11 => tile::<$mv, 11, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    _ => tile::<$mv, 12, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                }
            }
        };
    }
    match (m > 4, ldb == 0) {
        (true, true) => by_n!(2, true),
        (true, false) => by_n!(2, false),
        (false, true) => by_n!(1, true),
        (false, false) => by_n!(1, false),
    }
}
