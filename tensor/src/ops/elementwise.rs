//! Elementwise ops: unary maps, and binary ops with NumPy broadcasting.

use crate::dtype::Elem;
use crate::layout::{broadcast_shapes, for_each_indices};
use crate::tensor::check_same_dtype;
use crate::{with_real, Error, Result, Tensor};
use humain_kernels::par::{collect_block_ranges, collect_filled_pieces, collect_pieces, MIN_PIECE};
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
    /// ln(1 + e^x), computed without overflow.
    Softplus,
    /// x tanh(softplus(x)) (Misra 2019): NoMaD's U-Net activation.
    Mish,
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

/// ln(1 + e^x) without overflow: max(x, 0) + ln(1 + e^-|x|).
#[inline(always)]
pub fn softplus<T: Real>(x: T) -> T {
    x.max(T::zero()) + (T::one() + (-x.abs()).exp()).ln()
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
        Unary::Softplus => softplus(x),
        Unary::Mish => x * softplus(x).tanh(),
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
    let (z, one, c) = (T::zero(), T::one(), T::from_f64);
    let y = match u {
        Unary::Exp => vector_map(&x, T::vexp),
        Unary::Tanh => vector_map(&x, T::vtanh),
        Unary::GeluTanh => vector_map(&x, T::gelu_tanh),
        Unary::GeluErf => vector_map(&x, T::gelu_erf),
        // One closure per op, so the op's `match` is resolved before the loop rather than
        // per element, and each loop vectorises on its own.
        Unary::Relu => map(&x, |v| if v > z { v } else { z }),
        Unary::Step => map(&x, |v| if v > z { one } else { z }),
        Unary::Neg => map(&x, |v| -v),
        Unary::Square => map(&x, |v| v * v),
        Unary::Sqrt => map(&x, |v| v.sqrt()),
        Unary::Recip => map(&x, |v| one / v),
        Unary::Abs => map(&x, |v| v.abs()),
        // Through the vector exp: the scalar `exp` of a per-element loop was a tenth of a
        // ViNT training step (its MBConv blocks are SiLU throughout).
        Unary::Sigmoid => map(&exp_of_neg(&x), |e| one / (one + e)),
        Unary::Silu => zip_map(&x, &exp_of_neg(&x), |v, e| v / (one + e)),
        Unary::Mish => map(&x, |v| v * softplus(v).tanh()),
        Unary::AddScalar(a) => {
            let a = c(a);
            map(&x, |v| v + a)
        }
        Unary::MulScalar(a) => {
            let a = c(a);
            map(&x, |v| v * a)
        }
        Unary::Clamp(lo, hi) => {
            let (lo, hi) = (c(lo), c(hi));
            map(&x, |v| v.max(lo).min(hi))
        }
        other => map(&x, |v| unary_scalar(other, v)),
    };
    Tensor::from_vec(y, t.shape())
}

/// y = f(x) elementwise, into a fresh (not zero-filled) Vec, split across the pool when
/// large. Deterministic: each element is computed alone.
#[inline(always)]
fn map<T: Elem>(x: &[T], f: impl Fn(T) -> T + Sync) -> Vec<T> {
    collect_pieces(x.len(), MIN_PIECE, |start, out| {
        for (o, &v) in out.iter_mut().zip(&x[start..]) {
            o.write(f(v));
        }
    })
}

/// out = f(x, y) elementwise for two slices of one length, as [`map`].
#[inline(always)]
fn zip_map<T: Elem>(x: &[T], y: &[T], f: impl Fn(T, T) -> T + Sync) -> Vec<T> {
    debug_assert_eq!(x.len(), y.len());
    collect_pieces(x.len(), MIN_PIECE, |start, out| {
        let n = out.len();
        for ((o, &p), &q) in out
            .iter_mut()
            .zip(&x[start..start + n])
            .zip(&y[start..start + n])
        {
            o.write(f(p, q));
        }
    })
}

/// A slice kernel (`T::vexp` and kind) run piecewise across the pool. These kernels take a
/// `&mut [T]`, so the output is zero-filled first.
fn vector_map<T: Elem>(x: &[T], kernel: impl Fn(&[T], &mut [T]) + Sync) -> Vec<T> {
    collect_filled_pieces(x.len(), MIN_PIECE, T::zero(), |start, out| {
        kernel(&x[start..start + out.len()], out)
    })
}

/// The gradient of y = relu(x) from y alone: g where y > 0, else 0 (y > 0 exactly where
/// x > 0), in one pass. y and g have one shape.
pub fn relu_backward(y: &Tensor, g: &Tensor) -> Result<Tensor> {
    let dt = check_same_dtype("relu backward", y, g)?;
    if y.shape() != g.shape() {
        return Err(Error::shape(
            "relu backward",
            &[y.shape(), g.shape()],
            "the output and its gradient must have one shape",
        ));
    }
    with_real!(dt, "relu backward", T => {
        let (yv, gv) = (y.values::<T>("relu backward")?, g.values::<T>("relu backward")?);
        let z = T::zero();
        Tensor::from_vec(zip_map(&yv, &gv, |p, q| if p > z { q } else { z }), y.shape())
    })
}

/// exp(-x) elementwise, with the vector exp.
fn exp_of_neg<T: Elem>(x: &[T]) -> Vec<T> {
    vector_map(&map(x, |v| -v), T::vexp)
}

/// The gradient of y = silu(x) = x s(x), s the sigmoid, given x: g s (1 + x (1 - s)), in one
/// pass after one vector exp (the composed form took seven passes and a scalar exp).
pub fn silu_backward(x: &Tensor, g: &Tensor) -> Result<Tensor> {
    let dt = check_same_dtype("silu backward", x, g)?;
    if x.shape() != g.shape() {
        return Err(Error::shape(
            "silu backward",
            &[x.shape(), g.shape()],
            "the input and its gradient must have one shape",
        ));
    }
    with_real!(dt, "silu backward", T => {
        let (xv, gv) = (x.values::<T>("silu backward")?, g.values::<T>("silu backward")?);
        let e = exp_of_neg(&xv);
        let one = T::one();
        let out = collect_pieces(xv.len(), MIN_PIECE, |start, out| {
            let n = out.len();
            let (xs, es, gs) = (&xv[start..start + n], &e[start..start + n], &gv[start..start + n]);
            for (((o, &v), &e), &g) in out.iter_mut().zip(xs).zip(es).zip(gs) {
                let s = one / (one + e);
                o.write(g * s * (one + v * (one - s)));
            }
        });
        Tensor::from_vec(out, x.shape())
    })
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

/// Shape `small` broadcast to `shape` as a repeated block: `shape` ends with `small` (once
/// `small`'s leading 1s are dropped). Then element i of the result reads small's element
/// i % numel(small): a bias [D] under [N, D], a scalar under anything.
fn repeats(small: &[usize], shape: &[usize]) -> bool {
    let lead = small.iter().take_while(|&&d| d == 1).count();
    let core = &small[lead..];
    core.len() <= shape.len() && shape.ends_with(core)
}

/// f over contiguous a and b where each is either the output's shape or a repeated block
/// of it ([`repeats`]); None for other layouts.
#[inline(always)]
fn binary_blocks<T: Elem>(
    f: impl Fn(T, T) -> T + Sync,
    a: &Tensor,
    b: &Tensor,
    shape: &[usize],
) -> Option<Vec<T>> {
    let (x, y) = (a.contiguous_slice::<T>()?, b.contiguous_slice::<T>()?);
    let (full_a, full_b) = (a.shape() == shape, b.shape() == shape);
    if full_a && full_b {
        return Some(zip_map(x, y, f));
    }
    let n = crate::layout::numel(shape);
    if n == 0 {
        return None;
    }
    if full_a && repeats(b.shape(), shape) {
        return Some(map_repeated(x, y, n, f));
    }
    if full_b && repeats(a.shape(), shape) {
        return Some(map_repeated(y, x, n, |q, p| f(p, q)));
    }
    None
}

/// f(full[i], small[i mod len(small)]) over the n elements of `full`: a binary op whose
/// smaller operand repeats along the leading axes (a bias [D] under [N, D], a scalar).
fn map_repeated<T: Elem>(
    full: &[T],
    small: &[T],
    n: usize,
    f: impl Fn(T, T) -> T + Sync,
) -> Vec<T> {
    if let [q] = *small {
        return map(full, |p| f(p, q));
    }
    let ns = small.len();
    collect_block_ranges(n / ns, ns, pieces(n), |first, run| {
        let full = &full[first * ns..];
        for (o, fb) in run.chunks_exact_mut(ns).zip(full.chunks_exact(ns)) {
            for ((o, &p), &q) in o.iter_mut().zip(fb).zip(small) {
                o.write(f(p, q));
            }
        }
    })
}

/// The pool pieces for an n-element map, as [`for_each_piece`] picks them.
fn pieces(n: usize) -> usize {
    (n / MIN_PIECE).clamp(1, humain_kernels::gemm::available_threads())
}

fn binary_t<T: Elem>(op: Binary, a: &Tensor, b: &Tensor, shape: &[usize]) -> Result<Tensor> {
    let n = crate::layout::numel(shape);
    // Fast paths: contiguous operands, each the output's shape or a block it repeats. As in
    // `unary_t`, the common ops get their own loop.
    let fast = match op {
        Binary::Add => binary_blocks(|p: T, q: T| p + q, a, b, shape),
        Binary::Sub => binary_blocks(|p: T, q: T| p - q, a, b, shape),
        Binary::Mul => binary_blocks(|p: T, q: T| p * q, a, b, shape),
        Binary::Div => binary_blocks(|p: T, q: T| p / q, a, b, shape),
        _ => binary_blocks(|p: T, q: T| binary_scalar(op, p, q), a, b, shape),
    };
    if let Some(out) = fast {
        return Tensor::from_vec(out, shape);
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
