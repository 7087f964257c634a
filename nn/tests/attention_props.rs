//! Property tests of attention: gradient checks over random shapes, head counts and
//! key-padding masks (rows with every key masked included), and no NaN anywhere.

mod common;

use common::*;
use humain_autograd::Var;
use humain_nn::{Init, ModuleExt, MultiHeadAttention};
use humain_tensor::{DType, Rng, Tensor};
use proptest::prelude::*;

fn mask(b: usize, tk: usize, seed: u64, full_row: bool) -> Tensor {
    let mut rng = Rng::new(seed);
    let mut m: Vec<f64> = (0..b * tk)
        .map(|_| if rng.uniform() < 0.4 { 1.0 } else { 0.0 })
        .collect();
    if full_row {
        m[..tk].iter_mut().for_each(|v| *v = 1.0);
    }
    Tensor::from_f64s(&m, &[b, tk], DType::F64).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn attention_gradients_with_random_masks(
        b in 1usize..3, tq in 1usize..4, tk in 1usize..4, heads in 1usize..3, dh in 1usize..3,
        cross in any::<bool>(), full_row in any::<bool>(), seed in 0u64..1000,
    ) {
        let d = heads * dh;
        let kv = if cross { d + 1 } else { d };
        let tk = if cross { tk } else { tq };
        let a = MultiHeadAttention::new(d, kv, heads, &mut Init::f64(seed)).unwrap();
        let m = mask(b, tk, seed, full_row);
        let xq = input(&[b, tq, d], seed + 1, DType::F64);
        let xk = input(&[b, tk, kv], seed + 2, DType::F64);
        let y = if cross {
            a.forward(&Var::constant(xq.clone()), Some(&Var::constant(xk.clone())), Some(&m))
        } else {
            a.forward(&Var::constant(xq.clone()), None, Some(&m))
        }.unwrap();
        prop_assert!(y.value().to_vec_f64().iter().all(|v| v.is_finite()));
        if cross {
            gradcheck_module(&a, &[xq, xk], |v| a.forward(&v[0], Some(&v[1]), Some(&m)), tol());
        } else {
            gradcheck_module(&a, &[xq], |v| a.forward(&v[0], None, Some(&m)), tol());
        }
        prop_assert_eq!(a.num_parameters(), 2 * (d * d + d) + 2 * (d * kv + d));
    }
}
