//! Packing: copies a strided block of A or B into the contiguous panel layout the
//! microkernels read, zero-padding the last panel so edge tiles never read past the data.
//!
//! Packing is where the operand strides are absorbed: a transposed, column-major or padded
//! operand costs one strided read here, and the microkernel only ever sees unit strides.

/// Packs the `rows x cols` block at `src` (element (i, p) at `src[i * rs + p * cs]`) into
/// panels of R rows: panel q holds rows q*R .. q*R+R, stored as `dst[q * cols * R + p * R + i]`.
/// Rows past `rows` in the last panel are zero.
///
/// For A (mc x kc block) R = MR and (rs, cs) are A's strides. For B the same layout is the
/// transpose: rows are B's columns (R = NR), cols are K, so (rs, cs) = (B.cs, B.rs).
///
/// # Safety
/// Every (i, p) with i < rows, p < cols must be readable at `src`, and `dst` must have room
/// for `rows.div_ceil(R) * R * cols` elements.
#[inline(always)]
pub unsafe fn pack_panels<const R: usize>(
    src: *const f32,
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
    dst: *mut f32,
) {
    if rs == 1 && rows >= R {
        // Unit stride along the panel rows: walk K outermost, so that each source column
        // (all `rows` values of one K step) is read as one sequential run. Panel by panel
        // would instead jump a whole column stride per K step, which the hardware
        // prefetchers do not follow (a 64 x 4096 x 576 product spent a third of its time
        // here that way).
        let full = rows / R;
        for p in 0..cols {
            for q in 0..full {
                // SAFETY: rows q * R .. q * R + R <= rows of column p < cols are readable at
                // unit stride, and panel q's K step p (R values) is inside `dst`'s
                // rows.div_ceil(R) * R * cols (this function's contract); `dst` is a
                // packing buffer, apart from `src`.
                unsafe {
                    let col = src.add(p * cs);
                    std::ptr::copy_nonoverlapping(col.add(q * R), dst.add(q * cols * R + p * R), R);
                }
            }
        }
        if full * R < rows {
            // SAFETY: the remaining rows full * R .. rows of the same block, and the panels
            // after the full ones in `dst`: the same contract for the smaller block.
            unsafe {
                pack_panels::<R>(
                    src.add(full * R),
                    rows - full * R,
                    cols,
                    rs,
                    cs,
                    dst.add(full * cols * R),
                )
            };
        }
        return;
    }
    let mut q = 0;
    while q * R < rows {
        let r0 = q * R;
        let rr = R.min(rows - r0);
        // SAFETY: r0 < rows: panel q starts inside `dst` and row r0 is an element of the
        // block (this function's contract).
        let (panel, base) = unsafe { (dst.add(q * cols * R), src.add(r0 * rs)) };
        if rr == R && rs == 1 {
            // Each K step is R contiguous source values: a straight copy.
            for p in 0..cols {
                // SAFETY: rows r0 .. r0 + R <= rows of column p < cols, at unit stride, are
                // readable; panel q's step p is R values inside `dst`; they do not overlap.
                unsafe { std::ptr::copy_nonoverlapping(base.add(p * cs), panel.add(p * R), R) };
            }
        } else if rr == R && cs == 1 {
            // Source rows are contiguous along K: transpose R rows at a time, reading each
            // source row sequentially (the panel is small enough to stay in L1/L2).
            let mut p0 = 0;
            while p0 < cols {
                let pw = 8.min(cols - p0);
                for i in 0..R {
                    // SAFETY: row r0 + i < rows (rr == R), K p0 + p < cols at unit stride:
                    // readable; slot i of panel q's step p0 + p is inside `dst`.
                    unsafe {
                        let row = base.add(i * rs + p0);
                        for p in 0..pw {
                            *panel.add((p0 + p) * R + i) = *row.add(p);
                        }
                    }
                }
                p0 += pw;
            }
        } else {
            for p in 0..cols {
                // SAFETY: elements (r0 + i, p) with i < rr (so r0 + i < rows), p < cols are
                // readable, and all R slots of panel q's step p are inside `dst`.
                unsafe {
                    let out = panel.add(p * R);
                    for i in 0..rr {
                        *out.add(i) = *base.add(i * rs + p * cs);
                    }
                    for i in rr..R {
                        *out.add(i) = 0.0;
                    }
                }
            }
        }
        q += 1;
    }
}

/// A packing routine as the driver calls it (same arguments as [`pack_panels`]).
pub type PackFn = unsafe fn(*const f32, usize, usize, usize, usize, *mut f32);

/// [`pack_panels`] compiled for AVX-512: the copies become 64-byte moves (the portable build
/// only has 16-byte SSE2 ones).
///
/// # Safety
/// As [`pack_panels`], and the CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub unsafe fn pack_panels_avx512<const R: usize>(
    src: *const f32,
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
    dst: *mut f32,
) {
    // SAFETY: the same contract as `pack_panels`, passed on.
    unsafe { pack_panels::<R>(src, rows, cols, rs, cs, dst) }
}

/// [`pack_panels`] compiled for AVX2 (32-byte moves).
///
/// # Safety
/// As [`pack_panels`], and the CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub unsafe fn pack_panels_avx2<const R: usize>(
    src: *const f32,
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
    dst: *mut f32,
) {
    // SAFETY: the same contract as `pack_panels`, passed on.
    unsafe { pack_panels::<R>(src, rows, cols, rs, cs, dst) }
}

/// Copies an A panel given in place (MR values per K step, K steps `lda` apart) into the
/// packing buffer `pa`: what a kernel that never fuses the packing does if the driver hands
/// it A itself anyway.
///
/// # Safety
/// `a_src[i + p * lda]` readable and `pa[i + p * MR]` writable for i < MR, p < k; `pa` a
/// packing buffer, apart from A.
pub(crate) unsafe fn copy_a_panel<const MR: usize>(
    k: usize,
    a_src: *const f32,
    lda: usize,
    pa: *mut f32,
) {
    for p in 0..k {
        // SAFETY: p < k: A's column p (MR values at a_src + p * lda) is readable and the
        // panel's step p (MR values at pa + p * MR) writable (this function's contract).
        unsafe { std::ptr::copy_nonoverlapping(a_src.add(p * lda), pa.add(p * MR), MR) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check<const R: usize>(rows: usize, cols: usize, rs: usize, cs: usize) {
        let len = (rows - 1) * rs + (cols - 1) * cs + 1;
        let src: Vec<f32> = (0..len).map(|x| x as f32 + 1.0).collect();
        let panels = rows.div_ceil(R);
        let mut dst = vec![f32::NAN; panels * R * cols];
        // SAFETY: src holds every (row, col) the strides reach; dst holds panels * R * cols.
        unsafe { pack_panels::<R>(src.as_ptr(), rows, cols, rs, cs, dst.as_mut_ptr()) };
        for q in 0..panels {
            for p in 0..cols {
                for i in 0..R {
                    let r = q * R + i;
                    let want = if r < rows { src[r * rs + p * cs] } else { 0.0 };
                    assert_eq!(dst[q * cols * R + p * R + i], want, "q{q} p{p} i{i}");
                }
            }
        }
    }

    #[test]
    fn packs_every_layout() {
        for (rows, cols) in [(1, 1), (5, 3), (32, 17), (33, 9), (70, 20)] {
            check::<8>(rows, cols, 1, rows); // column-major
            check::<8>(rows, cols, cols, 1); // row-major
            check::<12>(rows, cols, cols + 3, 1); // padded row-major
            check::<32>(rows, cols, 2, 2 * rows + 1); // general strides
        }
    }
}
