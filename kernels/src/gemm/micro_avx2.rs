//! The AVX2 + FMA microkernel: a 16 x 6 register tile of C (MR = 16, NR = 6).
//!
//! Why 16 x 6: AVX2 has only 16 ymm registers. 2 x 6 = 12 accumulators (enough to cover
//! the 4-cycle FMA latency on two FMA ports: 8 needed) + 2 for the A column + 1 for a B
//! broadcast = 15 registers. A 24 x 8 tile would need 24 accumulators and spill. Per K
//! step: 2 A loads + 6 broadcasts for 12 FMAs.
//!
//! Vectors run along M, as in the AVX-512 kernel; every edge size is monomorphised.

// Index loops over the register tile read as the math does (acc[j][v] += a[v] * b[j]).
#![allow(clippy::needless_range_loop)]

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

pub const MR: usize = 16;
pub const NR: usize = 6;

/// One tile: C[0..m, 0..NC] = alpha * Apanel * Bpanel + beta * C (beta == 0: overwrite).
///
/// # Safety
/// AVX2 and FMA must be available; `pa` must hold k * MR elements; with PACKED_B `pb` must
/// hold k * NR elements, else `pb[p + j * ldb]` be readable for p < k, j < NC; C must be
/// readable and writable for i < m <= 8 * MV, j < NC at `c[i * rs_c + j * cs_c]`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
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
    let mut acc = [[_mm256_setzero_ps(); MV]; NC];
    let mut pa = pa;
    let mut pb = pb;
    // B(p, j) at pb[p * bk + j * bj]: packed, or B itself when its K stride is 1.
    let (bk, bj) = if PACKED_B { (NR, 1) } else { (1, ldb) };
    for _ in 0..k {
        // SAFETY: one of the k K steps: `pa` is at the panel's step (MR = 8 * MV values,
        // readable) and `pb` at B's (NC values bj apart, readable), by this function's
        // contract; the pointers move on to the next step.
        unsafe {
            let mut a = [_mm256_setzero_ps(); MV];
            for v in 0..MV {
                a[v] = _mm256_loadu_ps(pa.add(v * 8));
            }
            for j in 0..NC {
                let bv = _mm256_broadcast_ss(&*pb.add(j * bj));
                for v in 0..MV {
                    acc[j][v] = _mm256_fmadd_ps(a[v], bv, acc[j][v]);
                }
            }
            pa = pa.add(MR);
            pb = pb.add(bk);
        }
    }

    let va = _mm256_set1_ps(alpha);
    if rs_c == 1 {
        // Lane i of vector v is written iff v * 8 + i < m (maskload/maskstore never touch
        // masked-off lanes, so nothing past the edge is read or written).
        let vb = _mm256_set1_ps(beta);
        let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut masks = [_mm256_setzero_si256(); MV];
        for (v, mk) in masks.iter_mut().enumerate() {
            let rest = m.saturating_sub(v * 8).min(8) as i32;
            *mk = _mm256_cmpgt_epi32(_mm256_set1_epi32(rest), iota);
        }
        for j in 0..NC {
            // SAFETY: column j < NC of C; vector v covers rows v * 8.., and its mask keeps
            // only rows < m, which are readable and writable (this function's contract);
            // masked-off lanes are not accessed.
            unsafe {
                let col = c.add(j * cs_c);
                for v in 0..MV {
                    let mut r = _mm256_mul_ps(va, acc[j][v]);
                    if beta != 0.0 {
                        let old = _mm256_maskload_ps(col.add(v * 8), masks[v]);
                        r = _mm256_fmadd_ps(vb, old, r);
                    }
                    _mm256_maskstore_ps(col.add(v * 8), masks[v], r);
                }
            }
        }
    } else {
        let mut buf = [0f32; MR * NR];
        for j in 0..NC {
            for v in 0..MV {
                // SAFETY: j * MR + v * 8 + 8 <= NC * MR <= MR * NR, inside `buf`.
                unsafe { _mm256_storeu_ps(buf.as_mut_ptr().add(j * MR + v * 8), acc[j][v]) };
            }
        }
        // SAFETY: C is readable and writable for i < m, j < NC (this function's contract).
        unsafe { super::micro_scalar::store_strided(&buf, MR, m, NC, c, rs_c, cs_c, alpha, beta) };
    }
}

/// Runs the kernel specialised for this edge: m <= MR rows, n <= NR columns.
///
/// # Safety
/// The CPU has AVX2 and FMA (the caller checked it); 1 <= m <= MR, 1 <= n <= NR; `pa`
/// holds k * MR elements, and when `lda != 0` is writable, with A's panel readable at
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
    // This kernel's `Kernel` never asks for fused packing; honour it anyway by copying.
    if lda != 0 {
        // SAFETY: A's panel and `pa` as this function's contract states them.
        unsafe { super::pack::copy_a_panel::<MR>(k, a_src, lda, pa as *mut f32) };
    }
    macro_rules! by_n {
        ($mv:literal, $pk:literal) => {
            // SAFETY: the caller checked AVX2 and FMA and guarantees the panels and C for this
            // m x n tile (this function's contract); `$mv` vectors cover m (m > 8 picks 2),
            // and the n-column kernel reads and writes only n <= NR columns.
            unsafe {
                match n {
                    1 => tile::<$mv, 1, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    2 => tile::<$mv, 2, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    3 => tile::<$mv, 3, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    4 => tile::<$mv, 4, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    5 => tile::<$mv, 5, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                    _ => tile::<$mv, 6, $pk>(k, pa, pb, ldb, c, rs_c, cs_c, m, alpha, beta),
                }
            }
        };
    }
    match (m > 8, ldb == 0) {
        (true, true) => by_n!(2, true),
        (true, false) => by_n!(2, false),
        (false, true) => by_n!(1, true),
        (false, false) => by_n!(1, false),
    }
}
