//! What a convolution's output goes through as it is written, at inference: per output
//! channel o, y = x * scale[o] + shift[o], then + residual, then ReLU (each optional). A
//! BatchNorm in eval mode folded this way closes a ResNet block without another pass over
//! the activation. The arithmetic is that of the BatchNorm's own eval pass (f32 products
//! and sums in the same order), so the fused result equals the composed one bit for bit.

use crate::{Error, Result, Tensor};
use humain_kernels::par::collect_block_ranges;

/// The per-channel affine map, residual and ReLU applied to a convolution's output.
#[derive(Clone, Copy, Debug)]
pub struct ConvEpilogue<'a> {
    /// [O]
    pub scale: &'a [f32],
    /// [O]
    pub shift: &'a [f32],
    /// [B, O, OH, OW], contiguous f32, added after the affine map.
    pub residual: Option<&'a [f32]>,
    pub relu: bool,
}

impl ConvEpilogue<'_> {
    /// Checks the sizes against an output [B, O, OH, OW].
    pub(super) fn check(&self, out: &[usize]) -> Result<()> {
        let o = out[1];
        let numel: usize = out.iter().product();
        let bad = if self.scale.len() != o || self.shift.len() != o {
            Some(format!(
                "scale and shift need one value per output channel ({o}), got {} and {}",
                self.scale.len(),
                self.shift.len()
            ))
        } else {
            match self.residual {
                Some(r) if r.len() != numel => Some(format!(
                    "the residual has {} values for an output of {numel}",
                    r.len()
                )),
                _ => None,
            }
        };
        match bad {
            Some(why) => Err(Error::shape("conv2d_then", &[out], why)),
            None => Ok(()),
        }
    }

    /// One output row of channel o: out = epilogue(row), `res` the residual's row.
    #[inline]
    pub(super) fn write_row(
        &self,
        out: &mut [std::mem::MaybeUninit<f32>],
        row: &[f32],
        o: usize,
        res: Option<&[f32]>,
    ) {
        let (k, d) = (self.scale[o], self.shift[o]);
        // As `relu` does it (NaN and -0 become 0); the branches hoisted out of the loops.
        let relu = |y: f32| if y > 0.0 { y } else { 0.0 };
        match (res, self.relu) {
            (Some(r), true) => {
                for ((o, &v), &r) in out.iter_mut().zip(row).zip(r) {
                    o.write(relu((v * k + d) + r));
                }
            }
            (Some(r), false) => {
                for ((o, &v), &r) in out.iter_mut().zip(row).zip(r) {
                    o.write((v * k + d) + r);
                }
            }
            (None, true) => {
                for (o, &v) in out.iter_mut().zip(row) {
                    o.write(relu(v * k + d));
                }
            }
            (None, false) => {
                for (o, &v) in out.iter_mut().zip(row) {
                    o.write(v * k + d);
                }
            }
        }
    }

    /// Applies the epilogue to a finished output y [B, O, OH, OW] (paths that do not fuse it).
    pub(super) fn apply_to(&self, y: &Tensor) -> Result<Tensor> {
        let sh = y.shape().to_vec();
        let (o, s) = (sh[1], sh[2] * sh[3]);
        let planes = sh[0] * o;
        if planes * s == 0 {
            return Ok(y.clone());
        }
        let v = y.values::<f32>("conv2d_then")?;
        // One plane (image, channel) per block, written row by row as the fused path does.
        let out = collect_block_ranges(planes, s, 1, |first, run| {
            for (i, out) in run.chunks_exact_mut(s).enumerate() {
                let plane = first + i;
                let res = self.residual.map(|r| &r[plane * s..(plane + 1) * s]);
                self.write_row(out, &v[plane * s..(plane + 1) * s], plane % o, res);
            }
        });
        Tensor::from_vec(out, &sh)
    }
}
