//! Depthwise convolution (groups = C = O: one KH x KW filter per channel), computed
//! directly, forward and both backward products side by side.
//!
//! im2col would unfold each channel's plane KH * KW times to feed a 1-row GEMM per
//! channel: all packing, no reuse. A depthwise filter has KH * KW weights, so the direct
//! loop is the whole work: for each tap (ky, kx) and output row, one multiply-add of a
//! weight into a run of the output row (unit stride when the stride is 1, so it
//! vectorises). MobileNet's and EfficientNet's blocks (GNM, ViNT, NoMaD) are built on it.
//!
//! x [B, C, H, W], w [C, 1, KH, KW] -> y [B, C, OH, OW], with
//! y[b, c, oy, ox] = sum_{ky, kx} w[c, ky, kx] x[b, c, oy sh - ph + ky dh, ox sw - pw + kx dw]
//! (taps outside the input read zero). Every plane (b, c) is computed by one thread alone,
//! and dw sums its images in order, so results do not depend on the thread count.
//!
//! With stride 1 (most depthwise layers) each plane is first copied into a zero-padded
//! buffer of width PW = W + 2 pw, and the output is computed on a "wide" grid of the same
//! width: then every tap is one multiply-add over a single contiguous run of OH * PW
//! values (y_wide[i] += w_k xpad[i + offset_k]), with no bounds per row, and the wide
//! rows are cropped to OW at the end. A 6 x 6 plane with a 5 x 5 kernel (EfficientNet's
//! last stages) is then 25 runs of 60 instead of 150 runs of at most 6. Strided layers
//! take the per-row loops below, which skip the outputs a stride never reaches.

use super::ConvShape;
use crate::dtype::Elem;
use crate::{Result, Tensor};
use humain_kernels::gemm::available_threads;
use humain_kernels::par::{collect_block_ranges, zeroed};
use std::ops::Range;

/// Whether the convolution is depthwise (and more than one channel: a single-channel
/// convolution is an ordinary one).
pub(super) fn applies(s: &ConvShape) -> bool {
    s.g > 1 && s.g == s.c && s.o == s.c
}

/// Pieces of work per thread: a few, so a thread slowed by another process hands planes
/// to the rest.
fn pieces() -> usize {
    4 * available_threads()
}

/// The output positions o (of `n_out`) whose input index o * stride + offset lies in
/// [0, n_in), with offset = k * dilation - pad: a contiguous range.
fn valid(n_out: usize, n_in: usize, stride: usize, offset: isize) -> Range<usize> {
    // o * stride + offset >= 0  <=>  o >= ceil(-offset / stride)
    let lo = if offset >= 0 {
        0
    } else {
        ((-offset) as usize).div_ceil(stride)
    };
    // o * stride + offset <= n_in - 1
    let top = n_in as isize - 1 - offset;
    let hi = if top < 0 {
        0
    } else {
        (top as usize / stride + 1).min(n_out)
    };
    lo.min(hi)..hi
}

/// The taps of one plane: for each (ky, kx), the weight index, the valid output rows and
/// columns, and the input offsets (row, column) of output (0, 0).
struct Tap {
    k: usize,
    rows: Range<usize>,
    cols: Range<usize>,
    dy: isize,
    dx: isize,
}

fn taps(s: &ConvShape) -> Vec<Tap> {
    let g = &s.geom;
    let mut out = Vec::with_capacity(g.kh * g.kw);
    for ky in 0..g.kh {
        let dy = (ky * g.dilation.0) as isize - g.pad.0 as isize;
        let rows = valid(s.oh, g.h, g.stride.0, dy);
        for kx in 0..g.kw {
            let dx = (kx * g.dilation.1) as isize - g.pad.1 as isize;
            let cols = valid(s.ow, g.w, g.stride.1, dx);
            if !rows.is_empty() && !cols.is_empty() {
                out.push(Tap {
                    k: ky * g.kw + kx,
                    rows: rows.clone(),
                    cols,
                    dy,
                    dx,
                });
            }
        }
    }
    out
}

/// The input index of output position o on an axis: o * stride + offset (in range for o
/// in the tap's valid range).
#[inline(always)]
fn at(o: usize, stride: usize, offset: isize) -> usize {
    (o as isize * stride as isize + offset) as usize
}

/// The padded-plane geometry of a stride-1 depthwise convolution (see the module doc).
struct Wide {
    /// Padded width.
    pw: usize,
    /// Padded plane length, plus the slack the last wide row's taps read past its end.
    len: usize,
    /// Per tap, the offset of its input from the output's wide index.
    offsets: Vec<usize>,
}

fn wide(s: &ConvShape) -> Option<Wide> {
    if s.geom.stride != (1, 1) {
        return None;
    }
    Some(padded(s))
}

/// The padded-plane geometry for any stride.
fn padded(s: &ConvShape) -> Wide {
    let g = &s.geom;
    let (pw, ph) = (g.w + 2 * g.pad.1, g.h + 2 * g.pad.0);
    let slack = (g.kw - 1) * g.dilation.1;
    let offsets = (0..g.kh)
        .flat_map(|ky| (0..g.kw).map(move |kx| ky * g.dilation.0 * pw + kx * g.dilation.1))
        .collect();
    Wide {
        pw,
        len: ph * pw + slack,
        offsets,
    }
}

/// Copies plane x [H, W] into the zeroed padded buffer `pad` [PH, PW].
fn pad_plane<T: Copy>(s: &ConvShape, wd: &Wide, x: &[T], pad: &mut [T]) {
    let g = &s.geom;
    for r in 0..g.h {
        let at = (r + g.pad.0) * wd.pw + g.pad.1;
        pad[at..at + g.w].copy_from_slice(&x[r * g.w..(r + 1) * g.w]);
    }
}

/// Lays out an output-shaped plane dy [OH, OW] on rows of `pw` in `wide` [OH, PW] (whose
/// columns past OW stay zero), the layout the stride-1 backward products read.
fn widen<T: Copy>(s: &ConvShape, pw: usize, dy: &[T], wide: &mut [T]) {
    for (wr, dr) in wide.chunks_exact_mut(pw).zip(dy.chunks_exact(s.ow)) {
        wr[..s.ow].copy_from_slice(dr);
    }
}

/// y = depthwise conv2d(x, w).
pub(super) fn forward<T: Elem>(x: &Tensor, w: &Tensor, s: &ConvShape) -> Result<Tensor> {
    let (xv, wv) = (x.values::<T>("conv2d")?, w.values::<T>("conv2d")?);
    match wide(s) {
        Some(wd) => forward_wide::<T>(&xv, &wv, s, &wd),
        None => forward_strided::<T>(&xv, &wv, s, &padded(s)),
    }
}

/// The stride-1 forward on padded planes and wide output rows.
fn forward_wide<T: Elem>(xv: &[T], wv: &[T], s: &ConvShape, wd: &Wide) -> Result<Tensor> {
    let g = s.geom;
    let (hw, ohw, kk) = (g.h * g.w, s.oh * s.ow, g.kh * g.kw);
    let n = s.oh * wd.pw;
    let y = collect_block_ranges::<T>(s.b * s.c, ohw, pieces(), |first, run| {
        let (mut pad, mut acc) = (vec![T::zero(); wd.len], vec![T::zero(); n]);
        for (i, yp) in run.chunks_exact_mut(ohw.max(1)).enumerate() {
            let plane = first + i;
            let c = plane % s.c;
            pad_plane(s, wd, &xv[plane * hw..][..hw], &mut pad);
            acc.fill(T::zero());
            for (&wk, &off) in wv[c * kk..][..kk].iter().zip(&wd.offsets) {
                for (a, &v) in acc.iter_mut().zip(&pad[off..off + n]) {
                    *a += wk * v;
                }
            }
            for (yr, ar) in yp.chunks_exact_mut(s.ow).zip(acc.chunks_exact(wd.pw)) {
                for (o, &v) in yr.iter_mut().zip(ar) {
                    o.write(v);
                }
            }
        }
    });
    Tensor::from_vec(y, &[s.b, s.c, s.oh, s.ow])
}

/// The strided forward: each output row at full column resolution over a padded row
/// (contiguous runs of PW per tap), then every SW-th column kept. The columns a stride
/// skips are computed too (SW times the work of the row), which on these short rows still
/// beats a gathered read per output.
fn forward_strided<T: Elem>(xv: &[T], wv: &[T], s: &ConvShape, wd: &Wide) -> Result<Tensor> {
    let g = s.geom;
    let (hw, ohw, kk) = (g.h * g.w, s.oh * s.ow, g.kh * g.kw);
    let y = collect_block_ranges::<T>(s.b * s.c, ohw, pieces(), |first, run| {
        let (mut pad, mut acc) = (vec![T::zero(); wd.len], vec![T::zero(); wd.pw]);
        for (i, yp) in run.chunks_exact_mut(ohw.max(1)).enumerate() {
            let plane = first + i;
            let c = plane % s.c;
            pad_plane(s, wd, &xv[plane * hw..][..hw], &mut pad);
            let wc = &wv[c * kk..][..kk];
            for (oy, yr) in yp.chunks_exact_mut(s.ow).enumerate() {
                let row = oy * g.stride.0 * wd.pw;
                acc.fill(T::zero());
                for (&wk, &off) in wc.iter().zip(&wd.offsets) {
                    let src = &pad[row + off..][..wd.pw];
                    for (a, &v) in acc.iter_mut().zip(src) {
                        *a += wk * v;
                    }
                }
                for (ox, o) in yr.iter_mut().enumerate() {
                    o.write(acc[ox * g.stride.1]);
                }
            }
        }
    });
    Tensor::from_vec(y, &[s.b, s.c, s.oh, s.ow])
}

/// dx for y = depthwise conv2d(x, w): each output's gradient goes back to the inputs its
/// taps read, dx[b, c, iy, ix] += w[c, ky, kx] dy[b, c, oy, ox].
pub(super) fn input_grad<T: Elem>(
    dy: &Tensor,
    w: &Tensor,
    x_shape: &[usize],
    s: &ConvShape,
) -> Result<Tensor> {
    let (dyv, wv) = (
        dy.values::<T>("conv2d backward")?,
        w.values::<T>("conv2d backward")?,
    );
    let g = s.geom;
    let (hw, ohw, kk) = (g.h * g.w, s.oh * s.ow, g.kh * g.kw);
    if let Some(wd) = wide(s) {
        // dxpad[i + offset_k] += w_k dy_wide[i], dy_wide being dy on rows of PW (zeros past
        // OW), then the padding cropped away.
        let n = s.oh * wd.pw;
        let dx = collect_block_ranges::<T>(s.b * s.c, hw, pieces(), |first, run| {
            let (mut dpad, mut dwide) = (vec![T::zero(); wd.len], vec![T::zero(); n]);
            for (i, dxp) in run.chunks_exact_mut(hw.max(1)).enumerate() {
                let plane = first + i;
                let c = plane % s.c;
                widen(s, wd.pw, &dyv[plane * ohw..][..ohw], &mut dwide);
                dpad.fill(T::zero());
                for (&wk, &off) in wv[c * kk..][..kk].iter().zip(&wd.offsets) {
                    for (d, &v) in dpad[off..off + n].iter_mut().zip(&dwide) {
                        *d += wk * v;
                    }
                }
                for (r, dr) in dxp.chunks_exact_mut(g.w).enumerate() {
                    let at = (r + g.pad.0) * wd.pw + g.pad.1;
                    for (o, &v) in dr.iter_mut().zip(&dpad[at..at + g.w]) {
                        o.write(v);
                    }
                }
            }
        });
        return Tensor::from_vec(dx, x_shape);
    }
    let taps = taps(s);
    let dx = collect_block_ranges::<T>(s.b * s.c, hw, pieces(), |first, run| {
        for (i, dxp) in run.chunks_exact_mut(hw.max(1)).enumerate() {
            let plane = first + i;
            let c = plane % s.c;
            let (dyp, wc) = (&dyv[plane * ohw..][..ohw], &wv[c * kk..][..kk]);
            let dxp = zeroed(dxp);
            for t in &taps {
                let wk = wc[t.k];
                for oy in t.rows.clone() {
                    let dyr = &dyp[oy * s.ow..][..s.ow];
                    let dxr = &mut dxp[at(oy, g.stride.0, t.dy) * g.w..][..g.w];
                    if g.stride.1 == 1 {
                        let x0 = at(t.cols.start, 1, t.dx);
                        let n = t.cols.len();
                        for (d, &v) in dxr[x0..x0 + n].iter_mut().zip(&dyr[t.cols.clone()]) {
                            *d += wk * v;
                        }
                    } else {
                        for ox in t.cols.clone() {
                            let ix = at(ox, g.stride.1, t.dx);
                            dxr[ix] += wk * dyr[ox];
                        }
                    }
                }
            }
        }
    });
    Tensor::from_vec(dx, x_shape)
}

/// dw for y = depthwise conv2d(x, w): dw[c, ky, kx] = sum over images and outputs of
/// dy[b, c, oy, ox] x[b, c, iy, ix]. One thread per channel, its images summed in order.
pub(super) fn weight_grad<T: Elem>(
    dy: &Tensor,
    x: &Tensor,
    w_shape: &[usize],
    s: &ConvShape,
) -> Result<Tensor> {
    let (dyv, xv) = (
        dy.values::<T>("conv2d backward")?,
        x.values::<T>("conv2d backward")?,
    );
    let g = s.geom;
    let (hw, ohw, kk) = (g.h * g.w, s.oh * s.ow, g.kh * g.kw);
    if let Some(wd) = wide(s) {
        // dw_k = sum_i dy_wide[i] xpad[i + offset_k]: one dot product per tap and image.
        let n = s.oh * wd.pw;
        let dw = collect_block_ranges::<T>(s.c, kk, pieces(), |first, run| {
            let (mut pad, mut dwide) = (vec![T::zero(); wd.len], vec![T::zero(); n]);
            for (i, dwc) in run.chunks_exact_mut(kk.max(1)).enumerate() {
                let c = first + i;
                let dwc = zeroed(dwc);
                for b in 0..s.b {
                    let plane = b * s.c + c;
                    pad_plane(s, &wd, &xv[plane * hw..][..hw], &mut pad);
                    widen(s, wd.pw, &dyv[plane * ohw..][..ohw], &mut dwide);
                    for (d, &off) in dwc.iter_mut().zip(&wd.offsets) {
                        let mut acc = T::zero();
                        for (&a, &v) in dwide.iter().zip(&pad[off..off + n]) {
                            acc += a * v;
                        }
                        *d += acc;
                    }
                }
            }
        });
        return Tensor::from_vec(dw, w_shape);
    }
    let taps = taps(s);
    let dw = collect_block_ranges::<T>(s.c, kk, pieces(), |first, run| {
        for (i, dwc) in run.chunks_exact_mut(kk.max(1)).enumerate() {
            let c = first + i;
            let dwc = zeroed(dwc);
            for b in 0..s.b {
                let plane = b * s.c + c;
                let (xp, dyp) = (&xv[plane * hw..][..hw], &dyv[plane * ohw..][..ohw]);
                for t in &taps {
                    let mut acc = T::zero();
                    for oy in t.rows.clone() {
                        let xr = &xp[at(oy, g.stride.0, t.dy) * g.w..][..g.w];
                        let dyr = &dyp[oy * s.ow..][..s.ow];
                        for ox in t.cols.clone() {
                            acc += dyr[ox] * xr[at(ox, g.stride.1, t.dx)];
                        }
                    }
                    dwc[t.k] += acc;
                }
            }
        }
    });
    Tensor::from_vec(dw, w_shape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Conv2dParams, DType, Rng};
    use proptest::prelude::*;

    #[test]
    fn valid_ranges_are_the_outputs_whose_taps_land_inside() {
        for n_in in 1..7usize {
            for stride in 1..4usize {
                for offset in -3isize..4 {
                    let n_out = 6;
                    let r = valid(n_out, n_in, stride, offset);
                    for o in 0..n_out {
                        let i = o as isize * stride as isize + offset;
                        let inside = i >= 0 && i < n_in as isize;
                        assert_eq!(
                            r.contains(&o),
                            inside,
                            "n_in {n_in} stride {stride} offset {offset} o {o}"
                        );
                    }
                }
            }
        }
    }

    /// The direct kernels against the im2col + GEMM path they replace, in f64.
    fn check(
        b: usize,
        c: usize,
        hw: (usize, usize),
        k: (usize, usize),
        p: Conv2dParams,
        seed: u64,
    ) {
        let mut rng = Rng::new(seed);
        let x = rng.normal_tensor(&[b, c, hw.0, hw.1], 0.0, 1.0, DType::F64);
        let w = rng.normal_tensor(&[c, 1, k.0, k.1], 0.0, 1.0, DType::F64);
        let s = ConvShape::new(x.shape(), w.shape(), &p).unwrap();
        assert!(applies(&s));
        let direct = forward::<f64>(&x, &w, &s).unwrap();
        let gemm = super::super::conv2d_t::<f64>(&x, &w, &s).unwrap();
        assert_eq!(direct.shape(), gemm.shape());
        let close = |a: &Tensor, b: &Tensor, what: &str| {
            for (u, v) in a.to_vec_f64().iter().zip(b.to_vec_f64()) {
                assert!(
                    (u - v).abs() <= 1e-12 * (1.0 + v.abs()),
                    "{what}: {u} vs {v} ({p:?})"
                );
            }
        };
        close(&direct, &gemm, "y");
        let dy = rng.normal_tensor(direct.shape(), 0.0, 1.0, DType::F64);
        let dx = input_grad::<f64>(&dy, &w, x.shape(), &s).unwrap();
        let dw = weight_grad::<f64>(&dy, &x, w.shape(), &s).unwrap();
        close(
            &dx,
            &super::super::conv2d_input_grad_gemm(&dy, &w, x.shape(), &s).unwrap(),
            "dx",
        );
        close(
            &dw,
            &super::super::conv2d_weight_grad_gemm(&dy, &x, w.shape(), &s).unwrap(),
            "dw",
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

        #[test]
        fn direct_kernels_equal_the_gemm_path(
            b in 1usize..3, c in 2usize..5, h in 1usize..9, w in 1usize..9,
            kh in 1usize..4, kw in 1usize..4, sh in 1usize..3, sw in 1usize..3,
            ph in 0usize..3, pw in 0usize..3, dh in 1usize..3, dw in 1usize..3, seed in any::<u64>(),
        ) {
            let p = Conv2dParams { stride: (sh, sw), padding: (ph, pw), dilation: (dh, dw), groups: c };
            let fits = h + 2 * ph > dh * (kh - 1) && w + 2 * pw > dw * (kw - 1);
            prop_assume!(fits);
            check(b, c, (h, w), (kh, kw), p, seed);
        }
    }
}
