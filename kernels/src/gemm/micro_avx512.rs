//! The AVX-512 microkernel: a 32 x 12 register tile of C (MR = 32, NR = 12).
//!
//! Why 32 x 12: an FMA has 4 cycles latency and two FMA ports, so at least 8 independent
//! accumulators must be in flight, and we want 12 or more for slack. 32 x 12 uses
//! 2 x 12 = 24 zmm accumulators + 2 for the A column + 1 for a B broadcast = 27 of the 32
//! registers. Per K step it loads 2 vectors of A and broadcasts 12 values of B: 24 FMAs
//! (12 cycles on 2 ports) for 14 loads (under 5 cycles on 3 load ports).
//! Its flops per loaded element (32*12 / (32+12) = 8.7) beat the taller 48 x 8 (6.9).
//!
//! Vectors run along M (the tile's columns are 32 contiguous rows of C when C.rs == 1; the
//! driver transposes the problem so that this holds for row-major C as well).
//! Every edge size (M rest 1..32 via masks and 1 or 2 vectors, N rest 1..12 via a const
//! generic) is its own monomorphised kernel, so edges waste no FMAs on padding columns.

// Index loops over the register tile read as the math does (acc[j][v] += a[v] * b[j]).
#![allow(clippy::needless_range_loop)]

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

pub const MR: usize = 32;
pub const NR: usize = 12;

/// One tile: C[0..m, 0..NC] = alpha * Apanel * Bpanel + beta * C (beta == 0: overwrite).
/// `pa` is a packed A panel (K steps of MR), which FUSE_A first fills from `a_src` (A
/// itself: unit M stride, K stride `lda`) while computing; `pb` a packed B panel (K steps of NR) when
/// PACKED_B, else B itself with unit K stride and column stride `ldb`.
///
/// # Safety
/// AVX-512F must be available. `pa` must hold k * MR elements (and, with FUSE_A, be
/// writable, and `a_src[v + p * lda]` readable for v < MR, p < k). With PACKED_B `pb` must
/// hold k * NR elements, else `pb[p + j * ldb]` be readable for p < k, j < NC. C must be
/// readable and writable for i < m <= 16 * MV, j < NC at `c[i * rs_c + j * cs_c]`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<const MV: usize, const NC: usize, const PACKED_B: bool, const FUSE_A: bool>(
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
    alpha: f32,
    beta: f32,
) {
    let mut acc = [[_mm512_setzero_ps(); MV]; NC];
    let mut pa = pa;
    let mut pb = pb;
    // B(p, j) at pb[p * bk + j * bj]: a packed panel, or B itself when its K stride is 1
    // (broadcasts can read any address, so a K-contiguous B needs no packing).
    let (bk, bj) = if PACKED_B { (NR, 1) } else { (1, ldb) };
    if FUSE_A {
        // The first tile to use this A panel reads A itself (unit M stride, K stride lda)
        // and writes the packed panel on the way: A is read once instead of twice (pack,
        // then compute). One K step per iteration keeps register pressure as in the loop
        // below (the packed stores go after the FMAs).
        let mut src = a_src;
        let dst = pa as *mut f32;
        for p in 0..k {
            // SAFETY: K step p < k: `src` is A's column p, whose 16 * MV = MR values are
            // readable; `pb` is at B's K step p, whose NC values (bj apart) are readable;
            // the panel's step p (MR values at p * MR) is writable (this function's contract).
            unsafe {
                let mut a = [_mm512_setzero_ps(); MV];
                for v in 0..MV {
                    a[v] = _mm512_loadu_ps(src.add(v * 16));
                }
                for j in 0..NC {
                    let bv = _mm512_set1_ps(*pb.add(j * bj));
                    for v in 0..MV {
                        acc[j][v] = _mm512_fmadd_ps(a[v], bv, acc[j][v]);
                    }
                }
                for v in 0..MV {
                    _mm512_storeu_ps(dst.add(p * MR + v * 16), a[v]);
                }
                src = src.add(lda);
                pb = pb.add(bk);
            }
        }
    } else {
        // Two K steps per iteration halves the loop overhead; the body is 2 x 24 FMAs.
        let mut p = 0;
        while p + 2 <= k {
            // SAFETY: K steps p and p + 1 < k: `pa` / `pb` are at step p of the A panel
            // (MR values per step) and of B (NC values bj apart per step, steps bk apart),
            // all readable by this function's contract.
            unsafe {
                for s in 0..2 {
                    let mut a = [_mm512_setzero_ps(); MV];
                    for v in 0..MV {
                        a[v] = _mm512_loadu_ps(pa.add(s * MR + v * 16));
                    }
                    for j in 0..NC {
                        let bv = _mm512_set1_ps(*pb.add(s * bk + j * bj));
                        for v in 0..MV {
                            acc[j][v] = _mm512_fmadd_ps(a[v], bv, acc[j][v]);
                        }
                    }
                }
                pa = pa.add(2 * MR);
                pb = pb.add(2 * bk);
            }
            p += 2;
        }
        if p < k {
            // SAFETY: the last K step, p = k - 1, as above.
            unsafe {
                let mut a = [_mm512_setzero_ps(); MV];
                for v in 0..MV {
                    a[v] = _mm512_loadu_ps(pa.add(v * 16));
                }
                for j in 0..NC {
                    let bv = _mm512_set1_ps(*pb.add(j * bj));
                    for v in 0..MV {
                        acc[j][v] = _mm512_fmadd_ps(a[v], bv, acc[j][v]);
                    }
                }
            }
        }
    }

    let va = _mm512_set1_ps(alpha);
    if rs_c == 1 {
        // Columns of the tile are contiguous in C: masked vector load/store for the M rest
        // (masked-off lanes are neither read nor written, so nothing past the edge is touched).
        let vb = _mm512_set1_ps(beta);
        let mut masks = [0u16; MV];
        for (v, mk) in masks.iter_mut().enumerate() {
            let rest = m.saturating_sub(v * 16).min(16);
            *mk = ((1u32 << rest) - 1) as u16;
        }
        for j in 0..NC {
            // SAFETY: column j < NC of C; vector v covers rows v * 16.., and its mask keeps
            // only rows < m, which are readable and writable (this function's contract);
            // masked-off lanes are not accessed.
            unsafe {
                let col = c.add(j * cs_c);
                for v in 0..MV {
                    let mut r = _mm512_mul_ps(va, acc[j][v]);
                    if beta != 0.0 {
                        let old = _mm512_maskz_loadu_ps(masks[v], col.add(v * 16));
                        r = _mm512_fmadd_ps(vb, old, r);
                    }
                    _mm512_mask_storeu_ps(col.add(v * 16), masks[v], r);
                }
            }
        }
    } else {
        let mut buf = [0f32; MR * NR];
        for j in 0..NC {
            for v in 0..MV {
                // SAFETY: j * MR + v * 16 + 16 <= NC * MR <= MR * NR, inside `buf`.
                unsafe { _mm512_storeu_ps(buf.as_mut_ptr().add(j * MR + v * 16), acc[j][v]) };
            }
        }
        // SAFETY: C is readable and writable for i < m, j < NC (this function's contract).
        unsafe { super::micro_scalar::store_strided(&buf, MR, m, NC, c, rs_c, cs_c, alpha, beta) };
    }
}

/// Runs the kernel specialised for this edge: m <= MR rows, n <= NR columns.
///
/// # Safety
/// The CPU has AVX-512F (the caller checked it); 1 <= m <= MR, 1 <= n <= NR; `pa` holds k * MR
/// elements, and when `lda != 0` (only with m == MR) is writable, with A's panel readable at
/// `a_src[i + p * lda]` for i < MR, p < k; when `ldb == 0` `pb` holds a packed panel of
/// k * NR elements, else `pb[p + j * ldb]` is readable for p < k, j < n; C is readable and
/// writable at `c[i * rs_c + j * cs_c]` for i < m, j < n.
#[cfg(target_arch = "x86_64")]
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
    macro_rules! by_n {
        ($mv:literal, $pk:literal, $fa:literal) => {
            // SAFETY: the caller checked AVX-512F and guarantees the panels and C for this
            // m x n tile (this function's contract); `$mv` vectors cover m (m > 16 picks
            // 2), and the n-column kernel reads and writes only n <= NR columns.
            unsafe {
                match n {
                    1 => tile::<$mv, 1, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    2 => tile::<$mv, 2, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    3 => tile::<$mv, 3, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    4 => tile::<$mv, 4, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    5 => tile::<$mv, 5, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    6 => tile::<$mv, 6, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    7 => tile::<$mv, 7, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    8 => tile::<$mv, 8, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    9 => tile::<$mv, 9, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    10 => tile::<$mv, 10, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    11 => tile::<$mv, 11, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                    _ => tile::<$mv, 12, $pk, $fa>(
                        k, pa, a_src, lda, pb, ldb, c, rs_c, cs_c, m, alpha, beta,
                    ),
                }
            }
        };
    }
    // Fused A packing comes only with full panels (m == MR), as the driver asks for it.
    debug_assert!(lda == 0 || m == MR);
    match (m > 16, ldb == 0, lda != 0) {
        (true, true, true) => by_n!(2, true, true),
        (true, false, true) => by_n!(2, false, true),
        (true, true, false) => by_n!(2, true, false),
        (true, false, false) => by_n!(2, false, false),
        (false, true, _) => by_n!(1, true, false),
        (false, false, _) => by_n!(1, false, false),
    }
}
