//! Python bindings for dvo360, importable as `dvo360_rs` (this crate is its extension `dvo360_rs._native`).
//!
//! A thin layer over dvo360-core, dvo360-onnx, dvo360-io and dvo360-gpu: no algorithm lives here.
//!
//! - [`track::track`]: a video, image folder or image list in, a `TrackResult` out (poses, points, stats).
//! - [`track::Odometry`]: frames pushed one at a time from any Python source.
//! - [`synth::render`]: rendered sequences with ground truth as numpy arrays.
//! - [`eval::evaluate`]: ATE and RPE as `dvo360 eval` computes them.
//! - [`batch`]: the batch runner of `dvo360 batch`, for `dvo360_rs.batch` (locally or one Ray task per item).
//!
//! Every call that computes runs without the GIL. Errors become Python exceptions ([`error`]); arrays are
//! checked for dtype, shape and contiguity ([`arrays`]).

#![deny(missing_docs)]

pub mod arrays;
pub mod batch;
pub mod error;
pub mod eval;
pub mod runtime;
pub mod synth;
pub mod track;

use pyo3::prelude::*;

/// The `dvo360_rs._native` extension module.
#[pymodule]
#[pyo3(name = "_native")]
fn dvo360_rs(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(track::track, m)?)?;
    m.add_class::<track::Odometry>()?;
    m.add_class::<track::TrackResult>()?;
    m.add_function(wrap_pyfunction!(eval::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(synth::render, m)?)?;
    m.add_class::<synth::SynthSequence>()?;
    m.add_function(wrap_pyfunction!(batch::batch_plan, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_needs_run, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_summary, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_run_item, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_run_local, m)?)?;
    Ok(())
}
