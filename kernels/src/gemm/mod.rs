//! General matrix multiply: C = alpha * A B + beta * C on strided views.
//!
//! M, N, K: C is M x N, A is M x K, B is K x N. Any row/column strides, so a transposed
//! operand is just swapped strides, never a copy.
//!
//! f32 goes through the packed, cache-blocked BLIS-style driver (`driver.rs`) with a
//! microkernel picked at run time (`micro_avx512.rs`, `micro_avx2.rs`, `micro_neon.rs`,
//! `micro_scalar.rs`);
//! f64 through the plain loop-ordered `simple.rs`; `naive.rs` is the definition both are
//! tested against (`kernels/tests/gemm.rs`, on every ISA path in one process).
//!
//! The f32 path, in order:
//! - `gemm_f32_with` checks the views (all three must lie inside their slices);
//! - `gemm_raw` turns a row-major C into its transpose (C^T = B^T A^T, by strides) so the
//!   microkernel's vectors always run along C's unit stride;
//! - at most 8 columns with K-contiguous operands (a Linear on a few tokens) take the
//!   unpacked dot-product path of `skinny.rs` (AVX-512);
//! - above a work threshold (`driver::threads_for`) C is cut into blocks for rayon
//!   (`driver::gemm_par`); small products stay on the calling thread;
//! - each block runs the BLIS loops (`driver::gemm_seq`), packing through `pack.rs`, with
//!   block sizes from the cache sizes (`blocking.rs`).
//!
//! `implicit.rs` is the same driver with A given as one contiguous run per K index (a
//! convolution's taps over its padded image), packed straight from those runs.
//!
//! `conv.rs` is that product with the weights prepared once per convolution call, and on
//! the tiles the image read in place (`amx/conv.rs`).
//!
//! `kept.rs` keeps a right operand's tile packing for later products by it (inference's
//! weights).
//!
//! `amx/` takes both (strided and offset-run A) when bf16 products are allowed
//! (`precision.rs`) and the CPU has AMX tiles: operands rounded to bf16 while packed, f32
//! sums. Checked against the bf16 reference in `kernels/tests/gemm_bf16.rs`.
//!
//! Speed against faer: `cargo run --release -p humain -- bench gemm --json`.

#[cfg(target_arch = "x86_64")]
pub mod amx;
pub mod batched;
pub mod blocking;
pub mod conv;
mod driver;
pub mod implicit;
mod kept;
pub mod micro_avx2;
pub mod micro_avx512;
pub mod micro_neon;
pub mod micro_scalar;
pub mod naive;
pub mod pack;
pub mod simple;
// AVX-512 only: other paths take the packed driver for skinny products too.
#[cfg(target_arch = "x86_64")]
pub(crate) mod skinny;

pub use batched::{gemm_batched, gemm_batched_f32, gemm_batched_f32_with};
pub use conv::{ConvGemm, ConvGeometry, OutputEpilogue, PackedConv};
pub use implicit::gemm_f32_koffs;
pub use kept::KeptOperand;

use crate::dispatch::{self, Isa};
use driver::{Dst, Kernel, Src};
use std::sync::OnceLock;

/// A read-only strided matrix: element (i, j) is `data[i * rs + j * cs]`.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a, T> {
    pub data: &'a [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

/// A writable strided matrix: element (i, j) is `data[i * rs + j * cs]`. Two distinct
/// (i, j) must never map to the same element (no zero strides unless the dim is 1).
#[derive(Debug)]
pub struct MatMut<'a, T> {
    pub data: &'a mut [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

/// The last element index a rows x cols view with these strides touches, plus one.
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    extent_checked(rows, cols, rs, cs).expect("matrix view extent overflows usize")
}

/// [`extent`], or None when it overflows (fields are public, so views built without `new`
/// reach the GEMM unchecked: the fast paths check again before touching raw pointers).
pub(crate) fn extent_checked(rows: usize, cols: usize, rs: usize, cs: usize) -> Option<usize> {
    if rows == 0 || cols == 0 {
        Some(0)
    } else {
        (rows - 1)
            .checked_mul(rs)?
            .checked_add((cols - 1).checked_mul(cs)?)?
            .checked_add(1)
    }
}

/// True when no two index tuples of a strided layout map to the same element: a sufficient
/// test (sorted by stride, each stride exceeds the span of all smaller ones). Dims of
/// length 1 are ignored. Pairs are (stride, len).
pub(crate) fn injective(dims: &[(usize, usize)]) -> bool {
    let mut d: Vec<(usize, usize)> = dims.iter().copied().filter(|&(_, n)| n > 1).collect();
    d.sort_unstable();
    let mut span = 0usize; // largest offset reachable with the smaller strides
    for (s, n) in d {
        if s <= span || s == 0 {
            return false;
        }
        span = match s.checked_mul(n - 1).and_then(|x| x.checked_add(span)) {
            Some(v) => v,
            None => return false,
        };
    }
    true
}

impl<'a, T> MatRef<'a, T> {
    /// Checks that the view stays inside `data`.
    pub fn new(data: &'a [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            extent(rows, cols, rs, cs) <= data.len(),
            "MatRef {rows}x{cols} strides ({rs},{cs}) overruns a buffer of {}",
            data.len()
        );
        MatRef {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
    /// A dense row-major view.
    pub fn row_major(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }
    /// The transpose, as swapped strides.
    pub fn t(self) -> Self {
        MatRef {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }
    #[inline]
    pub fn at(&self, i: usize, j: usize) -> &T {
        &self.data[i * self.rs + j * self.cs]
    }
}

impl<'a, T> MatMut<'a, T> {
    /// Checks that the view stays inside `data` and that no two elements alias.
    pub fn new(data: &'a mut [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            extent(rows, cols, rs, cs) <= data.len(),
            "MatMut {rows}x{cols} strides ({rs},{cs}) overruns a buffer of {}",
            data.len()
        );
        assert!(
            (rows <= 1 || rs != 0) && (cols <= 1 || cs != 0),
            "MatMut with a zero stride would alias"
        );
        MatMut {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
    pub fn row_major(data: &'a mut [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }
    #[inline]
    pub fn at(&mut self, i: usize, j: usize) -> &mut T {
        &mut self.data[i * self.rs + j * self.cs]
    }
}

pub(crate) fn check_dims<T>(a: &MatRef<T>, b: &MatRef<T>, c: &MatMut<T>) {
    assert!(
        a.rows == c.rows && b.cols == c.cols && a.cols == b.rows,
        "gemm: A {}x{} B {}x{} C {}x{} do not agree",
        a.rows,
        a.cols,
        b.rows,
        b.cols,
        c.rows,
        c.cols
    );
}

/// The f32 GEMM behind `f32::gemm`: C = alpha A B + beta C, on the detected ISA path.
///
/// As in BLAS, beta == 0 means C is only written (NaN or garbage in C does not leak), and
/// alpha == 0 (or K == 0) means A and B are not read: C = beta C.
pub fn gemm_f32(alpha: f32, a: MatRef<f32>, b: MatRef<f32>, beta: f32, c: MatMut<f32>) {
    gemm_f32_with(dispatch::isa(), alpha, a, b, beta, c)
}

/// [`gemm_f32`] on a chosen ISA path (capped at what the CPU has), so tests can run every
/// path in one process. Multithreaded (feature `threads`) above a work threshold, with
/// `rayon::current_num_threads()` threads at most.
pub fn gemm_f32_with(
    isa: Isa,
    alpha: f32,
    a: MatRef<f32>,
    b: MatRef<f32>,
    beta: f32,
    c: MatMut<f32>,
) {
    gemm_f32_threads(isa, available_threads(), alpha, a, b, beta, c)
}

/// The threads the f32 GEMM may use: the current rayon pool's size (1 without `threads`).
pub fn available_threads() -> usize {
    #[cfg(feature = "threads")]
    {
        rayon::current_num_threads()
    }
    #[cfg(not(feature = "threads"))]
    {
        1
    }
}

/// [`gemm_f32_with`] with at most `threads` threads (1: on the calling thread only).
pub fn gemm_f32_threads(
    isa: Isa,
    threads: usize,
    alpha: f32,
    a: MatRef<f32>,
    b: MatRef<f32>,
    beta: f32,
    c: MatMut<f32>,
) {
    check_dims(&a, &b, &c);
    check_view(a.data.len(), a.rows, a.cols, a.rs, a.cs, "A");
    check_view(b.data.len(), b.rows, b.cols, b.rs, b.cs, "B");
    check_view(c.data.len(), c.rows, c.cols, c.rs, c.cs, "C");
    let (m, n, k) = (c.rows, c.cols, a.cols);
    let c_injective = injective(&[(c.rs, m), (c.cs, n)]);
    let src = |x: &MatRef<f32>| Src {
        ptr: x.data.as_ptr(),
        rs: x.rs,
        cs: x.cs,
    };
    let dst = Dst {
        ptr: c.data.as_mut_ptr(),
        rs: c.rs,
        cs: c.cs,
    };
    // SAFETY: all three views were checked to lie inside their slices; C is a unique
    // borrow, so it overlaps neither A nor B; threads only when C is injective.
    unsafe {
        gemm_raw(
            isa,
            if c_injective { threads } else { 1 },
            m,
            n,
            k,
            alpha,
            src(&a),
            src(&b),
            beta,
            dst,
            None,
        )
    }
}

/// Panics unless a rows x cols view with strides (rs, cs) lies inside `len` elements.
pub(crate) fn check_view(len: usize, rows: usize, cols: usize, rs: usize, cs: usize, what: &str) {
    let e = extent_checked(rows, cols, rs, cs);
    assert!(
        matches!(e, Some(e) if e <= len),
        "gemm: {what} {rows}x{cols} strides ({rs},{cs}) overruns a buffer of {len}"
    );
}

/// The microkernel and blocking for an ISA path, never one the CPU lacks.
pub(crate) fn kernel(isa: Isa) -> &'static Kernel {
    static KERNELS: [OnceLock<Kernel>; 4] = [
        OnceLock::new(),
        OnceLock::new(),
        OnceLock::new(),
        OnceLock::new(),
    ];
    let isa = isa.capped();
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => KERNELS[2].get_or_init(|| {
            use micro_avx512::{MR, NR};
            Kernel {
                fuses_a: true,
                ..Kernel::new(
                    MR,
                    NR,
                    micro_avx512::run,
                    pack::pack_panels_avx512::<MR>,
                    pack::pack_panels_avx512::<NR>,
                )
            }
        }),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => KERNELS[1].get_or_init(|| {
            use micro_avx2::{MR, NR};
            Kernel::new(
                MR,
                NR,
                micro_avx2::run,
                pack::pack_panels_avx2::<MR>,
                pack::pack_panels_avx2::<NR>,
            )
        }),
        #[cfg(target_arch = "aarch64")]
        Isa::Neon => KERNELS[3].get_or_init(|| {
            use micro_neon::{MR, NR};
            Kernel::new(
                MR,
                NR,
                micro_neon::run,
                pack::pack_panels::<MR>,
                pack::pack_panels::<NR>,
            )
        }),
        _ => KERNELS[0].get_or_init(|| {
            use micro_scalar::{MR, NR};
            Kernel::new(
                MR,
                NR,
                micro_scalar::run,
                pack::pack_panels::<MR>,
                pack::pack_panels::<NR>,
            )
        }),
    }
}

/// C[m x n] = alpha A B + beta C on raw views, on up to `threads` threads.
///
/// # Safety
/// The views must be valid for m, n, k; C must not overlap A or B; when threads > 1 the
/// elements of C must be pairwise distinct.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm_raw(
    isa: Isa,
    threads: usize,
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: Src,
    b: Src,
    beta: f32,
    c: Dst,
    kept: Option<&KeptOperand>,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 || alpha == 0.0 {
        // SAFETY: C is valid for m x n (this function's contract).
        return unsafe { scale_c(m, n, beta, c) };
    }
    // The microkernels' vectors run along M and want C's unit stride there. For row-major C
    // (cs == 1) compute the transpose instead: C^T (N x M) = B^T A^T, all by swapped strides.
    let (m, n, a, b, c) = if c.rs != 1 && c.cs == 1 {
        let t = |x: Src| Src {
            ptr: x.ptr,
            rs: x.cs,
            cs: x.rs,
        };
        let ct = Dst {
            ptr: c.ptr,
            rs: c.cs,
            cs: c.rs,
        };
        (n, m, t(b), t(a), ct)
    } else {
        (m, n, a, b, c)
    };
    let t = driver::threads_for(m, n, k, threads);
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx512 && skinny::applies(m, n, k, a, b) {
        // SAFETY: the views as this function's contract guarantees them (swapping the roles
        // of A and B and transposing C addresses the same elements); `skinny::applies` just
        // held, and the CPU has AVX-512F (isa capped by `detected`).
        return unsafe { skinny_rows(t, m, n, k, alpha, a, b, beta, c) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx512 && amx_applies(m, n, k) {
        let a = match kept.and_then(|kp| kp.as_driver_a(a, m, k)) {
            Some(packed) => packed,
            None => amx::AOperand::Strided(a),
        };
        // SAFETY: `amx_applies` held, so `amx::available()` is true
        // (`bf16_matmul_active`); the views as this function's contract guarantees them,
        // C injective when t > 1 (t <= threads); a kept A (`as_driver_a`) was made from a
        // view with this A's pointer, strides and [m, k], so its tiles cover every block read.
        return unsafe { amx::gemm(t, m, n, k, alpha, a, b, beta, c) };
    }
    let _ = kept;
    let kern = kernel(isa);
    #[cfg(feature = "threads")]
    if t > 1 {
        // SAFETY: the views as this function's contract guarantees them, and C injective
        // since t > 1 means threads > 1; `kernel` never picks a path the CPU lacks.
        return unsafe { driver::gemm_par(kern, t, m, n, k, alpha, a, b, beta, c) };
    }
    let _ = t;
    // SAFETY: the views as this function's contract guarantees them; `kernel` never picks
    // a path the CPU lacks.
    unsafe { driver::gemm_seq(kern, m, n, k, alpha, a, b, beta, c) }
}

/// Whether a product goes to the bf16 tile unit: only when bf16 matmuls are allowed
/// (`precision::matmul_precision`) and the machine has AMX, and only products of at least
/// one 16 x 16 x 16 product (half a tile step), below which packing costs more than the
/// tiles save.
#[cfg(target_arch = "x86_64")]
pub(crate) fn amx_applies(m: usize, n: usize, k: usize) -> bool {
    m >= 16 && n >= 16 && k >= 16 && crate::precision::bf16_matmul_active()
}

/// C = beta C for a product without a product term (K == 0 or alpha == 0); beta == 0
/// clears C, NaN included.
///
/// # Safety
/// C must be writable at `c.ptr[i * c.rs + j * c.cs]` for i < m, j < n.
pub(crate) unsafe fn scale_c(m: usize, n: usize, beta: f32, c: Dst) {
    for i in 0..m {
        for j in 0..n {
            // SAFETY: i < m, j < n: an element of C the caller guarantees writable (and
            // readable: it is initialised f32).
            unsafe {
                let p = c.ptr.add(i * c.rs + j * c.cs);
                *p = if beta == 0.0 { 0.0 } else { beta * *p };
            }
        }
    }
}

/// The skinny path on `t` threads, each taking a band of C's rows (A's rows).
///
/// # Safety
/// As `gemm_raw`, with `skinny::applies` true and AVX-512F available.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn skinny_rows(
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
        // Whole blocks of the kernel's four rows per band, so only the last band has a rest.
        let band = m.div_ceil(t).next_multiple_of(4);
        (0..m.div_ceil(band)).into_par_iter().for_each(|i| {
            let (i0, rows) = (i * band, band.min(m - i * band));
            // SAFETY: the bands are disjoint rows of C, and C is injective (`gemm_raw` is
            // given threads > 1 only for an injective C), so no two bands share an element.
            unsafe {
                skinny::gemm(
                    rows,
                    n,
                    k,
                    alpha,
                    a.offset(i0 * a.rs),
                    b,
                    beta,
                    c.offset(i0 * c.rs),
                )
            }
        });
        return;
    }
    let _ = t;
    // SAFETY: this function's contract, passed on.
    unsafe { skinny::gemm(m, n, k, alpha, a, b, beta, c) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn injectivity() {
        assert!(injective(&[(3, 2), (1, 3)]));
        assert!(injective(&[(1, 5), (5, 4)]));
        assert!(!injective(&[(1, 2), (1, 2)]));
        assert!(!injective(&[(0, 2), (1, 1)]));
        assert!(injective(&[(0, 1), (0, 1)]));
        // Heads interleaved in rows: (j: 1, D), (batch: D, H), (i: H * D, T).
        assert!(injective(&[(1, 8), (8, 4), (32, 10)]));
        assert!(!injective(&[(1, 8), (7, 4)]));
    }
}
