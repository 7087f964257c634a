//! General matrix multiply: C = alpha * A B + beta * C on strided views.
//!
//! M, N, K: C is M x N, A is M x K, B is K x N. Any row/column strides, so a transposed
//! operand is just swapped strides, never a copy.

pub mod naive;

/// A read-only strided matrix: element (i, j) is `data[i * rs + j * cs]`.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a, T> {
    pub data: &'a [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

/// A writable strided matrix: element (i, j) is `data[i * rs + j * cs]`. Two distinct
/// (i, j) must never map to the same element (no zero strides unless the dim is 1).
#[derive(Debug)]
pub struct MatMut<'a, T> {
    pub data: &'a mut [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

/// The last element index a rows x cols view with these strides touches, plus one.
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

impl<'a, T> MatRef<'a, T> {
    /// Checks that the view stays inside `data`.
    pub fn new(data: &'a [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            extent(rows, cols, rs, cs) <= data.len(),
            "MatRef {rows}x{cols} strides ({rs},{cs}) overruns a buffer of {}",
            data.len()
        );
        MatRef {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
    /// A dense row-major view.
    pub fn row_major(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }
    /// The transpose, as swapped strides.
    pub fn t(self) -> Self {
        MatRef {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }
    #[inline]
    pub fn at(&self, i: usize, j: usize) -> &T {
        &self.data[i * self.rs + j * self.cs]
    }
}

impl<'a, T> MatMut<'a, T> {
    /// Checks that the view stays inside `data` and that no two elements alias.
    pub fn new(data: &'a mut [T], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            extent(rows, cols, rs, cs) <= data.len(),
            "MatMut {rows}x{cols} strides ({rs},{cs}) overruns a buffer of {}",
            data.len()
        );
        assert!(
            (rows <= 1 || rs != 0) && (cols <= 1 || cs != 0),
            "MatMut with a zero stride would alias"
        );
        MatMut {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
    pub fn row_major(data: &'a mut [T], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }
    #[inline]
    pub fn at(&mut self, i: usize, j: usize) -> &mut T {
        &mut self.data[i * self.rs + j * self.cs]
    }
}

pub(crate) fn check_dims<T>(a: &MatRef<T>, b: &MatRef<T>, c: &MatMut<T>) {
    assert!(
        a.rows == c.rows && b.cols == c.cols && a.cols == b.rows,
        "gemm: A {}x{} B {}x{} C {}x{} do not agree",
        a.rows,
        a.cols,
        b.rows,
        b.cols,
        c.rows,
        c.cols
    );
}

/// The f32 GEMM behind `f32::gemm`: C = alpha A B + beta C.
pub fn gemm_f32(alpha: f32, a: MatRef<f32>, b: MatRef<f32>, beta: f32, c: MatMut<f32>) {
    naive::gemm(alpha, a, b, beta, c)
}
