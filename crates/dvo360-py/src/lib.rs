//! Python bindings for dvo360, importable as `dvo360_rs`.
//!
//! A thin layer over dvo360-core: no algorithm lives here. The tracking API arrives with the tracking
//! pipeline; for now the module reports its version.

#![deny(missing_docs)]

use pyo3::prelude::*;

/// The `dvo360_rs` extension module.
#[pymodule]
fn dvo360_rs(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
