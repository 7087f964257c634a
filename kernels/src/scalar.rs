//! Plain generic kernels: the default bodies of [`crate::Real`]'s methods, the f64 path, and
//! the definition the SIMD f32 kernels are tested against.

use crate::Real;

pub fn map<T: Real>(x: &[T], y: &mut [T], f: impl Fn(T) -> T) {
    assert_eq!(x.len(), y.len());
    for (o, &v) in y.iter_mut().zip(x) {
        *o = f(v);
    }
}

/// erf(x) in f64 by its Taylor series near 0 and a continued fraction for erfc further out.
/// Both are accurate to about 1e-15, which f64 gradient checks of GELU need.
pub fn erf_f64(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    let ax = x.abs();
    let r = if ax < 2.5 {
        // erf(x) = 2/sqrt(pi) * sum_n (-1)^n x^(2n+1) / (n! (2n+1))
        let x2 = ax * ax;
        let mut term = ax;
        let mut sum = ax;
        let mut n = 0.0;
        while term.abs() > 1e-17 * sum.abs() {
            n += 1.0;
            term *= -x2 / n;
            sum += term / (2.0 * n + 1.0);
        }
        sum * std::f64::consts::FRAC_2_SQRT_PI
    } else if ax > 6.0 {
        1.0
    } else {
        // erfc(x) = exp(-x^2)/sqrt(pi) * 1/(x + 1/2/(x + 1/(x + 3/2/(x + ...)))), evaluated
        // bottom-up with enough terms for x >= 2.5.
        let mut f = ax;
        for k in (1..60).rev() {
            f = ax + (k as f64 / 2.0) / f;
        }
        1.0 - (-ax * ax).exp() / (f * std::f64::consts::PI.sqrt())
    };
    r.copysign(x)
}

const SQRT_2_OVER_PI: f64 = 0.797_884_560_802_865_4;
const GELU_C: f64 = 0.044_715;

pub fn gelu_tanh<T: Real>(x: &[T], y: &mut [T]) {
    let (k, c, half) = (
        T::from_f64(SQRT_2_OVER_PI),
        T::from_f64(GELU_C),
        T::from_f64(0.5),
    );
    map(x, y, |v| {
        half * v * (T::one() + (k * (v + c * v * v * v)).tanh())
    });
}

pub fn gelu_tanh_backward<T: Real>(x: &[T], dy: &[T], dx: &mut [T]) {
    assert!(x.len() == dy.len() && x.len() == dx.len());
    let (k, c, half) = (
        T::from_f64(SQRT_2_OVER_PI),
        T::from_f64(GELU_C),
        T::from_f64(0.5),
    );
    let three = T::from_f64(3.0);
    for i in 0..x.len() {
        let v = x[i];
        let t = (k * (v + c * v * v * v)).tanh();
        // d/dv [0.5 v (1 + t)] = 0.5 (1 + t) + 0.5 v (1 - t^2) k (1 + 3 c v^2)
        let d = half * (T::one() + t)
            + half * v * (T::one() - t * t) * k * (T::one() + three * c * v * v);
        dx[i] += dy[i] * d;
    }
}

pub fn gelu_erf<T: Real>(x: &[T], y: &mut [T]) {
    let (r, half) = (
        T::from_f64(std::f64::consts::FRAC_1_SQRT_2),
        T::from_f64(0.5),
    );
    map(x, y, |v| half * v * (T::one() + (v * r).erf()));
}

pub fn gelu_erf_backward<T: Real>(x: &[T], dy: &[T], dx: &mut [T]) {
    assert!(x.len() == dy.len() && x.len() == dx.len());
    let (r, half) = (
        T::from_f64(std::f64::consts::FRAC_1_SQRT_2),
        T::from_f64(0.5),
    );
    let inv_sqrt_2pi = T::from_f64(0.398_942_280_401_432_7);
    for i in 0..x.len() {
        let v = x[i];
        // d/dv [0.5 v (1 + erf(v/sqrt2))] = 0.5 (1 + erf(v/sqrt2)) + v * phi(v)
        let d = half * (T::one() + (v * r).erf()) + v * inv_sqrt_2pi * (-half * v * v).exp();
        dx[i] += dy[i] * d;
    }
}

pub fn softmax_rows<T: Real>(x: &[T], cols: usize, y: &mut [T]) {
    assert_eq!(x.len(), y.len());
    if cols == 0 {
        return;
    }
    for (xr, yr) in x.chunks_exact(cols).zip(y.chunks_exact_mut(cols)) {
        let m = max_of(xr);
        if m == T::neg_infinity() {
            // Every entry masked: define the row as all zeros rather than NaN.
            yr.iter_mut().for_each(|v| *v = T::zero());
            continue;
        }
        let mut s = T::zero();
        for (o, &v) in yr.iter_mut().zip(xr) {
            *o = (v - m).exp();
            s += *o;
        }
        let inv = T::one() / s;
        yr.iter_mut().for_each(|v| *v *= inv);
    }
}

pub fn softmax_rows_backward<T: Real>(y: &[T], dy: &[T], cols: usize, dx: &mut [T]) {
    assert!(y.len() == dy.len() && y.len() == dx.len());
    if cols == 0 {
        return;
    }
    for ((yr, gr), dr) in y
        .chunks_exact(cols)
        .zip(dy.chunks_exact(cols))
        .zip(dx.chunks_exact_mut(cols))
    {
        let s = dot(yr, gr);
        for i in 0..cols {
            dr[i] += yr[i] * (gr[i] - s);
        }
    }
}

pub fn layernorm_rows<T: Real>(
    x: &[T],
    cols: usize,
    eps: T,
    y: &mut [T],
    mean: &mut [T],
    rstd: &mut [T],
) {
    assert_eq!(x.len(), y.len());
    if cols == 0 {
        return;
    }
    let n = T::from_usize(cols);
    for (r, (xr, yr)) in x
        .chunks_exact(cols)
        .zip(y.chunks_exact_mut(cols))
        .enumerate()
    {
        let m = sum(xr) / n;
        let mut v = T::zero();
        for &a in xr {
            v += (a - m) * (a - m);
        }
        let rs = T::one() / (v / n + eps).sqrt();
        for (o, &a) in yr.iter_mut().zip(xr) {
            *o = (a - m) * rs;
        }
        mean[r] = m;
        rstd[r] = rs;
    }
}

pub fn layernorm_rows_backward<T: Real>(
    x: &[T],
    mean: &[T],
    rstd: &[T],
    dxhat: &[T],
    cols: usize,
    dx: &mut [T],
) {
    if cols == 0 {
        return;
    }
    let n = T::from_usize(cols);
    for (r, ((xr, gr), dr)) in x
        .chunks_exact(cols)
        .zip(dxhat.chunks_exact(cols))
        .zip(dx.chunks_exact_mut(cols))
        .enumerate()
    {
        let (m, rs) = (mean[r], rstd[r]);
        // term 1: mean of dxhat; term 2: mean of dxhat * xhat
        let mut g_mean = T::zero();
        let mut gx_mean = T::zero();
        for i in 0..cols {
            let xh = (xr[i] - m) * rs;
            g_mean += gr[i];
            gx_mean += gr[i] * xh;
        }
        g_mean /= n;
        gx_mean /= n;
        for i in 0..cols {
            let xh = (xr[i] - m) * rs;
            dr[i] += rs * (gr[i] - g_mean - xh * gx_mean);
        }
    }
}

/// Pairwise summation: error grows with log n, not n.
pub fn sum<T: Real>(x: &[T]) -> T {
    if x.len() <= 64 {
        let mut s = T::zero();
        for &v in x {
            s += v;
        }
        s
    } else {
        let (a, b) = x.split_at(x.len() / 2);
        sum(a) + sum(b)
    }
}

/// The largest element; NaN if any element is NaN; -inf for an empty slice.
pub fn max_of<T: Real>(x: &[T]) -> T {
    let mut m = T::neg_infinity();
    for &v in x {
        if v.is_nan() {
            return v;
        }
        if v > m {
            m = v;
        }
    }
    m
}

pub fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    assert_eq!(a.len(), b.len());
    let mut s = T::zero();
    for i in 0..a.len() {
        s += a[i] * b[i];
    }
    s
}
