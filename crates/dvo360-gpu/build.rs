//! Copies the WGSL shaders into `OUT_DIR`, where `src/lib.rs` embeds them.
//!
//! They are read from the crate's `shaders/`, which in a checkout is a link to `shaders/` at the repository
//! root and in a packaged crate holds the files themselves; where links are not checked out as links, from
//! the repository's `shaders/` directly.

use std::error::Error;
use std::path::{Path, PathBuf};

/// The shaders `src/lib.rs` embeds.
const SHADERS: [&str; 3] = ["ba_assembly.wgsl", "ba_schur.wgsl", "ba_retract.wgsl"];

fn env_path(name: &str) -> Result<PathBuf, String> {
    std::env::var_os(name)
        .map(PathBuf::from)
        .ok_or_else(|| format!("{name} is not set"))
}

fn shader_dir(manifest: &Path) -> Result<PathBuf, String> {
    [manifest.join("shaders"), manifest.join("../../shaders")]
        .into_iter()
        .find(|dir| dir.is_dir())
        .ok_or_else(|| format!("no shaders/ in {} or two levels above it", manifest.display()))
}

fn main() -> Result<(), Box<dyn Error>> {
    let manifest = env_path("CARGO_MANIFEST_DIR")?;
    let out = env_path("OUT_DIR")?;
    let dir = shader_dir(&manifest)?;
    println!("cargo:rerun-if-changed=build.rs");
    for name in SHADERS {
        let source = dir.join(name);
        println!("cargo:rerun-if-changed={}", source.display());
        let text = std::fs::read_to_string(&source).map_err(|e| format!("{}: {e}", source.display()))?;
        std::fs::write(out.join(name), text)?;
    }
    Ok(())
}
