//! The native module of the `humain` Python package (`humain._native`): thin bindings of
//! the Rust planner, dataset reader, metrics and checkpoint reader. The pure-Python
//! package beside it (python/humain/) turns NumPy arrays into bytes and back and is what
//! users import; docs/python.md describes the API.
//!
//! Nothing here panics on bad input: every refusal is a Python exception (`error`).

mod arrays;
mod dataset;
mod error;
mod metrics;
mod planner;
mod state_dict;

use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("HumainError", m.py().get_type::<error::HumainError>())?;
    m.add_class::<planner::Planner>()?;
    m.add_class::<dataset::Dataset>()?;
    m.add_function(wrap_pyfunction!(metrics::ade, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::fde, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::aoe, m)?)?;
    m.add_function(wrap_pyfunction!(state_dict::load_state_dict, m)?)?;
    Ok(())
}
