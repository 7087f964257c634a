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

/// The column matrix of image `b`, group `g`: [C/G*KH*KW, OH*OW]. For a 1x1 stride-1
/// convolution it is the input itself, so no copy is made.
fn columns<'a, T: Elem>(
    s: &ConvShape,
    x: &'a [T],
    b: usize,
    g: usize,
    buf: &'a mut Vec<T>,
) -> &'a [T] {
    let hw = s.geom.h * s.geom.w;
    let start = (b * s.c + g * s.cg()) * hw;
    let img = &x[start..start + s.cg() * hw];
    if s.is_pointwise() {
        return img;
    }
    buf.resize(s.kdim() * s.oh * s.ow, T::zero());
    im2col(&s.geom, img, buf);
    buf
}

fn conv2d_t<T: Elem>(x: &Tensor, w: &Tensor, s: &ConvShape) -> Result<Tensor> {
    let (xv, wv) = (x.values::<T>("conv2d")?, w.values::<T>("conv2d")?);
    let (og, kd, ohw) = (s.og(), s.kdim(), s.oh * s.ow);
    let mut y = vec![T::zero(); s.b * s.o * ohw];
    let mut buf = Vec::new();
    for b in 0..s.b {
        for g in 0..s.g {
            let cols = columns(s, &xv, b, g, &mut buf);
            let wm = MatRef::row_major(&wv[g * og * kd..(g + 1) * og * kd], og, kd);
            let start = (b * s.o + g * og) * ohw;
            let ym = MatMut::row_major(&mut y[start..start + og * ohw], og, ohw);
            T::gemm(
                T::one(),
                wm,
                MatRef::row_major(cols, kd, ohw),
                T::zero(),
                ym,
            );
        }
    }
    Tensor::from_vec(y, &[s.b, s.o, s.oh, s.ow])
}

impl Tensor {
    /// 2-D convolution (cross-correlation, as in PyTorch), without bias.
    pub fn conv2d(&self, w: &Tensor, p: &Conv2dParams) -> Result<Tensor> {
        let dt = check_same_dtype("conv2d", self, w)?;
        let s = ConvShape::new(self.shape(), w.shape(), p)?;
        with_real!(dt, "conv2d", T => conv2d_t::<T>(self, w, &s))
    }
}

/// dx for y = conv2d(x, w): per image and group, dcols = W^T dy, then col2im.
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
        let mut dcols = vec![T::zero(); kd * ohw];
        for b in 0..s.b {
            for g in 0..s.g {
                let wm = MatRef::row_major(&wv[g * og * kd..(g + 1) * og * kd], og, kd).t();
                let start = (b * s.o + g * og) * ohw;
                let dym = MatRef::row_major(&dyv[start..start + og * ohw], og, ohw);
                let xs = (b * s.c + g * s.cg()) * hw;
                let dximg = &mut dx[xs..xs + s.cg() * hw];
                if s.is_pointwise() {
                    T::gemm(T::one(), wm, dym, T::zero(), MatMut::row_major(dximg, kd, ohw));
                } else {
                    T::gemm(T::one(), wm, dym, T::zero(), MatMut::row_major(&mut dcols, kd, ohw));
                    col2im(&s.geom, &dcols, dximg);
                }
            }
        }
        Tensor::from_vec(dx, x_shape)
    })
}

/// dw for y = conv2d(x, w): the sum over images of dy cols^T, per group.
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
        let mut buf = Vec::new();
        for b in 0..s.b {
            for g in 0..s.g {
                let cols = columns(&s, &xv, b, g, &mut buf);
                let start = (b * s.o + g * og) * ohw;
                let dym = MatRef::row_major(&dyv[start..start + og * ohw], og, ohw);
                let dwm = MatMut::row_major(&mut dw[g * og * kd..(g + 1) * og * kd], og, kd);
                T::gemm(T::one(), dym, MatRef::row_major(cols, kd, ohw).t(), T::one(), dwm);
            }
        }
        Tensor::from_vec(dw, w_shape)
    })
}
