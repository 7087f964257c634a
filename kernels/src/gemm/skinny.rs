//! GEMM for a handful of columns: C[m x n] = alpha A B + beta C with n <= MAX_N, A's rows
//! and B's columns contiguous along K. This is a Linear on a few tokens at inference
//! (y[T, out] = x[T, in] W^T, oriented by `gemm_raw` as C^T = W x^T: A = W, B = x^T) and
//! the scores Q K^T of short attention sequences.
//!
//! Why not the packed path: it packs A (here the whole weight matrix) into MR-row panels on
//! every call, and each packed element then feeds only n FMAs; `perf` on a streamed student
//! plan (8 tokens) put 55% of the time in that packing. Here each row of A is read once,
//! straight from the weights, as dot products along K: a block of NI rows of A by NJ
//! columns of B keeps NI x NJ vector accumulators, loads NI + NJ vectors per K step of 16
//! for NI x NJ FMAs, and sums each accumulator's lanes at the end.
//!
//! The sums run in another order than the packed path's (lanes of 16 along K, then the
//! lanes), so results differ from it in the last bits; they are the same from call to call.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::{Dst, Src};

/// The most columns of B (tokens) this path takes.
pub const MAX_N: usize = 8;
/// Below this K the packed path is left the product: at K = 16 a block's sixteen lane sums
/// (each a few shuffles and adds) already outnumber its sixteen vector FMAs (a count of
/// operations, not a measurement).
pub const MIN_K: usize = 16;

/// Rows of A per block: 4 rows x 4 columns = 16 accumulators + 8 operand vectors.
const NI: usize = 4;
const NJ: usize = 4;

/// Whether the skinny path takes this (already oriented) problem.
pub fn applies(m: usize, n: usize, k: usize, a: Src, b: Src) -> bool {
    n <= MAX_N && k >= MIN_K && m > 0 && a.cs == 1 && b.rs == 1 && a.rs != 0 && b.cs != 0
}

/// C[m x n] = alpha A B + beta C (beta == 0: C overwritten) on this thread.
///
/// # Safety
/// AVX-512F must be available; `applies` must hold; A must be readable at
/// `a.ptr[i * a.rs + p]`, B at `b.ptr[p + j * b.cs]`, C writable at
/// `c.ptr[i * c.rs + j * c.cs]` for i < m, j < n, p < k; C must not overlap A or B.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm(m: usize, n: usize, k: usize, alpha: f32, a: Src, b: Src, beta: f32, c: Dst) {
    let mut i = 0;
    while i < m {
        let ni = NI.min(m - i);
        let mut j = 0;
        while j < n {
            let nj = NJ.min(n - j);
            // SAFETY: i < m, j < n: row i of A, column j of B and element (i, j) of C are
            // inside their views (this function's contract).
            let (ab, bb, cb) = unsafe {
                (
                    a.ptr.add(i * a.rs),
                    b.ptr.add(j * b.cs),
                    c.ptr.add(i * c.rs + j * c.cs),
                )
            };
            // Every block shape is its own monomorphised kernel (accumulators in registers).
            macro_rules! run {
                ($($i:literal $j:literal),*) => {
                    match (ni, nj) {
                        // SAFETY: the caller has AVX-512F; the block's ni <= m - i rows of A,
                        // nj <= n - j columns of B (k values each, unit K stride) and ni x nj
                        // elements of C are inside the views (this function's contract).
                        $(($i, $j) => unsafe {
                            block::<$i, $j>(k, ab, a.rs, bb, b.cs, cb, c.rs, c.cs, alpha, beta)
                        },)*
                        _ => unreachable!("block sizes are at most NI x NJ"),
                    }
                };
            }
            run!(1 1, 1 2, 1 3, 1 4, 2 1, 2 2, 2 3, 2 4, 3 1, 3 2, 3 3, 3 4, 4 1, 4 2, 4 3, 4 4);
            j += nj;
        }
        i += ni;
    }
}

/// C[0..BI, 0..BJ] = alpha sum_p A[i, p] B[p, j] + beta C: one block of dot products.
///
/// # Safety
/// AVX-512F available; `a[ii * lda + p]` and `b[jj * ldb + p]` readable for ii < BI,
/// jj < BJ, p < k; C readable and writable at `c[ii * rs_c + jj * cs_c]`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn block<const BI: usize, const BJ: usize>(
    k: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    rs_c: usize,
    cs_c: usize,
    alpha: f32,
    beta: f32,
) {
    let mut acc = [[_mm512_setzero_ps(); BJ]; BI];
    let mut p = 0;
    while p + 16 <= k {
        let mut bv = [_mm512_setzero_ps(); BJ];
        for (jj, v) in bv.iter_mut().enumerate() {
            // SAFETY: jj < BJ and p + 16 <= k: 16 values of B's column jj (this function's
            // contract).
            *v = unsafe { _mm512_loadu_ps(b.add(jj * ldb + p)) };
        }
        for (ii, row) in acc.iter_mut().enumerate() {
            // SAFETY: ii < BI and p + 16 <= k: 16 values of A's row ii.
            let av = unsafe { _mm512_loadu_ps(a.add(ii * lda + p)) };
            for (s, &v) in row.iter_mut().zip(&bv) {
                *s = _mm512_fmadd_ps(av, v, *s);
            }
        }
        p += 16;
    }
    if p < k {
        // The K rest: masked-off lanes are neither read nor added (they load as zero).
        let mask: __mmask16 = (1u32 << (k - p)) as u16 - 1;
        let mut bv = [_mm512_setzero_ps(); BJ];
        for (jj, v) in bv.iter_mut().enumerate() {
            // SAFETY: jj < BJ, p < k: the mask keeps the k - p < 16 values of B's column jj
            // from p on, and masked-off lanes are not read.
            *v = unsafe { _mm512_maskz_loadu_ps(mask, b.add(jj * ldb + p)) };
        }
        for (ii, row) in acc.iter_mut().enumerate() {
            // SAFETY: as above, for A's row ii < BI.
            let av = unsafe { _mm512_maskz_loadu_ps(mask, a.add(ii * lda + p)) };
            for (s, &v) in row.iter_mut().zip(&bv) {
                *s = _mm512_fmadd_ps(av, v, *s);
            }
        }
    }
    for (ii, row) in acc.iter().enumerate() {
        for (jj, s) in row.iter().enumerate() {
            let dot = alpha * _mm512_reduce_add_ps(*s);
            // SAFETY: ii < BI, jj < BJ: an element of C (this function's contract).
            unsafe {
                let dst = c.add(ii * rs_c + jj * cs_c);
                *dst = if beta == 0.0 { dot } else { dot + beta * *dst };
            }
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::gemm::{naive, MatMut, MatRef};

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    /// Every block shape and K rest against the reference, with strided rows and columns,
    /// alpha, and beta both 0 (overwriting NaN) and not.
    #[test]
    fn matches_the_reference_on_every_edge() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            eprintln!("skipped: no AVX-512F on this CPU");
            return;
        }
        let mut seed = 3u64;
        for &(m, n, k) in &[
            (1, 1, 16),
            (3, 2, 17),
            (4, 4, 31),
            (5, 8, 32),
            (9, 7, 100),
            (130, 6, 128),
            (64, 3, 513),
        ] {
            let (lda, ldb, ldc) = (k + 3, k + 5, n + 2);
            let a: Vec<f32> = (0..m * lda).map(|_| lcg(&mut seed)).collect();
            let b: Vec<f32> = (0..n * ldb).map(|_| lcg(&mut seed)).collect();
            for &(alpha, beta) in &[(1.0f32, 0.0f32), (0.5, 2.0)] {
                let init = if beta == 0.0 { f32::NAN } else { 0.25 };
                let mut c = vec![init; m * ldc];
                let mut want = vec![init; m * ldc];
                // Reference: B(p, j) = b[p + j * ldb], C(i, j) = c[i * ldc + j].
                naive::gemm(
                    alpha,
                    MatRef::new(&a, m, k, lda, 1),
                    MatRef::new(&b, k, n, 1, ldb),
                    beta,
                    MatMut::new(&mut want, m, n, ldc, 1),
                );
                let src = |ptr: *const f32, rs, cs| Src { ptr, rs, cs };
                let (sa, sb) = (src(a.as_ptr(), lda, 1), src(b.as_ptr(), 1, ldb));
                assert!(applies(m, n, k, sa, sb));
                let dst = Dst {
                    ptr: c.as_mut_ptr(),
                    rs: ldc,
                    cs: 1,
                };
                // SAFETY: AVX-512F checked; the views lie inside a, b and c.
                unsafe { gemm(m, n, k, alpha, sa, sb, beta, dst) };
                for i in 0..m {
                    for j in 0..ldc {
                        let (got, exp) = (c[i * ldc + j], want[i * ldc + j]);
                        if j >= n {
                            // Padding between rows of C is never written.
                            assert!(got.is_nan() == exp.is_nan() && (got.is_nan() || got == exp));
                            continue;
                        }
                        let tol = 1e-5 * (k as f32).sqrt() * (1.0 + exp.abs());
                        assert!(
                            (got - exp).abs() <= tol,
                            "{m}x{n}x{k} alpha {alpha} beta {beta} at ({i},{j}): {got} vs {exp}"
                        );
                    }
                }
            }
        }
    }

    /// Through the public entry point: a Linear on a few tokens, y[T, out] = x[T, in] W^T
    /// with W row-major [out, in] (`gemm_raw` orients it onto this path), on 1 and 2 threads
    /// (the last shape has work enough for two bands of rows, of unequal height).
    #[test]
    fn a_linear_on_a_few_tokens_agrees_through_the_public_entry() {
        use crate::dispatch::Isa;
        use crate::gemm::gemm_f32_threads;
        let mut seed = 11u64;
        for &(t, din, dout) in &[(1, 16, 3), (5, 40, 70), (8, 128, 512), (8, 1024, 2054)] {
            let x: Vec<f32> = (0..t * din).map(|_| lcg(&mut seed)).collect();
            let w: Vec<f32> = (0..dout * din).map(|_| lcg(&mut seed)).collect();
            let wt = MatRef::row_major(&w, dout, din).t();
            let mut want = vec![0.0f32; t * dout];
            naive::gemm(
                1.0,
                MatRef::row_major(&x, t, din),
                wt,
                0.0,
                MatMut::row_major(&mut want, t, dout),
            );
            for threads in [1, 2] {
                let mut y = vec![f32::NAN; t * dout];
                gemm_f32_threads(
                    Isa::Avx512,
                    threads,
                    1.0,
                    MatRef::row_major(&x, t, din),
                    wt,
                    0.0,
                    MatMut::row_major(&mut y, t, dout),
                );
                for (g, e) in y.iter().zip(&want) {
                    assert!(
                        (g - e).abs() <= 1e-4 * (1.0 + e.abs()),
                        "{t}x{din}x{dout}: {g} vs {e}"
                    );
                }
            }
        }
    }

    #[test]
    fn declines_what_it_cannot_read_as_dot_products() {
        let s = |rs, cs| Src {
            ptr: std::ptr::null(),
            rs,
            cs,
        };
        assert!(applies(512, 8, 128, s(128, 1), s(1, 128)));
        assert!(
            !applies(512, 9, 128, s(128, 1), s(1, 128)),
            "too many columns"
        );
        assert!(!applies(512, 8, 15, s(15, 1), s(1, 15)), "K too short");
        assert!(
            !applies(512, 8, 128, s(1, 512), s(1, 128)),
            "A strided along K"
        );
        assert!(
            !applies(512, 8, 128, s(128, 1), s(8, 1)),
            "B strided along K"
        );
    }
}
