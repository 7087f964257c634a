//! Gradient checks of every unary and binary op, over shapes, views and broadcasts.

mod common;
use common::*;
use humain_autograd::Var;
use humain_tensor::{Binary, Unary};
use proptest::prelude::*;

/// Each unary op with the input range where it is smooth.
fn unaries() -> Vec<(Unary, f64, f64)> {
    vec![
        (Unary::Neg, -2.0, 2.0),
        (Unary::Exp, -2.0, 2.0),
        (Unary::Ln, 0.3, 3.0),
        (Unary::Sqrt, 0.3, 3.0),
        (Unary::Tanh, -2.0, 2.0),
        (Unary::Sigmoid, -3.0, 3.0),
        (Unary::Relu, 0.1, 2.0),
        (Unary::Relu, -2.0, -0.1),
        (Unary::GeluTanh, -3.0, 3.0),
        (Unary::GeluErf, -3.0, 3.0),
        (Unary::Silu, -3.0, 3.0),
        (Unary::Softplus, -4.0, 4.0),
        (Unary::Mish, -4.0, 4.0),
        (Unary::Abs, 0.1, 2.0),
        (Unary::Square, -2.0, 2.0),
        (Unary::Recip, 0.3, 3.0),
        (Unary::Sin, -3.0, 3.0),
        (Unary::Cos, -3.0, 3.0),
        (Unary::AddScalar(0.7), -2.0, 2.0),
        (Unary::MulScalar(-1.3), -2.0, 2.0),
        (Unary::Powf(2.5), 0.3, 2.0),
        (Unary::Clamp(-0.5, 0.5), -0.45, 0.45),
        (Unary::Clamp(-0.5, 0.5), 0.55, 2.0),
    ]
}

proptest! {
    #![proptest_config(cases(12))]

    #[test]
    fn unary_ops(shape in shape_strategy(1, 3, 4), view in view_strategy(), seed in any::<u64>()) {
        for (u, lo, hi) in unaries() {
            let x = values(&stored_shape(&shape, view), seed, lo, hi);
            let target = shape.clone();
            assert_grads(move |v| apply(&v[0], &target, view)?.unary(u), &[x]);
        }
    }

    /// b's shape is a's with some axes set to 1 and some leading axes dropped, in either
    /// order, so both sides of every broadcast are checked.
    #[test]
    fn binary_ops_broadcast(
        shape in shape_strategy(1, 4, 3),
        ones in prop::collection::vec(any::<bool>(), 4),
        drop in 0usize..2,
        swap in any::<bool>(),
        view in view_strategy(),
        seed in any::<u64>(),
    ) {
        let mut small: Vec<usize> = shape.iter().zip(&ones).map(|(&d, &o)| if o { 1 } else { d }).collect();
        small.drain(..drop.min(small.len().saturating_sub(1)));
        let (sa, sb) = if swap { (small.clone(), shape.clone()) } else { (shape.clone(), small.clone()) };
        for op in [Binary::Add, Binary::Sub, Binary::Mul, Binary::Div, Binary::Maximum, Binary::Minimum, Binary::Pow] {
            let (lo, hi) = if matches!(op, Binary::Div | Binary::Pow) { (0.5, 2.0) } else { (-2.0, 2.0) };
            let a = values(&stored_shape(&sa, view), seed, lo, hi);
            let b = values(&sb, seed ^ 0x9e37, lo, hi);
            let ta = sa.clone();
            assert_grads(move |v| apply(&v[0], &ta, view)?.binary(op, &v[1]), &[a, b]);
        }
    }
}

#[test]
fn a_value_used_twice_accumulates() {
    // d/dx (x * x + x) = 2x + 1
    let x = Var::parameter(values(&[3], 1, -1.0, 1.0));
    let g = x
        .mul(&x)
        .unwrap()
        .add(&x)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    let (xv, gv) = (x.value().to_vec_f64(), g.get(&x).unwrap().to_vec_f64());
    for i in 0..3 {
        assert!((gv[i] - (2.0 * xv[i] + 1.0)).abs() < 1e-12);
    }
}

#[test]
fn comparisons_refuse_inputs_that_need_a_gradient() {
    let x = Var::parameter(values(&[3], 1, -1.0, 1.0));
    let c = Var::constant(values(&[3], 2, -1.0, 1.0));
    let err = x.binary(Binary::Gt, &c).unwrap_err();
    assert!(err.to_string().contains("no backward"), "{err}");
    // Detached, it runs.
    assert!(x.detach().binary(Binary::Gt, &c).is_ok());
}

#[test]
fn the_checker_catches_a_wrong_backward() {
    // y = 3x with a backward that claims 2: the checker must say so.
    let wrong = |v: &[Var]| {
        let x = v[0].value();
        Ok(Var::from_op(
            "wrong",
            x.mul_scalar(3.0)?,
            &[&v[0]],
            |g, _| Ok(vec![Some(g.mul_scalar(2.0)?)]),
        ))
    };
    let err =
        humain_autograd::gradcheck::check(wrong, &[values(&[4], 3, -1.0, 1.0)], Default::default())
            .unwrap_err();
    assert!(err.to_string().contains("analytic"), "{err}");
    let report = humain_autograd::gradcheck::check(
        |v| v[0].mul_scalar(3.0),
        &[values(&[4], 3, -1.0, 1.0)],
        Default::default(),
    )
    .unwrap();
    assert_eq!(report.checked, 4);
}
