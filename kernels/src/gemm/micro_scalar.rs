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
/// C must be writable for i < m, j < n at `c[i * rs_c + j * cs_c]`.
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
            let dst = c.add(i * rs_c + j * cs_c);
            let r = alpha * buf[j * ld + i];
            *dst = if beta == 0.0 { r } else { r + beta * *dst };
        }
    }
}

/// One tile of at most MR x NR: C[0..m, 0..n] = alpha * Apanel * Bpanel + beta * C.
/// `pb` is a packed B panel when `ldb == 0`, else B itself (unit K stride, columns ldb apart).
///
/// # Safety
/// `pa` / `pb` must hold k * MR / k * NR elements; C must be writable for i < m, j < n.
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
        for p in 0..k {
            std::ptr::copy_nonoverlapping(a_src.add(p * lda), (pa as *mut f32).add(p * MR), MR);
        }
    }
    let a = std::slice::from_raw_parts(pa, k * MR);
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
        let b = std::slice::from_raw_parts(pb, k * NR);
        for (ap, bp) in a.chunks_exact(MR).zip(b.chunks_exact(NR)) {
            step(ap, bp.try_into().unwrap());
        }
    } else {
        // B itself: unit K stride, columns ldb apart, only n of them valid (the rest 0).
        for (p, ap) in a.chunks_exact(MR).enumerate() {
            let mut bv = [0f32; NR];
            for (j, x) in bv.iter_mut().enumerate().take(n) {
                *x = *pb.add(p + j * ldb);
            }
            step(ap, &bv);
        }
    }
    store_strided(acc.as_flattened(), MR, m, n, c, rs_c, cs_c, alpha, beta);
}
