//! The reference GEMM: the definition every fast path is tested against.

use super::{check_dims, MatMut, MatRef};
use crate::Real;

/// C = alpha * A B + beta * C, one dot product per element, accumulated in T.
/// When beta is zero, C is overwritten (a NaN already in C does not leak through).
pub fn gemm<T: Real>(alpha: T, a: MatRef<T>, b: MatRef<T>, beta: T, mut c: MatMut<T>) {
    check_dims(&a, &b, &c);
    for i in 0..c.rows {
        for j in 0..c.cols {
            let mut acc = T::zero();
            for p in 0..a.cols {
                acc += *a.at(i, p) * *b.at(p, j);
            }
            let out = c.at(i, j);
            *out = if beta == T::zero() {
                alpha * acc
            } else {
                alpha * acc + beta * *out
            };
        }
    }
}
