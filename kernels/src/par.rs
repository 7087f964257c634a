//! Splitting elementwise work across the rayon pool.
//!
//! Elementwise maps are memory-bound: one core cannot saturate the memory bus, so a large
//! map runs faster on every core of the pool. Small ones stay on the calling thread, where
//! a rayon hand-off (a few microseconds) would cost more than the map.

/// Below this many elements per piece a map stays on one thread (a 128 KiB f32 piece takes
/// ~10 us, several rayon hand-offs).
pub const MIN_PIECE: usize = 1 << 15;

/// Runs `f(start, piece)` over `out` cut into contiguous pieces, in parallel under the
/// `threads` feature. The pieces are at most one per pool thread and at least `min` long
/// (one piece for a short slice). Each element is written by exactly one call, so results
/// never depend on how `out` was cut.
pub fn for_each_piece<T: Send>(out: &mut [T], min: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    let pieces = (out.len() / min.max(1)).clamp(1, crate::gemm::available_threads());
    for_each_block_range(out, 1, pieces, f)
}

/// Runs `f(first, blocks)` over `out` seen as blocks of `block` elements (its length a
/// multiple of `block`), cut into `pieces` runs of whole blocks (fewer if there are fewer
/// blocks), in parallel under the `threads` feature; `first` is the index of the run's
/// first block. The cut depends only on the sizes and `pieces`.
pub fn for_each_block_range<T: Send>(
    out: &mut [T],
    block: usize,
    pieces: usize,
    f: impl Fn(usize, &mut [T]) + Sync,
) {
    let blocks = out.len().checked_div(block).unwrap_or(0);
    assert_eq!(
        blocks * block,
        out.len(),
        "for_each_block_range: not whole blocks"
    );
    let pieces = pieces.clamp(1, blocks.max(1));
    if pieces == 1 {
        return f(0, out);
    }
    let per = blocks.div_ceil(pieces);
    #[cfg(feature = "threads")]
    {
        use rayon::prelude::*;
        out.par_chunks_mut(per * block)
            .enumerate()
            .for_each(|(i, run)| f(i * per, run));
    }
    #[cfg(not(feature = "threads"))]
    for (i, run) in out.chunks_mut(per * block).enumerate() {
        f(i * per, run);
    }
}

/// A new Vec of `blocks` blocks of `block` elements, written by `f(first, run)` over runs
/// of whole blocks as [`for_each_block_range`] cuts them, without zero-filling it first.
///
/// `f` must write every element of its run: the runs are uninitialised memory.
pub fn collect_block_ranges<T: Copy + Send>(
    blocks: usize,
    block: usize,
    pieces: usize,
    f: impl Fn(usize, &mut [std::mem::MaybeUninit<T>]) + Sync,
) -> Vec<T> {
    let n = blocks * block;
    let mut v: Vec<T> = Vec::with_capacity(n);
    for_each_block_range(&mut v.spare_capacity_mut()[..n], block, pieces, f);
    // SAFETY: as in `collect_pieces`.
    unsafe { v.set_len(n) };
    v
}

/// Writes zeros over uninitialised memory and returns it as initialised.
pub fn zeroed<T: crate::Real>(s: &mut [std::mem::MaybeUninit<T>]) -> &mut [T] {
    for v in s.iter_mut() {
        v.write(T::zero());
    }
    // SAFETY: every element was just written; MaybeUninit<T> has T's layout.
    unsafe { &mut *(s as *mut [std::mem::MaybeUninit<T>] as *mut [T]) }
}

/// A new Vec of `n` elements, every one written by `f(start, piece)` (as in
/// [`for_each_piece`]), without zero-filling it first.
///
/// `f` must write every element of its piece: the pieces are uninitialised memory.
pub fn collect_pieces<T: Copy + Send>(
    n: usize,
    min: usize,
    f: impl Fn(usize, &mut [std::mem::MaybeUninit<T>]) + Sync,
) -> Vec<T> {
    let mut v: Vec<T> = Vec::with_capacity(n);
    for_each_piece(&mut v.spare_capacity_mut()[..n], min, f);
    // SAFETY: `f` initialised each of the n elements (its contract); T is Copy, so there is
    // nothing to drop if it panicked half-way (the Vec is then dropped with length 0).
    unsafe { v.set_len(n) };
    v
}

/// A new Vec of `n` copies of `fill`, each piece filled and then handed to
/// `f(start, piece)` by the thread that filled it: for kernels that accumulate into their
/// output, whose zeros are then written while the piece is in cache, across the pool,
/// rather than by one thread over the whole buffer beforehand.
pub fn collect_filled_pieces<T: Copy + Send + Sync>(
    n: usize,
    min: usize,
    fill: T,
    f: impl Fn(usize, &mut [T]) + Sync,
) -> Vec<T> {
    collect_pieces(n, min, |start, piece| {
        for e in piece.iter_mut() {
            e.write(fill);
        }
        // SAFETY: every element of the piece was just written.
        let piece = unsafe { &mut *(piece as *mut [std::mem::MaybeUninit<T>] as *mut [T]) };
        f(start, piece)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pieces_cover_every_element_once() {
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for n in [0, 1, 7, 100, 1001] {
                for min in [1, 3, 64, 5000] {
                    let v: Vec<usize> = pool.install(|| {
                        collect_pieces(n, min, |start, piece| {
                            for (i, o) in piece.iter_mut().enumerate() {
                                o.write(start + i);
                            }
                        })
                    });
                    assert_eq!(v, (0..n).collect::<Vec<_>>(), "n {n} min {min}");
                }
            }
        }
    }
}
