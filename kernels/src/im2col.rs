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

/// The output columns oj whose input column jj = oj * stride + off lies in [0, w): a
/// half-open range (empty if none), so the rest of an output row is padding.
fn valid_cols(off: isize, stride: usize, w: usize, ow: usize) -> (usize, usize) {
    let s = stride as isize;
    let lo = if off >= 0 { 0 } else { (-off + s - 1) / s };
    let last = w as isize - 1 - off; // largest oj * stride allowed
    let hi = if last < 0 { 0 } else { last / s + 1 };
    let hi = (hi as usize).min(ow);
    ((lo as usize).min(hi), hi)
}

/// dst[t] = src[S t]; `src` holds exactly the elements read ((len - 1) S + 1). A constant
/// stride lets the compiler use wide loads and shuffles instead of one element at a time;
/// for that every chunk must be whole, so the last element (alone in its chunk) is copied
/// apart.
#[inline]
fn gather<T: Copy, const S: usize>(dst: &mut [T], src: &[T]) {
    let Some((last, head)) = dst.split_last_mut() else {
        return;
    };
    for (d, c) in head.iter_mut().zip(src.chunks_exact(S)) {
        *d = c[0];
    }
    *last = src[head.len() * S];
}

fn gather_dyn<T: Copy>(dst: &mut [T], src: &[T], s: usize) {
    for (d, &v) in dst.iter_mut().zip(src.iter().step_by(s)) {
        *d = v;
    }
}

/// The number of output rows in `rows` and the output width, checking the block lies in
/// the output of a kernel that fits.
fn row_block(g: &ConvGeom, rows: &std::ops::Range<usize>, what: &str) -> (usize, usize) {
    let (oh, ow) = g
        .out_hw()
        .unwrap_or_else(|| panic!("{what}: kernel does not fit"));
    assert!(
        rows.start <= rows.end && rows.end <= oh,
        "{what}: rows outside the output"
    );
    (rows.end - rows.start, ow)
}

/// cols[(c, ki, kj), (oi, oj)] = input[c, oi*s + ki*d - p, oj*s + kj*d - p], 0 outside.
///
/// Row by row: each output row (fixed c, ki, kj, oi) is one input row sampled at a fixed
/// stride, with zeros where the window hangs over the padding. So each is a zero fill, a
/// copy (a memcpy at stride 1, a strided gather otherwise) and a zero fill, with no
/// per-element bounds tests.
pub fn im2col<T: Real>(g: &ConvGeom, input: &[T], cols: &mut [T]) {
    let (oh, _) = g.out_hw().expect("im2col: kernel does not fit");
    im2col_rows(g, input, 0..oh, cols)
}

/// The columns of the output rows `rows` only: cols [C*KH*KW, rows.len() * OW], the
/// matching column block of [`im2col`]'s result. A block of rows keeps the columns small
/// enough to stay in cache until the GEMM packs them.
pub fn im2col_rows<T: Real>(
    g: &ConvGeom,
    input: &[T],
    rows: std::ops::Range<usize>,
    cols: &mut [T],
) {
    let (nrows, ow) = row_block(g, &rows, "im2col");
    assert_eq!(input.len(), g.c * g.h * g.w);
    assert_eq!(cols.len(), g.c * g.kh * g.kw * nrows * ow);
    if nrows * ow == 0 {
        return;
    }
    if g.stride == (1, 1) && ow == g.w {
        return im2col_rows_unit_stride(g, input, rows, cols);
    }
    let (s0, s1) = g.stride;
    for (row, out) in cols.chunks_exact_mut(nrows * ow).enumerate() {
        let (c, ki, kj) = (row / (g.kh * g.kw), row / g.kw % g.kh, row % g.kw);
        let off = (kj * g.dilation.1) as isize - g.pad.1 as isize;
        let (lo, hi) = valid_cols(off, s1, g.w, ow);
        let plane = &input[c * g.h * g.w..(c + 1) * g.h * g.w];
        for (oi, o) in rows.clone().zip(out.chunks_exact_mut(ow)) {
            let ii = (oi * s0 + ki * g.dilation.0) as isize - g.pad.0 as isize;
            if ii < 0 || ii as usize >= g.h || lo == hi {
                o.fill(T::zero());
                continue;
            }
            let src = &plane[ii as usize * g.w..(ii as usize + 1) * g.w];
            let j0 = (lo as isize * s1 as isize + off) as usize;
            // Interior rows have no padding at all: skip the (call-sized) empty fills.
            if lo > 0 {
                o[..lo].fill(T::zero());
            }
            let len = hi - lo;
            // Exactly the (len - 1) * s1 + 1 input elements that are read.
            let src = &src[j0..j0 + (len - 1) * s1 + 1];
            match s1 {
                1 => o[lo..hi].copy_from_slice(src),
                2 => gather::<T, 2>(&mut o[lo..hi], src),
                _ => gather_dyn(&mut o[lo..hi], src, s1),
            }
            if hi < ow {
                o[hi..].fill(T::zero());
            }
        }
    }
}

/// [`im2col_rows`] for stride 1 and OW == W (a 3x3 pad 1 conv): output row oi of one row
/// (c, ki, kj) of the columns is input row oi + ki d - p shifted by off = kj d - p, so
/// consecutive output rows read consecutive input rows and the whole block is one copy of
/// a contiguous run of the plane, after which the |off| entries of each row that wrapped
/// round to the neighbouring input row are zeroed. (Row by row, the copies are OW long: a
/// call each, for 6 to 48 floats in the student.)
fn im2col_rows_unit_stride<T: Real>(
    g: &ConvGeom,
    input: &[T],
    rows: std::ops::Range<usize>,
    cols: &mut [T],
) {
    let (w, hw) = (g.w as isize, g.h * g.w);
    let nrows = rows.end - rows.start;
    for (row, out) in cols.chunks_exact_mut(nrows * g.w).enumerate() {
        let (c, ki, kj) = (row / (g.kh * g.kw), row / g.kw % g.kh, row % g.kw);
        let off = (kj * g.dilation.1) as isize - g.pad.1 as isize;
        let shift = (ki * g.dilation.0) as isize - g.pad.0 as isize;
        // The output rows [lo, hi) of the block whose input row oi + shift is inside.
        let lo = (rows.start as isize).max(-shift).min(rows.end as isize);
        let hi = (rows.end as isize).min(g.h as isize - shift).max(lo);
        let (a, b) = (
            (lo as usize - rows.start) * g.w,
            (hi as usize - rows.start) * g.w,
        );
        if off.abs() >= w || a == b {
            out.fill(T::zero());
            continue;
        }
        out[..a].fill(T::zero());
        out[b..].fill(T::zero());
        // out[a..b] = plane[start..start + b - a], clipped to the plane: what is cut off
        // (|off| entries at either end) is wrapped entries, zeroed below.
        let plane = &input[c * hw..(c + 1) * hw];
        let start = (lo + shift) * w + off;
        let (s0, s1) = (start.max(0), (start + (b - a) as isize).min(hw as isize));
        let d0 = a + (s0 - start) as usize;
        out[d0..d0 + (s1 - s0) as usize].copy_from_slice(&plane[s0 as usize..s1 as usize]);
        let wrap = off.unsigned_abs();
        for o in out[a..b].chunks_exact_mut(g.w) {
            if off > 0 {
                o[g.w - wrap..].fill(T::zero());
            } else {
                o[..wrap].fill(T::zero());
            }
        }
    }
}

/// The adjoint of im2col: input_grad += fold(cols). Same row decomposition as [`im2col`];
/// contributions reach each input element in the same order as in [`col2im_reference`], so
/// the results are identical.
pub fn col2im<T: Real>(g: &ConvGeom, cols: &[T], input_grad: &mut [T]) {
    let (oh, _) = g.out_hw().expect("col2im: kernel does not fit");
    col2im_rows(g, cols, 0..oh, input_grad)
}

/// [`col2im`] of the columns of output rows `rows` only (the block [`im2col_rows`] makes):
/// input_grad += their fold. Folding a conv's row blocks in turn sums the same terms as
/// one [`col2im`], in another order.
pub fn col2im_rows<T: Real>(
    g: &ConvGeom,
    cols: &[T],
    rows: std::ops::Range<usize>,
    input_grad: &mut [T],
) {
    let (nrows, ow) = row_block(g, &rows, "col2im");
    assert_eq!(input_grad.len(), g.c * g.h * g.w);
    assert_eq!(cols.len(), g.c * g.kh * g.kw * nrows * ow);
    if nrows * ow == 0 {
        return;
    }
    let (s0, s1) = g.stride;
    for (row, src_rows) in cols.chunks_exact(nrows * ow).enumerate() {
        let (c, ki, kj) = (row / (g.kh * g.kw), row / g.kw % g.kh, row % g.kw);
        let off = (kj * g.dilation.1) as isize - g.pad.1 as isize;
        let (lo, hi) = valid_cols(off, s1, g.w, ow);
        if lo == hi {
            continue;
        }
        let plane = &mut input_grad[c * g.h * g.w..(c + 1) * g.h * g.w];
        for (oi, src) in rows.clone().zip(src_rows.chunks_exact(ow)) {
            let ii = (oi * s0 + ki * g.dilation.0) as isize - g.pad.0 as isize;
            if ii < 0 || ii as usize >= g.h {
                continue;
            }
            let dst = &mut plane[ii as usize * g.w..(ii as usize + 1) * g.w];
            let j0 = (lo as isize * s1 as isize + off) as usize;
            if s1 == 1 {
                for (d, &v) in dst[j0..j0 + (hi - lo)].iter_mut().zip(&src[lo..hi]) {
                    *d += v;
                }
            } else {
                for (d, &v) in dst[j0..].iter_mut().step_by(s1).zip(&src[lo..hi]) {
                    *d += v;
                }
            }
        }
    }
}

/// Where the images of a batch lie in one buffer: image b's `len` elements start at
/// `offset + b * stride` (a group of channels of an NCHW tensor: offset g*C/G*H*W, stride
/// C*H*W, len C/G*H*W).
#[derive(Clone, Copy, Debug)]
pub struct Images {
    pub batch: usize,
    pub offset: usize,
    pub stride: usize,
    pub len: usize,
}

impl Images {
    fn check(&self, buf: usize) {
        if self.batch > 0 {
            assert!(
                self.len <= self.stride || self.batch == 1,
                "Images: overlapping images"
            );
            assert!(
                self.offset + (self.batch - 1) * self.stride + self.len <= buf,
                "Images: the batch overruns a buffer of {buf}"
            );
        }
    }
}

/// [`im2col`] of every image of a batch: cols[b] (C*KH*KW*OH*OW each, back to back) from
/// the image `at` describes. Parallel over images under the `threads` feature.
pub fn im2col_batch<T: Real>(g: &ConvGeom, input: &[T], at: Images, cols: &mut [T]) {
    at.check(input.len());
    let (oh, ow) = g.out_hw().expect("im2col: kernel does not fit");
    let per = g.c * g.kh * g.kw * oh * ow;
    assert_eq!(cols.len(), at.batch * per);
    if per == 0 {
        return;
    }
    let one = |b: usize, out: &mut [T]| {
        let start = at.offset + b * at.stride;
        im2col(g, &input[start..start + at.len], out)
    };
    #[cfg(feature = "threads")]
    {
        use rayon::prelude::*;
        cols.par_chunks_mut(per)
            .enumerate()
            .for_each(|(b, out)| one(b, out));
    }
    #[cfg(not(feature = "threads"))]
    for (b, out) in cols.chunks_mut(per).enumerate() {
        one(b, out);
    }
}

/// [`col2im`] of every image of a batch: grad's images (as `at` describes) += fold(cols[b]).
/// Parallel over images under the `threads` feature.
pub fn col2im_batch<T: Real>(g: &ConvGeom, cols: &[T], grad: &mut [T], at: Images) {
    at.check(grad.len());
    let (oh, ow) = g.out_hw().expect("col2im: kernel does not fit");
    let per = g.c * g.kh * g.kw * oh * ow;
    assert_eq!(cols.len(), at.batch * per);
    if per == 0 || at.batch == 0 {
        return;
    }
    // Image b owns grad[offset + b*stride..][..len]: chunks of `stride` starting at offset.
    let region = &mut grad[at.offset..];
    let one =
        |b: usize, chunk: &mut [T]| col2im(g, &cols[b * per..(b + 1) * per], &mut chunk[..at.len]);
    #[cfg(feature = "threads")]
    {
        use rayon::prelude::*;
        region
            .par_chunks_mut(at.stride.max(at.len))
            .take(at.batch)
            .enumerate()
            .for_each(|(b, chunk)| one(b, chunk));
    }
    #[cfg(not(feature = "threads"))]
    for (b, chunk) in region
        .chunks_mut(at.stride.max(at.len))
        .take(at.batch)
        .enumerate()
    {
        one(b, chunk);
    }
}

/// cols[(c, ki, kj), (oi, oj)] = input[c, oi*s + ki*d - p, oj*s + kj*d - p], 0 outside.
/// The definition, as plain loops; [`im2col`] is tested against it.
pub fn im2col_reference<T: Real>(g: &ConvGeom, input: &[T], cols: &mut [T]) {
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

/// The definition of [`col2im`], as plain loops.
pub fn col2im_reference<T: Real>(g: &ConvGeom, cols: &[T], input_grad: &mut [T]) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn geom() -> impl Strategy<Value = ConvGeom> {
        (
            (1usize..4, 1usize..13, 1usize..13),
            (1usize..5, 1usize..5),
            (1usize..4, 1usize..4),
            (0usize..4, 0usize..4),
            (1usize..4, 1usize..4),
        )
            .prop_map(|((c, h, w), (kh, kw), stride, pad, dilation)| ConvGeom {
                c,
                h,
                w,
                kh,
                kw,
                stride,
                pad,
                dilation,
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// The fast paths equal the definitions exactly, for every geometry that fits.
        #[test]
        fn matches_reference(g in geom(), seed in any::<u64>()) {
            prop_assume!(g.out_hw().is_some());
            let (oh, ow) = g.out_hw().unwrap();
            let mut r = seed | 1;
            let mut next = move || {
                r ^= r << 13;
                r ^= r >> 7;
                r ^= r << 17;
                (r >> 40) as f32 / (1u64 << 24) as f32 - 0.5
            };
            let input: Vec<f32> = (0..g.c * g.h * g.w).map(|_| next()).collect();
            let n = g.c * g.kh * g.kw * oh * ow;
            let (mut fast, mut slow) = (vec![f32::NAN; n], vec![f32::NAN; n]);
            im2col(&g, &input, &mut fast);
            im2col_reference(&g, &input, &mut slow);
            prop_assert_eq!(&fast, &slow);

            let cols: Vec<f32> = (0..n).map(|_| next()).collect();
            let base: Vec<f32> = (0..input.len()).map(|_| next()).collect();
            let (mut fast, mut slow) = (base.clone(), base);
            col2im(&g, &cols, &mut fast);
            col2im_reference(&g, &cols, &mut slow);
            prop_assert_eq!(fast, slow);
        }

        /// col2im is the adjoint of im2col: <im2col(x), y> = <x, col2im(y)>.
        #[test]
        fn adjoint(g in geom()) {
            prop_assume!(g.out_hw().is_some());
            let (oh, ow) = g.out_hw().unwrap();
            let x: Vec<f64> = (0..g.c * g.h * g.w).map(|i| (i as f64 * 0.37).sin()).collect();
            let n = g.c * g.kh * g.kw * oh * ow;
            let y: Vec<f64> = (0..n).map(|i| (i as f64 * 0.91).cos()).collect();
            let mut cx = vec![0.0; n];
            im2col(&g, &x, &mut cx);
            let mut fy = vec![0.0; x.len()];
            col2im(&g, &y, &mut fy);
            let a: f64 = cx.iter().zip(&y).map(|(p, q)| p * q).sum();
            let b: f64 = x.iter().zip(&fy).map(|(p, q)| p * q).sum();
            prop_assert!((a - b).abs() <= 1e-9 * (1.0 + a.abs()), "{} vs {}", a, b);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// A block of output rows is the matching column block of the whole; folding the
        /// blocks in turn sums to the whole fold.
        #[test]
        fn row_blocks_match_the_whole(g in geom(), cut in 0usize..16, seed in any::<u64>()) {
            prop_assume!(g.out_hw().is_some());
            let (oh, ow) = g.out_hw().unwrap();
            let kd = g.c * g.kh * g.kw;
            let x: Vec<f64> = (0..g.c * g.h * g.w).map(|i| ((i as u64 ^ seed) as f64 * 0.37).sin()).collect();
            let mut whole = vec![0.0; kd * oh * ow];
            im2col(&g, &x, &mut whole);
            let cut = cut.min(oh);
            let mut folded = vec![0.0; x.len()];
            for r in [0..cut, cut..oh] {
                let n = (r.end - r.start) * ow;
                let mut block = vec![f64::NAN; kd * n];
                im2col_rows(&g, &x, r.clone(), &mut block);
                for k in 0..kd {
                    prop_assert_eq!(&block[k * n..(k + 1) * n], &whole[k * oh * ow + r.start * ow..][..n]);
                }
                col2im_rows(&g, &block, r, &mut folded);
            }
            let mut want = vec![0.0; x.len()];
            col2im(&g, &whole, &mut want);
            for (a, b) in folded.iter().zip(&want) {
                prop_assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()));
            }
        }
    }

    #[test]
    fn batched_equals_one_image_at_a_time() {
        // Three images of 5 channels; the batch helpers see channels 2..4 (a group).
        let g = ConvGeom {
            c: 2,
            h: 7,
            w: 6,
            kh: 3,
            kw: 3,
            stride: (2, 1),
            pad: (1, 1),
            dilation: (1, 1),
        };
        let (oh, ow) = g.out_hw().unwrap();
        let (hw, per) = (g.h * g.w, g.c * 9 * oh * ow);
        let at = Images {
            batch: 3,
            offset: 2 * hw,
            stride: 5 * hw,
            len: 2 * hw,
        };
        let x: Vec<f32> = (0..3 * 5 * hw).map(|i| (i as f32 * 0.7).sin()).collect();
        let mut cols = vec![f32::NAN; 3 * per];
        im2col_batch(&g, &x, at, &mut cols);
        let mut grad = vec![1.0f32; x.len()];
        col2im_batch(&g, &cols, &mut grad, at);
        for b in 0..3 {
            let img = &x[2 * hw + b * 5 * hw..][..2 * hw];
            let mut one = vec![0.0; per];
            im2col(&g, img, &mut one);
            assert_eq!(&cols[b * per..(b + 1) * per], &one[..]);
            let mut back = vec![1.0; 2 * hw];
            col2im(&g, &one, &mut back);
            assert_eq!(&grad[2 * hw + b * 5 * hw..][..2 * hw], &back[..]);
            // The other channels are untouched.
            assert!(grad[b * 5 * hw..][..2 * hw].iter().all(|&v| v == 1.0));
        }
    }

    #[test]
    fn typical_layers() {
        // 3x3 stride 1 pad 1, 3x3 stride 2 pad 1, 1x1, 7x7 stride 2 pad 3: the shapes that
        // matter, at a realistic size.
        for (k, s, p) in [(3, 1, 1), (3, 2, 1), (1, 1, 0), (7, 2, 3), (2, 2, 0)] {
            let g = ConvGeom {
                c: 3,
                h: 20,
                w: 23,
                kh: k,
                kw: k,
                stride: (s, s),
                pad: (p, p),
                dilation: (1, 1),
            };
            let (oh, ow) = g.out_hw().unwrap();
            let input: Vec<f32> = (0..g.c * g.h * g.w).map(|i| i as f32).collect();
            let n = g.c * k * k * oh * ow;
            let (mut fast, mut slow) = (vec![0.0; n], vec![0.0; n]);
            im2col(&g, &input, &mut fast);
            im2col_reference(&g, &input, &mut slow);
            assert_eq!(fast, slow, "k {k} s {s} p {p}");
        }
    }
}
