//! Arrays handed to Python as (bytearray, shape, NumPy dtype): the pure-Python side makes
//! each a NumPy array with `np.frombuffer` (writable, no second copy), so this module
//! needs no NumPy headers and the wheel builds against any NumPy.

use crate::error::refusal;
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyTuple};

/// An element type NumPy knows, with its dtype string in the machine's byte order.
pub trait Element: bytemuck::Pod {
    const DTYPE: &'static str;
}
impl Element for f32 {
    const DTYPE: &'static str = "=f4";
}
impl Element for f64 {
    const DTYPE: &'static str = "=f8";
}
impl Element for u8 {
    const DTYPE: &'static str = "u1";
}
impl Element for i32 {
    const DTYPE: &'static str = "=i4";
}
impl Element for i64 {
    const DTYPE: &'static str = "=i8";
}

/// `data` with `shape` as (bytearray, shape, dtype); a length that does not fill the shape
/// is refused (it would be a bug of ours, reported rather than panicked on).
pub fn raw_array<'py, T: Element>(
    py: Python<'py>,
    data: &[T],
    shape: &[usize],
) -> PyResult<Bound<'py, PyTuple>> {
    if shape.iter().product::<usize>() != data.len() {
        return Err(refusal(format!(
            "internal: {} values do not fill the shape {shape:?}",
            data.len()
        )));
    }
    let bytes = PyByteArray::new(py, bytemuck::cast_slice(data));
    (bytes, PyTuple::new(py, shape)?, T::DTYPE).into_pyobject(py)
}
