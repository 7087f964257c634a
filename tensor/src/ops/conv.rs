//! 2-D convolution by im2col + GEMM, with a 1x1 fast path, and the two backward products
//! (input and weight gradients) that autograd uses.
//!
//! x: [B, C, H, W], w: [O, C/G, KH, KW] -> y: [B, O, OH, OW]; G groups.

use crate::dtype::Elem;
use crate::tensor::check_same_dtype;
use crate::{with_real, Error, Result, Tensor};
use humain_kernels::im2col::{col2im, im2col, ConvGeom};
use humain_kernels::{MatMut, MatRef, Real};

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
        if g == 0 || x[1] % g != 0 || w[0] % g != 0 || w[1] * g != x[1] {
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

/// The "wide" column matrix of group `g` for the whole batch: [C/G*KH*KW, B*OH*OW], image
/// b's columns at b*OH*OW. One GEMM per group then covers every image (large N, so the
/// GEMM's blocking and threads pay off), where a GEMM per image would be small.
fn wide_columns<T: Elem>(s: &ConvShape, x: &[T], g: usize) -> Vec<T> {
    let (hw, ohw, kd) = (s.geom.h * s.geom.w, s.oh * s.ow, s.kdim());
    let n = s.b * ohw;
    let mut wide = vec![T::zero(); kd * n];
    let mut one = vec![T::zero(); if s.is_pointwise() { 0 } else { kd * ohw }];
    for b in 0..s.b {
        let start = (b * s.c + g * s.cg()) * hw;
        let img = &x[start..start + s.cg() * hw];
        let cols: &[T] = if s.is_pointwise() {
            img
        } else {
            im2col(&s.geom, img, &mut one);
            &one
        };
        for r in 0..kd {
            wide[r * n + b * ohw..r * n + (b + 1) * ohw]
                .copy_from_slice(&cols[r * ohw..(r + 1) * ohw]);
        }
    }
    wide
}

fn conv2d_t<T: Elem>(x: &Tensor, w: &Tensor, s: &ConvShape) -> Result<Tensor> {
    let (xv, wv) = (x.values::<T>("conv2d")?, w.values::<T>("conv2d")?);
    let (og, kd, ohw) = (s.og(), s.kdim(), s.oh * s.ow);
    let n = s.b * ohw;
    let mut y = vec![T::zero(); s.b * s.o * ohw];
    let mut yg = vec![T::zero(); og * n];
    for g in 0..s.g {
        let cols = wide_columns(s, &xv, g);
        let wm = MatRef::row_major(&wv[g * og * kd..(g + 1) * og * kd], og, kd);
        T::gemm(
            T::one(),
            wm,
            MatRef::row_major(&cols, kd, n),
            T::zero(),
            MatMut::row_major(&mut yg, og, n),
        );
        // [OG, B, OHW] -> y[B, O, OHW]
        for b in 0..s.b {
            for o in 0..og {
                let dst = (b * s.o + g * og + o) * ohw;
                y[dst..dst + ohw].copy_from_slice(&yg[o * n + b * ohw..o * n + (b + 1) * ohw]);
            }
        }
    }
    Tensor::from_vec(y, &[s.b, s.o, s.oh, s.ow])
}

/// dy[B, O, OHW] of group g as [OG, B*OHW].
fn wide_grad<T: Elem>(s: &ConvShape, dy: &[T], g: usize) -> Vec<T> {
    let (og, ohw) = (s.og(), s.oh * s.ow);
    let n = s.b * ohw;
    let mut out = vec![T::zero(); og * n];
    for b in 0..s.b {
        for o in 0..og {
            let src = (b * s.o + g * og + o) * ohw;
            out[o * n + b * ohw..o * n + (b + 1) * ohw].copy_from_slice(&dy[src..src + ohw]);
        }
    }
    out
}

impl Tensor {
    /// 2-D convolution (cross-correlation, as in PyTorch), without bias.
    pub fn conv2d(&self, w: &Tensor, p: &Conv2dParams) -> Result<Tensor> {
        let dt = check_same_dtype("conv2d", self, w)?;
        let s = ConvShape::new(self.shape(), w.shape(), p)?;
        with_real!(dt, "conv2d", T => conv2d_t::<T>(self, w, &s))
    }
}

/// dx for y = conv2d(x, w): per group, dcols = W^T dy over the whole batch, then col2im
/// per image.
pub fn conv2d_input_grad(
    dy: &Tensor,
    w: &Tensor,
    x_shape: &[usize],
    p: &Conv2dParams,
) -> Result<Tensor> {
    let s = ConvShape::new(x_shape, w.shape(), p)?;
    with_real!(w.dtype(), "conv2d backward", T => {
        let (dyv, wv) = (dy.values::<T>("conv2d backward")?, w.values::<T>("conv2d backward")?);
        let (og, kd, ohw, hw) = (s.og(), s.kdim(), s.oh * s.ow, s.geom.h * s.geom.w);
        let n = s.b * ohw;
        let mut dx = vec![T::zero(); s.b * s.c * hw];
        let mut dcols = vec![T::zero(); kd * n];
        let mut one = vec![T::zero(); kd * ohw];
        for g in 0..s.g {
            let dyg = wide_grad(&s, &dyv, g);
            let wm = MatRef::row_major(&wv[g * og * kd..(g + 1) * og * kd], og, kd).t();
            T::gemm(T::one(), wm, MatRef::row_major(&dyg, og, n), T::zero(), MatMut::row_major(&mut dcols, kd, n));
            for b in 0..s.b {
                for r in 0..kd {
                    one[r * ohw..(r + 1) * ohw].copy_from_slice(&dcols[r * n + b * ohw..r * n + (b + 1) * ohw]);
                }
                let xs = (b * s.c + g * s.cg()) * hw;
                let dximg = &mut dx[xs..xs + s.cg() * hw];
                if s.is_pointwise() {
                    dximg.copy_from_slice(&one);
                } else {
                    col2im(&s.geom, &one, dximg);
                }
            }
        }
        Tensor::from_vec(dx, x_shape)
    })
}

/// dw for y = conv2d(x, w): per group one GEMM, dy [OG, B*OHW] x cols^T [B*OHW, KD].
pub fn conv2d_weight_grad(
    dy: &Tensor,
    x: &Tensor,
    w_shape: &[usize],
    p: &Conv2dParams,
) -> Result<Tensor> {
    let s = ConvShape::new(x.shape(), w_shape, p)?;
    with_real!(x.dtype(), "conv2d backward", T => {
        let (dyv, xv) = (dy.values::<T>("conv2d backward")?, x.values::<T>("conv2d backward")?);
        let (og, kd, ohw) = (s.og(), s.kdim(), s.oh * s.ow);
        let n = s.b * ohw;
        let mut dw = vec![T::zero(); s.o * kd];
        for g in 0..s.g {
            let cols = wide_columns(&s, &xv, g);
            let dyg = wide_grad(&s, &dyv, g);
            let dwm = MatMut::row_major(&mut dw[g * og * kd..(g + 1) * og * kd], og, kd);
            T::gemm(T::one(), MatRef::row_major(&dyg, og, n), MatRef::row_major(&cols, kd, n).t(), T::zero(), dwm);
        }
        Tensor::from_vec(dw, w_shape)
    })
}
