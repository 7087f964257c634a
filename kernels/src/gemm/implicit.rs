//! GEMM with an implicit im2col: C[m x n] = alpha A B + beta C where column p of A is the
//! contiguous run `a[offs[p] .. offs[p] + m]`.
//!
//! Why: a stride-1 convolution over an image padded to [C, Hp, Wp], with its output
//! computed at every position of the padded width (q = oh * Wp + ow, the last kw - 1 columns
//! of each row being junk the caller drops), reads for the kernel tap (c, ki, kj) the input
//! values `x[c * Hp * Wp + ki * Wp + kj + q]`: one contiguous run per tap, at its own offset.
//! So the column matrix is never built: packing reads the input's runs straight into the
//! GEMM's A panels. Explicit im2col wrote the columns, then packing read them and wrote the
//! panels; `perf` on a streamed student frame put a quarter of the CNN's time in im2col.

use super::driver::{self, Dst, Src};
use super::{check_view, kernel, MatRef};
use crate::dispatch::Isa;

/// Packs rows [0, rows) of A(i, p) = base[offs[p] + i], p < cols, into panels of `r` rows
/// (panel q at `dst[q * cols * r + p * r + i]`, the last panel's missing rows zero): the
/// layout of `pack::pack_panels`.
///
/// # Safety
/// `offs` holds `cols` offsets; `base[offs[p] + i]` is readable for i < rows; `dst` has room
/// for `rows.div_ceil(r) * r * cols` floats.
pub(crate) unsafe fn pack_koffs(
    base: *const f32,
    offs: *const usize,
    rows: usize,
    cols: usize,
    r: usize,
    dst: *mut f32,
) {
    // The panel height as a constant, so each run's copy is a few vector moves rather than
    // a call to memcpy (a quarter of a frame's packing time when it was).
    // SAFETY: this function's contract, passed on with R = r; the AVX-512 copy only where
    // the CPU has AVX-512F (`detected`).
    unsafe {
        match r {
            #[cfg(target_arch = "x86_64")]
            32 if Isa::Avx512.available() => pack_koffs_avx512(base, offs, rows, cols, dst),
            32 => pack_koffs_r::<32>(base, offs, rows, cols, dst),
            16 => pack_koffs_r::<16>(base, offs, rows, cols, dst),
            8 => pack_koffs_r::<8>(base, offs, rows, cols, dst),
            _ => pack_koffs_any(base, offs, rows, cols, r, dst),
        }
    }
}

/// [`pack_koffs_r`] for the AVX-512 kernel's 32-row panels, compiled with 64-byte moves
/// (plain x86-64 code copies a run in 16-byte pieces).
///
/// # Safety
/// As [`pack_koffs`], and AVX-512F must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn pack_koffs_avx512(
    base: *const f32,
    offs: *const usize,
    rows: usize,
    cols: usize,
    dst: *mut f32,
) {
    // SAFETY: the same contract as `pack_koffs` with r = 32, passed on.
    unsafe { pack_koffs_r::<32>(base, offs, rows, cols, dst) }
}

/// [`pack_koffs`] with the panel height a constant R.
///
/// # Safety
/// As [`pack_koffs`] with r = R.
#[inline(always)]
unsafe fn pack_koffs_r<const R: usize>(
    base: *const f32,
    offs: *const usize,
    rows: usize,
    cols: usize,
    dst: *mut f32,
) {
    // SAFETY: `offs` holds `cols` offsets (this function's contract).
    let offs = unsafe { std::slice::from_raw_parts(offs, cols) };
    let full = rows / R;
    for q in 0..full {
        // SAFETY: q < full: panel q starts inside `dst` (this function's contract).
        let panel = unsafe { dst.add(q * cols * R) };
        for (p, &off) in offs.iter().enumerate() {
            // SAFETY: q < full, so rows q * R .. q * R + R <= rows of run p are readable at
            // base + off; panel q's column p (R floats) is inside `dst`'s
            // rows.div_ceil(R) * R * cols (this function's contract).
            unsafe {
                let run = (base.add(off + q * R) as *const [f32; R]).read_unaligned();
                (panel.add(p * R) as *mut [f32; R]).write_unaligned(run);
            }
        }
    }
    if full * R < rows {
        // SAFETY: the remaining rows full * R .. rows of every run, into the panels after
        // the full ones: the same contract for the smaller block.
        unsafe {
            pack_koffs_any(
                base.add(full * R),
                offs.as_ptr(),
                rows - full * R,
                cols,
                R,
                dst.add(full * cols * R),
            )
        };
    }
}

/// [`pack_koffs`] for any panel height.
///
/// # Safety
/// As [`pack_koffs`].
unsafe fn pack_koffs_any(
    base: *const f32,
    offs: *const usize,
    rows: usize,
    cols: usize,
    r: usize,
    dst: *mut f32,
) {
    // SAFETY: `offs` holds `cols` offsets (this function's contract).
    let offs = unsafe { std::slice::from_raw_parts(offs, cols) };
    let mut q = 0;
    while q * r < rows {
        let (r0, rr) = (q * r, r.min(rows - q * r));
        // SAFETY: q * r < rows: panel q starts inside `dst` (this function's contract).
        let panel = unsafe { dst.add(q * cols * r) };
        for (p, &off) in offs.iter().enumerate() {
            // SAFETY: rows r0 .. r0 + rr <= rows of run p are readable at base + off, and
            // panel q's column p (r floats, the last r - rr zeroed) is inside `dst`'s
            // rows.div_ceil(r) * r * cols (this function's contract); `dst` is a packing
            // buffer, apart from the source.
            unsafe {
                let out = panel.add(p * r);
                std::ptr::copy_nonoverlapping(base.add(off + r0), out, rr);
                if rr < r {
                    std::ptr::write_bytes(out.add(rr), 0, r - rr);
                }
            }
        }
        q += 1;
    }
}

/// C[m x n] = alpha A B + beta C with A(i, p) = `a[offs[p] + i]` (k = offs.len()), on the
/// calling thread, on `isa`'s kernel (capped at what the CPU has). C must have unit stride
/// along M (`c.rs == 1`): the microkernels' vectors run along M. beta == 0 overwrites C.
///
/// Panics if a view overruns its slice.
pub fn gemm_f32_koffs(
    isa: Isa,
    alpha: f32,
    a: &[f32],
    offs: &[usize],
    b: MatRef<f32>,
    beta: f32,
    c: super::MatMut<f32>,
) {
    let (m, n, k) = (c.rows, c.cols, offs.len());
    assert_eq!(
        b.rows, k,
        "gemm_koffs: B has {} rows for {k} offsets",
        b.rows
    );
    assert_eq!(b.cols, n, "gemm_koffs: B has {} columns, C {n}", b.cols);
    assert!(
        c.rs == 1 || m <= 1,
        "gemm_koffs: C needs unit stride along M"
    );
    check_view(b.data.len(), b.rows, b.cols, b.rs, b.cs, "B");
    check_view(c.data.len(), c.rows, c.cols, 1, c.cs, "C");
    if m == 0 || n == 0 {
        return;
    }
    if k > 0 {
        let last = offs.iter().max().copied().unwrap_or(0);
        assert!(
            last.checked_add(m).is_some_and(|e| e <= a.len()),
            "gemm_koffs: A's runs of {m} from offsets up to {last} overrun a buffer of {}",
            a.len()
        );
    }
    let cd = Dst {
        ptr: c.data.as_mut_ptr(),
        rs: 1,
        cs: c.cs,
    };
    if k == 0 || alpha == 0.0 {
        // SAFETY: C was checked against its slice.
        return unsafe { super::scale_c(m, n, beta, cd) };
    }
    let bs = Src {
        ptr: b.data.as_ptr(),
        rs: b.rs,
        cs: b.cs,
    };
    #[cfg(target_arch = "x86_64")]
    if isa.capped() == Isa::Avx512 && super::amx_applies(m, n, k) {
        // SAFETY: as below; `amx_applies` checked the tiles are usable.
        return unsafe {
            super::amx::gemm_seq_koffs(m, n, k, alpha, a.as_ptr(), offs.as_ptr(), bs, beta, cd)
        };
    }
    let kern = kernel(isa.capped());
    // SAFETY: every offset's run of m lies inside `a`, B and C were checked against their
    // slices, and C (a unique borrow) overlaps neither.
    unsafe {
        driver::gemm_seq_koffs(
            kern,
            m,
            n,
            k,
            alpha,
            a.as_ptr(),
            offs.as_ptr(),
            bs,
            beta,
            cd,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gemm::{naive, MatMut};

    /// Against the reference on the explicit A, on every ISA path the CPU has, with runs
    /// that overlap (as a convolution's taps do), edge panels, several K blocks and beta.
    #[test]
    fn matches_the_explicit_product_on_every_path() {
        let paths: Vec<Isa> = Isa::ALL.into_iter().filter(|i| i.available()).collect();
        for &(m, n, k) in &[
            (1, 1, 1),
            (7, 3, 9),
            (33, 16, 27),
            (100, 13, 600),
            (2400, 16, 144),
        ] {
            let a: Vec<f32> = (0..m + 3 * k + 5)
                .map(|x| ((x * 7 % 13) as f32) - 6.0)
                .collect();
            // Overlapping runs, not in order.
            let offs: Vec<usize> = (0..k).map(|p| (p * 5) % (3 * k + 5)).collect();
            let explicit: Vec<f32> = (0..k)
                .flat_map(|p| a[offs[p]..offs[p] + m].to_vec())
                .collect();
            let b: Vec<f32> = (0..k * n).map(|x| ((x * 5 % 11) as f32) - 5.0).collect();
            for &beta in &[0.0f32, 2.0] {
                let init: Vec<f32> = (0..m * n).map(|x| (x % 3) as f32).collect();
                let mut want = init.clone();
                naive::gemm(
                    1.5,
                    MatRef::new(&explicit, m, k, 1, m),
                    MatRef::new(&b, k, n, 1, k),
                    beta,
                    MatMut::new(&mut want, m, n, 1, m),
                );
                for &isa in &paths {
                    let mut c = if beta == 0.0 {
                        vec![f32::NAN; m * n]
                    } else {
                        init.clone()
                    };
                    gemm_f32_koffs(
                        isa,
                        1.5,
                        &a,
                        &offs,
                        MatRef::new(&b, k, n, 1, k),
                        beta,
                        MatMut::new(&mut c, m, n, 1, m),
                    );
                    // Small integers times 1.5: exact on every path.
                    assert_eq!(c, want, "{isa:?} {m}x{n}x{k} beta {beta}");
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "overrun")]
    fn refuses_runs_past_the_buffer() {
        let a = vec![0.0f32; 10];
        let b = vec![0.0f32; 2];
        let mut c = vec![0.0f32; 8];
        gemm_f32_koffs(
            Isa::Scalar,
            1.0,
            &a,
            &[0, 3],
            MatRef::new(&b, 2, 1, 1, 2),
            0.0,
            MatMut::new(&mut c, 8, 1, 1, 8),
        );
    }
}
