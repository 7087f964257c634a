//! im2col / col2im: unfold image patches into GEMM columns and fold gradients back.
//!
//! Layout (one image): input C x H x W row-major; columns (C * KH * KW) x (OH * OW)
//! row-major, so conv2d is W[O, C*KH*KW] x cols[C*KH*KW, OH*OW].

use crate::Real;

/// The geometry of one 2-D convolution window sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeom {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: (usize, usize),
    pub pad: (usize, usize),
    pub dilation: (usize, usize),
}

impl ConvGeom {
    /// Output height and width; None if the (dilated) kernel does not fit the padded input.
    pub fn out_hw(&self) -> Option<(usize, usize)> {
        let eff_h = self.dilation.0 * (self.kh.checked_sub(1)?) + 1;
        let eff_w = self.dilation.1 * (self.kw.checked_sub(1)?) + 1;
        let ph = self.h + 2 * self.pad.0;
        let pw = self.w + 2 * self.pad.1;
        if eff_h > ph || eff_w > pw || self.stride.0 == 0 || self.stride.1 == 0 {
            return None;
        }
        Some((
            (ph - eff_h) / self.stride.0 + 1,
            (pw - eff_w) / self.stride.1 + 1,
        ))
    }
}

/// cols[(c, ki, kj), (oi, oj)] = input[c, oi*s + ki*d - p, oj*s + kj*d - p], 0 outside.
pub fn im2col<T: Real>(g: &ConvGeom, input: &[T], cols: &mut [T]) {
    let (oh, ow) = g.out_hw().expect("im2col: kernel does not fit");
    assert_eq!(input.len(), g.c * g.h * g.w);
    assert_eq!(cols.len(), g.c * g.kh * g.kw * oh * ow);
    let mut row = 0;
    for c in 0..g.c {
        for ki in 0..g.kh {
            for kj in 0..g.kw {
                let out = &mut cols[row * oh * ow..(row + 1) * oh * ow];
                for oi in 0..oh {
                    let ii = (oi * g.stride.0 + ki * g.dilation.0) as isize - g.pad.0 as isize;
                    for oj in 0..ow {
                        let jj = (oj * g.stride.1 + kj * g.dilation.1) as isize - g.pad.1 as isize;
                        out[oi * ow + oj] =
                            if ii >= 0 && jj >= 0 && (ii as usize) < g.h && (jj as usize) < g.w {
                                input[(c * g.h + ii as usize) * g.w + jj as usize]
                            } else {
                                T::zero()
                            };
                    }
                }
                row += 1;
            }
        }
    }
}

/// The adjoint of im2col: input_grad += fold(cols).
pub fn col2im<T: Real>(g: &ConvGeom, cols: &[T], input_grad: &mut [T]) {
    let (oh, ow) = g.out_hw().expect("col2im: kernel does not fit");
    assert_eq!(input_grad.len(), g.c * g.h * g.w);
    assert_eq!(cols.len(), g.c * g.kh * g.kw * oh * ow);
    let mut row = 0;
    for c in 0..g.c {
        for ki in 0..g.kh {
            for kj in 0..g.kw {
                let src = &cols[row * oh * ow..(row + 1) * oh * ow];
                for oi in 0..oh {
                    let ii = (oi * g.stride.0 + ki * g.dilation.0) as isize - g.pad.0 as isize;
                    if ii < 0 || ii as usize >= g.h {
                        continue;
                    }
                    for oj in 0..ow {
                        let jj = (oj * g.stride.1 + kj * g.dilation.1) as isize - g.pad.1 as isize;
                        if jj >= 0 && (jj as usize) < g.w {
                            input_grad[(c * g.h + ii as usize) * g.w + jj as usize] +=
                                src[oi * ow + oj];
                        }
                    }
                }
                row += 1;
            }
        }
    }
}
