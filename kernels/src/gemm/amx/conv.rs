//! A convolution straight on the tiles: the image side is never packed.
//!
//! The product is the offset-run GEMM of `implicit.rs`: C[M x N] with
//! A(i, c * T + t) = a[taps[t] + c * P + i] (P the channel plane, T the taps, C channels)
//! and B the weights (K = C * T rows, N output channels). The source is blocks of C planes
//! (a convolution's stride phases): tap t reads block taps[t] / (C P) at offset
//! taps[t] % (C P) within each plane.
//!
//! The tiles' Y operand (A^T, see `mod.rs`) wants 16 rows of 16 K pairs. Ordering K by
//! (tap, channel) instead of (channel, tap) makes the pair of a Y row two neighbouring
//! channels of one tap; so the source is copied once, rounded to bf16, into a
//! channel-paired image (pair plane cp holds channels 2cp and 2cp + 1 side by side at each
//! position), and every Y tile is a plain strided load from it: row r is pair plane
//! cb * 16 + r, 16 positions (64 bytes) from the tap's offset. The implicit path instead
//! paired every tap's run into packed tiles, nine times the image for a 3 x 3 kernel.
//!
//! A K step is 16 pairs (32 channels), or 8 under a half tile configuration when there are
//! at most 16 channels (a ResNet's first stage); channels are padded with zero planes to
//! whole steps. The weights
//! are packed once per [`ConvTiles`] (once per convolution call, for all its images), in
//! the same (tap, channel) order.

use super::pack::{to_bf16, vec};
use super::{block_1x4, block_2x2, write_block, Block, TileConfig, TileRelease, XTiles, YTiles};
use super::{CONFIG, HALF_1X4, HALF_2X2};
use super::{TILE, TK};
use crate::gemm::conv::{ConvGeometry, OutputEpilogue};
use crate::gemm::driver::{Dst, Src};
use std::arch::asm;

/// Positions read past the last one of a plane: a block of 64 positions (a 1 x 4 block)
/// starting below the end.
const MARGIN_POSITIONS: usize = 64;

/// The weights packed for one convolution, and where each K step's Y tiles are.
pub(crate) struct ConvTiles {
    /// Output channels (C's columns).
    n: usize,
    channels: usize,
    /// Channels per K step: 32, or 16 with the half tile configurations.
    kstep: usize,
    /// Channels rounded up to whole K steps.
    padded: usize,
    plane: usize,
    /// Source blocks (phases) some tap reads, in the order of the paired image.
    blocks: Vec<usize>,
    /// K steps: T * padded / kstep, ordered (tap, channel block).
    steps: usize,
    /// Byte offset in the paired image of each step's first Y tile at position 0.
    yoffs: Vec<usize>,
    /// X row tiles of the weights: output-channel tile o, step s at (o * steps + s) tiles.
    x: Vec<u16>,
    /// The taps the packing was made for (`yoffs` holds their offsets).
    taps: Vec<usize>,
}

impl ConvTiles {
    /// Packs B (element (k, o) at `b.ptr[k * b.rs + o * b.cs]`, k = c * T + t) for a source
    /// of `channels` planes of `plane` values read through `taps`.
    ///
    /// # Safety
    /// B readable for k < channels * taps.len(), o < n; the tile unit usable.
    pub(crate) unsafe fn new(
        b: Src,
        n: usize,
        channels: usize,
        plane: usize,
        taps: &[usize],
    ) -> ConvTiles {
        let t_n = taps.len();
        let kstep = if channels <= TK / 2 { TK / 2 } else { TK };
        let padded = channels.div_ceil(kstep) * kstep;
        let per_block = channels * plane;
        let mut blocks: Vec<usize> = taps.iter().map(|&t| t / per_block).collect();
        blocks.sort_unstable();
        blocks.dedup();
        let steps_per_tap = padded / kstep;
        let mut yoffs = Vec::with_capacity(t_n * steps_per_tap);
        for &tap in taps {
            let u = blocks.binary_search(&(tap / per_block)).unwrap_or(0);
            let within = tap % per_block;
            for cb in 0..steps_per_tap {
                // Elements: block u, pair plane cb * kstep / 2, position `within`; two
                // bytes each.
                let elem = u * padded * plane + cb * kstep * plane + 2 * within;
                yoffs.push(2 * elem);
            }
        }
        // The weights as X row tiles along K ordered (tap, channel), zero past the
        // channels: output-channel tile o, step s = t * (padded / kstep) + cb at tile
        // o * steps + s. The channels of one tap are T rows of B apart.
        let steps = yoffs.len();
        let xtile = TILE * kstep;
        let mut x = vec![0u16; n.div_ceil(TILE) * steps * xtile];
        let cstride = t_n * b.rs;
        let gather = cstride * (kstep - 1) <= i32::MAX as usize;
        for o0 in (0..n).step_by(TILE) {
            for s in 0..steps {
                let (t, c0) = (s / steps_per_tap, (s % steps_per_tap) * kstep);
                let (rn, cn) = (TILE.min(n - o0), kstep.min(channels.saturating_sub(c0)));
                // SAFETY: tile (o0 / 16, s) is one of the n.div_ceil(16) * steps tiles of xtile
                // values in `x`. Its weights are B's rows k = (c0 + j) * T + t for j < cn (so c0 +
                // j < channels) and columns o0 + r < n for r < rn, all readable (this function's
                // contract); `row0` is row c0 * T + t, column o0 (c0 < channels: the steps cover
                // the channels rounded up to whole steps). The gather's i32 offsets do not overflow
                // (`gather` checked cstride * (kstep - 1)); the packers' instructions come with the
                // tile unit.
                unsafe {
                    let tile = x.as_mut_ptr().add(((o0 / TILE) * steps + s) * xtile);
                    let row0 = b.ptr.add(t * b.rs + o0 * b.cs + c0 * cstride);
                    if gather {
                        vec::gathered_rows(row0, b.cs, cstride as i32, rn, cn, kstep, tile);
                    } else {
                        for r in 0..rn {
                            for j in 0..cn {
                                *tile.add(r * kstep + j) =
                                    to_bf16(*row0.add(r * b.cs + j * cstride));
                            }
                        }
                    }
                }
            }
        }
        ConvTiles {
            n,
            channels,
            kstep,
            padded,
            plane,
            blocks,
            steps,
            yoffs,
            x,
            taps: taps.to_vec(),
        }
    }

    /// Whether this packing is of weights for n outputs over these planes and taps: the
    /// tile reads follow the packing's own taps, so a reuse with other taps would read
    /// outside what the bounds checks (made on the new taps) allow.
    pub(crate) fn matches(&self, n: usize, channels: usize, plane: usize, taps: &[usize]) -> bool {
        (self.n, self.channels, self.plane) == (n, channels, plane) && self.taps == taps
    }

    /// The source blocks (phases) the taps read: the source must hold every plane of them.
    fn last_block(&self) -> usize {
        self.blocks.last().copied().unwrap_or(0)
    }

    /// Whether runs of m positions from every tap stay inside the tap's plane (each plane
    /// is paired whole, so a run may not cross into the next).
    fn runs_stay_in_planes(&self, m: usize) -> bool {
        let per_block = self.channels * self.plane;
        self.taps.iter().all(|&t| t % per_block + m <= self.plane)
    }

    /// Whether [`ConvTiles::run`] takes a product of m rows over a source of `len` values:
    /// at least 16 rows, no run leaving its plane, and every plane of the blocks read
    /// inside the source.
    pub(crate) fn takes_source(&self, m: usize, len: usize) -> bool {
        m >= 16
            && self.runs_stay_in_planes(m)
            && (self.last_block() + 1) * self.channels * self.plane <= len
    }

    /// C[m x n] = alpha A B + beta C on this thread.
    ///
    /// # Safety
    /// The planes of every block in `blocks` readable at `a`; each tap's offset within its
    /// plane plus m at most the plane (no run crosses a plane); C writable for m x n and
    /// overlapping nothing read.
    pub(crate) unsafe fn run(&self, m: usize, alpha: f32, a: *const f32, beta: f32, c: Dst) {
        let per_block = self.channels * self.plane;
        // Each block's channel planes paired as they are: one row of `plane` values.
        // SAFETY: (each call, from `with_paired`) block blk is one of `blocks`, whose
        // planes are readable at `a` (this function's contract), ch < channels (and ch + 1
        // paired only if < channels); `out` is that pair plane's 2 * plane values.
        let pair = |blk: usize, ch: usize, out: *mut u16| unsafe {
            let first = a.add(blk * per_block + ch * self.plane);
            let second = (ch + 1 < self.channels).then(|| first.add(self.plane));
            let whole = (1, self.plane);
            vec::pair_phase_plane(first, second, whole, (1, 1), (0, 0), whole, out)
        };
        // SAFETY: `pair` as above; every tap's run of m positions stays in its plane and C
        // is writable for m x n, apart from A (this function's contract).
        unsafe {
            self.with_paired(pair, |paired| {
                self.blocks_on_tiles(m, alpha, paired, beta, c)
            })
        }
    }

    /// Builds the paired image in this thread's scratch and hands it to `then`:
    /// `pair(blk, ch, out)` pairs channels ch and ch + 1 (if there is one) of source block
    /// blk into the pair plane at `out`. Pair planes past the channels are zero, and so is
    /// the margin read past the last plane.
    ///
    /// # Safety
    /// `pair(blk, ch, out)` is sound for every blk in `blocks`, ch < channels and `out` a
    /// pair plane of 2 * plane values; the tile unit's packers usable.
    unsafe fn with_paired<R>(
        &self,
        pair: impl Fn(usize, usize, *mut u16),
        then: impl FnOnce(*const u16) -> R,
    ) -> R {
        let pairs_per_block = self.padded * self.plane;
        let len = self.blocks.len() * pairs_per_block + 2 * MARGIN_POSITIONS;
        crate::scratch::with(&crate::scratch::AMX_PAIRED, |paired| {
            crate::scratch::fit(paired, len, 0);
            for (u, &blk) in self.blocks.iter().enumerate() {
                // SAFETY: u < blocks.len(): block u's pair planes start inside the `len`
                // values just fitted.
                let dst = unsafe { paired.as_mut_ptr().add(u * pairs_per_block) };
                for cp in 0..self.padded / 2 {
                    // SAFETY: cp < padded / 2: pair plane cp of block u is the 2 * plane
                    // values from 2 cp * plane on, inside block u's padded * plane.
                    let out = unsafe { dst.add(cp * 2 * self.plane) };
                    if 2 * cp < self.channels {
                        pair(blk, 2 * cp, out);
                    } else {
                        // SAFETY: as above: that pair plane's 2 * plane values.
                        unsafe { std::ptr::write_bytes(out, 0, 2 * self.plane) };
                    }
                }
            }
            paired[len - 2 * MARGIN_POSITIONS..len].fill(0);
            then(paired.as_ptr())
        })
    }

    /// Whether [`ConvTiles::run_image`] takes an image of this geometry: stride 1 or 2
    /// along the width, the phases' planes the taps were given for, and at least 16 wide
    /// positions, none of whose runs leaves its plane.
    pub(crate) fn takes_image(&self, g: &ConvGeometry) -> bool {
        let (sh, sw) = g.stride;
        let m = g.wide_positions();
        (sw == 1 || sw == 2)
            && sh >= 1
            && g.hq * g.wq == self.plane
            && g.hq == (g.h + 2 * g.pad.0).div_ceil(sh)
            && g.wq == (g.w + 2 * g.pad.1).div_ceil(sw)
            && g.oh >= 1
            && g.ow >= 1
            && g.ow <= g.wq
            && g.oh
                .checked_mul(g.ow)
                .is_some_and(|p| p <= u32::MAX as usize)
            && m >= 16
            && self.last_block() < sh * sw
            && self.runs_stay_in_planes(m)
    }

    /// One image straight from its unpadded planes x [C, H, W] into y [N, OH, OW]: the
    /// paired phases built from x (padding as zeros, the stride's phases split on the way),
    /// and each block of the product written to y through the crop to OW columns and the
    /// epilogue.
    ///
    /// # Safety
    /// [`ConvTiles::takes_image`] holds; x holds C * H * W values, y N * OH * OW, and the
    /// epilogue's slices their sizes (N, and N * OH * OW for the residual).
    pub(crate) unsafe fn run_image(
        &self,
        x: *const f32,
        g: &ConvGeometry,
        epi: Option<&OutputEpilogue>,
        y: *mut f32,
    ) {
        let sw = g.stride.1;
        let image = g.h * g.w;
        // Block (ri, rj) row rq, column cq is padded pixel (rq SH + ri, cq SW + rj).
        // SAFETY: (each call, from `with_paired`) ch < channels (ch + 1 paired only if
        // < channels), whose H x W planes x holds (this function's contract); `out` is a
        // pair plane of 2 * plane = 2 hq wq values; sw is 1 or 2 (`takes_image`).
        let pair = |blk: usize, ch: usize, out: *mut u16| unsafe {
            let (ri, rj) = (blk / sw, blk % sw);
            let origin = (
                ri as isize - g.pad.0 as isize,
                rj as isize - g.pad.1 as isize,
            );
            let first = x.add(ch * image);
            let second = (ch + 1 < self.channels).then(|| first.add(image));
            let phase = (g.hq, g.wq);
            vec::pair_phase_plane(first, second, (g.h, g.w), g.stride, origin, phase, out)
        };
        let m = g.wide_positions();
        // SAFETY: `pair` as above; `takes_image` holds (runs of the m wide positions stay in
        // their planes, blocks within the phases); each block handed to `write_cropped` has
        // pm rows of `width` values and lies inside y's N x OH x OW (this function's
        // contract); AVX-512F comes with the tile unit.
        unsafe {
            self.with_paired(pair, |paired| {
                self.for_each_block(m, paired, |t, width, pb, pm, qb, qm| {
                    write_cropped(t, width, pb, pm, qb, qm, g, epi, y)
                })
            })
        }
    }

    /// The block loop: every 32 x 32 (or 16 x 64) block of C^T from the packed weights and
    /// the paired image, handed to `write(t, width, pb, pm, qb, qm)`: T[p][q] at
    /// t[p * width + q] is C's element (qb + q, pb + p), for p < pm, q < qm.
    ///
    /// # Safety
    /// `paired` is this packing's paired image (from [`ConvTiles::with_paired`]) and every
    /// tap's run of m positions stays in its plane; the tile unit usable on this thread.
    unsafe fn for_each_block(
        &self,
        m: usize,
        paired: *const u16,
        mut write: impl FnMut(*const f32, usize, usize, usize, usize, usize),
    ) {
        let mut block = Block([0.0; 32 * 32]);
        let steps = self.steps;
        let xtile = TILE * self.kstep;
        let xt = XTiles {
            step: 2 * xtile,
            stride: 2 * self.kstep,
        };
        // The configuration in force: full steps have one for both block shapes, half
        // steps one per shape (their X and Y tiles sit in different registers).
        let mut loaded: Option<*const TileConfig> = None;
        let mut release: Option<TileRelease> = None;
        for pb in (0..self.n).step_by(32) {
            // SAFETY: pb < n: output-channel tile pb / 16 of the packed weights.
            let x0 = unsafe { self.x.as_ptr().add((pb / TILE) * steps * xtile) };
            let pm = 32.min(self.n - pb);
            let wide = pm <= TILE;
            let width = if wide { 64 } else { 32 };
            let config: *const TileConfig = match (self.kstep == TK, wide) {
                (true, _) => &CONFIG,
                (false, true) => &HALF_1X4,
                (false, false) => &HALF_2X2,
            };
            if loaded != Some(config) {
                // SAFETY: the tile unit is usable on this thread (this function's contract);
                // `config` is one of the valid 64-byte palette-1 configurations above.
                unsafe { asm!("ldtilecfg [{}]", in(reg) config, options(nostack, readonly)) };
                loaded = Some(config);
                // Released however this returns (once, at the end), now that tiles are
                // configured. (Not `get_or_insert`: a second guard made and dropped there
                // would release the tiles at once.)
                if release.is_none() {
                    release = Some(TileRelease);
                }
            }
            for qb in (0..m).step_by(width) {
                // SAFETY: the tiles are configured for this block shape (above). X: tile rows
                // pb / 16 (and the next for pm > 16) of `steps` tiles each, inside the
                // packed weights. Y: step s's tile rows are pair planes of the paired image,
                // each read at positions within + qb .. within + qb + 64 (`within` the tap's
                // offset in its plane, yoffs[s]); within + qb < within + m <= plane, so a
                // read ends at most 64 positions past its plane: in the next pair plane, or
                // in the 64-position zero margin past the last (`with_paired`).
                unsafe {
                    let y = YTiles {
                        // Position qb: one pair (4 bytes) per position.
                        base: (paired as *const u8).add(4 * qb),
                        offs: self.yoffs.as_ptr(),
                        stride: 4 * self.plane,
                        next: 4 * TILE,
                    };
                    if wide {
                        block_1x4(x0, xt, y, steps, &mut block);
                    } else {
                        block_2x2(x0, x0.add(steps * xtile), xt, y, steps, &mut block);
                    }
                }
                write(block.0.as_ptr(), width, pb, pm, qb, width.min(m - qb));
            }
        }
    }

    /// C = alpha A B + beta C through [`write_block`].
    ///
    /// # Safety
    /// As [`ConvTiles::for_each_block`], and C writable for m x n.
    unsafe fn blocks_on_tiles(&self, m: usize, alpha: f32, paired: *const u16, beta: f32, c: Dst) {
        // SAFETY: this function's contract for the blocks; each block's C elements
        // (qb + q, pb + p), q < qm, p < pm, lie inside C [m, n], and T holds pm rows of
        // `width` >= qm rounded up to 16; AVX-512F comes with the tile unit.
        unsafe {
            self.for_each_block(m, paired, |t, width, pb, pm, qb, qm| {
                let corner = c.ptr.add(pb * c.cs + qb * c.rs);
                write_block(t, width, pm, qm, alpha, beta, corner, c.rs, c.cs)
            })
        };
    }
}

/// Writes a block of the wide output (positions q = oh * Wq + ow) into y [N, OH, OW]:
/// columns from OW on are dropped, and each value goes through the epilogue, with the
/// arithmetic of the tensor crate's `ConvEpilogue` (a product, then sums, then ReLU as
/// max(v, 0), which maps NaN and -0 to 0 as `relu` does), so the result is the same to
/// the bit.
///
/// # Safety
/// As [`ConvTiles::run_image`]; t holds pm rows of `width` values.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn write_cropped(
    t: *const f32,
    width: usize,
    pb: usize,
    pm: usize,
    qb: usize,
    qm: usize,
    g: &ConvGeometry,
    epi: Option<&OutputEpilogue>,
    y: *mut f32,
) {
    use std::arch::x86_64::*;
    // The block's runs of real columns, the same for every channel: (offset in the block
    // row, offset in the output plane, length <= 16). Each is at least one of the block's
    // at most 64 positions.
    let mut runs = [(0u32, 0u32, 0u32); 64];
    let mut n_runs = 0;
    let (mut oh, mut ow) = (qb / g.wq, qb % g.wq);
    let mut q = 0;
    while q < qm {
        if ow >= g.ow {
            // Junk columns to the end of the wide row.
            q += g.wq - ow;
            (oh, ow) = (oh + 1, 0);
            continue;
        }
        let len = (g.ow - ow).min(qm - q).min(16);
        // In u32 (`takes_image` bounds the plane): a small array to clear per block.
        runs[n_runs] = (q as u32, (oh * g.ow + ow) as u32, len as u32);
        n_runs += 1;
        q += len;
        ow += len;
    }
    let plane = g.oh * g.ow;
    let zero = _mm512_setzero_ps();
    for p in 0..pm {
        let oc = pb + p;
        // SAFETY: p < pm: row p of T; oc < N: output channel oc's plane of y (this
        // function's contract).
        let (src, dst) = unsafe { (t.add(p * width), y.add(oc * plane)) };
        let (k, d) = match epi {
            Some(e) => (_mm512_set1_ps(e.scale[oc]), _mm512_set1_ps(e.shift[oc])),
            None => (zero, zero),
        };
        let res = epi
            .and_then(|e| e.residual)
            // SAFETY: the residual holds N * OH * OW values (this function's contract).
            .map(|r| unsafe { r.as_ptr().add(oc * plane) });
        for &(from, to, len) in &runs[..n_runs] {
            let mask = ((1u32 << len) - 1) as u16;
            // SAFETY: a run is len <= 16 real columns: block positions from + l < qm
            // <= width of T's row p, and output positions to + l inside the OH x OW plane
            // (ow + l < OW on row oh < OH); the mask keeps exactly those lanes, and
            // masked-off lanes are not accessed.
            unsafe {
                let mut v = _mm512_maskz_loadu_ps(mask, src.add(from as usize));
                if let Some(e) = epi {
                    v = _mm512_add_ps(_mm512_mul_ps(v, k), d);
                    if let Some(r) = res {
                        v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(mask, r.add(to as usize)));
                    }
                    if e.relu {
                        v = _mm512_max_ps(v, zero);
                    }
                }
                _mm512_mask_storeu_ps(dst.add(to as usize), mask, v);
            }
        }
    }
}
