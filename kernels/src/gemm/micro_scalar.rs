//! The portable microkernel: an 8 x 4 tile in plain Rust (MR = 8, NR = 4), for CPUs
//! without AVX2 (and non-x86 targets). 32 accumulators in an array that LLVM keeps in
//! registers and vectorises with the baseline ISA (SSE2 on x86_64, NEON on aarch64).
//! Also holds the strided tile store shared by all kernels.

pub const MR: usize = 8;
pub const NR: usize = 4;

/// Writes a computed tile `buf` (column j at `buf[j * ld ..]`, m x n used) to C at any
/// strides: C = alpha * buf + beta * C, and C is not read when beta == 0.
///
/// # Safety
/// C must be writable (and, when beta != 0, readable) for i < m, j < n at
/// `c[i * rs_c + j * cs_c]`. (`buf` is indexed with bounds checks.)
#[allow(clippy::too_many_arguments)]
#[inline]
pub unsafe fn store_strided(
    buf: &[f32],
    ld: usize,
    m: usize,
    n: usize,
    c: *mut f32,
    rs_c: usize,
    cs_c: usize,
    alpha: f32,
    beta: f32,
) {
    for j in 0..n {
        for i in 0..m {
            let r = alpha * buf[j * ld + i];
            // SAFETY: i < m, j < n: an element of C the caller guarantees (this function's
            // contract).
            unsafe {
                let dst = c.add(i * rs_c + j * cs_c);
                *dst = if beta == 0.0 { r } else { r + beta * *dst };
            }
        }
    }
}

/// One tile of at most MR x NR: C[0..m, 0..n] = alpha * Apanel * Bpanel + beta * C.
/// `pb` is a packed B panel when `ldb == 0`, else B itself (unit K stride, columns ldb apart).
///
/// # Safety
/// m <= MR, n <= NR; `pa` must hold k * MR elements, and when `lda != 0` be writable, with
/// A's panel readable at `a_src[i + p * lda]` for i < MR, p < k; when `ldb == 0` `pb` must
/// hold k * NR elements, else `pb[p + j * ldb]` be readable for p < k, j < n; C must be
/// readable and writable for i < m, j < n at `c[i * rs_c + j * cs_c]`.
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
    // SAFETY: `pa` holds k * MR initialised elements (this function's contract), not written
    // while `a` lives.
    let a = unsafe { std::slice::from_raw_parts(pa, k * MR) };
    let mut acc = [[0f32; MR]; NR];
    // Fixed-size arrays and constant trip counts throughout, so LLVM keeps `acc` in
    // registers and vectorises the i loop.
    let mut step = |ap: &[f32], bv: &[f32; NR]| {
        let ap: &[f32; MR] = ap.try_into().unwrap();
        for j in 0..NR {
            for i in 0..MR {
                acc[j][i] += ap[i] * bv[j];
            }
        }
    };
    if ldb == 0 {
        // Packed B: K steps of NR.
        // SAFETY: a packed panel of k * NR elements (this function's contract).
        let b = unsafe { std::slice::from_raw_parts(pb, k * NR) };
        for (ap, bp) in a.chunks_exact(MR).zip(b.chunks_exact(NR)) {
            step(ap, bp.try_into().unwrap());
        }
    } else {
        // B itself: unit K stride, columns ldb apart, only n of them valid (the rest 0).
        for (p, ap) in a.chunks_exact(MR).enumerate() {
            let mut bv = [0f32; NR];
            for (j, x) in bv.iter_mut().enumerate().take(n) {
                // SAFETY: p < k (one chunk of `a` per K step) and j < n: readable (this
                // function's contract).
                *x = unsafe { *pb.add(p + j * ldb) };
            }
            step(ap, &bv);
        }
    }
    // SAFETY: C as this function's contract guarantees it for i < m, j < n.
    unsafe { store_strided(acc.as_flattened(), MR, m, n, c, rs_c, cs_c, alpha, beta) };
}
