//! The forward of a convolution in f32 without a column matrix.
//!
//! x: [B, C, H, W], w: [O, C/G, KH, KW] -> y: [B, O, OH, OW]; stride (SH, SW); Hp, Wp the
//! padded size. Stride 1 first: each image's group is copied once into a zero-padded
//! buffer [C/G, Hp, Wp]. Computed at every position q = oh * Wp + ow of the padded width,
//! the output reads for the tap (c, ki, kj) the contiguous run
//! x_pad[c * Hp * Wp + ki * Wp + kj + q], so the GEMM y_wide[OG, M] = W_g [OG, KD] . A [KD, M]
//! takes A as one offset per tap (`ConvGemm`, over `gemm_f32_koffs`) and packs those runs
//! straight from the padded image: the [KD, M] columns, KH * KW times the input, are never
//! written. The columns of each wide row past OW are junk, dropped when y_wide is compacted
//! into y.
//!
//! A stride S becomes stride 1 by splitting the padded image into its S_H x S_W phases
//! (rows congruent to ri mod SH, columns to rj mod SW), each [C/G, Hq, Wq] with
//! Hq = ceil(Hp / SH): input row oh * SH + ki is row oh + ki / SH of phase ki mod SH, so the
//! tap (c, ki, kj) is again one run, x_phase(ki % SH, kj % SW)[c, ki / SH, kj / SW] + q with
//! q = oh * Wq + ow.
//! Each image is computed by one thread, as on the im2col path.
//!
//! With bf16 products on the tiles (`ConvGemm::takes_image`), the padded phases and the
//! wide output are not built at all: the kernel pairs the unpadded image into its tile
//! layout, making the padding and phases as it goes, and writes y through the crop and the
//! epilogue itself (`humain_kernels::gemm::amx`'s `conv.rs`).

use super::{image_group, split, ConvShape};
use crate::{Result, Tensor};
use humain_kernels::gemm::{ConvGeometry, OutputEpilogue};
use humain_kernels::par::collect_block_ranges;
use humain_kernels::MatMut;

/// Whether this path takes the convolution: dilation 1, a kernel that is more than a
/// point (a 1x1 stride-1 conv needs no columns anyway), and each GEMM on one thread
/// (images split over the threads, or one thread in all: the offset GEMM does not split
/// one product). With bf16 products on the tiles, also fewer images than threads: one
/// image straight on the tiles on one thread beat the im2col path's product split over
/// two (a streamed frame on a pool of 2: 0.54 against 1.06-1.29 ms).
pub(super) fn applies(s: &ConvShape) -> bool {
    let g = &s.geom;
    let one_gemm_per_thread = split(s.b).1 == 1 || humain_kernels::precision::bf16_matmul_active();
    // Empty planes (only padding to convolve) stay on the im2col path, which zero-fills.
    g.dilation == (1, 1) && g.h * g.w > 0 && !s.is_pointwise() && one_gemm_per_thread && enabled()
}

/// On unless the `experiments` knob `HUMAIN_CONV_IMPLICIT=0` sends every convolution to
/// the im2col path (`humain_kernels::config`).
fn enabled() -> bool {
    humain_kernels::config::env().conv_implicit
}

/// y = conv2d(x, w) for f32 x [B, C, H, W] and w [O, C/G, KH, KW] of shape `s`. With an
/// epilogue, each output value goes through it as it is cropped from the wide output (the
/// caller checked its sizes).
pub(super) fn conv2d(
    x: &Tensor,
    w: &Tensor,
    s: &ConvShape,
    epi: Option<&super::ConvEpilogue>,
    prepared: Option<&crate::Prepared>,
) -> Result<Tensor> {
    let (xv, wv) = (x.values::<f32>("conv2d")?, w.values::<f32>("conv2d")?);
    let g = &s.geom;
    let (sh, sw) = g.stride;
    let (hp, wp) = (g.h + 2 * g.pad.0, g.w + 2 * g.pad.1);
    // One phase plane: [Hq, Wq]; a phase: [C/G, Hq, Wq].
    let (hq, wq) = (hp.div_ceil(sh), wp.div_ceil(sw));
    let (cg, og, ohw) = (s.cg(), s.og(), s.oh * s.ow);
    if s.o * ohw == 0 {
        return Tensor::from_vec(Vec::<f32>::new(), &[s.b, s.o, s.oh, s.ow]);
    }
    let (plane, phase) = (hq * wq, cg * hq * wq);
    let geom = ConvGeometry {
        h: g.h,
        w: g.w,
        pad: g.pad,
        stride: g.stride,
        hq,
        wq,
        oh: s.oh,
        ow: s.ow,
    };
    let m = geom.wide_positions();
    // Tap (ki, kj) of channel 0; channel c is `plane` further (the weight's order is
    // [C/G, KH, KW]: channel-major, as `ConvGemm` takes it).
    let taps: Vec<usize> = (0..g.kh)
        .flat_map(|ki| (0..g.kw).map(move |kj| (ki, kj)))
        .map(|(ki, kj)| ((ki % sh) * sw + kj % sw) * phase + (ki / sh) * wq + kj / sw)
        .collect();
    // Phase (ri, rj) is read only if some tap has ki % SH == ri and kj % SW == rj: a 1x1
    // stride-2 convolution (a ResNet shortcut) reads one of its four.
    let used = |ri: usize, rj: usize| ri < g.kh.min(sh) && rj < g.kw.min(sw);
    let isa = humain_kernels::isa();
    // Each group's weights, prepared once for every image (or kept in the layer's
    // `Prepared` from an earlier call, see `packed.rs`): B(k, o) = W_g[o, k], K-contiguous.
    let gemms = super::packed::group_gemms(isa, w, &wv, s, plane, &taps, prepared);
    let (runs, _) = split(s.b);
    if gemms.iter().all(|gm| gm.takes_image(&geom)) {
        // On the tiles: each image group read in place, no phases and no wide output.
        let y = collect_block_ranges(s.b, s.o * ohw, runs, |first, run| {
            for (i, yb) in run.chunks_exact_mut(s.o * ohw).enumerate() {
                for (gi, gm) in gemms.iter().enumerate() {
                    let (o0, o1) = (gi * og, (gi + 1) * og);
                    let from = ((first + i) * s.o + o0) * ohw;
                    let epi = epi.map(|e| OutputEpilogue {
                        scale: &e.scale[o0..o1],
                        shift: &e.shift[o0..o1],
                        residual: e.residual.map(|r| &r[from..from + og * ohw]),
                        relu: e.relu,
                    });
                    let planes = image_group(s, &xv, first + i, gi);
                    gm.run_image(planes, &geom, epi.as_ref(), &mut yb[o0 * ohw..o1 * ohw]);
                }
            }
        });
        return Tensor::from_vec(y, &[s.b, s.o, s.oh, s.ow]);
    }
    let y = collect_block_ranges(s.b, s.o * ohw, runs, |first, run| {
        humain_kernels::scratch::with(&humain_kernels::scratch::CONV_PHASES, |scratch| {
            let (phases, wide) = scratch;
            // The buffers are the thread's own, kept between calls (a batch-1 forward would
            // otherwise zero-fill and page-fault them in for every convolution): each image
            // overwrites the interior entries, and the padding is zeroed here.
            humain_kernels::scratch::fit(phases, sh * sw * phase, 0.0);
            let phases = &mut phases[..sh * sw * phase];
            zero_padding(phases, s, hq, wq, plane, phase, &used);
            // Written whole by the GEMM (beta = 0) before it is read.
            humain_kernels::scratch::fit(wide, og * m, 0.0);
            let wide = &mut wide[..og * m];
            for (i, yb) in run.chunks_exact_mut(s.o * ohw).enumerate() {
                for gi in 0..s.g {
                    let planes = image_group(s, &xv, first + i, gi);
                    for (c, src) in planes.chunks_exact(g.h * g.w).enumerate() {
                        for (r, row) in src.chunks_exact(g.w).enumerate() {
                            let rp = r + g.pad.0;
                            let (ri, rq) = (rp % sh, rp / sh);
                            if !used(ri, 0) {
                                continue;
                            }
                            if sw == 1 {
                                let at = ri * phase + c * plane + rq * wq + g.pad.1;
                                phases[at..at + g.w].copy_from_slice(row);
                                continue;
                            }
                            let row_at = |rj: usize| (ri * sw + rj) * phase + c * plane + rq * wq;
                            if sw == 2 && used(ri, 1) {
                                // Input column j goes to phase (j + PW) % 2 at (j + PW) / 2: the
                                // even columns to one phase row, the odd to the other.
                                let p0 = g.pad.1 % 2;
                                let (e_at, o_at) = (
                                    row_at(p0) + g.pad.1 / 2,
                                    row_at(1 - p0) + g.pad.1.div_ceil(2),
                                );
                                let (even, odd) =
                                    two_runs(phases, e_at, g.w.div_ceil(2), o_at, g.w / 2);
                                deinterleave2(row, even, odd);
                                continue;
                            }
                            // Phase column rj takes input columns j0, j0 + SW, ... (padded
                            // column j + PW is congruent to rj), side by side from (j0 + PW) / SW.
                            for rj in 0..sw {
                                let j0 = (rj + sw - g.pad.1 % sw) % sw;
                                if j0 >= g.w || !used(ri, rj) {
                                    continue;
                                }
                                let at = row_at(rj) + (j0 + g.pad.1) / sw;
                                let dst = &mut phases[at..at + (g.w - j0).div_ceil(sw)];
                                for (d, &v) in dst.iter_mut().zip(row[j0..].iter().step_by(sw)) {
                                    *d = v;
                                }
                            }
                        }
                    }
                    // wide^T [M, OG]: unit stride along M, as the kernels want.
                    let wide_t = MatMut::new(&mut wide[..og * m], m, og, 1, m);
                    gemms[gi].run(1.0, phases, 0.0, wide_t);
                    let yg = &mut yb[gi * og * ohw..(gi + 1) * og * ohw];
                    let planes = yg.chunks_exact_mut(ohw).zip(wide.chunks_exact(m));
                    for (oi, (yo, wo)) in planes.enumerate() {
                        let oc = gi * og + oi;
                        // The residual's plane for image first + i, channel oc.
                        let res = epi
                            .and_then(|e| e.residual)
                            .map(|r| &r[((first + i) * s.o + oc) * ohw..][..ohw]);
                        for (yr, oh) in yo.chunks_exact_mut(s.ow).zip(0..s.oh) {
                            let row = &wo[oh * wq..oh * wq + s.ow];
                            match epi {
                                None => {
                                    for (o, &v) in yr.iter_mut().zip(row) {
                                        o.write(v);
                                    }
                                }
                                Some(e) => {
                                    let r = res.map(|r| &r[oh * s.ow..(oh + 1) * s.ow]);
                                    e.write_row(yr, row, oc, r);
                                }
                            }
                        }
                    }
                }
            }
        })
    });
    Tensor::from_vec(y, &[s.b, s.o, s.oh, s.ow])
}

/// Zeroes every entry of the used phase planes that no input value lands on: whole rows
/// of padding, and the padded columns of the other rows. Phase (ri, rj)'s entry (rq, cq)
/// holds padded pixel (rq SH + ri, cq SW + rj), an input value when that lies in
/// [PH, PH + H) x [PW, PW + W).
#[allow(clippy::too_many_arguments)]
fn zero_padding(
    phases: &mut [f32],
    s: &ConvShape,
    hq: usize,
    wq: usize,
    plane: usize,
    phase: usize,
    used: &impl Fn(usize, usize) -> bool,
) {
    let g = &s.geom;
    let (sh, sw) = g.stride;
    let inside = |p: usize, pad: usize, len: usize| p >= pad && p < pad + len;
    for ri in 0..sh {
        for rj in 0..sw {
            if !used(ri, rj) {
                continue;
            }
            // The phase's columns holding input: cq with cq SW + rj in [PW, PW + W).
            let c0 = (0..wq)
                .find(|&cq| inside(cq * sw + rj, g.pad.1, g.w))
                .unwrap_or(wq);
            let c1 = (c0..wq)
                .find(|&cq| !inside(cq * sw + rj, g.pad.1, g.w))
                .unwrap_or(wq);
            for c in 0..s.cg() {
                let base = (ri * sw + rj) * phase + c * plane;
                for rq in 0..hq {
                    let row = &mut phases[base + rq * wq..base + (rq + 1) * wq];
                    if inside(rq * sh + ri, g.pad.0, g.h) {
                        row[..c0].fill(0.0);
                        row[c1..].fill(0.0);
                    } else {
                        row.fill(0.0);
                    }
                }
            }
        }
    }
}

/// Two disjoint runs of `v`: [a, a + na) and [b, b + nb).
fn two_runs(v: &mut [f32], a: usize, na: usize, b: usize, nb: usize) -> (&mut [f32], &mut [f32]) {
    if a < b {
        let (lo, hi) = v.split_at_mut(b);
        (&mut lo[a..a + na], &mut hi[..nb])
    } else {
        let (lo, hi) = v.split_at_mut(a);
        (&mut hi[..na], &mut lo[b..b + nb])
    }
}

/// even[t] = row[2t], odd[t] = row[2t + 1].
fn deinterleave2(row: &[f32], even: &mut [f32], odd: &mut [f32]) {
    for ((e, o), pair) in even.iter_mut().zip(odd.iter_mut()).zip(row.chunks_exact(2)) {
        *e = pair[0];
        *o = pair[1];
    }
    if row.len() % 2 == 1 {
        even[row.len() / 2] = row[row.len() - 1];
    }
}

#[cfg(test)]
mod tests {
    use super::super::{conv2d_t, Conv2dParams};
    use super::*;
    use crate::{DType, Rng};

    /// (B, C, O, G, H, W, KH, KW, PH, PW, SH, SW)
    type Case = (
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
    );

    /// Random x [B, C, H, W] and w [O, C/G, KH, KW] of a case, and its parameters.
    fn inputs(rng: &mut Rng, case: Case) -> (Tensor, Tensor, Conv2dParams) {
        let (b, c, o, g, h, w, kh, kw, ph, pw, sh, sw) = case;
        let x = rng.normal_tensor(&[b, c, h, w], 0.0, 1.0, DType::F32);
        let wt = rng.normal_tensor(&[o, c / g, kh, kw], 0.0, 1.0, DType::F32);
        let p = Conv2dParams {
            stride: (sh, sw),
            padding: (ph, pw),
            groups: g,
            ..Default::default()
        };
        (x, wt, p)
    }

    /// This path against the im2col one: |a - e| <= tol * C KH KW * (1 + |e|).
    fn assert_matches_im2col(x: &Tensor, w: &Tensor, p: &Conv2dParams, tol: f32, case: Case) {
        let s = ConvShape::new(x.shape(), w.shape(), p).unwrap();
        let got = conv2d(x, w, &s, None, None).unwrap();
        let want = conv2d_t::<f32>(x, w, &s).unwrap();
        assert_eq!(got.shape(), want.shape());
        let terms = (case.1 * case.6 * case.7) as f32;
        for (a, e) in got.to_vec_f32().iter().zip(want.to_vec_f32()) {
            assert!(
                (a - e).abs() <= tol * terms * (1.0 + e.abs()),
                "{case:?}: {a} vs {e}"
            );
        }
    }

    /// Against the im2col path, f32, over kernel sizes, strides (1, 2, 3, unequal),
    /// paddings (none, less and more than the kernel's half), groups, batch and non-square
    /// images, odd and even sizes (phases of unequal length).
    #[test]
    fn equals_the_im2col_path() {
        let mut rng = Rng::new(5);
        let cases: [Case; 14] = [
            (1, 3, 16, 1, 96, 96, 3, 3, 1, 1, 2, 2),
            (2, 4, 6, 2, 7, 9, 3, 3, 1, 1, 2, 2),
            (1, 3, 5, 1, 10, 11, 5, 5, 2, 2, 3, 3),
            (1, 2, 4, 1, 9, 8, 3, 1, 1, 0, 2, 1),
            (1, 16, 32, 1, 12, 12, 1, 1, 0, 0, 2, 2),
            (1, 2, 3, 1, 5, 5, 2, 2, 0, 1, 1, 3),
            (1, 3, 16, 1, 9, 9, 3, 3, 1, 1, 1, 1),
            (2, 4, 6, 2, 7, 5, 3, 3, 1, 1, 1, 1),
            (3, 2, 5, 1, 6, 8, 1, 3, 0, 1, 1, 1),
            (1, 5, 7, 1, 8, 6, 5, 5, 2, 2, 1, 1),
            (2, 3, 4, 1, 6, 6, 3, 3, 0, 0, 1, 1),
            (1, 2, 3, 1, 4, 5, 3, 2, 2, 0, 1, 1),
            (1, 16, 33, 1, 12, 12, 3, 3, 1, 1, 1, 1),
            (1, 8, 8, 1, 1, 1, 3, 3, 1, 1, 1, 1),
        ];
        for case in cases {
            let (x, wt, p) = inputs(&mut rng, case);
            assert_matches_im2col(&x, &wt, &p, 1e-5, case);
        }
    }

    /// The thread's scratch outlives a call: a call whose image is all NaN, then calls of
    /// other geometries whose padding falls where that image's values were, must still see
    /// zeros there (any stale NaN would reach a real output). Strides 1 to 3 and unequal,
    /// padding past the kernel's half, a 3 x 1 kernel at stride 2 (one column phase),
    /// groups, batch 2, and 16 -> 20 channels (wide enough for the bf16 tiles when those
    /// are on).
    #[test]
    fn reused_scratch_leaves_no_stale_padding() {
        let mut rng = Rng::new(11);
        let nan = Tensor::from_vec(vec![f32::NAN; 16 * 14 * 14], &[1, 16, 14, 14]).unwrap();
        let wn = rng.normal_tensor(&[3, 16, 3, 3], 0.0, 1.0, DType::F32);
        let s_nan = ConvShape::new(nan.shape(), wn.shape(), &Conv2dParams::default()).unwrap();
        let cases: [Case; 9] = [
            (1, 4, 3, 1, 6, 7, 3, 3, 2, 2, 1, 1),
            (1, 4, 3, 1, 9, 10, 3, 3, 1, 1, 2, 2),
            (1, 4, 3, 1, 5, 6, 3, 3, 3, 3, 1, 1),
            (1, 4, 3, 1, 12, 13, 3, 3, 0, 0, 1, 1),
            (2, 4, 6, 2, 10, 9, 3, 3, 2, 1, 3, 3),
            (1, 4, 3, 1, 8, 11, 3, 3, 1, 2, 1, 2),
            (1, 4, 5, 1, 9, 9, 3, 1, 2, 0, 2, 2),
            (2, 16, 20, 1, 11, 12, 3, 3, 1, 1, 1, 1),
            (1, 16, 20, 1, 13, 13, 3, 3, 2, 2, 2, 2),
        ];
        for case in cases {
            let _ = conv2d(&nan, &wn, &s_nan, None, None).unwrap();
            let (x, wt, p) = inputs(&mut rng, case);
            assert_matches_im2col(&x, &wt, &p, 1e-4, case);
        }
    }

    #[test]
    fn applies_without_dilation_and_past_a_point() {
        let s =
            |p: Conv2dParams, k: usize| ConvShape::new(&[1, 2, 8, 8], &[3, 2, k, k], &p).unwrap();
        let one_thread = split(1).1 == 1;
        assert_eq!(
            applies(&s(Conv2dParams::default().with_padding(1), 3)),
            one_thread
        );
        assert_eq!(
            applies(&s(Conv2dParams::stride(2).with_padding(1), 3)),
            one_thread
        );
        assert_eq!(
            applies(&s(Conv2dParams::stride(2), 1)),
            one_thread,
            "strided 1x1"
        );
        assert!(
            !applies(&s(Conv2dParams::default(), 1)),
            "1x1 has its own path"
        );
        let dilated = Conv2dParams {
            dilation: (2, 2),
            ..Default::default()
        };
        assert!(!applies(&s(dilated.with_padding(2), 3)));
    }
}
