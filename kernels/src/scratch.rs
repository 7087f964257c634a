//! Per-thread scratch buffers that outlive a call: packing buffers, a convolution's padded
//! image. Reusing them spares a zero-fill and page faults per call.
//!
//! Every one of them is declared here, below, so this file is the whole of the engine's
//! per-thread memory. They hold no state a result depends on: each user overwrites what
//! it reads (or zero-fills it), so a fresh buffer gives the same result as a reused one.
//!
//! Two rules keep them safe. A buffer already borrowed on this thread (a kernel re-entered
//! on the same thread, say by rayon work-stealing inside a future parallel region) is
//! never shared: the second user gets a fresh buffer. And a buffer much larger than what
//! is asked for is given back, so one large image does not pin its memory for good.
//! [`held_bytes`] tells what a thread holds and [`release`] gives it all back.

use std::cell::RefCell;
use std::thread::LocalKey;

/// The f32 GEMM's packed panels of A and B (`gemm/driver.rs`), 64-byte aligned in place.
#[derive(Default)]
pub struct GemmPanels {
    pub(crate) a: Vec<f32>,
    pub(crate) b: Vec<f32>,
}

thread_local! {
    /// The f32 GEMM's packed panels (`gemm/driver.rs`).
    pub(crate) static GEMM_PANELS: RefCell<GemmPanels> =
        const { RefCell::new(GemmPanels { a: Vec::new(), b: Vec::new() }) };
    /// The bf16 copy of an offset-run GEMM's source (`gemm/amx/mod.rs`).
    pub(crate) static AMX_SOURCE: RefCell<Vec<u16>> = const { RefCell::new(Vec::new()) };
    /// The bf16 tile packings of A and B (`gemm/amx/mod.rs`).
    pub(crate) static AMX_PANELS: RefCell<(Vec<u16>, Vec<u16>)> =
        const { RefCell::new((Vec::new(), Vec::new())) };
    /// The channel-paired bf16 image of a convolution's source (`gemm/amx/conv.rs`).
    pub(crate) static AMX_PAIRED: RefCell<Vec<u16>> = const { RefCell::new(Vec::new()) };
    /// A convolution's padded phase planes and its wide output (the tensor crate's
    /// `ops/conv/implicit.rs`).
    pub static CONV_PHASES: RefCell<(Vec<f32>, Vec<f32>)> =
        const { RefCell::new((Vec::new(), Vec::new())) };
}

fn bytes<T>(v: &Vec<T>) -> usize {
    v.capacity() * std::mem::size_of::<T>()
}

/// The bytes this thread's scratch buffers hold now (0 for those in use).
pub fn held_bytes() -> usize {
    let get = |n: Option<usize>| n.unwrap_or(0);
    get(GEMM_PANELS.with(|c| c.try_borrow().ok().map(|p| bytes(&p.a) + bytes(&p.b))))
        + get(AMX_SOURCE.with(|c| c.try_borrow().ok().map(|v| bytes(&v))))
        + get(AMX_PANELS.with(|c| c.try_borrow().ok().map(|v| bytes(&v.0) + bytes(&v.1))))
        + get(AMX_PAIRED.with(|c| c.try_borrow().ok().map(|v| bytes(&v))))
        + get(CONV_PHASES.with(|c| c.try_borrow().ok().map(|v| bytes(&v.0) + bytes(&v.1))))
}

/// Gives back every scratch buffer of this thread that is not in use (a long-lived
/// thread done with large work). Later calls grow them again.
pub fn release() {
    fn take<T: Default>(cell: &'static LocalKey<RefCell<T>>) {
        cell.with(|c| {
            if let Ok(mut v) = c.try_borrow_mut() {
                *v = T::default();
            }
        });
    }
    take(&GEMM_PANELS);
    take(&AMX_SOURCE);
    take(&AMX_PANELS);
    take(&AMX_PAIRED);
    take(&CONV_PHASES);
}

/// Runs `f` on this thread's buffer in `cell`, or on a fresh one if it is in use.
pub fn with<T: Default, R>(cell: &'static LocalKey<RefCell<T>>, f: impl FnOnce(&mut T) -> R) -> R {
    cell.with(|c| match c.try_borrow_mut() {
        Ok(mut mine) => f(&mut mine),
        Err(_) => f(&mut T::default()),
    })
}

/// Makes `v` hold at least `len` elements (new ones `fill`, the others keeping their
/// values; the caller uses `v[..len]`). It does not shrink for a smaller call, which would
/// refill on the next larger one, but gives memory back when the buffer holds over four
/// times `len` and more than 16 MiB.
pub fn fit<T: Clone>(v: &mut Vec<T>, len: usize, fill: T) {
    let bytes = v.capacity() * std::mem::size_of::<T>();
    if v.capacity() > 4 * len && bytes > 16 << 20 {
        v.truncate(len);
        v.shrink_to(len);
    }
    if v.len() < len {
        v.resize(len, fill);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    thread_local! {
        static BUF: RefCell<Vec<u8>> = const { RefCell::new(Vec::new()) };
    }

    #[test]
    fn a_nested_user_gets_its_own_buffer() {
        let outer = with(&BUF, |b| {
            b.push(1);
            // Re-entered while borrowed: a fresh, empty buffer, not a panic.
            let inner = with(&BUF, |b2| {
                b2.push(2);
                b2.len()
            });
            (b.len(), inner)
        });
        assert_eq!(outer, (1, 1));
        // The thread's own buffer kept its contents.
        assert_eq!(with(&BUF, |b| b.clone()), vec![1]);
    }

    /// A GEMM on this thread leaves its panels held; `release` gives them back, and the
    /// next GEMM, on fresh buffers, gives the same bits.
    #[test]
    fn release_gives_back_what_a_gemm_held_and_changes_no_result() {
        use crate::{MatMut, MatRef};
        let (m, k, n) = (96, 80, 72);
        let a: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
            .collect();
        let b: Vec<f32> = (0..k * n)
            .map(|i| ((i * 104_729) % 1000) as f32 / 500.0 - 1.0)
            .collect();
        let run = || {
            let mut c = vec![0.0f32; m * n];
            let (am, bm) = (MatRef::row_major(&a, m, k), MatRef::row_major(&b, k, n));
            let isa = crate::dispatch::isa();
            crate::gemm::gemm_f32_threads(
                isa,
                1,
                1.0,
                am,
                bm,
                0.0,
                MatMut::row_major(&mut c, m, n),
            );
            c
        };
        release();
        assert_eq!(held_bytes(), 0);
        let first = run();
        assert!(held_bytes() > 0, "the GEMM kept no panels on this thread");
        release();
        assert_eq!(held_bytes(), 0);
        assert_eq!(run(), first);
    }

    #[test]
    fn fit_resizes_and_gives_back_large_buffers() {
        let mut v = vec![7u8; 64 << 20];
        fit(&mut v, 10, 0);
        assert!(
            v.len() >= 10 && v.capacity() < 64 << 20,
            "capacity {}",
            v.capacity()
        );
        let mut w = vec![1u8; 100];
        fit(&mut w, 150, 0);
        assert_eq!((&w[..100], &w[100..150]), (&[1u8; 100][..], &[0u8; 50][..]));
        // A smaller call keeps the buffer whole (no refill on the next larger one).
        fit(&mut w, 20, 0);
        assert_eq!(w.len(), 150);
    }
}
