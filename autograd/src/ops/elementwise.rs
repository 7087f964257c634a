//! Elementwise ops, forward and backward side by side. Binary ops broadcast; their
//! backward sums each gradient back to its input's shape with `unbroadcast`, the one place
//! that rule lives.

use crate::Var;
use humain_tensor::ops::elementwise::{relu_backward, silu_backward};
use humain_tensor::ops::rowwise::backward as rowwise_bw;
use humain_tensor::{Binary, Result, Tensor, Unary};

/// The adjoint of broadcasting: sum the gradient over the axes that were expanded.
pub fn unbroadcast(g: &Tensor, shape: &[usize]) -> Result<Tensor> {
    g.sum_to(shape)
}

fn scalar_like(t: &Tensor, v: f64) -> Tensor {
    Tensor::scalar(v, t.dtype())
}

/// Which of x and y = unary(x) the backward of `u` reads: (x, y). The op's closure keeps
/// only those alive, so a ReLU's input can be freed as soon as the next layer is done.
fn saves(u: Unary) -> (bool, bool) {
    match u {
        Unary::Neg | Unary::Step | Unary::Sign | Unary::AddScalar(_) | Unary::MulScalar(_) => {
            (false, false)
        }
        Unary::Relu | Unary::Exp | Unary::Sqrt | Unary::Tanh | Unary::Sigmoid | Unary::Recip => {
            (false, true)
        }
        _ => (true, false),
    }
}

/// d unary(x) / dx, given x and y = unary(x) (each present when [`saves`] says it is read)
/// and the output gradient g.
fn unary_backward(u: Unary, x: Option<&Tensor>, y: Option<&Tensor>, g: &Tensor) -> Result<Tensor> {
    let x = || x.expect("saves() keeps x for this op");
    let y = || y.expect("saves() keeps y for this op");
    match u {
        Unary::Neg => g.neg(),
        Unary::Exp => g.mul(y()),
        Unary::Ln => g.div(x()),
        // d sqrt(x) = 1 / (2 sqrt(x))
        Unary::Sqrt => g.div(&y().mul_scalar(2.0)?),
        // d tanh = 1 - tanh^2
        Unary::Tanh => g.mul(&y().square()?.neg()?.add_scalar(1.0)?),
        // d sigmoid = s (1 - s)
        Unary::Sigmoid => g.mul(&y().mul(&y().neg()?.add_scalar(1.0)?)?),
        // One pass from y alone (y > 0 exactly where x > 0).
        Unary::Relu => relu_backward(y(), g),
        Unary::GeluTanh => rowwise_bw::gelu(x(), &g.contiguous(), true),
        Unary::GeluErf => rowwise_bw::gelu(x(), &g.contiguous(), false),
        // d [x s(x)] = s + x s (1 - s)
        Unary::Silu => silu_backward(x(), g),
        // d softplus = sigmoid
        Unary::Softplus => g.mul(&x().sigmoid()?),
        // d [x tanh(sp(x))] = tanh(sp) + x (1 - tanh(sp)^2) sigmoid(x), as sp' = sigmoid.
        Unary::Mish => {
            let x = x();
            let t = x.unary(Unary::Softplus)?.tanh()?;
            let dt = t.square()?.neg()?.add_scalar(1.0)?;
            g.mul(&t.add(&x.mul(&dt)?.mul(&x.sigmoid()?)?)?)
        }
        Unary::Abs => g.mul(&x().unary(Unary::Sign)?),
        // Piecewise constant: zero almost everywhere.
        Unary::Step | Unary::Sign => Ok(g.zeros_like()),
        Unary::Square => g.mul(&x().mul_scalar(2.0)?),
        // d 1/x = -1/x^2
        Unary::Recip => g.mul(&y().square()?.neg()?),
        Unary::Sin => g.mul(&x().unary(Unary::Cos)?),
        Unary::Cos => g.mul(&x().unary(Unary::Sin)?.neg()?),
        Unary::AddScalar(_) => Ok(g.clone()),
        Unary::MulScalar(a) => g.mul_scalar(a),
        Unary::Powf(p) => g.mul(&x().powf(p - 1.0)?.mul_scalar(p)?),
        // Gradient passes where lo <= x <= hi.
        Unary::Clamp(lo, hi) => {
            let inside = x()
                .binary(Binary::Ge, &scalar_like(x(), lo))?
                .mul(&x().binary(Binary::Le, &scalar_like(x(), hi))?)?;
            g.mul(&inside)
        }
    }
}

impl Var {
    pub fn unary(&self, u: Unary) -> Result<Var> {
        let x = self.value();
        let y = x.unary(u)?;
        let (keep_x, keep_y) = saves(u);
        let (x, y_saved) = (keep_x.then_some(x), keep_y.then(|| y.clone()));
        Ok(Var::from_op("unary", y, &[self], move |g, _| {
            Ok(vec![Some(unary_backward(
                u,
                x.as_ref(),
                y_saved.as_ref(),
                g,
            )?)])
        }))
    }
    pub fn neg(&self) -> Result<Var> {
        self.unary(Unary::Neg)
    }
    pub fn exp(&self) -> Result<Var> {
        self.unary(Unary::Exp)
    }
    pub fn ln(&self) -> Result<Var> {
        self.unary(Unary::Ln)
    }
    pub fn sqrt(&self) -> Result<Var> {
        self.unary(Unary::Sqrt)
    }
    pub fn tanh(&self) -> Result<Var> {
        self.unary(Unary::Tanh)
    }
    pub fn sigmoid(&self) -> Result<Var> {
        self.unary(Unary::Sigmoid)
    }
    pub fn relu(&self) -> Result<Var> {
        self.unary(Unary::Relu)
    }
    pub fn silu(&self) -> Result<Var> {
        self.unary(Unary::Silu)
    }
    pub fn softplus(&self) -> Result<Var> {
        self.unary(Unary::Softplus)
    }
    pub fn mish(&self) -> Result<Var> {
        self.unary(Unary::Mish)
    }
    /// GELU; `tanh_approx` picks the tanh form over the exact erf form.
    pub fn gelu(&self, tanh_approx: bool) -> Result<Var> {
        self.unary(if tanh_approx {
            Unary::GeluTanh
        } else {
            Unary::GeluErf
        })
    }
    pub fn square(&self) -> Result<Var> {
        self.unary(Unary::Square)
    }
    pub fn abs(&self) -> Result<Var> {
        self.unary(Unary::Abs)
    }
    pub fn add_scalar(&self, a: f64) -> Result<Var> {
        self.unary(Unary::AddScalar(a))
    }
    pub fn mul_scalar(&self, a: f64) -> Result<Var> {
        self.unary(Unary::MulScalar(a))
    }
    pub fn powf(&self, p: f64) -> Result<Var> {
        self.unary(Unary::Powf(p))
    }
    pub fn clamp(&self, lo: f64, hi: f64) -> Result<Var> {
        self.unary(Unary::Clamp(lo, hi))
    }

    pub fn binary(&self, op: Binary, other: &Var) -> Result<Var> {
        let (a, b) = (self.value(), other.value());
        match op {
            Binary::Add
            | Binary::Sub
            | Binary::Mul
            | Binary::Div
            | Binary::Maximum
            | Binary::Minimum
            | Binary::Pow => {}
            _ => Var::refuse_grad("comparison", &[self, other])?,
        }
        let y = a.binary(op, &b)?;
        let y_saved = y.clone();
        Ok(Var::from_op(
            "binary",
            y,
            &[self, other],
            move |g, needs| {
                let (sa, sb) = (a.shape().to_vec(), b.shape().to_vec());
                let (ga, gb) = binary_backward(op, &a, &b, &y_saved, g, needs)?;
                Ok(vec![
                    ga.map(|t| unbroadcast(&t, &sa)).transpose()?,
                    gb.map(|t| unbroadcast(&t, &sb)).transpose()?,
                ])
            },
        ))
    }
    pub fn add(&self, o: &Var) -> Result<Var> {
        self.binary(Binary::Add, o)
    }
    pub fn sub(&self, o: &Var) -> Result<Var> {
        self.binary(Binary::Sub, o)
    }
    pub fn mul(&self, o: &Var) -> Result<Var> {
        self.binary(Binary::Mul, o)
    }
    pub fn div(&self, o: &Var) -> Result<Var> {
        self.binary(Binary::Div, o)
    }
    pub fn maximum(&self, o: &Var) -> Result<Var> {
        self.binary(Binary::Maximum, o)
    }
    pub fn minimum(&self, o: &Var) -> Result<Var> {
        self.binary(Binary::Minimum, o)
    }
    /// Adds / multiplies a constant tensor (broadcast), e.g. a mask or a fixed embedding.
    pub fn add_const(&self, t: &Tensor) -> Result<Var> {
        self.add(&Var::constant(t.clone()))
    }
    pub fn mul_const(&self, t: &Tensor) -> Result<Var> {
        self.mul(&Var::constant(t.clone()))
    }
}

/// Gradients of a binary op at the broadcast (output) shape, before unbroadcasting.
fn binary_backward(
    op: Binary,
    a: &Tensor,
    b: &Tensor,
    y: &Tensor,
    g: &Tensor,
    needs: &[bool],
) -> Result<(Option<Tensor>, Option<Tensor>)> {
    let want =
        |i: usize, f: &dyn Fn() -> Result<Tensor>| if needs[i] { f().map(Some) } else { Ok(None) };
    match op {
        Binary::Add => Ok((want(0, &|| Ok(g.clone()))?, want(1, &|| Ok(g.clone()))?)),
        Binary::Sub => Ok((want(0, &|| Ok(g.clone()))?, want(1, &|| g.neg())?)),
        Binary::Mul => Ok((want(0, &|| g.mul(b))?, want(1, &|| g.mul(a))?)),
        // d a/b = 1/b, -a/b^2
        Binary::Div => Ok((
            want(0, &|| g.div(b))?,
            want(1, &|| g.mul(&y.div(b)?)?.neg())?,
        )),
        // The larger input takes the gradient; ties split it in half.
        Binary::Maximum | Binary::Minimum => {
            let win = if op == Binary::Maximum {
                Binary::Gt
            } else {
                Binary::Lt
            };
            let share = |first: bool| -> Result<Tensor> {
                let (p, q) = if first { (a, b) } else { (b, a) };
                let w = p.binary(win, q)?;
                let tie = p.binary(Binary::Eq, q)?.mul_scalar(0.5)?;
                g.mul(&w.add(&tie)?)
            };
            Ok((want(0, &|| share(true))?, want(1, &|| share(false))?))
        }
        // d a^b = b a^(b-1), a^b ln a
        Binary::Pow => Ok((
            want(0, &|| {
                g.mul(&b.mul(&a.binary(Binary::Pow, &b.add_scalar(-1.0)?)?)?)
            })?,
            want(1, &|| g.mul(&y.mul(&a.ln()?)?))?,
        )),
        _ => unreachable!("comparisons were refused"),
    }
}
