//! The fast GEMMs against the naive reference (computed in f64 from the same f32 inputs),
//! on every ISA path this CPU has, in one process, at random shapes, strides, alpha, beta.
//!
//! Shape letters: C is M x N, A is M x K, B is K x N.

use humain_kernels::dispatch::Isa;
use humain_kernels::gemm::{
    gemm_batched, gemm_batched_f32_with, gemm_f32_threads, naive, simple, MatMut, MatRef,
};
use proptest::prelude::*;

/// Every path the CPU can run.
fn isas() -> Vec<Isa> {
    Isa::ALL.into_iter().filter(|i| i.available()).collect()
}

/// How a matrix sits in its buffer.
#[derive(Clone, Copy, Debug)]
enum Layout {
    RowMajor,
    ColMajor,
    /// Row-major with a leading dimension `cols + pad`.
    PaddedRows(usize),
    /// Column-major with a leading dimension `rows + pad`.
    PaddedCols(usize),
    /// Neither stride is 1: (rs, cs) = (2, 2 * rows + 1).
    General,
}

fn layout() -> impl Strategy<Value = Layout> {
    prop_oneof![
        Just(Layout::RowMajor),
        Just(Layout::ColMajor),
        (1usize..5).prop_map(Layout::PaddedRows),
        (1usize..5).prop_map(Layout::PaddedCols),
        Just(Layout::General),
    ]
}

fn strides(l: Layout, rows: usize, cols: usize) -> (usize, usize) {
    match l {
        Layout::RowMajor => (cols, 1),
        Layout::ColMajor => (1, rows),
        Layout::PaddedRows(p) => (cols + p, 1),
        Layout::PaddedCols(p) => (1, rows + p),
        Layout::General => (2, 2 * rows + 1),
    }
}

fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

/// A deterministic pseudo-random buffer in [-1, 1).
fn fill(len: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..len)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

struct Case {
    m: usize,
    n: usize,
    k: usize,
    a: Vec<f32>,
    ars: usize,
    acs: usize,
    b: Vec<f32>,
    brs: usize,
    bcs: usize,
    c: Vec<f32>,
    crs: usize,
    ccs: usize,
}

#[allow(clippy::too_many_arguments)]
fn case(
    m: usize,
    n: usize,
    k: usize,
    la: Layout,
    lb: Layout,
    lc: Layout,
    nan_c: bool,
    seed: u64,
) -> Case {
    let (ars, acs) = strides(la, m, k);
    let (brs, bcs) = strides(lb, k, n);
    let (crs, ccs) = strides(lc, m, n);
    let mut c = fill(extent(m, n, crs, ccs) + 3, seed + 2);
    if nan_c {
        c.iter_mut().for_each(|x| *x = f32::NAN);
    }
    Case {
        m,
        n,
        k,
        a: fill(extent(m, k, ars, acs), seed),
        ars,
        acs,
        b: fill(extent(k, n, brs, bcs), seed + 1),
        brs,
        bcs,
        c,
        crs,
        ccs,
    }
}

/// The reference result in f64 (C's untouched padding stays as it was).
fn reference(t: &Case, alpha: f32, beta: f32) -> Vec<f64> {
    let a: Vec<f64> = t.a.iter().map(|&x| x as f64).collect();
    let b: Vec<f64> = t.b.iter().map(|&x| x as f64).collect();
    let mut c: Vec<f64> = t.c.iter().map(|&x| x as f64).collect();
    naive::gemm(
        alpha as f64,
        MatRef::new(&a, t.m, t.k, t.ars, t.acs),
        MatRef::new(&b, t.k, t.n, t.brs, t.bcs),
        beta as f64,
        MatMut::new(&mut c, t.m, t.n, t.crs, t.ccs),
    );
    c
}

/// Largest error over the tolerance, which scales with K (f32 rounding of a K-term sum of
/// products of values in [-1, 1]); the padding between C's elements must be untouched.
fn compare(got: &[f32], want: &[f64], orig: &[f32], t: &Case, alpha: f32, beta: f32, what: &str) {
    let tol = 2e-6 * (t.k as f64 + 4.0) * (alpha.abs() as f64 + 1.0) + 2e-6 * beta.abs() as f64;
    let mut inside = vec![false; got.len()];
    for i in 0..t.m {
        for j in 0..t.n {
            let idx = i * t.crs + j * t.ccs;
            inside[idx] = true;
            let (g, w) = (got[idx] as f64, want[idx]);
            assert!(
                (g - w).abs() <= tol,
                "{what}: C({i},{j}) = {g}, want {w} (tol {tol}); m{} n{} k{} alpha {alpha} beta {beta}",
                t.m,
                t.n,
                t.k
            );
        }
    }
    for (idx, &inn) in inside.iter().enumerate() {
        if !inn {
            assert!(
                got[idx].to_bits() == orig[idx].to_bits(),
                "{what}: wrote outside C at {idx}"
            );
        }
    }
}

/// Runs the case on every ISA path with 1 and 2 threads.
fn run_all(t: &Case, alpha: f32, beta: f32) {
    let want = reference(t, alpha, beta);
    for isa in isas() {
        for threads in [1, 2] {
            let mut c = t.c.clone();
            gemm_f32_threads(
                isa,
                threads,
                alpha,
                MatRef::new(&t.a, t.m, t.k, t.ars, t.acs),
                MatRef::new(&t.b, t.k, t.n, t.brs, t.bcs),
                beta,
                MatMut::new(&mut c, t.m, t.n, t.crs, t.ccs),
            );
            compare(
                &c,
                &want,
                &t.c,
                t,
                alpha,
                beta,
                &format!("{} x{threads}", isa.name()),
            );
        }
    }
}

/// Sizes: 1, primes, tile multiples and near-multiples of every kernel's MR / NR.
fn dim() -> impl Strategy<Value = usize> {
    prop_oneof![
        1usize..40,
        prop::sample::select(vec![
            1usize, 2, 3, 5, 7, 11, 12, 13, 16, 17, 24, 31, 32, 33, 47, 48, 64, 65, 97, 127, 128
        ]),
        40usize..300,
    ]
}

fn scalar_coef() -> impl Strategy<Value = f32> {
    prop::sample::select(vec![0.0f32, 1.0, -1.0, 0.5, 2.5, -0.75])
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn gemm_matches_naive(
        (m, n, k) in (dim(), dim(), dim()).prop_filter("keep cases quick", |&(m, n, k)| m * n * k <= 3_000_000),
        la in layout(), lb in layout(), lc in layout(),
        alpha in scalar_coef(), beta in scalar_coef(), nan_c in any::<bool>(), seed in any::<u32>(),
    ) {
        // NaN in C is only meaningful with beta = 0 (C is then write-only).
        let nan_c = nan_c && beta == 0.0;
        let t = case(m, n, k, la, lb, lc, nan_c, seed as u64);
        run_all(&t, alpha, beta);
    }

    #[test]
    fn batched_matches_naive(
        batch in 1usize..6, m in 1usize..40, n in 1usize..40, k in 1usize..70,
        la in layout(), lb in layout(), lc in layout(),
        bcast in 0usize..3, beta in scalar_coef(), gap in 0usize..7, seed in any::<u32>(),
    ) {
        let (ars, acs) = strides(la, m, k);
        let (brs, bcs) = strides(lb, k, n);
        let (crs, ccs) = strides(lc, m, n);
        // bcast 1: one A for the whole batch; 2: one B.
        let a_bs = if bcast == 1 { 0 } else { extent(m, k, ars, acs) + gap };
        let b_bs = if bcast == 2 { 0 } else { extent(k, n, brs, bcs) + gap };
        let c_bs = extent(m, n, crs, ccs) + gap;
        let a = fill(a_bs * (batch - 1) + extent(m, k, ars, acs), seed as u64);
        let b = fill(b_bs * (batch - 1) + extent(k, n, brs, bcs), seed as u64 + 1);
        let mut c0 = fill(c_bs * (batch - 1) + extent(m, n, crs, ccs), seed as u64 + 2);
        if beta == 0.0 {
            c0.iter_mut().for_each(|x| *x = f32::NAN);
        }
        let alpha = 1.5;
        for isa in isas() {
            let mut c = c0.clone();
            gemm_batched_f32_with(isa, batch, alpha,
                MatRef::new(&a, m, k, ars, acs), a_bs,
                MatRef::new(&b, k, n, brs, bcs), b_bs,
                beta, MatMut::new(&mut c, m, n, crs, ccs), c_bs);
            for i in 0..batch {
                let t = Case { m, n, k,
                    a: a[i * a_bs..].to_vec(), ars, acs,
                    b: b[i * b_bs..].to_vec(), brs, bcs,
                    c: c0[i * c_bs..].to_vec(), crs, ccs };
                let want = reference(&t, alpha, beta);
                let got = &c[i * c_bs..];
                let orig = &c0[i * c_bs..];
                // Compare only this member's window (the rest belongs to later members).
                let w = extent(m, n, crs, ccs);
                compare(&got[..w], &want[..w], &orig[..w], &Case { c: orig[..w].to_vec(), ..t }, alpha, beta, &format!("batched {} #{i}", isa.name()));
            }
        }
    }

    #[test]
    fn f64_simple_matches_naive(
        m in 1usize..50, n in 1usize..50, k in 0usize..50,
        la in layout(), lb in layout(), lc in layout(), beta in scalar_coef(), seed in any::<u32>(),
    ) {
        let t = case(m, n, k, la, lb, lc, beta == 0.0, seed as u64);
        let want = reference(&t, 0.5, beta);
        let a: Vec<f64> = t.a.iter().map(|&x| x as f64).collect();
        let b: Vec<f64> = t.b.iter().map(|&x| x as f64).collect();
        let mut c: Vec<f64> = t.c.iter().map(|&x| x as f64).collect();
        simple::gemm(0.5, MatRef::new(&a, m, k, t.ars, t.acs), MatRef::new(&b, k, n, t.brs, t.bcs),
            beta as f64, MatMut::new(&mut c, m, n, t.crs, t.ccs));
        for i in 0..m {
            for j in 0..n {
                let idx = i * t.crs + j * t.ccs;
                prop_assert!((c[idx] - want[idx]).abs() <= 1e-12 * (k as f64 + 1.0), "C({i},{j})");
            }
        }
    }
}

#[test]
fn large_shapes_every_path() {
    // Several mc / kc blocks in both orientations, plus threads.
    for &(m, n, k, la, lb, lc) in &[
        (
            517,
            389,
            1031,
            Layout::RowMajor,
            Layout::RowMajor,
            Layout::RowMajor,
        ),
        (
            1100,
            70,
            600,
            Layout::ColMajor,
            Layout::RowMajor,
            Layout::ColMajor,
        ),
        (
            64,
            700,
            513,
            Layout::RowMajor,
            Layout::ColMajor,
            Layout::PaddedRows(3),
        ),
    ] {
        let t = case(m, n, k, la, lb, lc, true, 7);
        run_all(&t, 1.0, 0.0);
        let t = case(m, n, k, la, lb, lc, false, 8);
        run_all(&t, -0.5, 2.0);
    }
}

#[test]
fn degenerate_shapes() {
    for isa in isas() {
        // K = 0: C = beta C; beta = 0 clears NaN.
        let mut c = vec![f32::NAN; 6];
        gemm_f32_threads(
            isa,
            2,
            1.0,
            MatRef::new(&[], 2, 0, 0, 1),
            MatRef::new(&[], 0, 3, 3, 1),
            0.0,
            MatMut::row_major(&mut c, 2, 3),
        );
        assert!(c.iter().all(|&x| x == 0.0));
        let mut c = vec![2.0; 6];
        gemm_f32_threads(
            isa,
            2,
            1.0,
            MatRef::new(&[], 2, 0, 0, 1),
            MatRef::new(&[], 0, 3, 3, 1),
            0.5,
            MatMut::row_major(&mut c, 2, 3),
        );
        assert!(c.iter().all(|&x| x == 1.0));
        // M = 0 or N = 0: nothing happens.
        let mut c: Vec<f32> = vec![];
        gemm_f32_threads(
            isa,
            2,
            1.0,
            MatRef::new(&[1.0; 4], 0, 4, 4, 1),
            MatRef::new(&[1.0; 4], 4, 1, 1, 1),
            0.0,
            MatMut::new(&mut c, 0, 1, 1, 1),
        );
        // alpha = 0 with beta = 0 clears NaN too.
        let mut c = vec![f32::NAN; 4];
        gemm_f32_threads(
            isa,
            1,
            0.0,
            MatRef::row_major(&[1.0; 4], 2, 2),
            MatRef::row_major(&[1.0; 4], 2, 2),
            0.0,
            MatMut::row_major(&mut c, 2, 2),
        );
        assert!(c.iter().all(|&x| x == 0.0));
    }
}

#[test]
fn real_trait_routes_and_pool_size_is_respected() {
    use humain_kernels::Real;
    let t = case(
        200,
        210,
        220,
        Layout::RowMajor,
        Layout::RowMajor,
        Layout::RowMajor,
        true,
        3,
    );
    let want = reference(&t, 1.0, 0.0);
    let mut c = t.c.clone();
    let run = |c: &mut Vec<f32>| {
        f32::gemm(
            1.0,
            MatRef::row_major(&t.a, 200, 220),
            MatRef::row_major(&t.b, 220, 210),
            0.0,
            MatMut::row_major(c, 200, 210),
        )
    };
    run(&mut c);
    compare(&c, &want, &t.c, &t, 1.0, 0.0, "f32::gemm");
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut c = t.c.clone();
        pool.install(|| run(&mut c));
        compare(&c, &want, &t.c, &t, 1.0, 0.0, "f32::gemm in pool");
    }
    // Batched through the trait, f32 and f64, B broadcast.
    let (a, b) = (fill(3 * 20 * 30, 1), fill(30 * 10, 2));
    let mut c32 = vec![f32::NAN; 3 * 20 * 10];
    f32::gemm_batched(
        3,
        1.0,
        MatRef::row_major(&a, 20, 30),
        600,
        MatRef::row_major(&b, 30, 10),
        0,
        0.0,
        MatMut::row_major(&mut c32, 20, 10),
        200,
    );
    let (a64, b64): (Vec<f64>, Vec<f64>) = (
        a.iter().map(|&x| x as f64).collect(),
        b.iter().map(|&x| x as f64).collect(),
    );
    let mut c64 = vec![f64::NAN; 3 * 20 * 10];
    f64::gemm_batched(
        3,
        1.0,
        MatRef::row_major(&a64, 20, 30),
        600,
        MatRef::row_major(&b64, 30, 10),
        0,
        0.0,
        MatMut::row_major(&mut c64, 20, 10),
        200,
    );
    for (x, y) in c32.iter().zip(&c64) {
        assert!((*x as f64 - y).abs() < 1e-4);
    }
    // Interleaved heads: C rows hold all heads (batch stride = head width) and still match.
    let (h, tq, d, kk) = (4, 9, 8, 16);
    let q = fill(h * tq * kk, 5);
    let kmat = fill(kk * d, 6);
    let mut out = vec![f32::NAN; tq * h * d];
    gemm_batched(
        h,
        1.0f32,
        MatRef::new(&q, tq, kk, kk, 1),
        tq * kk,
        MatRef::row_major(&kmat, kk, d),
        0,
        0.0,
        MatMut::new(&mut out, tq, d, h * d, 1),
        d,
    );
    for hh in 0..h {
        for i in 0..tq {
            for j in 0..d {
                let want: f32 = (0..kk)
                    .map(|p| q[hh * tq * kk + i * kk + p] * kmat[p * d + j])
                    .sum();
                assert!((out[i * h * d + hh * d + j] - want).abs() < 1e-4);
            }
        }
    }
}

#[test]
fn threaded_is_correct_and_deterministic_at_any_strides() {
    // Big enough to be split across threads; every thread count must give the same bits
    // (each element's K sum runs in the same order whatever block it falls in).
    use humain_kernels::gemm::gemm_f32_with;
    let layouts = [
        (Layout::RowMajor, Layout::RowMajor, Layout::RowMajor),
        (Layout::ColMajor, Layout::PaddedRows(3), Layout::ColMajor),
        (Layout::General, Layout::PaddedCols(2), Layout::General),
        (
            Layout::PaddedRows(1),
            Layout::ColMajor,
            Layout::PaddedRows(5),
        ),
    ];
    for (li, &(la, lb, lc)) in layouts.iter().enumerate() {
        let t = case(301, 203, 257, la, lb, lc, false, 40 + li as u64);
        let want = reference(&t, 0.75, -1.5);
        for isa in isas() {
            let mut outs = Vec::new();
            for threads in [1, 2, 3, 4] {
                let mut c = t.c.clone();
                gemm_f32_threads(
                    isa,
                    threads,
                    0.75,
                    MatRef::new(&t.a, t.m, t.k, t.ars, t.acs),
                    MatRef::new(&t.b, t.k, t.n, t.brs, t.bcs),
                    -1.5,
                    MatMut::new(&mut c, t.m, t.n, t.crs, t.ccs),
                );
                compare(
                    &c,
                    &want,
                    &t.c,
                    &t,
                    0.75,
                    -1.5,
                    &format!("{} x{threads}", isa.name()),
                );
                outs.push(c);
            }
            // The public `_with` entry (pool-sized thread count) agrees too.
            let mut c = t.c.clone();
            gemm_f32_with(
                isa,
                0.75,
                MatRef::new(&t.a, t.m, t.k, t.ars, t.acs),
                MatRef::new(&t.b, t.k, t.n, t.brs, t.bcs),
                -1.5,
                MatMut::new(&mut c, t.m, t.n, t.crs, t.ccs),
            );
            outs.push(c);
            for o in &outs[1..] {
                assert!(
                    o.iter()
                        .zip(&outs[0])
                        .all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{}: thread counts disagree bitwise (layouts {li})",
                    isa.name()
                );
            }
        }
    }
}

#[test]
fn batched_in_parallel_over_the_batch() {
    // Many small products: split over the batch (each on one thread), in a 3-thread pool.
    // C interleaves the members in its rows (row stride h * n, batch stride n), A is shared.
    let (h, m, n, k) = (32, 64, 48, 80);
    let a = fill(m * k, 11);
    let b = fill(h * k * n, 12);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    for isa in isas() {
        let mut c = vec![f32::NAN; m * h * n];
        pool.install(|| {
            gemm_batched_f32_with(
                isa,
                h,
                1.0,
                MatRef::row_major(&a, m, k),
                0,
                MatRef::row_major(&b, k, n),
                k * n,
                0.0,
                MatMut::new(&mut c, m, n, h * n, 1),
                n,
            )
        });
        for bi in 0..h {
            for i in 0..m {
                for j in 0..n {
                    let want: f64 = (0..k)
                        .map(|p| a[i * k + p] as f64 * b[bi * k * n + p * n + j] as f64)
                        .sum();
                    let got = c[i * h * n + bi * n + j] as f64;
                    assert!(
                        (got - want).abs() < 1e-4,
                        "{} batch {bi} ({i},{j})",
                        isa.name()
                    );
                }
            }
        }
    }
}
