//! The graph's behaviour: what is recorded, what is freed, what is refused.

use humain_autograd::{no_grad, Var};
use humain_tensor::{DType, Tensor};

fn t(v: &[f64]) -> Tensor {
    Tensor::from_f64s(v, &[v.len()], DType::F64).unwrap()
}

#[test]
fn no_grad_records_nothing() {
    let x = Var::parameter(t(&[1.0, 2.0]));
    let y = no_grad(|| x.mul(&x).unwrap().exp().unwrap());
    assert!(!y.requires_grad());
    assert!(!y.has_graph());
    // Outside the scope recording is back.
    assert!(x.mul(&x).unwrap().has_graph());
}

#[test]
fn ops_on_constants_record_nothing() {
    let c = Var::constant(t(&[1.0, 2.0]));
    let y = c.exp().unwrap().sum_all().unwrap();
    assert!(!y.requires_grad() && !y.has_graph());
    assert!(y.backward().unwrap().is_empty());
}

#[test]
fn detach_cuts_on_purpose() {
    let x = Var::parameter(t(&[3.0]));
    // y = x * detach(x): dy/dx = detach(x) = 3, not 2x = 6.
    let g = x
        .mul(&x.detach())
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    assert_eq!(g.get(&x).unwrap().to_vec_f64(), vec![3.0]);
}

#[test]
fn backward_frees_the_graph_as_it_goes_and_refuses_a_second_pass() {
    let x = Var::parameter(t(&[1.0, 2.0]));
    let h = x.exp().unwrap();
    let loss = h.sum_all().unwrap();
    assert!(h.has_graph() && loss.has_graph());
    loss.backward().unwrap();
    assert!(
        !h.has_graph(),
        "intermediate backward closures (and their saved tensors) are dropped"
    );
    assert!(!loss.has_graph());
    let err = loss.backward().unwrap_err();
    assert!(err.to_string().contains("already consumed"), "{err}");
}

#[test]
fn frozen_leaves_get_no_gradient_and_their_branch_is_not_recorded() {
    let w = Var::parameter(t(&[2.0]));
    let frozen = Var::parameter(t(&[5.0]));
    frozen.set_requires_grad(false).unwrap();
    let branch = frozen.exp().unwrap();
    assert!(
        !branch.has_graph(),
        "a branch leading to no trainable value is not recorded"
    );
    let g = w
        .mul(&branch)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    assert!(g.get(&frozen).is_none());
    assert!((g.get(&w).unwrap().item().unwrap() - 5f64.exp()).abs() < 1e-9);
}

#[test]
fn backward_needs_a_scalar() {
    let x = Var::parameter(t(&[1.0, 2.0]));
    let err = x.exp().unwrap().backward().unwrap_err();
    assert!(err.to_string().contains("one-element"), "{err}");
}

#[test]
fn a_deep_chain_does_not_overflow_the_stack() {
    let x = Var::parameter(t(&[0.5]));
    let mut y = x.clone();
    for _ in 0..20_000 {
        y = y.mul_scalar(1.0).unwrap();
    }
    let g = y.sum_all().unwrap().backward().unwrap();
    assert_eq!(g.get(&x).unwrap().to_vec_f64(), vec![1.0]);
}

#[test]
fn argmax_refuses_a_value_that_needs_a_gradient() {
    let x = Var::parameter(t(&[1.0, 3.0, 2.0]));
    assert!(x.argmax(0, false).is_err());
    assert_eq!(x.detach().argmax(0, false).unwrap().to_vec_f64(), vec![1.0]);
}

#[test]
fn set_value_checks_shape_and_only_applies_to_leaves() {
    let x = Var::parameter(t(&[1.0, 2.0]));
    assert!(x.set_value(t(&[1.0])).is_err());
    x.set_value(t(&[4.0, 5.0])).unwrap();
    assert_eq!(x.value().to_vec_f64(), vec![4.0, 5.0]);
    assert!(x.exp().unwrap().set_value(t(&[0.0, 0.0])).is_err());
}

#[test]
fn dropping_a_deep_unused_graph_does_not_overflow_the_stack() {
    let x = Var::parameter(t(&[0.5]));
    let mut y = x.clone();
    for _ in 0..200_000 {
        y = y.mul_scalar(1.0).unwrap();
    }
    drop(y);
}

#[test]
fn a_product_by_weights_records_only_with_a_graph() {
    let x = Var::parameter(t(&[1.0, 2.0, 3.0, 4.0]).reshape(&[2, 2]).unwrap());
    let w = Var::parameter(t(&[0.5, -1.0, 2.0, 0.25]).reshape(&[2, 2]).unwrap());
    let b = Var::parameter(t(&[0.1, -0.2]));
    let with_graph = x.matmul_weights(&w, Some(&b), None).unwrap();
    assert!(with_graph.requires_grad());
    let plain = x.matmul_bias(&w, &b).unwrap();
    assert_eq!(with_graph.value().to_vec_f64(), plain.value().to_vec_f64());
    let without = no_grad(|| x.matmul_weights(&w, Some(&b), None).unwrap());
    assert!(!without.requires_grad());
    assert_eq!(without.value().to_vec_f64(), plain.value().to_vec_f64());
    // A wrong bias is an error on both paths.
    let bad = Var::constant(t(&[1.0, 2.0, 3.0]));
    assert!(x.matmul_weights(&w, Some(&bad), None).is_err());
    assert!(no_grad(|| x.matmul_weights(&w, Some(&bad), None)).is_err());
}
