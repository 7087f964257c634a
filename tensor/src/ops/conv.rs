//! 2-D convolution by im2col + GEMM, with a 1x1 fast path, and the two backward products
//! (input and weight gradients) that autograd uses.
//!
//! x: [B, C, H, W], w: [O, C/G, KH, KW] -> y: [B, O, OH, OW]; G groups.

use crate::dtype::Elem;
use crate::tensor::check_same_dtype;
use crate::{with_real, Error, Result, Tensor};
use humain_kernels::im2col::{col2im_batch, im2col_batch, ConvGeom, Images};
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

// Layout: the batch is never copied into one wide [KD, B*OHW] matrix. Each image's
// columns cols[b] = im2col(x[b]) [KD, OHW] lie back to back, and one strided-batched GEMM
// computes y[b] = W cols[b] straight into y's [B, O, OHW] layout (A broadcast, stride 0).
// A 1x1 stride-1 convolution needs no columns at all: x[b] itself is [C, HW].

/// Group g's input channels of every image: C/G planes of H*W, one image every C*H*W.
fn group_images(s: &ConvShape, g: usize) -> Images {
    let hw = s.geom.h * s.geom.w;
    Images {
        batch: s.b,
        offset: g * s.cg() * hw,
        stride: s.c * hw,
        len: s.cg() * hw,
    }
}

/// The columns of group g for every image, [B, KD, OHW] (empty for a pointwise conv,
/// whose columns are the input itself).
fn columns<T: Elem>(s: &ConvShape, x: &[T], g: usize) -> Vec<T> {
    if s.is_pointwise() {
        return Vec::new();
    }
    let mut cols = vec![T::zero(); s.b * s.kdim() * s.oh * s.ow];
    im2col_batch(&s.geom, x, group_images(s, g), &mut cols);
    cols
}

/// Group g's columns as the B operand of a batched GEMM: (data, [KD, OHW] view, batch stride).
fn columns_view<'a, T: Elem>(
    s: &ConvShape,
    x: &'a [T],
    cols: &'a [T],
    g: usize,
) -> (MatRef<'a, T>, usize) {
    let (kd, ohw) = (s.kdim(), s.oh * s.ow);
    if s.is_pointwise() {
        let at = group_images(s, g);
        (MatRef::row_major(&x[at.offset..], kd, ohw), at.stride)
    } else {
        (MatRef::row_major(cols, kd, ohw), kd * ohw)
    }
}

fn conv2d_t<T: Elem>(x: &Tensor, w: &Tensor, s: &ConvShape) -> Result<Tensor> {
    let (xv, wv) = (x.values::<T>("conv2d")?, w.values::<T>("conv2d")?);
    let (og, kd, ohw) = (s.og(), s.kdim(), s.oh * s.ow);
    let mut y = vec![T::zero(); s.b * s.o * ohw];
    for g in 0..s.g {
        let cols = columns(s, &xv, g);
        let (cm, c_bs) = columns_view(s, &xv, &cols, g);
        let wm = MatRef::row_major(&wv[g * og * kd..(g + 1) * og * kd], og, kd);
        // y[b, g*OG.., :] = W_g cols[b]
        let yg = MatMut::row_major(&mut y[g * og * ohw..], og, ohw);
        T::gemm_batched(s.b, T::one(), wm, 0, cm, c_bs, T::zero(), yg, s.o * ohw);
    }
    Tensor::from_vec(y, &[s.b, s.o, s.oh, s.ow])
}

/// dy[b] of group g as a batched GEMM operand: [OG, OHW] views, one every O*OHW.
fn grad_view<'a, T: Elem>(s: &ConvShape, dy: &'a [T], g: usize) -> MatRef<'a, T> {
    let (og, ohw) = (s.og(), s.oh * s.ow);
    MatRef::row_major(&dy[g * og * ohw..], og, ohw)
}

impl Tensor {
    /// 2-D convolution (cross-correlation, as in PyTorch), without bias.
    pub fn conv2d(&self, w: &Tensor, p: &Conv2dParams) -> Result<Tensor> {
        let dt = check_same_dtype("conv2d", self, w)?;
        let s = ConvShape::new(self.shape(), w.shape(), p)?;
        with_real!(dt, "conv2d", T => conv2d_t::<T>(self, w, &s))
    }
}

/// dx for y = conv2d(x, w): per group, dcols[b] = W^T dy[b] (one batched GEMM), then
/// col2im per image.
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
        let mut dx = vec![T::zero(); s.b * s.c * hw];
        let mut dcols = vec![T::zero(); if s.is_pointwise() { 0 } else { s.b * kd * ohw }];
        for g in 0..s.g {
            let wm = MatRef::row_major(&wv[g * og * kd..(g + 1) * og * kd], og, kd).t();
            let dyg = grad_view(&s, &dyv, g);
            let at = group_images(&s, g);
            if s.is_pointwise() {
                // dx[b] of the group is [C/G, HW] = [KD, OHW]: written in place.
                let dxg = MatMut::row_major(&mut dx[at.offset..], kd, ohw);
                T::gemm_batched(s.b, T::one(), wm, 0, dyg, s.o * ohw, T::zero(), dxg, at.stride);
            } else {
                let dc = MatMut::row_major(&mut dcols, kd, ohw);
                T::gemm_batched(s.b, T::one(), wm, 0, dyg, s.o * ohw, T::zero(), dc, kd * ohw);
                col2im_batch(&s.geom, &dcols, &mut dx, at);
            }
        }
        Tensor::from_vec(dx, x_shape)
    })
}

/// dw for y = conv2d(x, w): per group dw_g = sum over images of dy[b] cols[b]^T, one GEMM
/// per image accumulating into dw (beta = 1 after the first).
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
        let mut dw = vec![T::zero(); s.o * kd];
        for g in 0..s.g {
            let cols = columns(&s, &xv, g);
            let (cm, c_bs) = columns_view(&s, &xv, &cols, g);
            let dyg = grad_view(&s, &dyv, g);
            let dwg = &mut dw[g * og * kd..(g + 1) * og * kd];
            for b in 0..s.b {
                let d = MatRef::new(&dyg.data[b * s.o * ohw..], og, ohw, dyg.rs, dyg.cs);
                let c = MatRef::new(&cm.data[b * c_bs..], kd, ohw, cm.rs, cm.cs);
                let beta = if b == 0 { T::zero() } else { T::one() };
                T::gemm(T::one(), d, c.t(), beta, MatMut::row_major(dwg, og, kd));
            }
        }
        Tensor::from_vec(dw, w_shape)
    })
}
