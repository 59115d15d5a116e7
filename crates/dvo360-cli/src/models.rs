//! The model `dvo360 track` uses by default (the lookup lives in [`dvo360_onnx::locate`]).

use std::path::PathBuf;

use anyhow::{Context, Result};

/// The folder of the default model: `$DVO360_MODELS/<default>`, else `models/<default>` above the executable
/// or the working directory.
pub fn default_model() -> Result<PathBuf> {
    dvo360_onnx::locate::default_model(&dvo360_onnx::locate::search_roots())
        .context("finding the default model (pass --model DIR)")
}
