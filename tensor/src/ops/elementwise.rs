//! Elementwise ops: unary maps, and binary ops with NumPy broadcasting.

use crate::dtype::Elem;
use crate::layout::{broadcast_shapes, for_each_indices};
use crate::tensor::check_same_dtype;
use crate::{with_real, Error, Result, Tensor};
use humain_kernels::Real;

/// A one-input map. Variants with a number carry their constant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Unary {
    Neg,
    Exp,
    Ln,
    Sqrt,
    Tanh,
    Sigmoid,
    Relu,
    /// 1 where x > 0, else 0: ReLU's derivative.
    Step,
    GeluTanh,
    GeluErf,
    Silu,
    Abs,
    /// -1, 0 or 1.
    Sign,
    Square,
    Recip,
    Sin,
    Cos,
    AddScalar(f64),
    MulScalar(f64),
    /// x^p for a constant p.
    Powf(f64),
    Clamp(f64, f64),
}

#[inline(always)]
fn unary_scalar<T: Real>(u: Unary, x: T) -> T {
    let c = T::from_f64;
    match u {
        Unary::Neg => -x,
        Unary::Exp => x.exp(),
        Unary::Ln => x.ln(),
        Unary::Sqrt => x.sqrt(),
        Unary::Tanh => x.tanh(),
        Unary::Sigmoid => T::one() / (T::one() + (-x).exp()),
        Unary::Relu => {
            if x > T::zero() {
                x
            } else {
                T::zero()
            }
        }
        Unary::Step => {
            if x > T::zero() {
                T::one()
            } else {
                T::zero()
            }
        }
        Unary::GeluTanh | Unary::GeluErf => unreachable!("vector kernels handle GELU"),
        Unary::Silu => x / (T::one() + (-x).exp()),
        Unary::Abs => x.abs(),
        Unary::Sign => {
            if x > T::zero() {
                T::one()
            } else if x < T::zero() {
                -T::one()
            } else {
                T::zero()
            }
        }
        Unary::Square => x * x,
        Unary::Recip => T::one() / x,
        Unary::Sin => c(x.to_f64().sin()),
        Unary::Cos => c(x.to_f64().cos()),
        Unary::AddScalar(a) => x + c(a),
        Unary::MulScalar(a) => x * c(a),
        Unary::Powf(p) => x.powf(c(p)),
        Unary::Clamp(lo, hi) => x.max(c(lo)).min(c(hi)),
    }
}

fn unary_t<T: Elem>(u: Unary, t: &Tensor) -> Result<Tensor> {
    let x = t.values::<T>("unary")?;
    let mut y = vec![T::zero(); x.len()];
    match u {
        Unary::Exp => T::vexp(&x, &mut y),
        Unary::Tanh => T::vtanh(&x, &mut y),
        Unary::GeluTanh => T::gelu_tanh(&x, &mut y),
        Unary::GeluErf => T::gelu_erf(&x, &mut y),
        // One loop per common op, so the op's `match` is resolved before the loop rather
        // than per element (the loops then vectorise).
        Unary::Relu => map_into(&x, &mut y, op1(Unary::Relu)),
        Unary::Step => map_into(&x, &mut y, op1(Unary::Step)),
        Unary::Neg => map_into(&x, &mut y, op1(Unary::Neg)),
        Unary::Square => map_into(&x, &mut y, op1(Unary::Square)),
        Unary::Sqrt => map_into(&x, &mut y, op1(Unary::Sqrt)),
        Unary::Recip => map_into(&x, &mut y, op1(Unary::Recip)),
        Unary::AddScalar(a) => map_into(&x, &mut y, op1(Unary::AddScalar(a))),
        Unary::MulScalar(a) => map_into(&x, &mut y, op1(Unary::MulScalar(a))),
        other => map_into(&x, &mut y, op1(other)),
    }
    Tensor::from_vec(y, t.shape())
}

/// The scalar map of one fixed op.
#[inline(always)]
fn op1<T: Real>(u: Unary) -> impl Fn(T) -> T {
    move |v| unary_scalar(u, v)
}

#[inline(always)]
fn map_into<T: Copy>(x: &[T], y: &mut [T], f: impl Fn(T) -> T) {
    for (o, &v) in y.iter_mut().zip(x) {
        *o = f(v);
    }
}

impl Tensor {
    pub fn unary(&self, u: Unary) -> Result<Tensor> {
        with_real!(self.dtype(), "unary", T => unary_t::<T>(u, self))
    }
    pub fn neg(&self) -> Result<Tensor> {
        self.unary(Unary::Neg)
    }
    pub fn exp(&self) -> Result<Tensor> {
        self.unary(Unary::Exp)
    }
    pub fn ln(&self) -> Result<Tensor> {
        self.unary(Unary::Ln)
    }
    pub fn sqrt(&self) -> Result<Tensor> {
        self.unary(Unary::Sqrt)
    }
    pub fn tanh(&self) -> Result<Tensor> {
        self.unary(Unary::Tanh)
    }
    pub fn sigmoid(&self) -> Result<Tensor> {
        self.unary(Unary::Sigmoid)
    }
    pub fn relu(&self) -> Result<Tensor> {
        self.unary(Unary::Relu)
    }
    pub fn square(&self) -> Result<Tensor> {
        self.unary(Unary::Square)
    }
    pub fn abs(&self) -> Result<Tensor> {
        self.unary(Unary::Abs)
    }
    pub fn add_scalar(&self, a: f64) -> Result<Tensor> {
        self.unary(Unary::AddScalar(a))
    }
    pub fn mul_scalar(&self, a: f64) -> Result<Tensor> {
        self.unary(Unary::MulScalar(a))
    }
    pub fn powf(&self, p: f64) -> Result<Tensor> {
        self.unary(Unary::Powf(p))
    }
}

/// A two-input op. Comparisons give 1.0 / 0.0 in the inputs' dtype.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Maximum,
    Minimum,
    Pow,
    Eq,
    Ne,
    Gt,
    Ge,
    Lt,
    Le,
}

impl Binary {
    fn name(self) -> &'static str {
        match self {
            Binary::Add => "add",
            Binary::Sub => "sub",
            Binary::Mul => "mul",
            Binary::Div => "div",
            Binary::Maximum => "maximum",
            Binary::Minimum => "minimum",
            Binary::Pow => "pow",
            Binary::Eq => "eq",
            Binary::Ne => "ne",
            Binary::Gt => "gt",
            Binary::Ge => "ge",
            Binary::Lt => "lt",
            Binary::Le => "le",
        }
    }
}

#[inline]
fn binary_scalar<T: Real>(op: Binary, a: T, b: T) -> T {
    let flag = |c: bool| if c { T::one() } else { T::zero() };
    match op {
        Binary::Add => a + b,
        Binary::Sub => a - b,
        Binary::Mul => a * b,
        Binary::Div => a / b,
        Binary::Maximum => a.max(b),
        Binary::Minimum => a.min(b),
        Binary::Pow => a.powf(b),
        Binary::Eq => flag(a == b),
        Binary::Ne => flag(a != b),
        Binary::Gt => flag(a > b),
        Binary::Ge => flag(a >= b),
        Binary::Lt => flag(a < b),
        Binary::Le => flag(a <= b),
    }
}

#[inline(always)]
fn zip_map<T: Copy>(x: &[T], y: &[T], f: impl Fn(T, T) -> T) -> Vec<T> {
    x.iter().zip(y).map(|(&p, &q)| f(p, q)).collect()
}

fn binary_t<T: Elem>(op: Binary, a: &Tensor, b: &Tensor, shape: &[usize]) -> Result<Tensor> {
    let n = crate::layout::numel(shape);
    // Fast path: both contiguous with the output's shape.
    if let (Some(x), Some(y)) = (a.contiguous_slice::<T>(), b.contiguous_slice::<T>()) {
        if a.shape() == shape && b.shape() == shape {
            // As in `unary_t`: the common ops get their own loop.
            let out = match op {
                Binary::Add => zip_map(x, y, |p, q| p + q),
                Binary::Sub => zip_map(x, y, |p, q| p - q),
                Binary::Mul => zip_map(x, y, |p, q| p * q),
                Binary::Div => zip_map(x, y, |p, q| p / q),
                _ => zip_map(x, y, |p, q| binary_scalar(op, p, q)),
            };
            return Tensor::from_vec(out, shape);
        }
    }
    let (la, lb) = (a.layout().expand(shape)?, b.layout().expand(shape)?);
    let (sa, sb) = (
        T::slice(a.storage()).expect("dtype checked"),
        T::slice(b.storage()).expect("dtype checked"),
    );
    let mut out = Vec::with_capacity(n);
    for_each_indices([&la, &lb], |[i, j]| {
        out.push(binary_scalar(op, sa[i], sb[j]))
    });
    Tensor::from_vec(out, shape)
}

impl Tensor {
    pub fn binary(&self, op: Binary, other: &Tensor) -> Result<Tensor> {
        let dt = check_same_dtype(op.name(), self, other)?;
        let shape = broadcast_shapes(op.name(), self.shape(), other.shape())?;
        with_real!(dt, op.name(), T => binary_t::<T>(op, self, other, &shape))
    }
    pub fn add(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(Binary::Add, o)
    }
    pub fn sub(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(Binary::Sub, o)
    }
    pub fn mul(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(Binary::Mul, o)
    }
    pub fn div(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(Binary::Div, o)
    }
    pub fn maximum(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(Binary::Maximum, o)
    }
    pub fn minimum(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(Binary::Minimum, o)
    }

    /// cond ? a : b elementwise, all three broadcast together; `cond` is nonzero for true.
    pub fn where_cond(cond: &Tensor, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        let dt = check_same_dtype("where", a, b)?;
        let s1 = broadcast_shapes("where", cond.shape(), a.shape())?;
        let shape = broadcast_shapes("where", &s1, b.shape())?;
        let c = cond.to_dtype(dt);
        with_real!(dt, "where", T => {
            let (lc, la, lb) = (c.layout().expand(&shape)?, a.layout().expand(&shape)?, b.layout().expand(&shape)?);
            let (sc, sa, sb) = (T::slice(c.storage()).unwrap(), T::slice(a.storage()).unwrap(), T::slice(b.storage()).unwrap());
            let mut out = Vec::with_capacity(crate::layout::numel(&shape));
            for_each_indices([&lc, &la, &lb], |[i, j, k]| out.push(if sc[i] != T::zero() { sa[j] } else { sb[k] }));
            Tensor::from_vec(out, &shape)
        })
    }

    /// Replaces elements where `mask` (broadcast to self's shape) is nonzero by `value`.
    pub fn masked_fill(&self, mask: &Tensor, value: f64) -> Result<Tensor> {
        let shape = broadcast_shapes("masked_fill", self.shape(), mask.shape())?;
        if shape != self.shape() {
            return Err(Error::shape(
                "masked_fill",
                &[self.shape(), mask.shape()],
                "the mask must broadcast to the tensor",
            ));
        }
        let fill = Tensor::scalar(value, self.dtype());
        Tensor::where_cond(mask, &fill, self)
    }
}
