//! The blocked GEMM driver on raw strided pointers: the BLIS loop nest
//! (nc, kc, pack B, mc, pack A, jr, ir, microkernel) on one thread, and the split of C into
//! independent blocks for several threads.
//!
//! Shape letters: C is M x N, A is M x K, B is K x N. Here the microkernel's vectors run
//! along M; the caller has already oriented the problem (see `mod.rs`).

use super::blocking::{cache_sizes, Blocking};
use super::pack::PackFn;

/// A microkernel: computes an m x n (<= MR x NR) tile from a packed A panel (first filled
/// from `a_src`, A itself with unit M stride and K stride `lda`, when `lda != 0`: only for
/// m == MR) and either a
/// packed B panel (`ldb == 0`) or B itself (unit K stride, columns `ldb` apart) into C.
pub type MicroFn = unsafe fn(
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
);

/// One ISA path: its microkernel, the packing routines for its MR / NR (A into MR-row
/// panels, B into NR-column panels) and the block sizes.
#[derive(Clone, Copy)]
pub struct Kernel {
    pub mr: usize,
    pub nr: usize,
    pub run: MicroFn,
    pub pack_a: PackFn,
    pub pack_b: PackFn,
    /// Whether `run` packs full A panels itself during its K loop (see `micro_avx512.rs`).
    pub fuses_a: bool,
    pub blocking: Blocking,
}

impl Kernel {
    pub fn new(mr: usize, nr: usize, run: MicroFn, pack_a: PackFn, pack_b: PackFn) -> Kernel {
        Kernel {
            mr,
            nr,
            run,
            pack_a,
            pack_b,
            fuses_a: false,
            blocking: Blocking::new(cache_sizes(), mr, nr),
        }
    }
}

/// A read-only strided operand: element (i, j) at `ptr[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub struct Src {
    pub ptr: *const f32,
    pub rs: usize,
    pub cs: usize,
}

/// The output: element (i, j) at `ptr[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub struct Dst {
    pub ptr: *mut f32,
    pub rs: usize,
    pub cs: usize,
}

// SAFETY: the threaded split hands each task a disjoint block of C (checked injective by the
// caller) and shared read-only A and B, which the borrow of the caller's slices keeps alive.
unsafe impl Send for Src {}
// SAFETY: as above: A and B are only read, by every task.
unsafe impl Sync for Src {}
// SAFETY: as above: each task writes only its own block of C.
unsafe impl Send for Dst {}
// SAFETY: as above: no two tasks write one element (C injective, checked by the caller).
unsafe impl Sync for Dst {}

impl Src {
    /// The same view moved `off` elements on (a batch member).
    ///
    /// # Safety
    /// `ptr + off` must stay inside (or one past) the allocation `ptr` points into.
    pub(crate) unsafe fn offset(self, off: usize) -> Src {
        Src {
            // SAFETY: in bounds by this function's contract.
            ptr: unsafe { self.ptr.add(off) },
            ..self
        }
    }
    /// The view from element (i, j) on.
    ///
    /// # Safety
    /// Element (i, j) must lie inside (or one past) the allocation `ptr` points into.
    pub(crate) unsafe fn at(self, i: usize, j: usize) -> Src {
        Src {
            // SAFETY: in bounds by this function's contract.
            ptr: unsafe { self.ptr.add(i * self.rs + j * self.cs) },
            ..self
        }
    }
}
impl Dst {
    /// The same view moved `off` elements on (a batch member).
    ///
    /// # Safety
    /// `ptr + off` must stay inside (or one past) the allocation `ptr` points into.
    pub(crate) unsafe fn offset(self, off: usize) -> Dst {
        Dst {
            // SAFETY: in bounds by this function's contract.
            ptr: unsafe { self.ptr.add(off) },
            ..self
        }
    }
    /// The view from element (i, j) on.
    ///
    /// # Safety
    /// Element (i, j) must lie inside (or one past) the allocation `ptr` points into.
    pub(crate) unsafe fn at(self, i: usize, j: usize) -> Dst {
        Dst {
            // SAFETY: in bounds by this function's contract.
            ptr: unsafe { self.ptr.add(i * self.rs + j * self.cs) },
            ..self
        }
    }
}

/// How the driver reads A: by strides, or (an implicit im2col) A(i, p) = base[offs[p] + i],
/// each column a contiguous run starting at its own offset (see `implicit.rs`).
#[derive(Clone, Copy)]
enum AOperand {
    Strided(Src),
    KOffsets {
        base: *const f32,
        offs: *const usize,
    },
}

impl AOperand {
    /// The block of A from row i, column p on.
    ///
    /// # Safety
    /// Element (i, p) of A must be inside its allocation (for offsets: `base + i` and
    /// `offs + p` inside theirs).
    unsafe fn at(self, i: usize, p: usize) -> AOperand {
        // SAFETY: in bounds by this function's contract.
        unsafe {
            match self {
                AOperand::Strided(a) => AOperand::Strided(a.at(i, p)),
                AOperand::KOffsets { base, offs } => AOperand::KOffsets {
                    base: base.add(i),
                    offs: offs.add(p),
                },
            }
        }
    }
}

/// A 64-byte aligned pointer to at least `len` floats inside `v` (grown if needed).
fn aligned(v: &mut Vec<f32>, len: usize) -> *mut f32 {
    if v.len() < len + 16 {
        v.resize(len + 16, 0.0);
    }
    let p = v.as_mut_ptr();
    let off = p.align_offset(64);
    // SAFETY: off < 16 floats, and the vec has len + 16 elements.
    unsafe { p.add(off.min(15)) }
}

/// C[m x n] = alpha A[m x k] B[k x n] + beta C on this thread. m, n, k > 0.
///
/// # Safety
/// Every element the views address for these sizes must be valid (A, B readable, C
/// writable) and C must not overlap A or B. `kern` must be a path's own kernel (as
/// `gemm::kernel` makes it: microkernel and packers of one MR x NR, for an instruction set
/// the CPU has).
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_seq(
    kern: &Kernel,
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: Src,
    b: Src,
    beta: f32,
    c: Dst,
) {
    // SAFETY: this function's contract, passed on.
    unsafe { gemm_seq_a(kern, m, n, k, alpha, AOperand::Strided(a), b, beta, c) }
}

/// [`gemm_seq`] with A(i, p) = `a_base[offs[p] + i]` (an implicit im2col: column p of A is
/// the contiguous run of m values from offset offs[p]).
///
/// # Safety
/// `offs` must hold k offsets, `a_base[offs[p] + i]` be readable for i < m, p < k; B and C
/// as for [`gemm_seq`].
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_seq_koffs(
    kern: &Kernel,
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
    let a = AOperand::KOffsets { base: a_base, offs };
    // SAFETY: this function's contract, passed on.
    unsafe { gemm_seq_a(kern, m, n, k, alpha, a, b, beta, c) }
}

/// [`gemm_seq`] for either kind of A, with this thread's packing buffers.
///
/// # Safety
/// As [`gemm_seq`] (strided A) or [`gemm_seq_koffs`] (A by offsets); `kern` is the kernel
/// of a path the CPU has.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_seq_a(
    kern: &Kernel,
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: AOperand,
    b: Src,
    beta: f32,
    c: Dst,
) {
    // The thread's packing buffers (`scratch.rs`): a 64^3 GEMM must not pay an allocation.
    crate::scratch::with(&crate::scratch::GEMM_PANELS, |bufs| {
        // SAFETY: this function's contract, passed on.
        unsafe { gemm_seq_in(kern, m, n, k, alpha, a, b, beta, c, bufs) }
    })
}

/// The loop nest of [`gemm_seq`].
///
/// # Safety
/// As [`gemm_seq_a`].
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_seq_in(
    kern: &Kernel,
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: AOperand,
    b: Src,
    beta: f32,
    c: Dst,
    bufs: &mut crate::scratch::GemmPanels,
) {
    let (mr, nr) = (kern.mr, kern.nr);
    let kc_max = kern.blocking.kc_for(k);
    let mc_max = kern.blocking.mc_for(m, mr);
    let nc_max = kern.blocking.nc;
    let in_place = read_b_in_place(m, mr, b);
    let pb = if in_place {
        std::ptr::null_mut()
    } else {
        aligned(&mut bufs.b, kc_max * n.min(nc_max).next_multiple_of(nr))
    };
    let pa = aligned(&mut bufs.a, kc_max * m.min(mc_max).next_multiple_of(mr));

    let mut jc = 0;
    while jc < n {
        let ncb = nc_max.min(n - jc);
        let mut pc = 0;
        while pc < k {
            let kcb = kc_max.min(k - pc);
            // The first K block applies the caller's beta; later blocks accumulate.
            let beta_k = if pc == 0 { beta } else { 1.0 };
            // B block: kcb x ncb, packed as panels of NR columns (its transpose's rows),
            // unless the kernel can broadcast straight from B (see `read_b_in_place`).
            // SAFETY: pc < k, jc < n: element (pc, jc) of B (this function's contract).
            let bb = unsafe { b.at(pc, jc) };
            if !in_place {
                // SAFETY: B's block (kcb x ncb from (pc, jc)) is readable, and `pb` holds
                // kc_max * ncb rounded up to NR >= what the packing writes; `pack_b` is the
                // kernel's own, for a path the CPU has.
                unsafe { (kern.pack_b)(bb.ptr, ncb, kcb, bb.cs, bb.rs, pb) };
            }
            let mut ic = 0;
            while ic < m {
                let mcb = mc_max.min(m - ic);
                // SAFETY: ic < m, pc < k: element (ic, pc) of A (this function's contract).
                let ab = unsafe { a.at(ic, pc) };
                // With a unit M stride the kernel packs full A panels itself on the first B
                // micro-panel's pass (A read once); only a partial last panel is packed here.
                // Not for long K strides: the kernel walks a panel K step by K step, a new
                // page each step past 4 KiB, which the prefetchers do not follow (the
                // separate packing walks A sequentially instead; 64 x 4096 x 576 lost 15%).
                // And only when K is one block: measured +15% at 48 x 384 x 384, but -10% at
                // 96 x 384 x 1536 (three K blocks), for a reason not yet understood.
                let (fuse, strided) = match ab {
                    AOperand::Strided(ab) => (
                        kern.fuses_a
                            && ab.rs == 1
                            && ab.cs != 0
                            && ab.cs <= MAX_FUSED_A_STRIDE
                            && kcb == k
                            && fuse_mode(),
                        ab,
                    ),
                    // The kernels' fused packing walks A by one stride; offsets are packed here.
                    AOperand::KOffsets { .. } => (
                        false,
                        Src {
                            ptr: std::ptr::null(),
                            rs: 0,
                            cs: 0,
                        },
                    ),
                };
                let pack_from = if fuse { mcb / mr * mr } else { 0 };
                if pack_from < mcb {
                    // SAFETY: rows pack_from .. mcb of A's block (kcb K values) are readable,
                    // and `pa` holds kc_max * mcb rounded up to MR >= the panels written from
                    // pack_from * kcb on (pack_from a multiple of MR); `pack_a` is the
                    // kernel's own.
                    unsafe {
                        match ab {
                            AOperand::Strided(ab) => (kern.pack_a)(
                                ab.ptr.add(pack_from * ab.rs),
                                mcb - pack_from,
                                kcb,
                                ab.rs,
                                ab.cs,
                                pa.add(pack_from * kcb),
                            ),
                            AOperand::KOffsets { base, offs } => {
                                super::implicit::pack_koffs(base, offs, mcb, kcb, mr, pa)
                            }
                        }
                    }
                }
                // jr outer, ir inner: one B micro-panel stays in L1 while the A panels of
                // the block stream past it from L2.
                let mut jr = 0;
                while jr < ncb {
                    let nn = nr.min(ncb - jr);
                    // SAFETY: jr < ncb: column jr of B's block, or the start of its packed
                    // micro-panel (jr * kcb floats into `pb`).
                    let (bp, ldb) = unsafe {
                        if in_place {
                            (bb.ptr.add(jr * bb.cs), bb.cs)
                        } else {
                            (pb.add(jr * kcb) as *const f32, 0)
                        }
                    };
                    let mut ir = 0;
                    while ir < mcb {
                        let mm = mr.min(mcb - ir);
                        // SAFETY: one mm x nn tile: element (ic + ir, jc + jr) of C and row ir
                        // of A's block exist (ir < mcb); `pa + ir * kcb` is its packed panel
                        // (packed above, or packed by the kernel itself from `a_src` when
                        // lda != 0, a full panel since ir < pack_from); `bp` is B's (packed)
                        // micro-panel of kcb steps; C is valid and apart from A and B (this
                        // function's contract); `run` is the kernel of a path the CPU has.
                        unsafe {
                            let cc = c.at(ic + ir, jc + jr);
                            let (a_src, lda) = if jr == 0 && ir < pack_from {
                                (strided.ptr.add(ir), strided.cs)
                            } else {
                                (std::ptr::null(), 0)
                            };
                            (kern.run)(
                                kcb,
                                pa.add(ir * kcb),
                                a_src,
                                lda,
                                bp,
                                ldb,
                                cc.ptr,
                                cc.rs,
                                cc.cs,
                                mm,
                                nn,
                                alpha,
                                beta_k,
                            );
                        }
                        ir += mr;
                    }
                    jr += nr;
                }
                ic += mcb;
            }
            pc += kcb;
        }
        jc += ncb;
    }
}

/// Whether the microkernel should broadcast B's values straight from B instead of a packed
/// copy. Possible when B's K stride is 1 (each column a contiguous run: for row-major
/// A B = C this is the user's A, see `mod.rs`). Packing B transposes it, about as costly
/// per element as the FMAs that one element feeds when M is small; it pays only when
/// many M tiles reuse the packed panel (packed panels also avoid the cache-set conflicts of
/// NR columns a power-of-two stride apart).
fn read_b_in_place(m: usize, mr: usize, b: Src) -> bool {
    use crate::config::BMode;
    let mode = crate::config::env().gemm_b;
    b.rs == 1 && b.cs != 0 && (mode == BMode::InPlace || (mode == BMode::Auto && m <= 16 * mr))
}

/// The longest K stride of A (in elements: 2 KiB) for which the kernel packs A itself.
const MAX_FUSED_A_STRIDE: usize = 512;

/// Fused A packing (on unless the `experiments` knob `HUMAIN_GEMM_FUSE_A=0`, `config.rs`).
fn fuse_mode() -> bool {
    crate::config::env().gemm_fuse_a
}

/// Below this many flops per thread, another thread costs more (wake-up, a second packing
/// of the shared operand) than it saves. About 25 us of one core's work.
pub const MIN_FLOPS_PER_THREAD: f64 = 4.0e6;

/// Blocks beyond one per thread only when each keeps at least this much work (~0.3 ms).
#[cfg(feature = "threads")]
const MIN_FLOPS_PER_BLOCK: f64 = 5.0e7;

/// How many threads a problem of this size deserves, at most `avail`.
pub fn threads_for(m: usize, n: usize, k: usize, avail: usize) -> usize {
    let flops = 2.0 * m as f64 * n as f64 * k as f64;
    ((flops / MIN_FLOPS_PER_THREAD) as usize).clamp(1, avail.max(1))
}

/// Splits C into a tm x tn grid of blocks (tm * tn = t), each a multiple of the tile.
/// Among the splits whose largest block is within 5% of the fewest tiles (the critical
/// path), the one reading the least operand data: each block reads its rows of A and its
/// columns of B, so the grid reads (tn * M + tm * N) * K elements in all. (64 x 4096 with
/// 4 blocks: 1 x 4 reads the large B once, 2 x 2 twice.) Returns (tm, tn).
#[cfg_attr(not(feature = "threads"), allow(dead_code))]
pub fn grid(m: usize, n: usize, mr: usize, nr: usize, t: usize) -> (usize, usize) {
    let (mt, nt) = (m.div_ceil(mr), n.div_ceil(nr));
    let options: Vec<(usize, usize, usize, usize)> = (1..=t)
        .filter(|&tm| t.is_multiple_of(tm))
        .map(|tm| (tm, t / tm))
        .filter(|&(tm, tn)| tm <= mt && tn <= nt)
        .map(|(tm, tn)| {
            let tiles = mt.div_ceil(tm) * nt.div_ceil(tn);
            (tm, tn, tiles, tn * m + tm * n)
        })
        .collect();
    let Some(fewest) = options.iter().map(|o| o.2).min() else {
        return (1, 1);
    };
    options
        .iter()
        .filter(|o| o.2 * 100 <= fewest * 105)
        .min_by_key(|o| o.3)
        .map_or((1, 1), |o| (o.0, o.1))
}

/// The same product on `t` threads: C is cut into a grid of blocks, each computed by
/// [`gemm_seq`] with its own packing (A and B are shared read-only).
///
/// # Safety
/// As [`gemm_seq`], and the elements of C must be pairwise distinct (no aliasing), since
/// blocks are written concurrently.
#[cfg(feature = "threads")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_par(
    kern: &Kernel,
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
    // Large products get 2 or 4 blocks per thread, so that when a core is busy with another
    // process (or just slower) the idle threads steal the rest instead of waiting. Each
    // block packs its own copy of the shared operand, so small products keep one per thread.
    let flops = 2.0 * m as f64 * n as f64 * k as f64;
    let per_thread = if flops >= 4.0 * t as f64 * MIN_FLOPS_PER_BLOCK {
        4
    } else if flops >= 2.0 * t as f64 * MIN_FLOPS_PER_BLOCK {
        2
    } else {
        1
    };
    let (mut tm, mut tn) = grid(m, n, kern.mr, kern.nr, t * per_thread);
    if tm * tn <= 1 {
        (tm, tn) = grid(m, n, kern.mr, kern.nr, t);
    }
    if tm * tn <= 1 {
        // SAFETY: this function's contract, passed on.
        return unsafe { gemm_seq(kern, m, n, k, alpha, a, b, beta, c) };
    }
    for_each_block(m, n, kern.mr, kern.nr, tm, tn, |i0, j0, mm, nn| {
        // SAFETY: blocks are disjoint index ranges of an injective C.
        unsafe {
            gemm_seq(
                kern,
                mm,
                nn,
                k,
                alpha,
                a.at(i0, 0),
                b.at(0, j0),
                beta,
                c.at(i0, j0),
            )
        };
    });
}

/// Runs `block(i0, j0, rows, cols)` in parallel for each block of a tm x tn grid over an
/// m x n C, every block a whole number of mr x nr tiles (the last row and column of blocks
/// take the rest).
#[cfg(feature = "threads")]
#[allow(clippy::too_many_arguments)]
pub(crate) fn for_each_block(
    m: usize,
    n: usize,
    mr: usize,
    nr: usize,
    tm: usize,
    tn: usize,
    block: impl Fn(usize, usize, usize, usize) + Sync,
) {
    use rayon::prelude::*;
    let bm = m.div_ceil(mr).div_ceil(tm) * mr;
    let bn = n.div_ceil(nr).div_ceil(tn) * nr;
    (0..tm * tn).into_par_iter().for_each(|task| {
        let (i0, j0) = ((task / tn) * bm, (task % tn) * bn);
        if i0 < m && j0 < n {
            block(i0, j0, bm.min(m - i0), bn.min(n - j0));
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tiny blocks force several nc, kc and mc blocks (and partial ones) on small sizes.
    #[test]
    fn many_blocks_match_naive() {
        use crate::dispatch::Isa;
        use crate::gemm::{naive, MatMut, MatRef};
        // Every path's real kernel and packing, with tiny block sizes.
        let kernels: Vec<Kernel> = Isa::ALL
            .into_iter()
            .filter(|i| i.available())
            .map(|i| *crate::gemm::kernel(i))
            .collect();
        // (101, 77, 53) packs B; (20, 77, 53) with a K-contiguous B reads it in place.
        for (m, n, k, b_k_contig) in [(101, 77, 53, false), (20, 77, 53, true)] {
            let a: Vec<f32> = (0..m * k).map(|x| ((x * 7 % 13) as f32) - 6.0).collect();
            let b: Vec<f32> = (0..k * n).map(|x| ((x * 5 % 11) as f32) - 5.0).collect();
            let (brs, bcs) = if b_k_contig { (1, k) } else { (n, 1) };
            let mut want = vec![0.0f32; m * n];
            naive::gemm(
                1.0,
                MatRef::new(&a, m, k, 1, m),
                MatRef::new(&b, k, n, brs, bcs),
                0.0,
                MatMut::new(&mut want, m, n, 1, m),
            );
            for kern in &kernels {
                let mut kern = *kern;
                kern.blocking = Blocking {
                    mc: 2 * kern.mr,
                    kc: 8,
                    nc: 3 * kern.nr,
                };
                let mut c = vec![f32::NAN; m * n];
                let src_a = Src {
                    ptr: a.as_ptr(),
                    rs: 1,
                    cs: m,
                };
                let src_b = Src {
                    ptr: b.as_ptr(),
                    rs: brs,
                    cs: bcs,
                };
                let dst = Dst {
                    ptr: c.as_mut_ptr(),
                    rs: 1,
                    cs: m,
                };
                // SAFETY: A, B and C are the whole of live vectors of the sizes and
                // strides given, and C is borrowed uniquely.
                unsafe { gemm_seq(&kern, m, n, k, 1.0, src_a, src_b, 0.0, dst) };
                // Small integers: every path is exact.
                assert_eq!(c, want, "MR {} NR {} m {m}", kern.mr, kern.nr);
            }
        }
    }

    #[test]
    fn grid_splits_the_long_side() {
        assert_eq!(grid(64, 4096, 32, 12, 2), (1, 2));
        assert_eq!(grid(4096, 64, 32, 12, 2), (2, 1));
        assert_eq!(
            grid(1024, 1024, 32, 12, 4).0 * grid(1024, 1024, 32, 12, 4).1,
            4
        );
        assert_eq!(grid(8, 8, 32, 12, 2), (1, 1));
        // Narrow M, wide N: cut N only, so the wide operand is read once.
        assert_eq!(grid(64, 4096, 32, 12, 4), (1, 4));
        assert_eq!(grid(4096, 64, 32, 12, 4), (4, 1));
    }
}
