//! The plain generic GEMM (f64's path): no packing, no SIMD code of its own, only a loop
//! order that walks C and one operand along their unit stride, so LLVM vectorises the inner
//! loop and the reads stay sequential. Good enough for the gradient-check reference path.
//!
//! Shape letters: C is M x N, A is M x K, B is K x N.

use super::{check_dims, MatMut, MatRef};
use crate::Real;

/// C = alpha A B + beta C (beta == 0: C is overwritten, NaN in C does not leak).
pub fn gemm<T: Real>(alpha: T, a: MatRef<T>, b: MatRef<T>, beta: T, c: MatMut<T>) {
    check_dims(&a, &b, &c);
    let (m, n, k) = (c.rows, c.cols, a.cols);
    if m == 0 || n == 0 {
        return;
    }
    if c.cs != 1 && c.rs == 1 {
        // Column-major C: the same loops on the transpose, C^T = B^T A^T.
        let ct = MatMut {
            data: &mut *c.data,
            rows: n,
            cols: m,
            rs: c.cs,
            cs: c.rs,
        };
        return rows_first(alpha, b.t(), a.t(), beta, ct);
    }
    let _ = k;
    rows_first(alpha, a, b, beta, c)
}

/// The i, p, j loop order: row i of C gets alpha * A(i, p) times row p of B, for each p.
/// Contiguous when C and B are row-major; correct (just slower) for any strides.
fn rows_first<T: Real>(alpha: T, a: MatRef<T>, b: MatRef<T>, beta: T, c: MatMut<T>) {
    let (m, n, k) = (c.rows, c.cols, a.cols);
    for i in 0..m {
        // Scale row i first; beta == 0 writes zeros so that NaN in C is dropped.
        for j in 0..n {
            let x = &mut c.data[i * c.rs + j * c.cs];
            *x = if beta == T::zero() {
                T::zero()
            } else {
                beta * *x
            };
        }
        for p in 0..k {
            let s = alpha * *a.at(i, p);
            if c.cs == 1 && b.cs == 1 {
                let crow = &mut c.data[i * c.rs..i * c.rs + n];
                let brow = &b.data[p * b.rs..p * b.rs + n];
                for (x, &y) in crow.iter_mut().zip(brow) {
                    *x += s * y;
                }
            } else {
                for j in 0..n {
                    c.data[i * c.rs + j * c.cs] += s * b.data[p * b.rs + j * b.cs];
                }
            }
        }
    }
}
