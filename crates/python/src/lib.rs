//! The `huprior3r` Python module (placeholder while the bindings are written).
use pyo3::prelude::*;

#[pymodule]
#[pyo3(name = "huprior3r")]
fn huprior3r_py(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
