//! Gradient checks of whole layers: analytic gradients of every named leaf (parameters
//! and inputs) against central finite differences, in f64.
//!
//! autograd's checker builds its own leaves; a layer owns its parameters, so here we
//! perturb the layer's own `Var`s in place (`set_value`) and re-run the forward. The
//! output y is reduced to L = sum(y * w) with fixed random signs and sizes in w, so a
//! mix-up between output elements shows. Large tensors are checked at a sample of
//! elements (seeded), so checks stay fast.

use humain_autograd::gradcheck::{Report, Tolerance};
use humain_autograd::{no_grad, Var};
use humain_tensor::{DType, Error, Result, Rng, Tensor};

fn weights(shape: &[usize]) -> Result<Tensor> {
    let mut rng = Rng::new(0x5eed);
    let n: usize = shape.iter().product();
    let w: Vec<f64> = (0..n)
        .map(|_| if rng.uniform() < 0.5 { -1.0 } else { 1.0 } * rng.range(0.5, 1.5))
        .collect();
    Tensor::from_f64s(&w, shape, DType::F64)
}

fn loss(y: &Var, w: &Tensor) -> Result<Var> {
    y.mul(&Var::constant(w.clone()))?.sum_all()
}

/// Checks d f() / d v for every (name, v) in `vars` (f64 leaves that require a gradient),
/// at up to `max_per_tensor` elements of each. `f` must be deterministic (dropout off).
pub fn check_leaves<F>(
    f: F,
    vars: &[(String, Var)],
    tol: Tolerance,
    max_per_tensor: usize,
) -> Result<Report>
where
    F: Fn() -> Result<Var>,
{
    for (n, v) in vars {
        if v.dtype() != DType::F64 || !v.is_leaf() || !v.requires_grad() {
            return Err(Error::other(
                "gradcheck",
                format!("{n}: needs an f64 leaf that requires a gradient"),
            ));
        }
    }
    let y = f()?;
    let w = weights(y.shape())?;
    let grads = loss(&y, &w)?.backward()?;
    let eval = || -> Result<f64> { no_grad(|| loss(&f()?, &w)?.value().item()) };
    let mut rep = Report::default();
    let mut rng = Rng::new(7);
    for (name, v) in vars {
        let x0 = v.value();
        let base = x0.to_vec_f64();
        let analytic = match grads.get(v) {
            Some(g) => g.to_vec_f64(),
            None => vec![0.0; base.len()],
        };
        let mut idx: Vec<usize> = (0..base.len()).collect();
        if idx.len() > max_per_tensor {
            rng.shuffle(&mut idx);
            idx.truncate(max_per_tensor);
        }
        for i in idx {
            let at = |d: f64| -> Result<f64> {
                let mut p = base.clone();
                p[i] += d;
                v.set_value(Tensor::from_f64s(&p, x0.shape(), DType::F64)?)?;
                eval()
            };
            let (lp, lm) = (at(tol.eps)?, at(-tol.eps)?);
            v.set_value(x0.clone())?;
            let numeric = (lp - lm) / (2.0 * tol.eps);
            let a = analytic[i];
            let err = (a - numeric).abs();
            rep.max_abs_err = rep.max_abs_err.max(err);
            rep.checked += 1;
            // Negated on purpose: a NaN on either side fails the check.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            let bad = !(err <= tol.atol + tol.rtol * a.abs().max(numeric.abs()));
            if bad {
                return Err(Error::other(
                    "gradcheck",
                    format!(
                        "{name}[{i}] (shape {:?}): analytic {a:.9e}, numeric {numeric:.9e}",
                        x0.shape()
                    ),
                ));
            }
        }
    }
    Ok(rep)
}
