//! Gradient checks of reductions, views and matmul (with and without a bias), over shapes, axes and strided inputs.
// Test configurations read best as edits of the default, and inputs as literal slices.
#![allow(clippy::field_reassign_with_default, clippy::cloned_ref_to_slice_refs)]

mod common;
use common::*;
use proptest::prelude::*;

proptest! {
    #![proptest_config(cases(16))]

    #[test]
    fn sum_and_mean_over_axes(shape in shape_strategy(1, 4, 3), pick in prop::collection::vec(any::<bool>(), 4), keep in any::<bool>(), view in view_strategy(), seed in any::<u64>()) {
        let axes: Vec<isize> = (0..shape.len()).filter(|&i| pick[i]).map(|i| i as isize).collect();
        let x = values(&stored_shape(&shape, view), seed, -2.0, 2.0);
        let (t, a) = (shape.clone(), axes.clone());
        assert_grads(move |v| apply(&v[0], &t, view)?.sum(&a, keep), &[x.clone()]);
        let t = shape.clone();
        assert_grads(move |v| apply(&v[0], &t, view)?.mean(&axes, keep), &[x]);
    }

    #[test]
    fn max_min_logsumexp(shape in shape_strategy(1, 3, 4), ax in 0usize..3, keep in any::<bool>(), view in view_strategy(), seed in any::<u64>()) {
        let ax = (ax % shape.len()) as isize;
        // Distinct values (a shuffled ramp), so the maximum is unique and smooth nearby.
        let n: usize = stored_shape(&shape, view).iter().product();
        let mut ramp: Vec<f64> = (0..n).map(|i| i as f64 * 0.37 - 1.0).collect();
        humain_tensor::Rng::new(seed).shuffle(&mut ramp);
        let x = humain_tensor::Tensor::from_f64s(&ramp, &stored_shape(&shape, view), humain_tensor::DType::F64).unwrap();
        for which in 0..3 {
            let t = shape.clone();
            assert_grads(move |v| {
                let y = apply(&v[0], &t, view)?;
                match which { 0 => y.max(ax, keep), 1 => y.min(ax, keep), _ => y.logsumexp(ax, keep) }
            }, &[x.clone()]);
        }
    }

    #[test]
    fn views_reshape_permute_narrow_expand(shape in shape_strategy(2, 4, 3), seed in any::<u64>(), perm_seed in any::<u64>()) {
        let x = values(&shape, seed, -2.0, 2.0);
        let r = shape.len();
        let mut perm: Vec<usize> = (0..r).collect();
        humain_tensor::Rng::new(perm_seed).shuffle(&mut perm);
        let p = perm.clone();
        // permute, then a reshape of the (non-contiguous) result
        assert_grads(move |v| v[0].permute(&p)?.reshape(&[usize::MAX])?.mul_scalar(1.5), &[x.clone()]);
        let d0 = shape[0];
        assert_grads(move |v| v[0].narrow(0, d0 / 2, d0 - d0 / 2), &[x.clone()]);
        let mut big = vec![2];
        big.extend_from_slice(&shape);
        assert_grads(move |v| v[0].expand(&big), &[x.clone()]);
        assert_grads(|v| v[0].unsqueeze(1)?.flatten(0, 1)?.transpose(0, -1)?.contiguous(), &[x.clone()]);
        assert_grads(|v| v[0].unsqueeze(-1)?.squeeze(-1), &[x]);
    }

    /// [batch.., M, K] x [batch.., K, N] with broadcast batch axes and transposed operands.
    #[test]
    fn matmul_batched_broadcast(m in 1usize..5, k in 1usize..5, n in 1usize..5, ba in 0usize..3, bb in 0usize..3, ta in any::<bool>(), tb in any::<bool>(), seed in any::<u64>()) {
        let batch = |c: usize| -> Vec<usize> { match c { 0 => vec![], 1 => vec![2], _ => vec![3, 1] } };
        let bbatch = |c: usize| -> Vec<usize> { match c { 0 => vec![], 1 => vec![1], _ => vec![2] } };
        let mut sa = batch(ba); sa.extend_from_slice(&if ta { [k, m] } else { [m, k] });
        let mut sb = bbatch(bb); sb.extend_from_slice(&if tb { [n, k] } else { [k, n] });
        let a = values(&sa, seed, -1.0, 1.0);
        let b = values(&sb, seed ^ 1, -1.0, 1.0);
        assert_grads(move |v| {
            let a = if ta { v[0].transpose(-1, -2)? } else { v[0].clone() };
            let b = if tb { v[1].transpose(-1, -2)? } else { v[1].clone() };
            a.matmul(&b)
        }, &[a.clone(), b.clone()]);
        let c = values(&[n], seed ^ 2, -1.0, 1.0);
        assert_grads(move |v| {
            let a = if ta { v[0].transpose(-1, -2)? } else { v[0].clone() };
            let b = if tb { v[1].transpose(-1, -2)? } else { v[1].clone() };
            a.matmul_bias(&b, &v[2])
        }, &[a.clone(), b.clone(), c.clone()]);
        // The product by a model's weights: with a graph, the same op and gradients.
        assert_grads(move |v| {
            let a = if ta { v[0].transpose(-1, -2)? } else { v[0].clone() };
            let b = if tb { v[1].transpose(-1, -2)? } else { v[1].clone() };
            a.matmul_weights(&b, Some(&v[2]), None)
        }, &[a, b, c]);
    }
}
