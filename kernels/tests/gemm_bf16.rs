//! The bf16 tile GEMM (`gemm/amx/`), through the public f32 entry points with bf16
//! matmuls allowed. Its own test binary: the precision is process-wide.
//!
//! The reference is the exact (f64) product of the bf16-rounded inputs; the tiles sum in
//! f32, so the tolerance is a few f32 roundings per term, far below what a misplaced
//! element or a lost K step would cost.
#![cfg(target_arch = "x86_64")]

use humain_kernels::gemm::{gemm_f32_threads, MatMut, MatRef};
use humain_kernels::precision::{bf16_matmul_supported, set_matmul_precision, MatmulPrecision};
use humain_kernels::Isa;

fn bf16(x: f32) -> f64 {
    humain_kernels::gemm::amx::from_bf16(humain_kernels::gemm::amx::to_bf16(x)) as f64
}

/// Deterministic values in [-1, 1] with every mantissa bit used (so rounding happens).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32
        })
        .collect()
}

/// How C is stored.
#[derive(Clone, Copy, Debug)]
enum CLayout {
    RowMajor,
    ColMajor,
    /// Neither stride 1, with gaps: (rs, cs) = (2, 2m + 1).
    Strided,
}

/// One product C (m x n) = alpha A B + beta C with A stored transposed or not and C in
/// `layout`, on `threads`; checks against the bf16 reference (and that C's gaps are
/// untouched) and returns whether any element differs from the plain f32 result (the
/// tiles were used).
#[allow(clippy::too_many_arguments)]
fn check(
    m: usize,
    n: usize,
    k: usize,
    a_t: bool,
    layout: CLayout,
    alpha: f32,
    beta: f32,
    threads: usize,
) -> bool {
    let a = values(m * k, (m * 31 + k) as u64);
    let b = values(k * n, (n * 17 + k) as u64);
    let (ars, acs) = if a_t { (1, m) } else { (k, 1) };
    let (crs, ccs) = match layout {
        CLayout::RowMajor => (n, 1),
        CLayout::ColMajor => (1, m),
        CLayout::Strided => (2, 2 * m + 1),
    };
    let c0 = values((m - 1) * crs + (n - 1) * ccs + 1, 5);
    let mut c = c0.clone();
    set_matmul_precision(MatmulPrecision::Bf16);
    gemm_f32_threads(
        Isa::Avx512,
        threads,
        alpha,
        MatRef::new(&a, m, k, ars, acs),
        MatRef::row_major(&b, k, n),
        beta,
        MatMut::new(&mut c, m, n, crs, ccs),
    );
    // The plain f32 result, from the scalar path (never the tiles).
    let mut exact = c0.clone();
    gemm_f32_threads(
        Isa::Scalar,
        1,
        alpha,
        MatRef::new(&a, m, k, ars, acs),
        MatRef::row_major(&b, k, n),
        beta,
        MatMut::new(&mut exact, m, n, crs, ccs),
    );
    let mut rounded = false;
    for i in 0..m {
        for j in 0..n {
            let (mut sum, mut mag) = (0.0f64, 0.0f64);
            for p in 0..k {
                let t = bf16(a[i * ars + p * acs]) * bf16(b[p * n + j]);
                sum += t;
                mag += t.abs();
            }
            let ci = i * crs + j * ccs;
            let prior = if beta == 0.0 {
                0.0
            } else {
                beta as f64 * c0[ci] as f64
            };
            let want = alpha as f64 * sum + prior;
            let tol = 1e-6 * (k as f64).sqrt().max(4.0) * (alpha.abs() as f64 * mag + prior.abs())
                + 1e-30;
            let got = c[ci] as f64;
            assert!(
                (got - want).abs() <= tol,
                "{m}x{n}x{k} a_t {a_t} {layout:?} alpha {alpha} beta {beta} threads {threads}: C[{i}][{j}] = {got}, want {want} (tol {tol})"
            );
            rounded |= (got - exact[ci] as f64).abs() > 1e-7 * (alpha.abs() as f64 * mag);
        }
    }
    let mut written = vec![false; c.len()];
    for i in 0..m {
        for j in 0..n {
            written[i * crs + j * ccs] = true;
        }
    }
    for (x, (&got, &was)) in c.iter().zip(&c0).enumerate() {
        assert!(
            written[x] || got.to_bits() == was.to_bits(),
            "{m}x{n}x{k} {layout:?}: gap {x} written"
        );
    }
    rounded
}

#[test]
fn tiles_match_the_bf16_reference_on_every_edge() {
    if !bf16_matmul_supported() {
        eprintln!("no AMX on this machine: the bf16 path is not reachable, nothing to test");
        return;
    }
    // K below one tile step (16, 27: a ResNet's 1x1 shortcut and 3-channel stem), tails of
    // the 16-row tiles, the 32 x 32 blocks and the 32-wide K steps; K across the
    // 512 chunk (partial sums added into C), C rows across the 512 chunk, C columns across
    // the 128 chunk.
    let shapes = [
        (16, 16, 16),
        (20, 18, 27),
        (16, 16, 32),
        (17, 33, 47),
        (31, 16, 64),
        (32, 32, 33),
        (48, 130, 100),
        (100, 20, 513),
        (530, 40, 70),
        (64, 300, 1100),
        // K exactly one and two chunks; large enough for two threads to split them, with
        // the 1 x 4 block on the split (17 and 48 columns).
        (40, 40, 512),
        (33, 70, 1024),
        (600, 48, 600),
        (1000, 17, 513),
    ];
    let mut any_rounded = false;
    for &(m, n, k) in &shapes {
        for (a_t, layout) in [
            (false, CLayout::RowMajor),
            (true, CLayout::ColMajor),
            (false, CLayout::ColMajor),
            (true, CLayout::RowMajor),
            (false, CLayout::Strided),
        ] {
            for (alpha, beta) in [(1.0, 0.0), (0.5, 1.0), (-2.0, 0.25)] {
                for threads in [1, 2] {
                    any_rounded |= check(m, n, k, a_t, layout, alpha, beta, threads);
                }
            }
        }
    }
    assert!(
        any_rounded,
        "no result differed from plain f32: the tile path was not taken"
    );
}

#[test]
fn beta_zero_does_not_read_c() {
    if !bf16_matmul_supported() {
        return;
    }
    // One K chunk on one thread, then two chunks (the second adds into C) on two.
    for (m, n, k, threads) in [(40, 36, 64, 1), (300, 200, 1030, 2)] {
        let a = values(m * k, 1);
        let b = values(k * n, 2);
        let mut c = vec![f32::NAN; m * n];
        set_matmul_precision(MatmulPrecision::Bf16);
        gemm_f32_threads(
            Isa::Avx512,
            threads,
            1.0,
            MatRef::row_major(&a, m, k),
            MatRef::row_major(&b, k, n),
            0.0,
            MatMut::row_major(&mut c, m, n),
        );
        assert!(c.iter().all(|x| x.is_finite()), "{m}x{n}x{k}");
    }
}

/// The implicit-im2col GEMM (A's column p the run `a[offs[p]..][..m]`, overlapping runs as
/// a convolution's taps are) on the tiles, against the bf16 reference.
#[test]
fn offset_runs_match_the_bf16_reference() {
    if !bf16_matmul_supported() {
        return;
    }
    set_matmul_precision(MatmulPrecision::Bf16);
    for &(m, n, k) in &[(16, 16, 32), (40, 24, 45), (130, 33, 75), (600, 20, 9 * 16)] {
        let a = values(m + 3 * k + 5, (m + n) as u64);
        let offs: Vec<usize> = (0..k).map(|p| (p * 3 + p % 5) % (3 * k + 5)).collect();
        let b = values(k * n, 9);
        let c0 = values(m * n, 4);
        for beta in [0.0f32, 1.0] {
            let mut c = c0.clone();
            // C column-major (unit stride along M), as the convolution writes it.
            humain_kernels::gemm::gemm_f32_koffs(
                Isa::Avx512,
                1.5,
                &a,
                &offs,
                MatRef::row_major(&b, k, n),
                beta,
                MatMut::new(&mut c, m, n, 1, m),
            );
            for i in 0..m {
                for j in 0..n {
                    let (mut sum, mut mag) = (0.0f64, 0.0f64);
                    for p in 0..k {
                        let t = bf16(a[offs[p] + i]) * bf16(b[p * n + j]);
                        sum += t;
                        mag += t.abs();
                    }
                    let prior = beta as f64 * c0[i + j * m] as f64;
                    let want = 1.5 * sum + prior;
                    let tol = 1e-6 * (k as f64).sqrt().max(4.0) * (1.5 * mag + prior.abs());
                    let got = c[i + j * m] as f64;
                    assert!(
                        (got - want).abs() <= tol,
                        "{m}x{n}x{k} beta {beta}: C[{i}][{j}] = {got}, want {want}"
                    );
                }
            }
        }
    }
}

/// A convolution's product through `ConvGemm` (channel planes read through taps, the
/// source in blocks of phases) on the tiles, against the bf16 reference: channel counts
/// that pad to whole K steps (and 16 on half steps), 16 to 64 outputs (1 x 4 and 2 x 2 blocks with tails), taps
/// in several phases, C with gaps between its columns, beta 0 over NaN and beta 1, a
/// reused packing, and a run that crosses its plane (which leaves the tiles' direct path).
#[test]
fn convolution_taps_match_the_bf16_reference() {
    use humain_kernels::gemm::ConvGemm;
    if !bf16_matmul_supported() {
        return;
    }
    set_matmul_precision(MatmulPrecision::Bf16);
    // A 3 x 3 kernel over a padded plane of width wq, stride 1 (one block).
    let same = |wq: usize| -> Vec<usize> {
        (0..3)
            .flat_map(|ki| (0..3).map(move |kj| ki * wq + kj))
            .collect()
    };
    // Stride 2: tap (ki, kj) in phase (ki % 2, kj % 2), each phase a block of C planes.
    let down = |c: usize, plane: usize, wq: usize| -> Vec<usize> {
        (0..3)
            .flat_map(|ki| (0..3).map(move |kj| (ki, kj)))
            .map(|(ki, kj)| ((ki % 2) * 2 + kj % 2) * c * plane + (ki / 2) * wq + kj / 2)
            .collect()
    };
    // (channels, outputs, plane, taps, m, blocks in the source)
    let cases: Vec<(usize, usize, usize, Vec<usize>, usize, usize)> = vec![
        (16, 16, 100, same(10), 7 * 10 + 8, 1),
        // 16 channels (half K steps) with 40 outputs: 2 x 2 blocks, then a 1 x 4 block
        // under the other half configuration.
        (16, 40, 100, same(10), 7 * 10 + 8, 1),
        (20, 24, 12 * 9, same(9), 9 * 9 + 7, 1),
        (32, 40, 36, down(32, 36, 6), 4 * 6 + 5, 4),
        (48, 64, 49, vec![3 * 48 * 49 + 8], 40, 4),
        (64, 20, 900, same(30), 27 * 30 + 28, 1),
        // Runs of 60 from offset 50 in a plane of 100 cross into the next channel's plane.
        (16, 16, 100, vec![0, 1, 50], 60, 1),
    ];
    for (ci, (channels, n, plane, taps, m, blocks)) in cases.into_iter().enumerate() {
        let t_n = taps.len();
        let k = channels * t_n;
        let a = values(blocks * channels * plane + 64, 3 + ci as u64);
        let b = values(k * n, 7 + ci as u64);
        let cs = m + 3;
        let prior = values((n - 1) * cs + m, 11);
        let gemm = ConvGemm::new(
            Isa::Avx512,
            channels,
            plane,
            &taps,
            MatRef::row_major(&b, k, n),
        );
        let packed = gemm.packed();
        assert_eq!(packed.is_some(), channels >= 16, "case {ci}: packing");
        for (alpha, beta) in [(1.5f32, 0.0f32), (1.0, 1.0)] {
            let mut c = if beta == 0.0 {
                let mut c = prior.clone();
                for j in 0..n {
                    c[j * cs..j * cs + m].fill(f32::NAN);
                }
                c
            } else {
                prior.clone()
            };
            gemm.run(alpha, &a, beta, MatMut::new(&mut c, m, n, 1, cs));
            let mut rounded_somewhere = false;
            for j in 0..n {
                for gap in m..cs.min(prior.len() - j * cs) {
                    assert_eq!(
                        c[j * cs + gap].to_bits(),
                        prior[j * cs + gap].to_bits(),
                        "case {ci}: gap touched"
                    );
                }
                for i in 0..m {
                    let (mut sum, mut exact, mut mag) = (0.0f64, 0.0f64, 0.0f64);
                    for ch in 0..channels {
                        for (t, &tap) in taps.iter().enumerate() {
                            let (x, w) = (a[tap + ch * plane + i], b[(ch * t_n + t) * n + j]);
                            sum += bf16(x) * bf16(w);
                            exact += x as f64 * w as f64;
                            mag += (x as f64 * w as f64).abs();
                        }
                    }
                    let before = beta as f64 * prior[j * cs + i] as f64;
                    let want = alpha as f64 * sum + before;
                    let tol =
                        1e-6 * (k as f64).sqrt().max(4.0) * (alpha as f64 * mag + before.abs());
                    let got = c[j * cs + i] as f64;
                    assert!(
                        (got - want).abs() <= tol,
                        "case {ci} beta {beta}: C[{i}][{j}] = {got}, want {want}"
                    );
                    rounded_somewhere |= (got - (alpha as f64 * exact + before)).abs() > tol;
                }
            }
            assert!(rounded_somewhere, "case {ci}: the f32 result: no tiles");
            // The same packing again, reused: the same result to the bit.
            if let Some(p) = &packed {
                let again = ConvGemm::with_packed(
                    Isa::Avx512,
                    channels,
                    plane,
                    &taps,
                    MatRef::row_major(&b, k, n),
                    p,
                );
                let mut c2 = prior.clone();
                again.run(alpha, &a, beta, MatMut::new(&mut c2, m, n, 1, cs));
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&c2), bits(&c), "case {ci}: reused packing");
            }
        }
    }
}

/// `ConvGemm::run_image` (the image paired straight from its unpadded planes, the output
/// cropped and put through the epilogue as it is written) against the definition of the
/// convolution over the bf16-rounded inputs, and bit for bit against `run` on the padded
/// phases followed by the crop and the epilogue in scalar code: strides 1 to 3 (unequal
/// along the two axes too), paddings 0 to 2, odd sizes, rows of more than one 16-column
/// chunk, channel counts that pad (and 16 on half steps), 16 to 40 outputs, with and
/// without the epilogue, residual and ReLU, NaN and -0 through the ReLU, and every output
/// written (y starts as a NaN no computation gives).
#[test]
fn convolution_images_match_the_definition_and_the_phase_path() {
    use humain_kernels::gemm::{ConvGemm, ConvGeometry, OutputEpilogue};
    use std::mem::MaybeUninit;
    if !bf16_matmul_supported() {
        return;
    }
    set_matmul_precision(MatmulPrecision::Bf16);
    // (channels, outputs, h, w, kernel, pad, (stride along h, along w))
    type Case = (usize, usize, usize, usize, usize, usize, (usize, usize));
    let cases: [Case; 9] = [
        (16, 16, 12, 12, 3, 1, (1, 1)),
        (20, 24, 9, 13, 3, 1, (2, 2)),
        (32, 40, 11, 7, 3, 2, (1, 1)),
        (48, 16, 14, 10, 1, 0, (2, 2)),
        (16, 32, 15, 15, 3, 0, (2, 2)),
        (24, 20, 6, 6, 3, 1, (1, 1)),
        (16, 24, 7, 40, 3, 1, (1, 2)),
        (20, 16, 13, 37, 3, 1, (3, 1)),
        (32, 16, 5, 45, 3, 1, (1, 1)),
    ];
    let unwritten = f32::from_bits(0x7FC0_1234);
    for (ci, &(c, n, h, w, kk, pad, (sh, sw))) in cases.iter().enumerate() {
        let (hp, wp) = (h + 2 * pad, w + 2 * pad);
        let (oh, ow) = ((hp - kk) / sh + 1, (wp - kk) / sw + 1);
        let (hq, wq) = (hp.div_ceil(sh), wp.div_ceil(sw));
        let (plane, phase) = (hq * wq, c * hq * wq);
        let taps: Vec<usize> = (0..kk)
            .flat_map(|ki| (0..kk).map(move |kj| (ki, kj)))
            .map(|(ki, kj)| ((ki % sh) * sw + kj % sw) * phase + (ki / sh) * wq + kj / sw)
            .collect();
        let t_n = taps.len();
        let x = values(c * h * w, 40 + ci as u64);
        let wts = values(n * c * t_n, 50 + ci as u64);
        // B(k, o) = W[o, k], k = channel * T + tap.
        let b = MatRef::new(&wts, c * t_n, n, 1, c * t_n);
        let gemm = ConvGemm::new(Isa::Avx512, c, plane, &taps, b);
        let g = ConvGeometry {
            h,
            w,
            pad: (pad, pad),
            stride: (sh, sw),
            hq,
            wq,
            oh,
            ow,
        };
        assert!(gemm.takes_image(&g), "case {ci}: geometry refused");
        // The phases, padded: phase (ri, rj) entry (rq, cq) is padded pixel
        // (rq SH + ri, cq SW + rj).
        let mut phases = vec![0.0f32; sh * sw * phase + 64];
        for ri in 0..sh {
            for rj in 0..sw {
                for ch in 0..c {
                    for rq in 0..hq {
                        for cq in 0..wq {
                            let (r, q) = (rq * sh + ri, cq * sw + rj);
                            if r >= pad && r < pad + h && q >= pad && q < pad + w {
                                phases[(ri * sw + rj) * phase + ch * plane + rq * wq + cq] =
                                    x[ch * h * w + (r - pad) * w + (q - pad)];
                            }
                        }
                    }
                }
            }
        }
        let m = g.wide_positions();
        let mut wide = vec![0.0f32; m * n];
        gemm.run(1.0, &phases, 0.0, MatMut::new(&mut wide, m, n, 1, m));
        // Channel 0's shift is NaN; channel 1 is scaled by 0 and shifted by -0, which
        // gives -0 for its negative products: the ReLU must turn both into +0.
        let mut scale: Vec<f32> = values(n, 60).iter().map(|v| v * 2.0).collect();
        let mut shift = values(n, 61);
        (scale[1], shift[0], shift[1]) = (0.0, f32::NAN, -0.0);
        let residual = values(n * oh * ow, 62);
        let relu = |v: f32| if v > 0.0 { v } else { 0.0 };
        for mode in 0..4 {
            let epi = match mode {
                0 => None,
                _ => Some(OutputEpilogue {
                    scale: &scale,
                    shift: &shift,
                    residual: (mode == 3).then_some(&residual[..]),
                    relu: mode >= 2,
                }),
            };
            let mut y = vec![MaybeUninit::new(unwritten); n * oh * ow];
            gemm.run_image(&x, &g, epi.as_ref(), &mut y);
            // SAFETY: every element was initialised (to `unwritten`) before the run.
            let y: Vec<f32> = y.iter().map(|v| unsafe { v.assume_init() }).collect();
            for o in 0..n {
                for r in 0..oh {
                    for q in 0..ow {
                        let at = (o * oh + r) * ow + q;
                        let v = wide[o * m + r * wq + q];
                        let want = match &epi {
                            None => v,
                            Some(e) => {
                                let a = v * e.scale[o] + e.shift[o];
                                let a = match e.residual {
                                    Some(res) => a + res[at],
                                    None => a,
                                };
                                if e.relu {
                                    relu(a)
                                } else {
                                    a
                                }
                            }
                        };
                        assert_eq!(
                            y[at].to_bits(),
                            want.to_bits(),
                            "case {ci} mode {mode}: y[{o}][{r}][{q}] = {}, phase path {want}",
                            y[at]
                        );
                        if mode != 0 {
                            continue;
                        }
                        // The definition, over the rounded inputs.
                        let (mut sum, mut mag) = (0.0f64, 0.0f64);
                        for ch in 0..c {
                            for ki in 0..kk {
                                for kj in 0..kk {
                                    let (pr, pc) = (r * sh + ki, q * sw + kj);
                                    if pr < pad || pr >= pad + h || pc < pad || pc >= pad + w {
                                        continue;
                                    }
                                    let xv = x[ch * h * w + (pr - pad) * w + (pc - pad)];
                                    let wv = wts[o * c * t_n + ch * t_n + ki * kk + kj];
                                    sum += bf16(xv) * bf16(wv);
                                    mag += (xv as f64 * wv as f64).abs();
                                }
                            }
                        }
                        let tol = 1e-6 * ((c * t_n) as f64).sqrt().max(4.0) * mag;
                        assert!(
                            (y[at] as f64 - sum).abs() <= tol,
                            "case {ci}: y[{o}][{r}][{q}] = {}, want {sum}",
                            y[at]
                        );
                    }
                }
            }
        }
        // Channel 1 did reach the ReLU as -0: some of its products are negative.
        assert!(
            (0..oh).any(|r| (0..ow).any(|q| wide[m + r * wq + q] < 0.0)),
            "case {ci}"
        );
    }
}

/// C = A B over `batch` matrices (A's `m * k` apart, B broadcast), C starting from `c0`
/// (beta 0.5), without and with the packing `kept`: the two results.
fn plain_and_kept(
    batch: usize,
    a: MatRef<f32>,
    b: MatRef<f32>,
    kept: &humain_kernels::gemm::KeptOperand,
    c0: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    use humain_kernels::gemm::gemm_batched_f32;
    use humain_kernels::Real;
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let (mut plain, mut with_kept) = (c0.to_vec(), c0.to_vec());
    let c = MatMut::row_major(&mut plain, m, n);
    gemm_batched_f32(batch, 1.0, a, m * k, b, 0, 0.5, c, m * n);
    let c = MatMut::row_major(&mut with_kept, m, n);
    // SAFETY: the callers pass a packing of this b, or (on purpose, to see it ignored or
    // read) of another matrix; the product only reads it.
    unsafe { f32::gemm_batched_kept(batch, 1.0, a, m * k, b, 0, 0.5, c, m * n, Some(kept)) };
    (plain, with_kept)
}

fn same_bits(x: &[f32], y: &[f32]) -> bool {
    x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
}

/// A kept packing of B (`KeptOperand`) gives the product without it bit for bit: one and
/// two K chunks, N past whole 32-column blocks (the 1 x 4 block at the end), a few tokens
/// and enough for the pool to split C, a batch broadcasting B, and B both row-major and
/// the transpose of a Linear's [N, K] weight. A B at another address is not taken for it.
#[test]
fn a_kept_right_operand_gives_the_same_products() {
    use humain_kernels::gemm::KeptOperand;
    if !bf16_matmul_supported() {
        return;
    }
    set_matmul_precision(MatmulPrecision::Bf16);
    if humain_kernels::isa() != Isa::Avx512 {
        // A lower path forced (HUMAIN_ISA): products never reach the tiles, so a packing
        // would never be read and none is made.
        let w = values(16 * 16, 1);
        assert!(KeptOperand::new(MatRef::row_major(&w, 16, 16)).is_none());
        return;
    }
    for &(m, k, n, batch) in &[
        (16, 16, 16, 1),
        (20, 128, 40, 1),
        (66, 128, 512, 1),
        (246, 192, 128, 1),
        (300, 600, 200, 1),
        (24, 512, 48, 3),
        (50, 1100, 17, 2),
    ] {
        let a = values(batch * m * k, (m + k) as u64);
        let a_m = MatRef::row_major(&a, m, k);
        let mut w = values(k * n, (k * 7 + n) as u64);
        // Another B (other values, another address).
        let w2: Vec<f32> = w.iter().map(|x| x * 0.5 + 0.25).collect();
        let c0 = values(batch * m * n, 9);
        for transposed in [false, true] {
            // B [K, N]: row-major, or W^T of a weight W [N, K].
            let (rs, cs) = if transposed { (1, k) } else { (n, 1) };
            let kept = KeptOperand::new(MatRef::new(&w, k, n, rs, cs))
                .expect("bf16 is on and B reaches the tiles");
            assert!(kept.bytes() >= k * n * 2);
            let (plain, with_kept) =
                plain_and_kept(batch, a_m, MatRef::new(&w, k, n, rs, cs), &kept, &c0);
            assert!(
                same_bits(&plain, &with_kept),
                "{m}x{k}x{n} batch {batch} transposed {transposed}"
            );
            let (plain2, kept2) =
                plain_and_kept(batch, a_m, MatRef::new(&w2, k, n, rs, cs), &kept, &c0);
            assert!(
                same_bits(&plain2, &kept2),
                "{m}x{k}x{n}: another B computed with the first one's packing"
            );
            // That the packing is what the product reads, in every block and K chunk: B's
            // values changed behind it (what the safety contract forbids, and the tensor
            // crate's cache prevents) leave the kept product at the old B's.
            w.iter_mut().for_each(|x| *x = -*x);
            let (changed, stale) =
                plain_and_kept(batch, a_m, MatRef::new(&w, k, n, rs, cs), &kept, &c0);
            assert!(!same_bits(&changed, &plain));
            assert!(
                same_bits(&stale, &plain),
                "{m}x{k}x{n}: the kept packing was not read"
            );
            w.iter_mut().for_each(|x| *x = -*x);
        }
    }
}
