//! Forward values of tensor ops against direct definitions, and their errors.

use humain_tensor::{Binary, Conv2dParams, DType, Error, Pool2d, Rng, Tensor};
use proptest::prelude::*;

fn rand(shape: &[usize], seed: u64, dt: DType) -> Tensor {
    Rng::new(seed).uniform_tensor(shape, -1.0, 1.0, dt)
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= tol * (1.0 + y.abs()))
}

/// The value at a multi-index of a row-major f64 buffer.
fn at(v: &[f64], shape: &[usize], idx: &[usize]) -> f64 {
    let mut o = 0;
    for (d, i) in shape.iter().zip(idx) {
        o = o * d + i;
    }
    v[o]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn matmul_matches_the_definition(b in 1usize..3, m in 1usize..9, k in 1usize..9, n in 1usize..9, ta in any::<bool>(), tb in any::<bool>(), bcast in any::<bool>(), f32_ in any::<bool>(), seed in any::<u64>()) {
        let dt = if f32_ { DType::F32 } else { DType::F64 };
        let sa = if ta { vec![b, k, m] } else { vec![b, m, k] };
        let sb = if bcast { if tb { vec![n, k] } else { vec![k, n] } } else if tb { vec![b, n, k] } else { vec![b, k, n] };
        let (a0, b0) = (rand(&sa, seed, dt), rand(&sb, seed ^ 7, dt));
        let a = if ta { a0.transpose(-1, -2).unwrap() } else { a0.clone() };
        let bm = if tb { b0.transpose(-1, -2).unwrap() } else { b0.clone() };
        let y = a.matmul(&bm).unwrap();
        prop_assert_eq!(y.shape(), &[b, m, n]);
        let (av, bv) = (a.to_vec_f64(), bm.to_vec_f64());
        let bshape = bm.shape().to_vec();
        let mut want = vec![0.0; b * m * n];
        for p in 0..b { for i in 0..m { for j in 0..n {
            let mut s = 0.0;
            for q in 0..k {
                let bb = if bshape.len() == 2 { at(&bv, &bshape, &[q, j]) } else { at(&bv, &bshape, &[p, q, j]) };
                s += at(&av, &[b, m, k], &[p, i, q]) * bb;
            }
            want[(p * m + i) * n + j] = s;
        }}}
        let tol = if f32_ { 1e-5 } else { 1e-12 };
        prop_assert!(close(&y.to_vec_f64(), &want, tol));
        // The same with a bias on every row, added inside the GEMM.
        let bias = rand(&[n], seed ^ 9, dt);
        let bv = bias.to_vec_f64();
        let yb = a.matmul_bias(&bm, &bias).unwrap();
        prop_assert_eq!(yb.shape(), &[b, m, n]);
        let want_b: Vec<f64> = want.iter().enumerate().map(|(i, w)| w + bv[i % n]).collect();
        prop_assert!(close(&yb.to_vec_f64(), &want_b, tol));
    }

    #[test]
    // f32 takes the implicit-GEMM forward (when each image has a thread to itself) and f64
    // the im2col one; empty planes with padding around them, strides up to 3 and paddings
    // past the kernel's half reach their edge cases.
    fn conv2d_matches_the_definition(b in 1usize..4, cg in 1usize..3, og in 1usize..3, g in 1usize..3, h in 0usize..8, w in 0usize..8, k in 1usize..4, s in 1usize..4, pad in 0usize..3, dil in 1usize..3, f32_ in any::<bool>(), seed in any::<u64>()) {
        let span = dil * (k - 1) + 1; // the dilated kernel's extent must fit the padded input
        prop_assume!(span <= h + 2 * pad && span <= w + 2 * pad);
        let (c, o) = (cg * g, og * g);
        let p = Conv2dParams { stride: (s, s), padding: (pad, pad), dilation: (dil, dil), groups: g };
        let dt = if f32_ { DType::F32 } else { DType::F64 };
        let x = rand(&[b, c, h, w], seed, dt);
        let wt = rand(&[o, cg, k, k], seed ^ 3, dt);
        let y = x.conv2d(&wt, &p).unwrap();
        let (oh, ow) = ((h + 2 * pad - dil * (k - 1) - 1) / s + 1, (w + 2 * pad - dil * (k - 1) - 1) / s + 1);
        prop_assert_eq!(y.shape(), &[b, o, oh, ow]);
        let (xv, wv, yv) = (x.to_vec_f64(), wt.to_vec_f64(), y.to_vec_f64());
        for bi in 0..b { for oc in 0..o { for i in 0..oh { for j in 0..ow {
            let grp = oc / og;
            let mut acc = 0.0;
            for ci in 0..cg { for ki in 0..k { for kj in 0..k {
                let (yy, xx) = ((i * s + ki * dil) as isize - pad as isize, (j * s + kj * dil) as isize - pad as isize);
                if yy >= 0 && xx >= 0 && (yy as usize) < h && (xx as usize) < w {
                    acc += at(&xv, &[b, c, h, w], &[bi, grp * cg + ci, yy as usize, xx as usize]) * at(&wv, &[o, cg, k, k], &[oc, ci, ki, kj]);
                }
            }}}
            let tol = if f32_ { 1e-5 } else { 1e-12 };
            prop_assert!((at(&yv, &[b, o, oh, ow], &[bi, oc, i, j]) - acc).abs() < tol);
        }}}}
    }

    #[test]
    fn broadcasting_follows_numpy(r in 1usize..4, dims in prop::collection::vec(1usize..4, 3), ones in prop::collection::vec(any::<bool>(), 3), seed in any::<u64>()) {
        let sa: Vec<usize> = dims[..r].to_vec();
        let sb: Vec<usize> = sa.iter().zip(&ones).map(|(&d, &o)| if o { 1 } else { d }).collect();
        let (a, b) = (rand(&sa, seed, DType::F64), rand(&sb, seed ^ 1, DType::F64));
        let y = a.sub(&b).unwrap();
        // The same as subtracting the explicitly expanded (and copied) tensor.
        let be = b.expand(&sa).unwrap().contiguous();
        prop_assert_eq!(y.to_vec_f64(), a.sub(&be).unwrap().to_vec_f64());
        // Reduction back to b's shape is the adjoint of expand.
        let s = y.sum_to(&sb).unwrap();
        prop_assert_eq!(s.shape(), &sb[..]);
        prop_assert!((s.sum_all().unwrap().item().unwrap() - y.sum_all().unwrap().item().unwrap()).abs() < 1e-9);
    }

    #[test]
    fn reductions_match_the_definition(shape in prop::collection::vec(1usize..5, 1..4), ax in 0usize..3, seed in any::<u64>()) {
        let ax = ax % shape.len();
        let x = rand(&shape, seed, DType::F64);
        let v = x.to_vec_f64();
        let outer: usize = shape[..ax].iter().product();
        let inner: usize = shape[ax + 1..].iter().product();
        let d = shape[ax];
        let (sum, max, arg, lse) = (x.sum(&[ax as isize], false).unwrap().to_vec_f64(), x.max(ax as isize, false).unwrap().to_vec_f64(), x.argmax(ax as isize, false).unwrap().to_vec_f64(), x.logsumexp(ax as isize, false).unwrap().to_vec_f64());
        for o in 0..outer { for i in 0..inner {
            let col: Vec<f64> = (0..d).map(|j| v[(o * d + j) * inner + i]).collect();
            let r = o * inner + i;
            let m = col.iter().cloned().fold(f64::MIN, f64::max);
            prop_assert!((sum[r] - col.iter().sum::<f64>()).abs() < 1e-12);
            prop_assert_eq!(max[r], m);
            prop_assert_eq!(col[arg[r] as usize], m);
            prop_assert!((lse[r] - col.iter().map(|c| c.exp()).sum::<f64>().ln()).abs() < 1e-12);
        }}
    }

    /// `contiguous` of a permuted, narrowed view and a sum over its leading axes (the
    /// row-copy and whole-row-sum fast paths) against index arithmetic on the source.
    #[test]
    fn permuted_copies_and_leading_sums_match_the_definition(shape in prop::collection::vec(1usize..5, 2..5), rot in 0usize..4, cut in any::<bool>(), lead in 1usize..4, f32_ in any::<bool>(), seed in any::<u64>()) {
        let dt = if f32_ { DType::F32 } else { DType::F64 };
        let r = shape.len();
        let x = rand(&shape, seed, dt);
        let xv = x.to_vec_f64();
        // Swap two leading axes so the last axis keeps unit stride (or rotate it away).
        let mut perm: Vec<usize> = (0..r).collect();
        perm.swap(0, rot % (r - 1));
        if rot == 3 { perm.rotate_left(1); }
        let start = usize::from(cut && shape[perm[0]] > 1);
        let y = x.permute(&perm).unwrap();
        let y = y.narrow(0, start, y.shape()[0] - start).unwrap();
        let ys = y.shape().to_vec();
        let mut want = Vec::with_capacity(y.numel());
        let mut idx = vec![0usize; r];
        for _ in 0..y.numel() {
            let mut src = vec![0usize; r];
            for (k, &p) in perm.iter().enumerate() { src[p] = idx[k] + if k == 0 { start } else { 0 }; }
            want.push(at(&xv, &shape, &src));
            for d in (0..r).rev() { idx[d] += 1; if idx[d] < ys[d] { break; } idx[d] = 0; }
        }
        let c = y.contiguous();
        prop_assert!(c.is_contiguous());
        prop_assert_eq!(c.to_vec_f64(), want.clone());
        // Sum over the first `lead` axes of the contiguous copy, keepdim or not.
        let lead = lead.min(r - 1);
        let axes: Vec<isize> = (0..lead as isize).rev().collect();
        let d: usize = ys[lead..].iter().product();
        let n: usize = ys[..lead].iter().product();
        let sums: Vec<f64> = (0..d).map(|j| (0..n).map(|i| want[i * d + j]).sum()).collect();
        let tol = if f32_ { 1e-5 } else { 1e-12 };
        for keep in [false, true] {
            let s = c.sum(&axes, keep).unwrap();
            let mut kshape = ys.clone();
            if keep { kshape[..lead].iter_mut().for_each(|v| *v = 1); } else { kshape.drain(..lead); }
            prop_assert_eq!(s.shape(), &kshape[..]);
            prop_assert!(close(&s.to_vec_f64(), &sums, tol));
            prop_assert!(close(&y.sum(&axes, keep).unwrap().to_vec_f64(), &sums, tol));
        }
    }
}

/// `contiguous` of views whose last two axes are a transposed matrix (the blocked copy),
/// at sizes across its 16 x 16 blocks, narrowed (a column stride past the rows) and under
/// a batch axis, against index arithmetic on the source.
#[test]
fn transposed_copies_match_the_definition() {
    for &(b, m, n, cut) in &[
        (1, 2, 3, 0),
        (3, 40, 37, 0),
        (2, 16, 16, 5),
        (1, 1, 50, 0),
        (2, 33, 70, 9),
    ] {
        let x = rand(&[b, m, n], (b * m + n) as u64, DType::F32);
        let xv = x.to_vec_f64();
        // [b, n - cut, m] with element (i, j, a) = x[i, a, cut + j].
        let y = x.narrow(2, cut, n - cut).unwrap().transpose(1, 2).unwrap();
        let mut want = Vec::new();
        for i in 0..b {
            for j in 0..n - cut {
                for a in 0..m {
                    want.push(xv[(i * m + a) * n + cut + j]);
                }
            }
        }
        assert_eq!(y.contiguous().to_vec_f64(), want, "{b}x{m}x{n} cut {cut}");
    }
}

#[test]
fn views_copy_nothing() {
    let x = rand(&[4, 6], 1, DType::F32);
    for v in [
        x.transpose(0, 1).unwrap(),
        x.narrow(1, 2, 3).unwrap(),
        x.reshape(&[2, 12]).unwrap(),
        x.unsqueeze(0).unwrap().expand(&[3, 4, 6]).unwrap(),
        x.permute(&[1, 0]).unwrap(),
    ] {
        assert!(v.shares_storage(&x));
    }
    // A reshape of a non-contiguous view has to copy.
    assert!(!x
        .transpose(0, 1)
        .unwrap()
        .reshape(&[24])
        .unwrap()
        .shares_storage(&x));
}

#[test]
fn shape_errors_name_the_op_and_both_shapes() {
    let (a, b) = (
        Tensor::zeros(&[2, 3], DType::F32),
        Tensor::zeros(&[4, 5], DType::F32),
    );
    let e = a.matmul(&b).unwrap_err().to_string();
    assert!(
        e.contains("matmul") && e.contains("[2, 3]") && e.contains("[4, 5]"),
        "{e}"
    );
    let e = a.add(&b).unwrap_err().to_string();
    assert!(
        e.contains("add") && e.contains("[2, 3]") && e.contains("[4, 5]"),
        "{e}"
    );
    let e = a
        .conv2d(&b, &Conv2dParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("conv2d"), "{e}");
    assert!(matches!(a.reshape(&[7]), Err(Error::Shape { .. })));
    assert!(matches!(a.narrow(1, 2, 2), Err(Error::Index { .. })));
    assert!(matches!(a.sum(&[2], false), Err(Error::Index { .. })));
}

#[test]
fn dtypes_must_match_and_half_types_only_store() {
    let a = Tensor::ones(&[2], DType::F32);
    let b = Tensor::ones(&[2], DType::F64);
    assert!(matches!(a.add(&b), Err(Error::DTypeMismatch { .. })));
    let h = a.to_dtype(DType::F16);
    assert!(matches!(h.exp(), Err(Error::StorageOnly { .. })));
    assert!(matches!(h.add(&h), Err(Error::StorageOnly { .. })));
    for dt in [DType::F16, DType::BF16, DType::F64] {
        let v = [0.5, -2.0, 1024.0, 3.25];
        let t = Tensor::from_f64s(&v, &[4], DType::F32)
            .unwrap()
            .to_dtype(dt)
            .to_dtype(DType::F32);
        assert_eq!(
            t.to_vec_f64(),
            v.to_vec(),
            "{dt:?} round trip of exactly representable values"
        );
    }
}

#[test]
fn pooling_matches_the_definition() {
    let x = Tensor::from_f64s(
        &(0..16).map(|i| i as f64).collect::<Vec<_>>(),
        &[1, 1, 4, 4],
        DType::F64,
    )
    .unwrap();
    let (m, arg) = x.max_pool2d(&Pool2d::new(2, 2, 0)).unwrap();
    assert_eq!(m.to_vec_f64(), vec![5.0, 7.0, 13.0, 15.0]);
    assert_eq!(arg, vec![5, 7, 13, 15]);
    let a = x.avg_pool2d(&Pool2d::new(2, 2, 0)).unwrap();
    assert_eq!(a.to_vec_f64(), vec![2.5, 4.5, 10.5, 12.5]);
    assert_eq!(x.global_avg_pool2d().unwrap().to_vec_f64(), vec![7.5]);
}

#[test]
fn where_masked_fill_concat_gather() {
    let x = Tensor::from_f64s(&[1.0, 2.0, 3.0, 4.0], &[2, 2], DType::F64).unwrap();
    let m = Tensor::from_f64s(&[1.0, 0.0], &[1, 2], DType::F64).unwrap();
    assert_eq!(
        x.masked_fill(&m, -1.0).unwrap().to_vec_f64(),
        vec![-1.0, 2.0, -1.0, 4.0]
    );
    let c = Tensor::concat(&[&x, &x.mul_scalar(10.0).unwrap()], 1).unwrap();
    assert_eq!(
        c.to_vec_f64(),
        vec![1.0, 2.0, 10.0, 20.0, 3.0, 4.0, 30.0, 40.0]
    );
    let i = Tensor::from_f64s(&[1.0, 1.0, 0.0, 1.0], &[2, 2], DType::F64).unwrap();
    assert_eq!(
        x.gather(1, &i).unwrap().to_vec_f64(),
        vec![2.0, 2.0, 3.0, 4.0]
    );
    let bad = Tensor::from_f64s(&[2.0, 0.0, 0.0, 0.0], &[2, 2], DType::F64).unwrap();
    assert!(x.gather(1, &bad).is_err());
    assert!(x.binary(Binary::Gt, &m).is_ok());
    assert_eq!(
        x.index_select(0, &[1, 1, 0]).unwrap().to_vec_f64(),
        vec![3.0, 4.0, 3.0, 4.0, 1.0, 2.0]
    );
}

/// Elementwise maps big enough to be split across the pool, and the repeated-block
/// broadcasts (a bias [D] under [N, D], a scalar), against the per-element definition.
#[test]
fn large_maps_and_repeated_broadcasts_match_the_definition() {
    use humain_tensor::ops::elementwise::relu_backward;
    use humain_tensor::Unary;
    for dt in [DType::F32, DType::F64] {
        let (n, d) = (97, 1003); // ~97k elements: several pieces, uneven ones
        let a = rand(&[n, d], 1, dt);
        let (av, bias) = (a.to_vec_f64(), rand(&[d], 2, dt));
        let bv = bias.to_vec_f64();
        let relu = a.relu().unwrap().to_vec_f64();
        let want: Vec<f64> = av.iter().map(|&x| x.max(0.0)).collect();
        assert_eq!(relu, want);
        let g = rand(&[n, d], 3, dt);
        let gv = g.to_vec_f64();
        let y = a.relu().unwrap();
        let dx = relu_backward(&y, &g).unwrap().to_vec_f64();
        let want: Vec<f64> = av
            .iter()
            .zip(&gv)
            .map(|(&x, &g)| if x > 0.0 { g } else { 0.0 })
            .collect();
        assert_eq!(dx, want);
        let sq = a.unary(Unary::Square).unwrap().to_vec_f64();
        assert!(close(
            &sq,
            &av.iter().map(|x| x * x).collect::<Vec<_>>(),
            1e-6
        ));
        for (lhs_full, b) in [
            (true, bias.clone()),
            (false, bias.reshape(&[1, d]).unwrap()),
        ] {
            let y = if lhs_full {
                a.sub(&b).unwrap()
            } else {
                b.sub(&a).unwrap()
            };
            let want: Vec<f64> = (0..n * d)
                .map(|i| {
                    if lhs_full {
                        av[i] - bv[i % d]
                    } else {
                        bv[i % d] - av[i]
                    }
                })
                .collect();
            assert!(close(&y.to_vec_f64(), &want, 1e-6));
        }
        let s = Tensor::scalar(0.5, dt);
        let y = s.div(&a.add_scalar(3.0).unwrap()).unwrap().to_vec_f64();
        assert!(close(
            &y,
            &av.iter().map(|x| 0.5 / (x + 3.0)).collect::<Vec<_>>(),
            1e-6
        ));
        // A bias's gradient: [N, D] summed to [D], and to [1, D].
        for target in [vec![d], vec![1, d]] {
            let s = a.sum_to(&target).unwrap();
            let want: Vec<f64> = (0..d)
                .map(|j| (0..n).map(|i| av[i * d + j]).sum())
                .collect();
            assert_eq!(s.shape(), &target[..]);
            assert!(close(&s.to_vec_f64(), &want, 1e-4));
        }
    }
}

/// relu_backward refuses mismatched shapes.
#[test]
fn relu_backward_checks_shapes() {
    use humain_tensor::ops::elementwise::relu_backward;
    let (y, g) = (rand(&[2, 3], 1, DType::F32), rand(&[3, 2], 2, DType::F32));
    assert!(relu_backward(&y, &g).is_err());
}

/// SiLU, the sigmoid and SiLU's fused gradient against their definitions in f64, over a
/// range that saturates exp(-x) both ways (the vector exp's overflow gives 0 and x, not NaN)
/// and a length past one piece of the pool's split.
#[test]
fn silu_sigmoid_and_the_silu_gradient_match_their_definitions() {
    use humain_tensor::ops::elementwise::silu_backward;
    let n = 70_001;
    let xs: Vec<f64> = (0..n)
        .map(|i| -120.0 + 240.0 * i as f64 / (n - 1) as f64)
        .collect();
    let gs: Vec<f64> = (0..n).map(|i| 1.0 + (i % 7) as f64 * 0.25).collect();
    for dt in [DType::F32, DType::F64] {
        let x = Tensor::from_f64s(&xs, &[n], dt).unwrap();
        let g = Tensor::from_f64s(&gs, &[n], dt).unwrap();
        let s = x.sigmoid().unwrap().to_vec_f64();
        let y = x.unary(humain_tensor::Unary::Silu).unwrap().to_vec_f64();
        let d = silu_backward(&x, &g).unwrap().to_vec_f64();
        let tol = if dt == DType::F32 { 2e-6 } else { 1e-12 };
        for i in 0..n {
            let (v, g) = (xs[i], gs[i]);
            let sig = 1.0 / (1.0 + (-v).exp());
            let want = [sig, v * sig, g * sig * (1.0 + v * (1.0 - sig))];
            for (got, want) in [s[i], y[i], d[i]].into_iter().zip(want) {
                assert!(
                    got.is_finite() && (got - want).abs() <= tol * (1.0 + want.abs()),
                    "{dt:?} x = {v}: {got} vs {want}"
                );
            }
        }
    }
    let (x, g) = (rand(&[2, 3], 1, DType::F32), rand(&[3, 2], 2, DType::F32));
    assert!(silu_backward(&x, &g).is_err());
}

/// The conv gradients on batches that split into several uneven runs of images (the f64
/// path against the f32 one, which both use the per-run split), with and without groups.
/// 3x3 kernels take the column-major weight-gradient path (OG <= KD), 1x1 ones with
/// OG > KD the row-major one.
#[test]
fn conv_gradients_on_split_batches() {
    use humain_tensor::ops::conv::{conv2d_input_grad, conv2d_weight_grad};
    for (b, k, s, pad, g) in [
        (9, 3, 1, 1, 1),
        (11, 3, 2, 1, 1),
        (10, 1, 1, 0, 1),
        (7, 1, 2, 0, 1),
        (5, 3, 1, 1, 2),
        (6, 1, 1, 0, 2),
    ] {
        let p = Conv2dParams {
            stride: (s, s),
            padding: (pad, pad),
            groups: g,
            ..Default::default()
        };
        let x = rand(&[b, 3 * g, 9, 8], 5, DType::F64);
        let w = rand(&[4 * g, 3, k, k], 6, DType::F64);
        let y = x.conv2d(&w, &p).unwrap();
        let dy = rand(y.shape(), 7, DType::F64);
        let dw = conv2d_weight_grad(&dy, &x, w.shape(), &p).unwrap();
        let dx = conv2d_input_grad(&dy, &w, x.shape(), &p).unwrap();
        // <dy, conv(x, w)> is linear in each: its derivative along w is <dw, w>, along x <dx, x>.
        let ip = |a: &Tensor, b: &Tensor| a.mul(b).unwrap().sum_all().unwrap().item().unwrap();
        let lhs = ip(&dy, &y);
        assert!(
            (ip(&dw, &w) - lhs).abs() < 1e-9 * (1.0 + lhs.abs()),
            "dw, b {b}"
        );
        assert!(
            (ip(&dx, &x) - lhs).abs() < 1e-9 * (1.0 + lhs.abs()),
            "dx, b {b}"
        );
        // The batch's gradients are the single images' ones: summed for dw, stacked for dx.
        let mut dw1 = Tensor::zeros(w.shape(), DType::F64);
        let mut dxs = Vec::new();
        for i in 0..b {
            let (xi, dyi) = (x.narrow(0, i, 1).unwrap(), dy.narrow(0, i, 1).unwrap());
            dw1 = dw1
                .add(&conv2d_weight_grad(&dyi, &xi, w.shape(), &p).unwrap())
                .unwrap();
            dxs.push(conv2d_input_grad(&dyi, &w, xi.shape(), &p).unwrap());
        }
        assert!(close(&dw.to_vec_f64(), &dw1.to_vec_f64(), 1e-12));
        let dxs: Vec<&Tensor> = dxs.iter().collect();
        assert_eq!(
            dx.to_vec_f64(),
            Tensor::concat(&dxs, 0).unwrap().to_vec_f64()
        );
        // f32 agrees with f64.
        let (x32, w32, dy32) = (
            x.to_dtype(DType::F32),
            w.to_dtype(DType::F32),
            dy.to_dtype(DType::F32),
        );
        let dw32 = conv2d_weight_grad(&dy32, &x32, w.shape(), &p).unwrap();
        let dx32 = conv2d_input_grad(&dy32, &w32, x.shape(), &p).unwrap();
        assert!(close(&dw32.to_vec_f64(), &dw.to_vec_f64(), 1e-4));
        assert!(close(&dx32.to_vec_f64(), &dx.to_vec_f64(), 1e-4));
    }
}

/// Training gives the same bits on one thread or many: every convolution product, the
/// weight gradient's partial sums over runs of images included, computed in pools of 1, 2,
/// 3 and 5 threads. (With the weight gradient's runs following the thread count, as before
/// 1ca19b5, it fails: dw on 2 threads differs from 1.)
#[test]
fn conv_products_do_not_depend_on_the_thread_count() {
    use humain_tensor::ops::conv::{conv2d_input_grad, conv2d_weight_grad};
    for (b, c, k, s, g) in [
        (32, 8, 3, 1, 1),
        (13, 6, 3, 2, 1),
        (32, 8, 1, 1, 1),
        (9, 8, 3, 1, 8),
    ] {
        let p = Conv2dParams {
            stride: (s, s),
            padding: (k / 2, k / 2),
            groups: g,
            ..Default::default()
        };
        let x = rand(&[b, c, 12, 10], 5, DType::F32);
        let w = rand(&[8, c / g, k, k], 6, DType::F32);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let y = x.conv2d(&w, &p).unwrap();
                let dy = rand(y.shape(), 7, DType::F32);
                let dw = conv2d_weight_grad(&dy, &x, w.shape(), &p).unwrap();
                let dx = conv2d_input_grad(&dy, &w, x.shape(), &p).unwrap();
                [y.to_vec_f64(), dw.to_vec_f64(), dx.to_vec_f64()]
            })
        };
        let one = run(1);
        for t in [2, 3, 5] {
            let many = run(t);
            for (i, what) in ["y", "dw", "dx"].iter().enumerate() {
                assert!(
                    one[i] == many[i],
                    "{what} on {t} threads, b {b} k {k} s {s} g {g}"
                );
            }
        }
    }
}

/// A product large enough for several K blocks (and threads, on a multi-core machine): the
/// bias rows the output starts from are added once, not once per K block or thread block.
#[test]
fn matmul_bias_large_matches_matmul_plus_bias() {
    let (m, k, n) = (150, 700, 70);
    let a = rand(&[m, k], 1, DType::F32);
    let w = rand(&[n, k], 2, DType::F32).transpose(0, 1).unwrap();
    let bias = rand(&[n], 3, DType::F32);
    let y = a.matmul_bias(&w, &bias).unwrap();
    let want = a.matmul(&w).unwrap().add(&bias).unwrap();
    assert!(close(&y.to_vec_f64(), &want.to_vec_f64(), 1e-5));
    let e = a
        .matmul_bias(&w, &rand(&[n + 1], 3, DType::F32))
        .unwrap_err();
    assert!(e.to_string().contains("matmul_bias"), "{e}");
}

/// into_vec takes the buffer of a sole owner and copies otherwise; the values are the
/// row-major elements either way.
#[test]
fn into_vec_moves_a_sole_owner_and_copies_views_and_shared() {
    let a = Tensor::from_vec(vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0], &[2, 3]).unwrap();
    let ptr = a.contiguous_slice::<f32>().unwrap().as_ptr();
    let kept = a.clone();
    assert_eq!(
        a.into_vec::<f32>().unwrap(),
        vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    );
    assert_eq!(kept.to_vec_f64(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let t = kept.transpose(0, 1).unwrap();
    let n = kept.narrow(1, 1, 2).unwrap();
    assert_eq!(
        t.into_vec::<f32>().unwrap(),
        vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]
    );
    assert_eq!(n.into_vec::<f32>().unwrap(), vec![2.0, 3.0, 5.0, 6.0]);
    let moved = kept.into_vec::<f32>().unwrap();
    assert_eq!(
        moved.as_ptr(),
        ptr,
        "the sole owner's buffer is moved, not copied"
    );
    assert!(Tensor::from_vec(vec![1.0f64], &[1])
        .unwrap()
        .into_vec::<f32>()
        .is_err());
}

/// affine_rows (LayerNorm's affine, x [R, C] with gamma, beta [C]) against mul then add,
/// bit for bit: the fused loop does the same two roundings per element.
#[test]
fn affine_rows_is_mul_then_add() {
    for dt in [DType::F32, DType::F64] {
        let c = 7;
        let contiguous = rand(&[4, 3, c], 1, dt);
        // A transposed view [C', C] of a [C, C'] tensor: C is not the unit-stride axis.
        let transposed = rand(&[c, 5], 2, dt).transpose(0, 1).unwrap();
        // A narrowed view: rows of the last axis are strided past the cut-off columns.
        let narrowed = rand(&[6, c + 3], 3, dt).narrow(1, 2, c).unwrap();
        // Over 2 * MIN_PIECE elements, so the rows are cut into pieces on a multi-core pool.
        let large = rand(&[(1 << 16) / c + 1, c], 4, dt);
        assert!(!transposed.is_contiguous() && !narrowed.is_contiguous());
        let gamma = rand(&[c], 5, dt);
        let beta = rand(&[c], 6, dt);
        for x in [&contiguous, &transposed, &narrowed, &large] {
            for (g, b) in [
                (None, None),
                (Some(&gamma), None),
                (None, Some(&beta)),
                (Some(&gamma), Some(&beta)),
            ] {
                let y = x.affine_rows(g, b).unwrap();
                let mut want = x.clone();
                if let Some(g) = g {
                    want = want.mul(g).unwrap();
                }
                if let Some(b) = b {
                    want = want.add(b).unwrap();
                }
                assert_eq!(y.shape(), x.shape());
                assert_eq!(y.dtype(), dt);
                assert_eq!(
                    y.to_vec_f64(),
                    want.to_vec_f64(),
                    "{dt:?} {:?} gamma {} beta {}",
                    x.shape(),
                    g.is_some(),
                    b.is_some()
                );
            }
        }
    }
    let x = rand(&[2, 3], 7, DType::F32);
    let e = x
        .affine_rows(Some(&rand(&[4], 8, DType::F32)), None)
        .unwrap_err();
    assert!(matches!(e, Error::Shape { .. }), "{e}");
    assert!(
        e.to_string().contains("affine_rows") && e.to_string().contains("[4]"),
        "{e}"
    );
    let e = x
        .affine_rows(None, Some(&rand(&[1, 3], 8, DType::F32)))
        .unwrap_err();
    assert!(matches!(e, Error::Shape { .. }), "{e}");
    let e = x
        .affine_rows(Some(&rand(&[3], 8, DType::F64)), None)
        .unwrap_err();
    assert!(matches!(e, Error::DTypeMismatch { .. }), "{e}");
    let e = x
        .affine_rows(None, Some(&rand(&[3], 8, DType::F64)))
        .unwrap_err();
    assert!(matches!(e, Error::DTypeMismatch { .. }), "{e}");
    let e = Tensor::scalar(1.0, DType::F32)
        .affine_rows(Some(&Tensor::ones(&[1], DType::F32)), None)
        .unwrap_err();
    assert!(matches!(e, Error::Shape { .. }), "{e}");
}

/// sum_rows_of_product (LayerNorm's gamma gradient) against mul then a sum over every axis
/// but the last, bit for bit: both add the row products in row order.
#[test]
fn sum_rows_of_product_is_mul_then_leading_sum() {
    for dt in [DType::F32, DType::F64] {
        let cases: [(&[usize], &[isize]); 4] = [
            (&[9], &[]),
            (&[5, 4], &[0]),
            (&[3, 2, 6], &[0, 1]),
            (&[70, 33], &[0]),
        ];
        for (shape, lead) in cases {
            let a = rand(shape, 1, dt);
            let b = rand(shape, 2, dt);
            let got = a.sum_rows_of_product(&b).unwrap();
            let want = a.mul(&b).unwrap().sum(lead, false).unwrap();
            assert_eq!(got.shape(), &shape[shape.len() - 1..]);
            assert_eq!(got.to_vec_f64(), want.to_vec_f64(), "{dt:?} {shape:?}");
        }
        // A non-contiguous operand is read in its logical order.
        let a = rand(&[4, 5], 3, dt).transpose(0, 1).unwrap();
        let b = rand(&[5, 4], 4, dt);
        let got = a.sum_rows_of_product(&b).unwrap();
        let want = a.mul(&b).unwrap().sum(&[0], false).unwrap();
        assert_eq!(got.to_vec_f64(), want.to_vec_f64(), "{dt:?} transposed");
    }
    let a = rand(&[2, 3], 5, DType::F32);
    let e = a
        .sum_rows_of_product(&rand(&[3, 2], 6, DType::F32))
        .unwrap_err();
    assert!(matches!(e, Error::Shape { .. }), "{e}");
    assert!(e.to_string().contains("sum_rows_of_product"), "{e}");
    let e = a
        .sum_rows_of_product(&rand(&[3], 6, DType::F32))
        .unwrap_err();
    assert!(matches!(e, Error::Shape { .. }), "{e}");
    let e = a
        .sum_rows_of_product(&rand(&[2, 3], 6, DType::F64))
        .unwrap_err();
    assert!(matches!(e, Error::DTypeMismatch { .. }), "{e}");
    let s = Tensor::scalar(2.0, DType::F32);
    assert!(matches!(
        s.sum_rows_of_product(&s),
        Err(Error::Shape { .. })
    ));
}

/// `conv2d_then` refuses, with an error naming the op, an epilogue of the wrong size and
/// tensors that are not f32; and applies scale, shift, residual and ReLU in that order.
#[test]
fn conv2d_then_checks_its_epilogue_and_applies_it() {
    use humain_tensor::ConvEpilogue;
    let x = rand(&[1, 2, 5, 5], 1, DType::F32);
    let w = rand(&[3, 2, 3, 3], 2, DType::F32);
    let p = Conv2dParams {
        padding: (1, 1),
        ..Conv2dParams::default()
    };
    let (scale, shift) = (vec![2.0f32, -1.0, 0.5], vec![0.25f32, 0.0, -0.5]);
    let res: Vec<f32> = (0..75).map(|i| (i as f32 - 37.0) / 50.0).collect();
    let short = [1.0f32; 2];
    for bad in [
        ConvEpilogue {
            scale: &short,
            shift: &shift,
            residual: None,
            relu: false,
        },
        ConvEpilogue {
            scale: &scale,
            shift: &shift,
            residual: Some(&res[..74]),
            relu: true,
        },
    ] {
        let e = x.conv2d_then(&w, &p, &bad, None).unwrap_err().to_string();
        assert!(e.contains("conv2d_then"), "{e}");
    }
    let x64 = rand(&[1, 2, 5, 5], 1, DType::F64);
    let w64 = rand(&[3, 2, 3, 3], 2, DType::F64);
    let ok = ConvEpilogue {
        scale: &scale,
        shift: &shift,
        residual: Some(&res),
        relu: true,
    };
    assert!(x64.conv2d_then(&w64, &p, &ok, None).is_err());
    let y = x.conv2d(&w, &p).unwrap().to_vec_f32();
    let got = x.conv2d_then(&w, &p, &ok, None).unwrap().to_vec_f32();
    for (i, (&g, &v)) in got.iter().zip(&y).enumerate() {
        let o = i / 25;
        let want = ((v * scale[o] + shift[o]) + res[i]).max(0.0);
        assert_eq!(g, want, "element {i}");
    }
}
