//! Finding and loading the ONNX Runtime shared library (`ort` with `load-dynamic`).
//!
//! Order: the `ORT_DYLIB_PATH` environment variable; else `.venv/ort/libonnxruntime.so`, the link that
//! `make setup` creates to the library inside the onnxruntime wheel, searched in the folders above the
//! executable (a `target/<profile>/dvo360` inside the repository) and above the working directory.

use anyhow::{Context, Result};

pub use dvo360_onnx::locate::LocatedLibrary as Located;

/// Finds the ONNX Runtime library without loading it.
pub fn locate_onnxruntime() -> Result<Located> {
    Ok(dvo360_onnx::locate::locate_library(
        &dvo360_onnx::locate::search_roots(),
    )?)
}

/// Loads the library and returns its build description.
pub fn load_onnxruntime(located: &Located) -> Result<String> {
    let _environment = ort::init_from(&located.path)
        .with_context(|| format!("loading ONNX Runtime from {}", located.path.display()))?
        .with_name("dvo360")
        .build()
        .context("creating an ONNX Runtime environment")?;
    Ok(ort::info().to_string())
}
