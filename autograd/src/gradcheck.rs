//! The gradient checker: analytic gradients from backward against central finite
//! differences, in f64.
//!
//! A non-scalar output y is reduced to L = sum(y * w) with fixed random weights w, so every
//! output element (and any mix-up between them) shows in the gradient. One checker serves
//! ops ([`check`]: fresh leaves from tensors) and whole layers ([`check_leaves`]: the
//! layer's own parameters, perturbed in place).

use crate::{no_grad, Var};
use humain_tensor::{DType, Error, Result, Rng, Tensor};

#[derive(Clone, Copy, Debug)]
pub struct Tolerance {
    /// Finite-difference step.
    pub eps: f64,
    pub atol: f64,
    pub rtol: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance {
            eps: 1e-6,
            atol: 1e-6,
            rtol: 1e-5,
        }
    }
}

/// The largest disagreement found.
#[derive(Clone, Copy, Debug, Default)]
pub struct Report {
    pub max_abs_err: f64,
    pub checked: usize,
}

/// The fixed weights w of L = sum(y * w): random signs and sizes, seeded, so a mix-up
/// between output elements shows.
fn weights(shape: &[usize]) -> Result<Tensor> {
    let mut rng = Rng::new(0x5eed);
    let n: usize = shape.iter().product();
    let w: Vec<f64> = (0..n)
        .map(|_| if rng.uniform() < 0.5 { -1.0 } else { 1.0 } * rng.range(0.5, 1.5))
        .collect();
    Tensor::from_f64s(&w, shape, DType::F64)
}

fn project(y: &Var, w: &Tensor) -> Result<Var> {
    y.mul(&Var::constant(w.clone()))?.sum_all()
}

/// Checks d f / d inputs of a function of tensors (an op, a composition of ops). `f` gets
/// f64 leaves that require gradients, in order. Fails with an error naming the input, the
/// element and both values at the first disagreement.
pub fn check<F>(f: F, inputs: &[Tensor], tol: Tolerance) -> Result<Report>
where
    F: Fn(&[Var]) -> Result<Var>,
{
    let leaves: Vec<Var> = inputs
        .iter()
        .map(|t| Var::parameter(t.to_dtype(DType::F64).contiguous()))
        .collect();
    let named: Vec<(String, Var)> = leaves
        .iter()
        .enumerate()
        .map(|(i, v)| (format!("input {i}"), v.clone()))
        .collect();
    check_leaves(|| f(&leaves), &named, tol, usize::MAX)
}

/// Checks d f() / d v for every (name, v) in `vars`: f64 leaves that require a gradient,
/// such as a layer's own parameters and inputs. Each is perturbed in place (`set_value`)
/// and `f` re-run, so `f` must be deterministic (dropout off). Tensors larger than
/// `max_per_tensor` are checked at that many elements, chosen by a seeded shuffle, so
/// checks of whole layers stay fast.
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
    let grads = project(&y, &w)?.backward()?;
    let eval = || -> Result<f64> { no_grad(|| project(&f()?, &w)?.value().item()) };
    let mut report = Report::default();
    let mut rng = Rng::new(7);
    for (name, v) in vars {
        let x0 = v.value();
        let base = x0.to_vec_f64();
        let analytic = match grads.get(v) {
            Some(g) => g.to_vec_f64(),
            None => vec![0.0; base.len()], // no path from this leaf: its gradient is zero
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
            report.max_abs_err = report.max_abs_err.max(err);
            report.checked += 1;
            // Negated on purpose: a NaN on either side fails the check.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            let bad = !(err <= tol.atol + tol.rtol * numeric.abs());
            if bad {
                return Err(Error::other(
                    "gradcheck",
                    format!(
                        "{name} {:?}, element {i}: analytic {a:.9e} vs numeric {numeric:.9e} (|diff| {err:e})",
                        x0.shape()
                    ),
                ));
            }
        }
    }
    Ok(report)
}
