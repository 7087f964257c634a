//! Per-thread scratch buffers that outlive a call: packing buffers, a convolution's padded
//! image. Reusing them spares a zero-fill and page faults per call.
//!
//! Two rules keep them safe. A buffer already borrowed on this thread (a kernel re-entered
//! on the same thread, say by rayon work-stealing inside a future parallel region) is
//! never shared: the second user gets a fresh buffer. And a buffer much larger than what
//! is asked for is given back, so one large image does not pin its memory for good.

use std::cell::RefCell;
use std::thread::LocalKey;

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
