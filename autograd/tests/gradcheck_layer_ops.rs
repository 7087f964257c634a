//! Gradient checks of the fused and layer-level ops: softmax, log-softmax, layer-norm,
//! conv2d, pooling, concat/stack, index_select, gather, masked_fill, where.

mod common;
use common::*;
use humain_autograd::Var;
use humain_tensor::{Conv2dParams, DType, Pool2d, Rng, Tensor};
use proptest::prelude::*;

proptest! {
    #![proptest_config(cases(16))]

    #[test]
    fn softmax_and_log_softmax(shape in shape_strategy(1, 3, 5), ax in 0usize..3, view in view_strategy(), seed in any::<u64>()) {
        let ax = (ax % shape.len()) as isize;
        let x = values(&stored_shape(&shape, view), seed, -3.0, 3.0);
        let t = shape.clone();
        assert_grads(move |v| apply(&v[0], &t, view)?.softmax(ax), std::slice::from_ref(&x));
        let t = shape.clone();
        assert_grads(move |v| apply(&v[0], &t, view)?.log_softmax(ax), &[x]);
    }

    #[test]
    fn layer_norm_with_and_without_affine(shape in shape_strategy(1, 3, 5), affine in 0usize..4, view in view_strategy(), seed in any::<u64>()) {
        let c = *shape.last().unwrap();
        prop_assume!(c >= 2);
        let x = values(&stored_shape(&shape, view), seed, -2.0, 2.0);
        let g = values(&[c], seed ^ 1, 0.5, 1.5);
        let b = values(&[c], seed ^ 2, -0.5, 0.5);
        let t = shape.clone();
        assert_grads(move |v| {
            let x = apply(&v[0], &t, view)?;
            match affine {
                0 => x.layer_norm(None, None, 1e-5),
                1 => x.layer_norm(Some(&v[1]), None, 1e-5),
                2 => x.layer_norm(None, Some(&v[2]), 1e-5),
                _ => x.layer_norm(Some(&v[1]), Some(&v[2]), 1e-5),
            }
        }, &[x, g, b]);
    }

    #[test]
    fn conv2d_stride_padding_dilation_groups(
        b in 1usize..3, cg in 1usize..3, og in 1usize..3, groups in 1usize..3,
        h in 3usize..7, w in 3usize..7, k in 1usize..4, stride in 1usize..3, pad in 0usize..2,
        dil in 1usize..3, bias in any::<bool>(), seed in any::<u64>(),
    ) {
        let span = dil * (k - 1) + 1; // the dilated kernel's extent must fit the padded input
        prop_assume!(span <= h + 2 * pad && span <= w + 2 * pad);
        let (c, o) = (cg * groups, og * groups);
        let p = Conv2dParams { stride: (stride, stride), padding: (pad, pad), dilation: (dil, dil), groups };
        let x = values(&[b, c, h, w], seed, -1.0, 1.0);
        let wt = values(&[o, cg, k, k], seed ^ 1, -1.0, 1.0);
        let bs = values(&[o], seed ^ 2, -1.0, 1.0);
        assert_grads(move |v| v[0].conv2d(&v[1], if bias { Some(&v[2]) } else { None }, &p), &[x, wt, bs]);
    }

    /// groups = C = O: the direct depthwise kernels, with per-axis strides and padding.
    #[test]
    fn depthwise_conv2d(
        b in 1usize..3, c in 2usize..5, h in 2usize..7, w in 2usize..7, kh in 1usize..4, kw in 1usize..4,
        sh in 1usize..3, sw in 1usize..3, ph in 0usize..2, pw in 0usize..2, seed in any::<u64>(),
    ) {
        prop_assume!(kh <= h + 2 * ph && kw <= w + 2 * pw);
        let p = Conv2dParams { stride: (sh, sw), padding: (ph, pw), dilation: (1, 1), groups: c };
        let x = values(&[b, c, h, w], seed, -1.0, 1.0);
        let wt = values(&[c, 1, kh, kw], seed ^ 1, -1.0, 1.0);
        assert_grads(move |v| v[0].conv2d(&v[1], None, &p), &[x, wt]);
    }

    #[test]
    fn pooling(b in 1usize..3, c in 1usize..3, h in 2usize..7, w in 2usize..7, k in 1usize..4, stride in 1usize..3, pad in 0usize..2, seed in any::<u64>()) {
        prop_assume!(k <= h + 2 * pad && k <= w + 2 * pad && 2 * pad <= k);
        let p = Pool2d::new(k, stride, pad);
        // Distinct values so each window's maximum is unique.
        let n = b * c * h * w;
        let mut ramp: Vec<f64> = (0..n).map(|i| i as f64 * 0.1).collect();
        Rng::new(seed).shuffle(&mut ramp);
        let x = Tensor::from_f64s(&ramp, &[b, c, h, w], DType::F64).unwrap();
        assert_grads(move |v| v[0].max_pool2d(&p), std::slice::from_ref(&x));
        assert_grads(move |v| v[0].avg_pool2d(&p), std::slice::from_ref(&x));
        assert_grads(|v| v[0].global_avg_pool2d(), &[x]);
    }

    #[test]
    fn concat_stack_select_gather(shape in shape_strategy(1, 3, 4), ax in 0usize..3, seed in any::<u64>()) {
        let a = (ax % shape.len()) as isize;
        let (x, y) = (values(&shape, seed, -1.0, 1.0), values(&shape, seed ^ 1, -1.0, 1.0));
        assert_grads(move |v| Var::concat(&[&v[0], &v[1], &v[0]], a), &[x.clone(), y.clone()]);
        assert_grads(move |v| Var::stack(&[&v[0], &v[1]], a), &[x.clone(), y.clone()]);
        let d = shape[a as usize];
        let mut rng = Rng::new(seed);
        let idx: Vec<usize> = (0..d + 1).map(|_| rng.below(d)).collect();
        assert_grads(move |v| v[0].index_select(a, &idx), std::slice::from_ref(&x));
        let gi: Vec<f64> = (0..shape.iter().product::<usize>()).map(|_| rng.below(d) as f64).collect();
        let gidx = Tensor::from_f64s(&gi, &shape, DType::F64).unwrap();
        assert_grads(move |v| v[0].gather(a, &gidx), &[x]);
    }

    #[test]
    fn masked_fill_and_where(shape in shape_strategy(1, 3, 4), seed in any::<u64>()) {
        let mut rng = Rng::new(seed);
        let m: Vec<f64> = (0..shape.iter().product::<usize>()).map(|_| (rng.uniform() < 0.4) as u8 as f64).collect();
        let mask = Tensor::from_f64s(&m, &shape, DType::F64).unwrap();
        let (x, y) = (values(&shape, seed, -1.0, 1.0), values(&[*shape.last().unwrap()], seed ^ 1, -1.0, 1.0));
        let mk = mask.clone();
        assert_grads(move |v| v[0].masked_fill(&mk, -7.0), std::slice::from_ref(&x));
        assert_grads(move |v| Var::where_cond(&mask, &v[0], &v[1]), &[x, y]);
    }
}

#[test]
fn softmax_of_a_fully_masked_row_is_zero_not_nan() {
    let x =
        Var::parameter(Tensor::from_f64s(&[f64::NEG_INFINITY; 3], &[1, 3], DType::F64).unwrap());
    let y = x.softmax(-1).unwrap();
    assert_eq!(y.value().to_vec_f64(), vec![0.0; 3]);
    let g = y.sum_all().unwrap().backward().unwrap();
    assert!(g.get(&x).unwrap().to_vec_f64().iter().all(|v| *v == 0.0));
}
