//! 2-D convolution by im2col + GEMM, with a 1x1 fast path and a direct depthwise path
//! (`conv/depthwise.rs`), and the two backward products (input and weight gradients)
//! that autograd uses.
//!
//! x: [B, C, H, W], w: [O, C/G, KH, KW] -> y: [B, O, OH, OW]; G groups.

use crate::dtype::Elem;
use crate::tensor::check_same_dtype;
use crate::{with_real, Error, Result, Tensor};
use humain_kernels::gemm::available_threads;
use humain_kernels::im2col::{col2im_rows, im2col_rows, ConvGeom};
use humain_kernels::par::{collect_block_ranges, for_each_block_range, zeroed};
use humain_kernels::{MatMut, MatRef, Real};
use std::ops::Range;

mod depthwise;
mod epilogue;
mod implicit;
mod packed;

pub use epilogue::ConvEpilogue;

/// Stride, padding, dilation (each as (h, w)) and groups.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dParams {
    pub stride: (usize, usize),
    pub padding: (usize, usize),
    pub dilation: (usize, usize),
    pub groups: usize,
}

impl Default for Conv2dParams {
    fn default() -> Self {
        Conv2dParams {
            stride: (1, 1),
            padding: (0, 0),
            dilation: (1, 1),
            groups: 1,
        }
    }
}

impl Conv2dParams {
    pub fn stride(s: usize) -> Self {
        Conv2dParams {
            stride: (s, s),
            ..Default::default()
        }
    }
    pub fn with_padding(mut self, p: usize) -> Self {
        self.padding = (p, p);
        self
    }
}

/// Checked sizes of one convolution.
#[derive(Clone, Copy, Debug)]
pub struct ConvShape {
    pub b: usize,
    pub c: usize,
    pub o: usize,
    pub g: usize,
    pub geom: ConvGeom,
    pub oh: usize,
    pub ow: usize,
}

impl ConvShape {
    pub fn new(x: &[usize], w: &[usize], p: &Conv2dParams) -> Result<ConvShape> {
        let err = |why: &str| Error::shape("conv2d", &[x, w], why.to_string());
        if x.len() != 4 || w.len() != 4 {
            return Err(err(
                "input must be [B, C, H, W] and weight [O, C/G, KH, KW]",
            ));
        }
        let g = p.groups;
        if g == 0 || !x[1].is_multiple_of(g) || !w[0].is_multiple_of(g) || w[1] * g != x[1] {
            return Err(err(&format!("channels do not split into {g} groups")));
        }
        let geom = ConvGeom {
            c: x[1] / g,
            h: x[2],
            w: x[3],
            kh: w[2],
            kw: w[3],
            stride: p.stride,
            pad: p.padding,
            dilation: p.dilation,
        };
        let (oh, ow) = geom
            .out_hw()
            .ok_or_else(|| err("the kernel does not fit the padded input (or a stride is 0)"))?;
        Ok(ConvShape {
            b: x[0],
            c: x[1],
            o: w[0],
            g,
            geom,
            oh,
            ow,
        })
    }
    fn cg(&self) -> usize {
        self.c / self.g
    }
    fn og(&self) -> usize {
        self.o / self.g
    }
    /// Rows of the column matrix: C/G * KH * KW.
    fn kdim(&self) -> usize {
        self.cg() * self.geom.kh * self.geom.kw
    }
    fn is_pointwise(&self) -> bool {
        let g = &self.geom;
        g.kh == 1 && g.kw == 1 && g.stride == (1, 1) && g.pad == (0, 0)
    }
}

// Layout: the columns are never built for the whole batch. Each pool thread takes a run
// of images and, per image and block of output rows, unfolds those rows' columns
// [KD, rows * OW] into its own buffer and multiplies them at once (y[b][:, rows] =
// W cols), so the columns go from im2col to the GEMM's packing while still in cache. (A batch's columns are KH*KW times the input: 255 MB for
// the student's first stage, far past every cache.) A 1x1 stride-1 convolution needs no
// columns at all: x[b] itself is [C, HW]. Each image's result is computed by one thread
// alone, so outputs do not depend on the split; the weight gradient sums one partial per
// run, in run order, over a number of runs fixed by the batch alone (`weight_grad_split`),
// so it gives the same bits on one thread or many.

/// How a batch of B images is split: (runs of images, threads for each GEMM). With at
/// least one image per thread, the images take the threads (a few runs per thread, so a
/// thread slowed by another process hands images to the rest) and each GEMM runs on its
/// own thread; with fewer, the images run in turn and each GEMM takes the pool.
fn split(b: usize) -> (usize, usize) {
    let t = available_threads();
    if t > 1 && b >= t {
        (b.min(4 * t), 1)
    } else {
        (1, t)
    }
}

/// Runs of images of the weight gradient, at most: its partial sums are added in run order,
/// so a count that followed the threads would make training depend on the machine (it
/// did: the quick demo's GNM scored 0.71 or 0.81 m OOD ADE on one thread or two). Eight
/// is what two threads took before (4 per thread) and keeps the partials' memory at
/// 8 x O x KD.
const WEIGHT_GRAD_RUNS: usize = 8;

/// The weight gradient's split: (runs, threads for each GEMM), the runs independent of the
/// thread count; a pool with more threads than runs gives the rest to each GEMM (whose
/// result does not depend on its threads).
fn weight_grad_split(b: usize) -> (usize, usize) {
    let runs = b.clamp(1, WEIGHT_GRAD_RUNS);
    (runs, (available_threads() / runs).max(1))
}

/// Image b's group g: its C/G input planes, [C/G, H*W].
fn image_group<'a, T>(s: &ConvShape, x: &'a [T], b: usize, g: usize) -> &'a [T] {
    let hw = s.geom.h * s.geom.w;
    &x[(b * s.c + g * s.cg()) * hw..][..s.cg() * hw]
}

/// About this many column elements (256 KiB of f32) per block: what a core's L2 holds
/// alongside the GEMM's packed panels.
const BLOCK_ELEMS: usize = 1 << 16;

/// The blocks of output rows each image's columns are built in, so that a block's columns
/// [KD, rows * OW] stay in cache from im2col to the GEMM's packing. (A pointwise conv has
/// no columns: one block.)
fn row_blocks(s: &ConvShape) -> impl Iterator<Item = Range<usize>> {
    let per_row = s.kdim() * s.ow;
    let step = if s.is_pointwise() || per_row == 0 {
        s.oh.max(1)
    } else {
        (BLOCK_ELEMS / per_row).clamp(1, s.oh.max(1))
    };
    let oh = s.oh;
    (0..oh.div_ceil(step)).map(move |i| i * step..((i + 1) * step).min(oh))
}

/// Image b's group g, output rows `r`, as a GEMM operand [KD, rows * OW]: a strided view
/// of the planes themselves for a pointwise conv, else their columns, unfolded into `buf`.
fn cols_of<'a, T: Elem>(
    s: &ConvShape,
    x: &'a [T],
    b: usize,
    g: usize,
    r: Range<usize>,
    buf: &'a mut [T],
) -> MatRef<'a, T> {
    let (kd, ohw, n) = (s.kdim(), s.oh * s.ow, (r.end - r.start) * s.ow);
    let planes = image_group(s, x, b, g);
    if s.is_pointwise() {
        return MatRef::new(&planes[r.start * s.ow..], kd, n, ohw, 1);
    }
    let buf = &mut buf[..kd * n];
    im2col_rows(&s.geom, planes, r, buf);
    MatRef::row_major(buf, kd, n)
}

/// A column buffer for one block (empty for a pointwise conv).
fn col_buf<T: Elem>(s: &ConvShape) -> Vec<T> {
    let rows = row_blocks(s).map(|r| r.end - r.start).max().unwrap_or(0);
    let n = if s.is_pointwise() {
        0
    } else {
        s.kdim() * rows * s.ow
    };
    vec![T::zero(); n]
}

/// Output rows `r` of a [rows, OH * OW] matrix (one image's OG channels): a [rows, r * OW]
/// view with the full row stride.
fn out_rows<'a, T>(s: &ConvShape, m: &'a [T], rows: usize, r: &Range<usize>) -> MatRef<'a, T> {
    let ohw = s.oh * s.ow;
    MatRef::new(&m[r.start * s.ow..], rows, (r.end - r.start) * s.ow, ohw, 1)
}

fn out_rows_mut<'a, T>(
    s: &ConvShape,
    m: &'a mut [T],
    rows: usize,
    r: &Range<usize>,
) -> MatMut<'a, T> {
    let ohw = s.oh * s.ow;
    MatMut::new(
        &mut m[r.start * s.ow..],
        rows,
        (r.end - r.start) * s.ow,
        ohw,
        1,
    )
}

/// Each of the `g` row-major [rows, cols] matrices of `m`, back to back, transposed to
/// [cols, rows].
fn transpose_groups<T: Copy>(m: &[T], g: usize, rows: usize, cols: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(m.len());
    if rows * cols == 0 {
        return out;
    }
    for mg in m.chunks_exact(rows * cols).take(g) {
        for j in 0..cols {
            out.extend((0..rows).map(|i| mg[i * cols + j]));
        }
    }
    out
}

fn conv2d_t<T: Elem>(x: &Tensor, w: &Tensor, s: &ConvShape) -> Result<Tensor> {
    let (xv, wv) = (x.values::<T>("conv2d")?, w.values::<T>("conv2d")?);
    let (og, kd, ohw) = (s.og(), s.kdim(), s.oh * s.ow);
    if s.o * ohw == 0 {
        return Tensor::from_vec(Vec::<T>::new(), &[s.b, s.o, s.oh, s.ow]);
    }
    let (runs, gemm_threads) = split(s.b);
    let y = collect_block_ranges(s.b, s.o * ohw, runs, |first, run| {
        let mut buf = col_buf::<T>(s);
        for (i, yb) in run.chunks_exact_mut(s.o * ohw).enumerate() {
            let yb = zeroed(yb);
            for g in 0..s.g {
                let wm = MatRef::row_major(&wv[g * og * kd..(g + 1) * og * kd], og, kd);
                let yg = &mut yb[g * og * ohw..(g + 1) * og * ohw];
                for r in row_blocks(s) {
                    // y[b, g*OG.., rows r] = W_g cols[b][:, rows r]
                    let cm = cols_of(s, &xv, first + i, g, r.clone(), &mut buf);
                    let yr = out_rows_mut(s, yg, og, &r);
                    T::gemm_threads(gemm_threads, T::one(), wm, cm, T::zero(), yr);
                }
            }
        }
    });
    Tensor::from_vec(y, &[s.b, s.o, s.oh, s.ow])
}

impl Tensor {
    /// 2-D convolution (cross-correlation, as in PyTorch), without bias.
    pub fn conv2d(&self, w: &Tensor, p: &Conv2dParams) -> Result<Tensor> {
        self.conv2d_prepared(w, p, None)
    }

    /// `conv2d` by a layer's weights `w`, whose tile packing (with bf16 products on the
    /// tiles) is kept in or found in `prepared` (see `prepared.rs`). The same values.
    pub fn conv2d_prepared(
        &self,
        w: &Tensor,
        p: &Conv2dParams,
        prepared: Option<&crate::Prepared>,
    ) -> Result<Tensor> {
        let dt = check_same_dtype("conv2d", self, w)?;
        let s = ConvShape::new(self.shape(), w.shape(), p)?;
        if depthwise::applies(&s) {
            return with_real!(dt, "conv2d", T => depthwise::forward::<T>(self, w, &s));
        }
        if dt == crate::DType::F32 && implicit::applies(&s) {
            return implicit::conv2d(self, w, &s, None, prepared);
        }
        with_real!(dt, "conv2d", T => conv2d_t::<T>(self, w, &s))
    }

    /// f32 `conv2d` with `epi` applied to each output value as it is written (see
    /// [`ConvEpilogue`]): on the implicit path in the same pass, on the others after.
    /// `prepared` as for [`Tensor::conv2d_prepared`].
    pub fn conv2d_then(
        &self,
        w: &Tensor,
        p: &Conv2dParams,
        epi: &ConvEpilogue,
        prepared: Option<&crate::Prepared>,
    ) -> Result<Tensor> {
        let dt = check_same_dtype("conv2d_then", self, w)?;
        if dt != crate::DType::F32 {
            return Err(Error::shape(
                "conv2d_then",
                &[self.shape(), w.shape()],
                format!("wants f32 tensors, got {dt:?}"),
            ));
        }
        let s = ConvShape::new(self.shape(), w.shape(), p)?;
        epi.check(&[s.b, s.o, s.oh, s.ow])?;
        if depthwise::applies(&s) {
            return epi.apply_to(&depthwise::forward::<f32>(self, w, &s)?);
        }
        if implicit::applies(&s) {
            return implicit::conv2d(self, w, &s, Some(epi), prepared);
        }
        epi.apply_to(&conv2d_t::<f32>(self, w, &s)?)
    }
}

/// dx for y = conv2d(x, w): per image, group and block of output rows, dcols = W^T dy
/// [KD, rows * OW], folded into dx[b] by col2im (for a pointwise conv the product is dx[b]
/// itself).
pub fn conv2d_input_grad(
    dy: &Tensor,
    w: &Tensor,
    x_shape: &[usize],
    p: &Conv2dParams,
) -> Result<Tensor> {
    let s = ConvShape::new(x_shape, w.shape(), p)?;
    if depthwise::applies(&s) {
        return with_real!(w.dtype(), "conv2d backward", T => depthwise::input_grad::<T>(dy, w, x_shape, &s));
    }
    conv2d_input_grad_gemm(dy, w, x_shape, &s)
}

/// `conv2d_input_grad` by GEMM and col2im (every convolution but the depthwise ones).
fn conv2d_input_grad_gemm(
    dy: &Tensor,
    w: &Tensor,
    x_shape: &[usize],
    s: &ConvShape,
) -> Result<Tensor> {
    let s = *s;
    with_real!(w.dtype(), "conv2d backward", T => {
        let (dyv, wv) = (dy.values::<T>("conv2d backward")?, w.values::<T>("conv2d backward")?);
        let (og, kd, ohw, hw) = (s.og(), s.kdim(), s.oh * s.ow, s.geom.h * s.geom.w);
        if s.c * hw == 0 {
            return Tensor::from_vec(Vec::<T>::new(), x_shape);
        }
        let (runs, gemm_threads) = split(s.b);
        // W_g^T [KD, OG] row-major, transposed once here: the GEMM reads it as the B of
        // C^T = dy^T W (see `gemm_raw`) with unit K stride, straight from memory. As W_g
        // [OG, KD] it would be packed again for every image and block.
        let wt = transpose_groups(&wv, s.g, og, kd);
        let dx = collect_block_ranges(s.b, s.c * hw, runs, |first, run| {
            let mut dcols = col_buf::<T>(&s);
            for (i, dxb) in run.chunks_exact_mut(s.c * hw).enumerate() {
                let (b, dxb) = (first + i, zeroed(dxb));
                for g in 0..s.g {
                    let wm = MatRef::row_major(&wt[g * og * kd..(g + 1) * og * kd], kd, og);
                    let dyg = &dyv[(b * s.o + g * og) * ohw..][..og * ohw];
                    let dxg = &mut dxb[g * s.cg() * hw..(g + 1) * s.cg() * hw];
                    if s.is_pointwise() {
                        // dx[b] of the group is [C/G, HW] = [KD, OHW]: written in place.
                        let dxg = MatMut::row_major(dxg, kd, ohw);
                        let dyg = MatRef::row_major(dyg, og, ohw);
                        T::gemm_threads(gemm_threads, T::one(), wm, dyg, T::zero(), dxg);
                        continue;
                    }
                    for r in row_blocks(&s) {
                        let n = (r.end - r.start) * s.ow;
                        let dc = MatMut::row_major(&mut dcols[..kd * n], kd, n);
                        let dyr = out_rows(&s, dyg, og, &r);
                        T::gemm_threads(gemm_threads, T::one(), wm, dyr, T::zero(), dc);
                        col2im_rows(&s.geom, &dcols[..kd * n], r, dxg);
                    }
                }
            }
        });
        Tensor::from_vec(dx, x_shape)
    })
}

/// dw for y = conv2d(x, w): per group dw_g = sum over images (and blocks of output rows)
/// of dy[b] cols[b]^T. Each run of images accumulates its own partial (beta = 1); the
/// partials are then added in run order.
///
/// The GEMM transposes (packs) one operand's block and reads the other in place: with
/// row-major dw_g it packs the columns [KD, rows], with column-major dw_g (dw_g^T [KD, OG],
/// transposed back once at the end) dy's [OG, rows]. The smaller is packed: OG <= KD for
/// every 3x3 conv (a ninth of the elements when C = O), but not for a widening 1x1.
pub fn conv2d_weight_grad(
    dy: &Tensor,
    x: &Tensor,
    w_shape: &[usize],
    p: &Conv2dParams,
) -> Result<Tensor> {
    let s = ConvShape::new(x.shape(), w_shape, p)?;
    if depthwise::applies(&s) {
        return with_real!(x.dtype(), "conv2d backward", T => depthwise::weight_grad::<T>(dy, x, w_shape, &s));
    }
    conv2d_weight_grad_gemm(dy, x, w_shape, &s)
}

/// `conv2d_weight_grad` by GEMM over the unfolded columns (every convolution but the
/// depthwise ones).
fn conv2d_weight_grad_gemm(
    dy: &Tensor,
    x: &Tensor,
    w_shape: &[usize],
    s: &ConvShape,
) -> Result<Tensor> {
    let s = *s;
    with_real!(x.dtype(), "conv2d backward", T => {
        let (dyv, xv) = (dy.values::<T>("conv2d backward")?, x.values::<T>("conv2d backward")?);
        let (og, kd, ohw) = (s.og(), s.kdim(), s.oh * s.ow);
        if s.o * kd == 0 {
            return Tensor::from_vec(Vec::<T>::new(), w_shape);
        }
        let (runs, gemm_threads) = weight_grad_split(s.b);
        let per_run = s.b.div_ceil(runs);
        let col_major = og <= kd;
        // Element (o, j) of dw_g at o * rs + j * cs.
        let (rs, cs) = if col_major { (1, og) } else { (kd, 1) };
        let mut partial = vec![T::zero(); runs * s.o * kd];
        for_each_block_range(&mut partial, s.o * kd, runs, |r0, dw| {
            let mut buf = col_buf::<T>(&s);
            for b in r0 * per_run..((r0 + 1) * per_run).min(s.b) {
                for g in 0..s.g {
                    let dyg = &dyv[(b * s.o + g * og) * ohw..][..og * ohw];
                    let dwg = &mut dw[g * og * kd..(g + 1) * og * kd];
                    for r in row_blocks(&s) {
                        let d = out_rows(&s, dyg, og, &r);
                        let cm = cols_of(&s, &xv, b, g, r, &mut buf);
                        let dwm = MatMut::new(&mut *dwg, og, kd, rs, cs);
                        T::gemm_threads(gemm_threads, T::one(), d, cm.t(), T::one(), dwm);
                    }
                }
            }
        });
        let mut parts = partial.chunks_exact(s.o * kd);
        let mut dw = parts.next().expect("at least one run").to_vec();
        for part in parts {
            for (a, &v) in dw.iter_mut().zip(part) {
                *a += v;
            }
        }
        if col_major {
            dw = transpose_groups(&dw, s.g, kd, og);
        }
        Tensor::from_vec(dw, w_shape)
    })
}
