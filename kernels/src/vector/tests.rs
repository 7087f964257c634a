//! Every vector kernel on every SIMD path this CPU has, against f64 references built from
//! the definitions in `crate::scalar` (or the exact max, for `max`).
//!
//! Error bounds are stated per kernel below. For the GELU family the bound also allows the
//! result to be the exact function at an input perturbed by `delta` relative (the kernels
//! round intermediate arguments such as u = k (v + c v^3), which moves the result by the
//! function's sensitivity there, not by a fixed number of ulp).
//!
//! `cargo test -p humain-kernels accuracy_report -- --nocapture` prints the measured maxima.

use super::*;
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_imports))]
use crate::dispatch::detected;
use proptest::prelude::*;

/// The SIMD paths to test: every one this CPU has.
fn simd_isas() -> Vec<Isa> {
    Isa::ALL
        .into_iter()
        .filter(|&i| i != Isa::Scalar && i.available())
        .collect()
}

/// 2^-140 ~ 7e-43: absolute slack for results in the subnormal range.
const TINY: f64 = 7.174648137343064e-43;

const SPECIALS: [f32; 32] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::NAN,
    f32::MIN_POSITIVE,
    -f32::MIN_POSITIVE,
    1e-40,
    -1e-45,
    f32::MAX,
    f32::MIN,
    f32::EPSILON,
    88.72,
    88.73,
    89.5,
    -87.33,
    -103.9,
    -104.5,
    0.625,
    -0.625,
    0.624_999_9,
    std::f32::consts::FRAC_1_SQRT_2,
    std::f32::consts::SQRT_2,
    -std::f32::consts::SQRT_2,
    10.1,
    14.28,
    -14.5,
    -9.5,
    44.0,
    1e20,
];

/// Unit in the last place of the f32 nearest to `r` (2^-149 in the subnormal range).
fn ulp_of(r: f64) -> f64 {
    let a = (r.abs() as f32).min(f32::MAX);
    if a < f32::MIN_POSITIVE {
        return f32::from_bits(1) as f64;
    }
    let e = f32::from_bits(a.to_bits() & 0x7f80_0000) as f64;
    e * f32::EPSILON as f64
}

/// Error allowed around an f64 reference value.
#[derive(Clone, Copy, Debug)]
struct Tol {
    /// ulp of the reference.
    ulps: f64,
    /// Absolute slack (for results that are meaningless below some level).
    abs: f64,
    /// Relative input perturbation the result may reflect (see the module comment).
    delta: f64,
}

/// How a result compares with its reference: Ok(err / allowed) or a message.
fn judge(got: f32, want: f64, allowed: f64) -> Result<f64, String> {
    let w32 = want as f32;
    if want.is_nan() || w32.is_infinite() {
        let same = (want.is_nan() && got.is_nan()) || got == w32;
        return if same {
            Ok(0.0)
        } else {
            Err(format!("got {got:e}, want {want:e}"))
        };
    }
    if !got.is_finite() {
        return Err(format!("got {got:e}, want {want:e}"));
    }
    let err = (got as f64 - want).abs();
    if err <= allowed {
        Ok(if allowed > 0.0 { err / allowed } else { 0.0 })
    } else {
        Err(format!(
            "got {got:e}, want {want:e}: err {err:e} > allowed {allowed:e} ({:.2} ulp)",
            err / ulp_of(want)
        ))
    }
}

/// f's change when x moves by delta relative.
fn sensitivity(f: &dyn Fn(f64) -> f64, x: f64, delta: f64) -> f64 {
    if delta == 0.0 {
        return 0.0;
    }
    let y = f(x);
    let a = (f(x * (1.0 + delta)) - y).abs();
    let b = (f(x * (1.0 - delta)) - y).abs();
    let s = a.max(b);
    if s.is_nan() {
        0.0
    } else {
        s
    }
}

/// An elementwise kernel, its f64 reference and bound.
struct Unary {
    name: &'static str,
    kernel: fn(Isa, &[f32], &mut [f32]),
    reference: fn(f64) -> f64,
    tol: Tol,
}

// The f64 references. The definitions in `scalar` written in f64 lose every digit in the
// left tails (1 + tanh u and 1 + erf z cancel), so the references are the algebraically
// identical stable forms; `references_match_definitions` ties them to the definitions where
// those are accurate.

const K: f64 = 0.797_884_560_802_865_4; // sqrt(2/pi)
const C: f64 = 0.044_715;

/// gelu_tanh = 0.5 v (1 + tanh u) = v / (1 + e^{-2u}).
fn gelu_tanh_ref(v: f64) -> f64 {
    let u = K * (v + C * v * v * v);
    v / (1.0 + (-2.0 * u).exp())
}
/// d/dv = s (1 + 2 v e s u'), s = 1 / (1 + e), e = e^{-2u}.
fn gelu_tanh_grad_ref(v: f64) -> f64 {
    let u = K * (v + C * v * v * v);
    if -2.0 * u > 700.0 {
        return 0.0; // below e^-700 (and f64 e would overflow)
    }
    let e = (-2.0 * u).exp();
    let s = 1.0 / (1.0 + e);
    s * (1.0 + 2.0 * v * e * s * K * (1.0 + 3.0 * C * v * v))
}
fn gelu_erf_ref(v: f64) -> f64 {
    v * normal_cdf_ref(v)
}
fn gelu_erf_grad_ref(v: f64) -> f64 {
    normal_cdf_ref(v) + v * (-0.5 * v * v).exp() / (2.0 * std::f64::consts::PI).sqrt()
}
/// Phi(v) = erfc(-v/sqrt2)/2, with erfc from its continued fraction in the left tail.
fn normal_cdf_ref(v: f64) -> f64 {
    if v < -3.0 {
        // erfc(x) = e^{-x^2}/sqrt(pi) / (x + (1/2)/(x + 1/(x + (3/2)/(x + ...)))), x = -v/sqrt2
        let x = -v * std::f64::consts::FRAC_1_SQRT_2;
        let mut f = x;
        for k in (1..300).rev() {
            f = x + (k as f64 / 2.0) / f;
        }
        0.5 * (-x * x).exp() / (f * std::f64::consts::PI.sqrt())
    } else {
        0.5 * (1.0 + scalar::erf_f64(v * std::f64::consts::FRAC_1_SQRT_2))
    }
}

#[test]
fn references_match_definitions() {
    for i in -500..=500 {
        let v = i as f64 / 100.0;
        let one = |f: fn(&[f64], &mut [f64])| {
            let mut y = [0.0];
            f(&[v], &mut y);
            y[0]
        };
        let grad = |f: fn(&[f64], &[f64], &mut [f64])| {
            let mut d = [0.0];
            f(&[v], &[1.0], &mut d);
            d[0]
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
        assert!(close(gelu_tanh_ref(v), one(scalar::gelu_tanh)), "{v}");
        assert!(close(gelu_erf_ref(v), one(scalar::gelu_erf)), "{v}");
        assert!(
            close(gelu_tanh_grad_ref(v), grad(scalar::gelu_tanh_backward)),
            "{v}"
        );
        assert!(
            close(gelu_erf_grad_ref(v), grad(scalar::gelu_erf_backward)),
            "{v}"
        );
    }
    // The tail formula of Phi joins the erf_f64 one.
    let v = -3.0 - 1e-12;
    let a = normal_cdf_ref(v);
    let b = 0.5 * (1.0 + scalar::erf_f64(v * std::f64::consts::FRAC_1_SQRT_2));
    assert!((a / b - 1.0).abs() < 1e-12, "{a} {b}");
}

fn normal_cdf_with(isa: Isa, x: &[f32], y: &mut [f32]) {
    dispatch!(isa, normal_cdf(x, y), {
        for (o, &v) in y.iter_mut().zip(x) {
            *o = normal_cdf_ref(v as f64) as f32;
        }
    })
}

/// The stated bounds. exp/tanh/erf are pure ulp bounds; the GELU forms may also reflect a
/// 2^-21 relative perturbation of v.
fn unaries() -> Vec<Unary> {
    let pure = |ulps| Tol {
        ulps,
        abs: 0.0,
        delta: 0.0,
    };
    // GELU results deep in the subnormal range carry |v| times the rounding of a subnormal
    // sigmoid / Phi, hence a tiny absolute slack.
    let gelu = Tol {
        ulps: 4.0,
        abs: TINY,
        delta: 2f64.powi(-21),
    };
    vec![
        Unary {
            name: "exp",
            kernel: exp_f32_with,
            reference: f64::exp,
            tol: pure(2.0),
        },
        Unary {
            name: "tanh",
            kernel: tanh_f32_with,
            reference: f64::tanh,
            tol: pure(3.0),
        },
        Unary {
            name: "erf",
            kernel: erf_f32_with,
            reference: scalar::erf_f64,
            tol: pure(3.0),
        },
        Unary {
            name: "normal_cdf",
            kernel: normal_cdf_with,
            reference: normal_cdf_ref,
            tol: Tol {
                ulps: 4.0,
                abs: 0.0,
                delta: 2f64.powi(-22),
            },
        },
        Unary {
            name: "gelu_tanh",
            kernel: gelu_tanh_f32_with,
            reference: gelu_tanh_ref,
            tol: gelu,
        },
        Unary {
            name: "gelu_erf",
            kernel: gelu_erf_f32_with,
            reference: gelu_erf_ref,
            tol: gelu,
        },
    ]
}

/// Worst err/allowed over x, or the first failure.
fn check_unary(u: &Unary, isa: Isa, x: &[f32]) -> Result<f64, String> {
    let mut y = vec![f32::NAN; x.len()];
    (u.kernel)(isa, x, &mut y);
    let mut worst = 0.0f64;
    for (&v, &g) in x.iter().zip(&y) {
        let want = (u.reference)(v as f64);
        let allowed = u.tol.ulps * ulp_of(want)
            + u.tol.abs
            + sensitivity(&u.reference, v as f64, u.tol.delta);
        let r = judge(g, want, allowed)
            .map_err(|e| format!("{} [{}] at x = {v:e}: {e}", u.name, isa.name()))?;
        worst = worst.max(r);
    }
    Ok(worst)
}

/// A backward kernel: dx += dy * f'(x).
struct Grad {
    name: &'static str,
    kernel: fn(Isa, &[f32], &[f32], &mut [f32]),
    derivative: fn(f64) -> f64,
    tol: Tol,
}

fn grads() -> Vec<Grad> {
    let tol = Tol {
        ulps: 4.0,
        abs: TINY,
        delta: 2f64.powi(-21),
    };
    vec![
        Grad {
            name: "gelu_tanh_backward",
            kernel: gelu_tanh_backward_f32_with,
            derivative: gelu_tanh_grad_ref,
            tol,
        },
        Grad {
            name: "gelu_erf_backward",
            kernel: gelu_erf_backward_f32_with,
            derivative: gelu_erf_grad_ref,
            tol,
        },
    ]
}

fn check_grad(g: &Grad, isa: Isa, x: &[f32], dy: &[f32], dx0: &[f32]) -> Result<f64, String> {
    let mut dx = dx0.to_vec();
    (g.kernel)(isa, x, dy, &mut dx);
    let mut worst = 0.0f64;
    for i in 0..x.len() {
        let v = x[i] as f64;
        let d = (g.derivative)(v);
        if x[i].is_infinite() || !dy[i].is_finite() || !dx0[i].is_finite() {
            // At +-inf the definition gives NaN and the kernels the limit; not compared.
            continue;
        }
        let want = dx0[i] as f64 + dy[i] as f64 * d;
        let d_allowed =
            g.tol.ulps * ulp_of(d) + g.tol.abs + sensitivity(&g.derivative, v, g.tol.delta);
        let allowed = 2.0 * ulp_of(dx0[i].abs() as f64 + (dy[i] as f64 * d).abs())
            + (dy[i] as f64).abs() * d_allowed;
        let r = judge(dx[i], want, allowed)
            .map_err(|e| format!("{} [{}] at x = {v:e}: {e}", g.name, isa.name()))?;
        worst = worst.max(r);
    }
    Ok(worst)
}

// ---------------------------------------------------------------------------------------
// Row kernels and reductions: f64 references, bounds relative to the natural scale.

const EPS: f64 = f32::EPSILON as f64 / 2.0; // unit roundoff 2^-24

/// sum: |err| <= 16 u sum|x| (independent of n).
fn check_sum(isa: Isa, x: &[f32]) -> Result<f64, String> {
    let got = sum_f32_with(isa, x);
    let want: f64 = x.iter().map(|&v| v as f64).sum();
    let scale: f64 = x.iter().map(|&v| (v as f64).abs()).sum();
    judge(got, want, 16.0 * EPS * scale + ulp_of(want))
        .map_err(|e| format!("sum [{}] n = {}: {e}", isa.name(), x.len()))
}

/// dot: |err| <= 16 u sum|a b|.
fn check_dot(isa: Isa, a: &[f32], b: &[f32]) -> Result<f64, String> {
    let got = dot_f32_with(isa, a, b);
    let want: f64 = a.iter().zip(b).map(|(&x, &y)| x as f64 * y as f64).sum();
    let scale: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 * y as f64).abs())
        .sum();
    judge(got, want, 16.0 * EPS * scale + ulp_of(want))
        .map_err(|e| format!("dot [{}] n = {}: {e}", isa.name(), a.len()))
}

/// max: exactly the definition, the same NaN bits included.
fn check_max(isa: Isa, x: &[f32]) -> Result<(), String> {
    let (got, want) = (max_f32_with(isa, x), scalar::max_of(x));
    if got.to_bits() == want.to_bits() || (got == want) {
        Ok(())
    } else {
        Err(format!(
            "max [{}] n = {}: got {got:e}, want {want:e}",
            isa.name(),
            x.len()
        ))
    }
}

fn softmax_ref(x: &[f32]) -> Vec<f64> {
    let m = x.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64));
    if m == f64::NEG_INFINITY {
        return vec![0.0; x.len()];
    }
    let e: Vec<f64> = x.iter().map(|&v| (v as f64 - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

/// softmax: |err_i| <= (8 u + 2 u |x_i - max| + 2 u cols / LANES) y_i + 2^-140. The
/// |x_i - max| term is the rounding of the exp argument (the definition has it too).
fn check_softmax(isa: Isa, x: &[f32], cols: usize) -> Result<f64, String> {
    let mut y = vec![f32::NAN; x.len()];
    softmax_rows_f32_with(isa, x, cols, &mut y);
    let mut worst = 0.0f64;
    for (xr, yr) in x.chunks_exact(cols).zip(y.chunks_exact(cols)) {
        let want = softmax_ref(xr);
        let m = xr.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)) as f64;
        for i in 0..cols {
            let shift = if want[i] == 0.0 {
                0.0
            } else {
                (xr[i] as f64 - m).abs()
            };
            let rel = 8.0 * EPS + 2.0 * EPS * shift + 2.0 * EPS * cols as f64 / 8.0;
            let r = judge(yr[i], want[i], rel * want[i] + 2f64.powi(-140))
                .map_err(|e| format!("softmax [{}] cols {cols} i {i}: {e}", isa.name()))?;
            worst = worst.max(r);
        }
    }
    Ok(worst)
}

/// softmax backward: |err_i| <= 16 u (|dx0_i| + y_i (|dy_i| + sum_j |y_j dy_j|)).
fn check_softmax_backward(
    isa: Isa,
    y: &[f32],
    dy: &[f32],
    dx0: &[f32],
    cols: usize,
) -> Result<f64, String> {
    let mut dx = dx0.to_vec();
    softmax_rows_backward_f32_with(isa, y, dy, cols, &mut dx);
    let mut worst = 0.0f64;
    for r in 0..y.len() / cols {
        let row = r * cols..(r + 1) * cols;
        let (yr, gr) = (&y[row.clone()], &dy[row.clone()]);
        let s: f64 = yr.iter().zip(gr).map(|(&a, &b)| a as f64 * b as f64).sum();
        let sa: f64 = yr
            .iter()
            .zip(gr)
            .map(|(&a, &b)| (a as f64 * b as f64).abs())
            .sum();
        for i in row {
            let (yi, gi) = (y[i] as f64, dy[i] as f64);
            let want = dx0[i] as f64 + yi * (gi - s);
            let scale = (dx0[i] as f64).abs() + yi.abs() * (gi.abs() + sa);
            let r = judge(dx[i], want, 16.0 * EPS * scale + 2f64.powi(-140))
                .map_err(|e| format!("softmax_backward [{}] cols {cols} i {i}: {e}", isa.name()))?;
            worst = worst.max(r);
        }
    }
    Ok(worst)
}

/// layer norm, with M = max|x| and u = 2^-24: the mean within 17 u M (blocked sum, then
/// the division); rstd within rs (16 u + (17 u M rs)^2 / 2) (rounding of the squared
/// deviations, plus the shift of the variance by the mean's error squared); y within
/// 16 u |y| + 17 u M rs + |y| drstd/rstd.
fn check_layernorm(isa: Isa, x: &[f32], cols: usize, eps: f32) -> Result<f64, String> {
    let rows = x.len() / cols;
    let (mut y, mut mean, mut rstd) = (vec![f32::NAN; x.len()], vec![0.0; rows], vec![0.0; rows]);
    layernorm_rows_f32_with(isa, x, cols, eps, &mut y, &mut mean, &mut rstd);
    let mut worst = 0.0f64;
    for r in 0..rows {
        let xr = &x[r * cols..(r + 1) * cols];
        let n = cols as f64;
        let m = xr.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = xr.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n;
        let rs = 1.0 / (var + eps as f64).sqrt();
        let big = xr.iter().fold(0.0f64, |a, &v| a.max((v as f64).abs()));
        let ctx = |what: &str, e: String| format!("layernorm {what} [{}] row {r}: {e}", isa.name());
        let dm = 17.0 * EPS * big;
        worst = worst.max(judge(mean[r], m, dm + 2f64.powi(-140)).map_err(|e| ctx("mean", e))?);
        let rs_rel = 16.0 * EPS + 0.5 * (dm * rs).powi(2);
        worst = worst.max(judge(rstd[r], rs, rs_rel * rs).map_err(|e| ctx("rstd", e))?);
        for i in 0..cols {
            let want = (xr[i] as f64 - m) * rs;
            let tol = 16.0 * EPS * want.abs() + dm * rs + want.abs() * rs_rel;
            worst = worst.max(judge(y[r * cols + i], want, tol).map_err(|e| ctx("y", e))?);
        }
    }
    Ok(worst)
}

/// layer norm backward: |err_i| <= 16 u (|dx0_i| + rs (|g_i| + mean|g| + |xh_i| mean|g xh|))
/// with mean and rstd taken as given (they are inputs).
fn check_layernorm_backward(
    isa: Isa,
    x: &[f32],
    mean: &[f32],
    rstd: &[f32],
    g: &[f32],
    dx0: &[f32],
    cols: usize,
) -> Result<f64, String> {
    let mut dx = dx0.to_vec();
    layernorm_rows_backward_f32_with(isa, x, mean, rstd, g, cols, &mut dx);
    let mut worst = 0.0f64;
    let n = cols as f64;
    for r in 0..x.len() / cols {
        let (m, rs) = (mean[r] as f64, rstd[r] as f64);
        let row = r * cols..(r + 1) * cols;
        let xh: Vec<f64> = x[row.clone()]
            .iter()
            .map(|&v| (v as f64 - m) * rs)
            .collect();
        let gr: Vec<f64> = g[row.clone()].iter().map(|&v| v as f64).collect();
        let gm = gr.iter().sum::<f64>() / n;
        let gxm = gr.iter().zip(&xh).map(|(a, b)| a * b).sum::<f64>() / n;
        let gma = gr.iter().map(|a| a.abs()).sum::<f64>() / n;
        let gxma = gr.iter().zip(&xh).map(|(a, b)| (a * b).abs()).sum::<f64>() / n;
        for (j, i) in row.enumerate() {
            let want = dx0[i] as f64 + rs * (gr[j] - gm - xh[j] * gxm);
            let scale = (dx0[i] as f64).abs() + rs * (gr[j].abs() + gma + xh[j].abs() * gxma);
            let r = judge(dx[i], want, 16.0 * EPS * scale + 2f64.powi(-140)).map_err(|e| {
                format!("layernorm_backward [{}] cols {cols} i {i}: {e}", isa.name())
            })?;
            worst = worst.max(r);
        }
    }
    Ok(worst)
}

// ---------------------------------------------------------------------------------------
// Inputs

/// A small deterministic generator (xorshift64*) for the sweeps.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
    fn vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }
}

/// Lengths around every vector and block boundary.
const LENGTHS: [usize; 24] = [
    0, 1, 2, 3, 7, 8, 9, 15, 16, 17, 31, 33, 63, 64, 65, 127, 511, 512, 513, 1021, 1024, 1025,
    2049, 3001,
];

fn value() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -1.0f32..1.0,
        4 => -10.0f32..10.0,
        2 => -120.0f32..120.0,
        1 => -1e6f32..1e6,
        1 => any::<u32>().prop_map(f32::from_bits),
        1 => prop::sample::select(SPECIALS.to_vec()),
    ]
}

fn finite_value() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -1.0f32..1.0,
        4 => -10.0f32..10.0,
        1 => -1e4f32..1e4,
        1 => -1e-30f32..1e-30,
    ]
}

/// Dense grid over [lo, hi] plus the specials.
fn grid(lo: f32, hi: f32, n: usize) -> Vec<f32> {
    let mut v: Vec<f32> = (0..=n)
        .map(|i| lo + (hi - lo) * i as f32 / n as f32)
        .collect();
    v.extend_from_slice(&SPECIALS);
    v.extend(SPECIALS.iter().map(|s| -s));
    v
}

// ---------------------------------------------------------------------------------------
// Tests

#[test]
fn a_simd_path_is_tested() {
    // On a CPU without AVX2 every test below would compare nothing; say so loudly.
    if simd_isas().is_empty() {
        eprintln!("WARNING: no SIMD path on this CPU; vector tests only cover dispatch");
    }
}

#[test]
fn accuracy_report() {
    // Dense sweeps over each function's interesting range (and all specials); asserts the
    // stated bounds and prints the worst error as a fraction of the bound.
    let ranges: [(&str, f32, f32); 6] = [
        ("exp", -105.0, 90.0),
        ("tanh", -12.0, 12.0),
        ("erf", -6.0, 6.0),
        ("normal_cdf", -16.0, 10.0),
        ("gelu_tanh", -16.0, 16.0),
        ("gelu_erf", -16.0, 16.0),
    ];
    for isa in simd_isas() {
        for u in unaries() {
            let &(_, lo, hi) = ranges.iter().find(|r| r.0 == u.name).unwrap();
            let x = grid(lo, hi, 200_000);
            let w = check_unary(&u, isa, &x).unwrap();
            println!(
                "{:>22} [{:>6}] worst err = {w:.3} of bound {:?}",
                u.name,
                isa.name(),
                u.tol
            );
        }
        for g in grads() {
            let x = grid(-16.0, 16.0, 100_000);
            let dy = vec![1.0; x.len()];
            let dx0 = vec![0.0; x.len()];
            let w = check_grad(&g, isa, &x, &dy, &dx0).unwrap();
            println!(
                "{:>22} [{:>6}] worst err = {w:.3} of bound {:?}",
                g.name,
                isa.name(),
                g.tol
            );
        }
    }
}

#[test]
fn special_values() {
    for isa in simd_isas() {
        let mut y = [0.0f32; 5];
        let x = [f32::NEG_INFINITY, f32::INFINITY, f32::NAN, -0.0, 0.0];
        exp_f32_with(isa, &x, &mut y);
        assert_eq!(y[..2], [0.0, f32::INFINITY]);
        assert!(y[2].is_nan() && y[3] == 1.0 && y[4] == 1.0);
        tanh_f32_with(isa, &x, &mut y);
        assert_eq!(y[..2], [-1.0, 1.0]);
        assert!(y[2].is_nan() && y[3].to_bits() == (-0.0f32).to_bits() && y[4] == 0.0);
        erf_f32_with(isa, &x, &mut y);
        assert_eq!(y[..2], [-1.0, 1.0]);
        assert!(y[2].is_nan() && y[3].to_bits() == (-0.0f32).to_bits() && y[4] == 0.0);
        gelu_tanh_f32_with(isa, &x, &mut y);
        assert!(y[0].is_nan() && y[1] == f32::INFINITY && y[2].is_nan() && y[4] == 0.0);
        gelu_erf_f32_with(isa, &x, &mut y);
        assert!(y[0].is_nan() && y[1] == f32::INFINITY && y[2].is_nan() && y[4] == 0.0);
        // exp saturates exactly where f32 does.
        let mut z = [0.0f32; 2];
        exp_f32_with(isa, &[88.72283, 88.72284], &mut z);
        assert!(z[0].is_finite() && z[1].is_infinite(), "{z:?}");
    }
}

#[test]
fn elementwise_all_lengths() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for isa in simd_isas() {
        for &n in &LENGTHS {
            let x = rng.vec(n, -12.0, 12.0);
            for u in unaries() {
                check_unary(&u, isa, &x).unwrap();
            }
            let dy = rng.vec(n, -2.0, 2.0);
            let dx0 = rng.vec(n, -1.0, 1.0);
            for g in grads() {
                check_grad(&g, isa, &x, &dy, &dx0).unwrap();
            }
        }
    }
}

#[test]
fn reductions_all_lengths() {
    let mut rng = Rng(12345);
    for isa in simd_isas() {
        for &n in &LENGTHS {
            let a = rng.vec(n, -3.0, 3.0);
            let b = rng.vec(n, -3.0, 3.0);
            check_sum(isa, &a).unwrap();
            check_dot(isa, &a, &b).unwrap();
            check_max(isa, &a).unwrap();
            // A NaN anywhere, including in the tail, comes out (the first one, as defined).
            for pos in [0, n / 2, n.saturating_sub(1)] {
                if n > 0 {
                    let mut c = a.clone();
                    c[pos] = f32::from_bits(0x7fc0_0001);
                    check_max(isa, &c).unwrap();
                    assert!(max_f32_with(isa, &c).is_nan());
                }
            }
        }
    }
}

#[test]
fn sum_error_does_not_grow_with_n() {
    // 0.1 a million times: a single f32 accumulator is off by ~1e-2 relative; blocked
    // summation keeps the error near one block's.
    for isa in simd_isas() {
        for n in [1_000, 100_000, 1_000_000] {
            let x = vec![0.1f32; n];
            let want = 0.1f32 as f64 * n as f64;
            let rel = ((sum_f32_with(isa, &x) as f64 - want) / want).abs();
            assert!(rel < 4e-7, "[{}] n = {n}: rel err {rel:e}", isa.name());
            let rel =
                ((dot_f32_with(isa, &x, &x) as f64 - want * 0.1f32 as f64) / (want * 0.1)).abs();
            assert!(rel < 4e-7, "[{}] dot n = {n}: rel err {rel:e}", isa.name());
        }
    }
}

#[test]
fn softmax_masked_and_rows() {
    let mut rng = Rng(777);
    for isa in simd_isas() {
        for cols in [1, 3, 8, 16, 17, 100, 1000] {
            let rows = 3;
            let mut x = rng.vec(rows * cols, -20.0, 20.0);
            // Row 1 fully masked, row 2 masked except one entry (or two).
            x[cols..2 * cols].fill(f32::NEG_INFINITY);
            x[2 * cols..3 * cols].fill(f32::NEG_INFINITY);
            x[2 * cols + cols / 2] = 5.0;
            check_softmax(isa, &x, cols).unwrap();
            let mut y = vec![f32::NAN; x.len()];
            softmax_rows_f32_with(isa, &x, cols, &mut y);
            assert!(y[cols..2 * cols].iter().all(|&v| v == 0.0));
            assert_eq!(y[2 * cols + cols / 2], 1.0);
            let s: f32 = y[..cols].iter().sum();
            assert!((s - 1.0).abs() < 1e-5, "row sum {s}");
        }
        // cols = 0 and a ragged remainder are left alone, as in the definition.
        let mut y = vec![7.0; 5];
        softmax_rows_f32_with(isa, &[1.0; 5], 0, &mut y);
        softmax_rows_f32_with(isa, &[1.0; 5], 2, &mut y);
        assert_eq!(y[4], 7.0);
        // A NaN poisons its row only.
        let mut y = vec![0.0; 6];
        softmax_rows_f32_with(isa, &[1.0, f32::NAN, 2.0, 1.0, 2.0, 3.0], 3, &mut y);
        assert!(y[..3].iter().all(|v| v.is_nan()) && y[3..].iter().all(|v| v.is_finite()));
    }
}

#[test]
fn layernorm_constant_and_offset_rows() {
    for isa in simd_isas() {
        for cols in [1, 5, 16, 33, 768] {
            for c in [0.0f32, 0.1, -3.0, 1000.0] {
                let x = vec![c; 2 * cols];
                let (mut y, mut m, mut rs) = (vec![f32::NAN; x.len()], [0.0; 2], [0.0; 2]);
                layernorm_rows_f32_with(isa, &x, cols, 1e-5, &mut y, &mut m, &mut rs);
                // The mean may be off by the rounding of sum/n; y is then that error * rstd.
                assert!(
                    (m[0] - c).abs() <= 2.0 * f32::EPSILON * c.abs(),
                    "{m:?} vs {c}"
                );
                assert!(
                    (rs[0] - 1.0 / 1e-5f32.sqrt()).abs() < 1e-3 * rs[0],
                    "{rs:?}"
                );
                let tol = 4.0 * f32::EPSILON * c.abs() * rs[0];
                assert!(
                    y.iter().all(|v| v.abs() <= tol),
                    "[{}] {c} {:?}",
                    isa.name(),
                    &y[..1]
                );
                check_layernorm(isa, &x, cols, 1e-5).unwrap();
            }
        }
        // A large mean with a small spread: the two-pass variance is still accurate.
        let mut rng = Rng(99);
        let x: Vec<f32> = rng
            .vec(4 * 300, -1.0, 1.0)
            .iter()
            .map(|v| 1e4 + v)
            .collect();
        check_layernorm(isa, &x, 300, 1e-5).unwrap();
    }
}

#[test]
fn row_kernels_all_lengths() {
    let mut rng = Rng(2024);
    for isa in simd_isas() {
        for &cols in &LENGTHS[1..] {
            let rows = if cols > 1000 { 1 } else { 3 };
            let n = rows * cols;
            let x = rng.vec(n, -8.0, 8.0);
            check_softmax(isa, &x, cols).unwrap();
            check_layernorm(isa, &x, cols, 1e-5).unwrap();
            let mut y = vec![0.0; n];
            softmax_rows_f32_with(Isa::Scalar, &x, cols, &mut y);
            let (dy, dx0) = (rng.vec(n, -1.0, 1.0), rng.vec(n, -1.0, 1.0));
            check_softmax_backward(isa, &y, &dy, &dx0, cols).unwrap();
            let (mut z, mut m, mut rs) = (vec![0.0; n], vec![0.0; rows], vec![0.0; rows]);
            layernorm_rows_f32_with(Isa::Scalar, &x, cols, 1e-5, &mut z, &mut m, &mut rs);
            check_layernorm_backward(isa, &x, &m, &rs, &dy, &dx0, cols).unwrap();
        }
    }
}

/// 64 cases keeps the suite quick; `PROPTEST_CASES=5000` runs a deeper search.
fn cfg() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    ProptestConfig::with_cases(cases)
}

proptest! {
    #![proptest_config(cfg())]

    #[test]
    fn prop_elementwise(x in prop::collection::vec(value(), 0..3000)) {
        for isa in simd_isas() {
            for u in unaries() {
                check_unary(&u, isa, &x).map_err(TestCaseError::fail)?;
            }
        }
    }

    #[test]
    fn prop_grads(xs in prop::collection::vec((value(), finite_value(), finite_value()), 0..2000)) {
        let x: Vec<f32> = xs.iter().map(|t| t.0).collect();
        let dy: Vec<f32> = xs.iter().map(|t| t.1).collect();
        let dx0: Vec<f32> = xs.iter().map(|t| t.2).collect();
        for isa in simd_isas() {
            for g in grads() {
                check_grad(&g, isa, &x, &dy, &dx0).map_err(TestCaseError::fail)?;
            }
        }
    }

    #[test]
    fn prop_reductions(ab in prop::collection::vec((value(), finite_value()), 0..3000)) {
        let a: Vec<f32> = ab.iter().map(|t| t.0).collect();
        let b: Vec<f32> = ab.iter().map(|t| t.1).collect();
        for isa in simd_isas() {
            check_max(isa, &a).map_err(TestCaseError::fail)?;
            // sum/dot on finite inputs only (inf - inf orders differ, all NaN anyway).
            let af: Vec<f32> = a.iter().map(|&v| if v.is_finite() { v.clamp(-1e30, 1e30) } else { 1.0 }).collect();
            check_sum(isa, &af).map_err(TestCaseError::fail)?;
            check_dot(isa, &af, &b).map_err(TestCaseError::fail)?;
        }
    }

    #[test]
    fn prop_rows(
        cols in 1usize..600,
        rows in 1usize..4,
        seed in any::<u64>(),
        masked in prop::collection::vec(any::<bool>(), 0..600),
        scale in prop::sample::select(vec![0.01f32, 1.0, 30.0, 1000.0]),
    ) {
        let mut rng = Rng(seed | 1);
        let n = rows * cols;
        let mut x = rng.vec(n, -scale, scale);
        for (i, &m) in masked.iter().enumerate().take(n) {
            if m {
                x[i] = f32::NEG_INFINITY;
            }
        }
        for isa in simd_isas() {
            check_softmax(isa, &x, cols).map_err(TestCaseError::fail)?;
            let xf: Vec<f32> = x.iter().map(|&v| if v.is_finite() { v } else { 0.5 }).collect();
            check_layernorm(isa, &xf, cols, 1e-5).map_err(TestCaseError::fail)?;
            let mut y = vec![0.0; n];
            softmax_rows_f32_with(Isa::Scalar, &x, cols, &mut y);
            let (dy, dx0) = (rng.vec(n, -1.0, 1.0), rng.vec(n, -1.0, 1.0));
            check_softmax_backward(isa, &y, &dy, &dx0, cols).map_err(TestCaseError::fail)?;
            let (mut z, mut m, mut rs) = (vec![0.0; n], vec![0.0; rows], vec![0.0; rows]);
            layernorm_rows_f32_with(Isa::Scalar, &xf, cols, 1e-5, &mut z, &mut m, &mut rs);
            check_layernorm_backward(isa, &xf, &m, &rs, &dy, &dx0, cols).map_err(TestCaseError::fail)?;
        }
    }
}

#[test]
#[should_panic(expected = "requested")]
fn asking_for_a_missing_isa_panics() {
    // Some path is always missing: x86-64 has no NEON and aarch64 no AVX.
    let missing = Isa::ALL.into_iter().find(|i| !i.available()).unwrap();
    let mut y = [0.0];
    exp_f32_with(missing, &[0.0], &mut y);
}

#[test]
fn entry_points_use_the_detected_path() {
    // The plain entry points are the `_with` versions at `isa()`, bit for bit.
    let x: Vec<f32> = Rng(5).vec(1000, -10.0, 10.0);
    let (mut a, mut b) = (vec![0.0; x.len()], vec![0.0; x.len()]);
    exp_f32(&x, &mut a);
    exp_f32_with(isa(), &x, &mut b);
    assert_eq!(a, b);
    gelu_erf_f32(&x, &mut a);
    gelu_erf_f32_with(isa(), &x, &mut b);
    assert_eq!(a, b);
    assert_eq!(sum_f32(&x).to_bits(), sum_f32_with(isa(), &x).to_bits());
    let mut c = vec![0.0; x.len()];
    <f32 as crate::Real>::vexp(&x, &mut c);
    exp_f32(&x, &mut a);
    assert_eq!(a, c);
}

#[test]
fn elementwise_results_are_identical_across_simd_paths() {
    // AVX2 and AVX-512 run the same operation sequence per lane, so elementwise kernels give
    // bit-identical results on either (reductions differ: their lane counts differ).
    let isas = simd_isas();
    if isas.len() < 2 {
        return;
    }
    let mut x = grid(-20.0, 20.0, 20_000);
    x.extend(Rng(3).vec(997, -100.0, 100.0));
    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    for u in unaries() {
        let (mut a, mut b) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        (u.kernel)(isas[0], &x, &mut a);
        (u.kernel)(isas[1], &x, &mut b);
        assert!(bits(&a) == bits(&b), "{}", u.name);
    }
    let dy = Rng(4).vec(x.len(), -1.0, 1.0);
    for g in grads() {
        let (mut a, mut b) = (vec![0.5; x.len()], vec![0.5; x.len()]);
        (g.kernel)(isas[0], &x, &dy, &mut a);
        (g.kernel)(isas[1], &x, &dy, &mut b);
        assert!(bits(&a) == bits(&b), "{}", g.name);
    }
}

/// AVX-512's own tails and lane sum: the tails touch only the slice (the lanes past it
/// come back as `fill`, the memory past it is unchanged), and the lane sum is the default's
/// pairwise tree, bit for bit.
#[cfg(target_arch = "x86_64")]
#[test]
fn avx512_tails_and_lane_sum() {
    use super::avx512::Avx512;
    use super::simd::Simd;
    if detected() != Isa::Avx512 {
        return;
    }
    #[target_feature(enable = "avx512f")]
    fn run(rng: &mut Rng) {
        let mut lanes = [0.0f32; 16];
        for n in 0..=16 {
            let src = rng.vec(n, -5.0, 5.0);
            // SAFETY: (for all lane calls below) compiled with AVX-512F; `lanes` and every
            // full load's source hold 16 floats, and the tails are at most 16 long.
            unsafe { Avx512::store(lanes.as_mut_ptr(), Avx512::load_tail(&src, 9.5)) };
            assert_eq!(&lanes[..n], &src[..]);
            assert!(lanes[n..].iter().all(|&v| v == 9.5), "n {n}");
            let mut buf = [-1.0f32; 18];
            // SAFETY: as above.
            unsafe {
                let v = Avx512::load(rng.vec(16, -5.0, 5.0).as_ptr());
                Avx512::store_tail(&mut buf[1..1 + n], v);
                Avx512::store(lanes.as_mut_ptr(), v);
            }
            assert_eq!(&buf[1..1 + n], &lanes[..n]);
            assert!(
                buf[0] == -1.0 && buf[1 + n..].iter().all(|&x| x == -1.0),
                "n {n}"
            );
        }
        for _ in 0..1000 {
            let x = rng.vec(16, -1e4, 1e4);
            let mut t = x.clone();
            let mut n = 16;
            while n > 1 {
                n /= 2;
                for i in 0..n {
                    t[i] += t[i + n];
                }
            }
            // SAFETY: as above.
            let got = unsafe { Avx512::reduce_add(Avx512::load(x.as_ptr())) };
            assert_eq!(got.to_bits(), t[0].to_bits(), "{x:?}");
        }
    }
    // SAFETY: the CPU has AVX-512F (checked above).
    unsafe { run(&mut Rng(4242)) }
}

// ---------------------------------------------------------------------------------------
// Tails at every length and alignment, between guards

/// Start offsets in f32 past a 64-byte boundary: aligned, and 4, 12, 28 and 52 bytes off.
const OFFSETS: [usize; 5] = [0, 1, 3, 7, 13];

/// Around inputs: a NaN, so a read past the slice that reached a sum, dot or max (or a
/// lane that a store then wrote) would show as NaN rather than pass as a plausible value.
const READ_GUARD: f32 = f32::from_bits(0x7fc0_0bad);

/// Around outputs: a value no kernel writes from the inputs below (outputs here are
/// NaN-free and far smaller), so any write past the slice shows.
const WRITE_GUARD: f32 = -1234.5;

/// `n` values at `offset` f32 past a 64-byte boundary, with a whole AVX-512 vector of
/// `guard` on either side (a full-width access past either end lands in it).
struct Guarded {
    buf: Vec<f32>,
    start: usize,
    n: usize,
    guard: f32,
}

impl Guarded {
    const PAD: usize = 16;

    fn new(values: &[f32], offset: usize, guard: f32) -> Guarded {
        let n = values.len();
        let mut buf = vec![guard; 15 + Self::PAD + offset + n + Self::PAD];
        let align = buf.as_ptr().align_offset(64);
        assert!(align < 16, "no 64-byte boundary in the first 15 f32");
        let start = align + Self::PAD + offset;
        buf[start..start + n].copy_from_slice(values);
        Guarded {
            buf,
            start,
            n,
            guard,
        }
    }
    fn get(&self) -> &[f32] {
        &self.buf[self.start..self.start + self.n]
    }
    fn get_mut(&mut self) -> &mut [f32] {
        &mut self.buf[self.start..self.start + self.n]
    }
    /// Err naming the first element outside the slice that is no longer the guard.
    fn check(&self) -> Result<(), String> {
        let inside = self.start..self.start + self.n;
        let bad = (0..self.buf.len())
            .find(|i| !inside.contains(i) && self.buf[*i].to_bits() != self.guard.to_bits());
        match bad {
            None => Ok(()),
            Some(i) => Err(format!(
                "guard at {} from the slice start overwritten with {:e}",
                i as isize - self.start as isize,
                self.buf[i]
            )),
        }
    }
}

/// A kernel under test, seen as inputs to outputs.
type Kernel<'a> = dyn Fn(&[&[f32]], &mut [&mut [f32]]) + 'a;

/// `kernel(inputs, outputs)` on plain Vecs and again on guarded copies (inputs at `offset`
/// between NaN guards, outputs at another offset between WRITE_GUARDs): the guarded
/// outputs must be the plain ones bit for bit (nothing depends on alignment or on the
/// memory around a slice) and every guard must be intact.
fn same_between_guards(
    what: &str,
    offset: usize,
    inputs: &[&[f32]],
    outputs: &[&[f32]],
    kernel: &Kernel,
) -> Result<(), String> {
    let mut plain: Vec<Vec<f32>> = outputs.iter().map(|o| o.to_vec()).collect();
    kernel(
        inputs,
        &mut plain.iter_mut().map(|v| &mut v[..]).collect::<Vec<_>>(),
    );
    let gin: Vec<Guarded> = inputs
        .iter()
        .map(|x| Guarded::new(x, offset, READ_GUARD))
        .collect();
    let mut gout: Vec<Guarded> = outputs
        .iter()
        .map(|o| Guarded::new(o, (offset + 5) % 16, WRITE_GUARD))
        .collect();
    kernel(
        &gin.iter().map(Guarded::get).collect::<Vec<_>>(),
        &mut gout.iter_mut().map(Guarded::get_mut).collect::<Vec<_>>(),
    );
    for (k, (g, p)) in gout.iter().zip(&plain).enumerate() {
        g.check().map_err(|e| format!("{what} output {k}: {e}"))?;
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        if bits(g.get()) != bits(p) {
            return Err(format!(
                "{what} output {k}: {:?} between guards, {p:?} plain",
                g.get()
            ));
        }
    }
    Ok(())
}

/// Ok's value, or a panic naming `ctx` and the error.
fn or_fail<T>(r: Result<T, String>, ctx: &str) -> T {
    r.unwrap_or_else(|e| panic!("{ctx}: {e}"))
}

/// Every vector kernel (all go through `load_tail` / `store_tail` / `reduce_add`, masked
/// and in registers on AVX-512) at every length 0..=70, which is every tail of 8 and 16 lanes
/// and past the sums' 4-vector loop, from the unaligned starts above, on the path that
/// `HUMAIN_ISA` selects and on every SIMD path this CPU has (`detected()`, i.e.
/// `is_x86_feature_detected!`; a missing AVX-512 is skipped). Values: within the bounds
/// stated above against the f64 references of the `scalar` definitions (for the scalar
/// path, which is those definitions, only the guards); memory: nothing outside a slice
/// is read into a result or written.
#[test]
fn kernels_at_every_length_and_offset_stay_in_their_slices() {
    let mut paths = vec![isa()];
    paths.extend(simd_isas().into_iter().filter(|&p| p != isa()));
    let mut rng = Rng(0x7a11_5eed);
    for &path in &paths {
        for n in 0..=70 {
            let ctx = format!("[{}] n = {n}", path.name());
            let (x, b, dx0) = (
                rng.vec(n, -8.0, 8.0),
                rng.vec(n, -2.0, 2.0),
                rng.vec(n, -1.0, 1.0),
            );
            // Row kernels: two rows of n columns, so the second row starts unaligned too.
            let x2: Vec<f32> = x.iter().chain(&b).copied().collect();
            let g2: Vec<f32> = b.iter().chain(&dx0).copied().collect();
            let d2: Vec<f32> = dx0.iter().chain(&x).map(|v| v / 8.0).collect();
            let rows = if n == 0 { 0 } else { 2 };
            let mut s2 = vec![0.0; 2 * n];
            softmax_rows_f32_with(Isa::Scalar, &x2, n, &mut s2);
            let (mut z, mut m, mut rs) = (vec![0.0; 2 * n], vec![0.0; rows], vec![0.0; rows]);
            layernorm_rows_f32_with(Isa::Scalar, &x2, n, 1e-5, &mut z, &mut m, &mut rs);

            if path != Isa::Scalar {
                for u in unaries() {
                    or_fail(check_unary(&u, path, &x), &ctx);
                }
                for g in grads() {
                    or_fail(check_grad(&g, path, &x, &b, &dx0), &ctx);
                }
                or_fail(check_sum(path, &x), &ctx);
                or_fail(check_dot(path, &x, &b), &ctx);
                or_fail(check_max(path, &x), &ctx);
                if n > 0 {
                    or_fail(check_softmax(path, &x2, n), &ctx);
                    or_fail(check_softmax_backward(path, &s2, &g2, &d2, n), &ctx);
                    or_fail(check_layernorm(path, &x2, n, 1e-5), &ctx);
                    or_fail(
                        check_layernorm_backward(path, &x2, &m, &rs, &g2, &d2, n),
                        &ctx,
                    );
                }
            }

            for &off in &OFFSETS {
                let ctx = format!("[{}] n = {n} offset {off}", path.name());
                let run = |what: &str, ins: &[&[f32]], outs: &[&[f32]], k: &Kernel| {
                    or_fail(same_between_guards(what, off, ins, outs, k), &ctx)
                };
                let y0 = vec![0.0; n];
                for u in unaries() {
                    run(u.name, &[&x], &[&y0], &|i, o| (u.kernel)(path, i[0], o[0]));
                }
                for g in grads() {
                    run(g.name, &[&x, &b], &[&dx0], &|i, o| {
                        (g.kernel)(path, i[0], i[1], o[0])
                    });
                }
                run("sum", &[&x], &[&[0.0]], &|i, o| {
                    o[0][0] = sum_f32_with(path, i[0])
                });
                run("dot", &[&x, &b], &[&[0.0]], &|i, o| {
                    o[0][0] = dot_f32_with(path, i[0], i[1])
                });
                run("max", &[&x], &[&[0.0]], &|i, o| {
                    o[0][0] = max_f32_with(path, i[0])
                });
                let y2 = vec![0.0; 2 * n];
                run("softmax_rows", &[&x2], &[&y2], &|i, o| {
                    softmax_rows_f32_with(path, i[0], n, o[0])
                });
                run("softmax_rows_backward", &[&s2, &g2], &[&d2], &|i, o| {
                    softmax_rows_backward_f32_with(path, i[0], i[1], n, o[0])
                });
                let r0 = vec![0.0; rows];
                run("layernorm_rows", &[&x2], &[&y2, &r0, &r0], &|i, o| {
                    let [y, mean, rstd] = o else { unreachable!() };
                    layernorm_rows_f32_with(path, i[0], n, 1e-5, y, mean, rstd)
                });
                run(
                    "layernorm_rows_backward",
                    &[&x2, &m, &rs, &g2],
                    &[&d2],
                    &|i, o| layernorm_rows_backward_f32_with(path, i[0], i[1], i[2], i[3], n, o[0]),
                );
            }
        }
    }
}

/// The tail primitives themselves on every SIMD lane type (AVX2's and NEON's are the
/// stack-buffer defaults, AVX-512's the masked ones): for every length up to a vector and every offset,
/// `load_tail` gives the slice then `fill` even with NaN right after the slice, and
/// `store_tail` writes the slice's lanes and nothing around them.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[test]
fn tail_loads_and_stores_stay_in_their_slices() {
    use super::simd::{Simd, MAX_LANES};
    /// # Safety
    /// `S`'s instruction set enabled in the calling code.
    #[inline(always)]
    unsafe fn run<S: Simd>() {
        let mut rng = Rng(31337);
        let mut lanes = [0.0f32; MAX_LANES];
        for n in 0..=S::LANES {
            for &off in &OFFSETS {
                let src = Guarded::new(&rng.vec(n, -5.0, 5.0), off, READ_GUARD);
                // SAFETY: `S`'s instruction set is enabled (this function's contract);
                // `lanes` holds MAX_LANES >= LANES floats and the tail n <= LANES.
                unsafe { S::store(lanes.as_mut_ptr(), S::load_tail(src.get(), 9.5)) };
                assert_eq!(&lanes[..n], src.get(), "n {n} offset {off}");
                assert!(
                    lanes[n..S::LANES].iter().all(|&v| v == 9.5),
                    "n {n} offset {off}: {lanes:?}"
                );
                let full = rng.vec(S::LANES, -5.0, 5.0);
                let mut dst = Guarded::new(&vec![0.0; n], off, WRITE_GUARD);
                // SAFETY: as above; `full` holds LANES floats and the tail n <= LANES.
                unsafe { S::store_tail(dst.get_mut(), S::load(full.as_ptr())) };
                assert_eq!(dst.get(), &full[..n], "n {n} offset {off}");
                dst.check()
                    .unwrap_or_else(|e| panic!("n {n} offset {off}: {e}"));
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn avx2() {
        // SAFETY: compiled with AVX2 and FMA, the lanes' instruction set.
        unsafe { run::<super::avx2::Avx2>() }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn avx512() {
        // SAFETY: compiled with AVX-512F, the lanes' instruction set.
        unsafe { run::<super::avx512::Avx512>() }
    }
    #[cfg(target_arch = "aarch64")]
    #[target_feature(enable = "neon")]
    fn neon() {
        // SAFETY: compiled with NEON, the lanes' instruction set.
        unsafe { run::<super::neon::Neon>() }
    }
    let paths = simd_isas();
    assert!(
        !paths.is_empty(),
        "no SIMD path on this CPU: nothing checked"
    );
    for path in paths {
        match path {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: simd_isas() lists only paths the CPU has.
            Isa::Avx2 => unsafe { avx2() },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Isa::Avx512 => unsafe { avx512() },
            #[cfg(target_arch = "aarch64")]
            // SAFETY: as above.
            Isa::Neon => unsafe { neon() },
            _ => unreachable!("{path:?} is not a SIMD path of this architecture"),
        }
    }
}
