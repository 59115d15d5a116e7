//! The models shipped in `models/` and which one `dvo360 track` uses by default.

use std::path::PathBuf;

use anyhow::{Result, bail};

/// Environment variable naming a models folder to use instead of the repository's `models/`.
pub const MODELS_ENV: &str = "DVO360_MODELS";

/// The default model: the best one shipped. Until a learned model beats it on the validation table, the
/// training-free classic model.
pub const DEFAULT_MODEL: &str = "classic";

/// The folder of the default model: `$DVO360_MODELS/<default>`, else `models/<default>` above the executable
/// or the working directory.
pub fn default_model() -> Result<PathBuf> {
    if let Some(dir) = std::env::var_os(MODELS_ENV).filter(|v| !v.is_empty()) {
        let candidate = PathBuf::from(dir).join(DEFAULT_MODEL);
        if candidate.join("model.json").is_file() {
            return Ok(candidate);
        }
        bail!("{MODELS_ENV}: {} has no model.json", candidate.display());
    }
    for root in crate::runtime::search_roots() {
        let candidate = root.join("models").join(DEFAULT_MODEL);
        if candidate.join("model.json").is_file() {
            return Ok(candidate);
        }
    }
    bail!(
        "no default model: models/{DEFAULT_MODEL}/model.json was not found above the executable or the working \
         directory; pass --model DIR"
    )
}
