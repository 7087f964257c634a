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
/// Both are accurate to about 1e-15 absolute (checked against 30-digit values in the tests),
/// which f64 gradient checks of GELU need.
///
/// The switch is at 1.5: the alternating series cancels more the further out it is summed
/// (it lost ~6e-15 near 2.5, where the switch used to be), while the continued fraction
/// with 100 terms is already converged to the last bit at 1.5.
pub fn erf_f64(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    let ax = x.abs();
    let r = if ax < ERF_SWITCH {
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
        // bottom-up with enough terms for x >= 1.5.
        let mut f = ax;
        for k in (1..100).rev() {
            f = ax + (k as f64 / 2.0) / f;
        }
        1.0 - (-ax * ax).exp() / (f * std::f64::consts::PI.sqrt())
    };
    r.copysign(x)
}

/// Where `erf_f64` changes from the series to the continued fraction.
const ERF_SWITCH: f64 = 1.5;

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

#[cfg(test)]
mod tests {
    use super::*;

    /// erf at points spanning both branches, from 30-digit arithmetic (mpmath).
    const ERF_TABLE: [(f64, f64); 13] = [
        (1e-10, 1.128_379_167_095_512_6e-10),
        (0.001, 0.001_128_378_790_969_236_4),
        (0.5, 0.520_499_877_813_046_5),
        (1.0, 0.842_700_792_949_714_9),
        (1.5, 0.966_105_146_475_310_7),
        (-1.5, -0.966_105_146_475_310_7),
        (2.0, 0.995_322_265_018_952_7),
        (2.5, 0.999_593_047_982_555),
        (3.0, 0.999_977_909_503_001_4),
        (4.0, 0.999_999_984_582_742_1),
        (5.0, 0.999_999_999_998_462_5),
        (5.9, 0.999_999_999_999_999_9),
        (7.0, 1.0),
    ];

    #[test]
    fn erf_f64_matches_known_values() {
        for (x, want) in ERF_TABLE {
            let got = erf_f64(x);
            assert!((got - want).abs() <= 1e-15, "erf({x}) = {got}, want {want}");
        }
        assert!(erf_f64(f64::NAN).is_nan());
        assert_eq!(erf_f64(f64::INFINITY), 1.0);
        assert_eq!(erf_f64(f64::NEG_INFINITY), -1.0);
        assert_eq!(erf_f64(-0.0).to_bits(), (-0.0f64).to_bits());
    }

    #[test]
    fn erf_f64_is_continuous_at_the_switches() {
        for s in [ERF_SWITCH, 2.5, 6.0] {
            let below = erf_f64(s - 1e-12);
            let above = erf_f64(s + 1e-12);
            // erf' <= 2/sqrt(pi), so the true difference is below 2.3e-12.
            assert!(
                (above - below).abs() <= 2.3e-12 + 2e-15,
                "{s}: {below} {above}"
            );
            assert!(above >= below, "{s}: not monotone: {below} {above}");
        }
    }

    #[test]
    fn erf_f64_is_odd_and_monotone() {
        let mut prev = -1.0;
        for i in -8000..=8000 {
            let x = i as f64 / 1000.0;
            let y = erf_f64(x);
            assert_eq!(y, -erf_f64(-x));
            assert!(y >= prev, "erf not monotone at {x}");
            prev = y;
        }
    }
}
