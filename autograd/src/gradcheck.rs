//! The gradient checker: analytic gradients from backward against central finite
//! differences, in f64.
//!
//! A non-scalar output y is reduced to L = sum(y * w) with fixed random weights w, so every
//! output element (and any mix-up between them) shows in the gradient.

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

fn project(y: &Var, w: &Tensor) -> Result<Var> {
    y.mul(&Var::constant(w.clone()))?.sum_all()
}

/// Checks d f / d inputs. `f` gets f64 leaves that require gradients, in order. Fails with
/// an error naming the input, the element and both values at the first disagreement.
pub fn check<F>(f: F, inputs: &[Tensor], tol: Tolerance) -> Result<Report>
where
    F: Fn(&[Var]) -> Result<Var>,
{
    let xs: Vec<Tensor> = inputs
        .iter()
        .map(|t| t.to_dtype(DType::F64).contiguous())
        .collect();
    let leaves: Vec<Var> = xs.iter().map(|t| Var::parameter(t.clone())).collect();
    let y = f(&leaves)?;
    let mut rng = Rng::new(0x5eed);
    let wv: Vec<f64> = (0..y.numel())
        .map(|_| if rng.uniform() < 0.5 { -1.0 } else { 1.0 } * rng.range(0.5, 1.5))
        .collect();
    let w = Tensor::from_f64s(&wv, y.shape(), DType::F64)?;
    let grads = project(&y, &w)?.backward()?;

    let loss_at = |vals: &[Tensor]| -> Result<f64> {
        no_grad(|| {
            let vs: Vec<Var> = vals.iter().map(|t| Var::constant(t.clone())).collect();
            project(&f(&vs)?, &w)?.value().item()
        })
    };
    let mut report = Report::default();
    for (i, x) in xs.iter().enumerate() {
        let analytic = match grads.get(&leaves[i]) {
            Some(g) => g.to_vec_f64(),
            None => vec![0.0; x.numel()], // no path from this input: its gradient is zero
        };
        let base = x.to_vec_f64();
        for j in 0..base.len() {
            let mut probe = xs.clone();
            let mut plus = base.clone();
            plus[j] += tol.eps;
            probe[i] = Tensor::from_f64s(&plus, x.shape(), DType::F64)?;
            let lp = loss_at(&probe)?;
            let mut minus = base.clone();
            minus[j] -= tol.eps;
            probe[i] = Tensor::from_f64s(&minus, x.shape(), DType::F64)?;
            let lm = loss_at(&probe)?;
            let numeric = (lp - lm) / (2.0 * tol.eps);
            let err = (analytic[j] - numeric).abs();
            report.max_abs_err = report.max_abs_err.max(err);
            report.checked += 1;
            if !(err <= tol.atol + tol.rtol * numeric.abs()) {
                return Err(Error::other(
                    "gradcheck",
                    format!(
                        "input {i} {:?}, element {j}: analytic {} vs numeric {numeric} (|diff| {err:e})",
                        x.shape(),
                        analytic[j]
                    ),
                ));
            }
        }
    }
    Ok(report)
}
