//! Finding and loading the ONNX Runtime shared library (`ort` with `load-dynamic`).
//!
//! Order: the `ORT_DYLIB_PATH` environment variable; else `.venv/ort/libonnxruntime.so`, the link that
//! `make setup` creates to the library inside the onnxruntime wheel, searched in the folders above the
//! executable (a `target/<profile>/dvo360` inside the repository) and above the working directory.

use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// Environment variable naming the ONNX Runtime library.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";
/// Where the set-up links the library, relative to the repository root.
pub const VENV_LINK: &str = ".venv/ort/libonnxruntime.so";

/// How the library was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// `ORT_DYLIB_PATH`.
    Environment,
    /// The set-up's link in `.venv`.
    Venv,
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Environment => ORT_DYLIB_ENV,
            Self::Venv => VENV_LINK,
        })
    }
}

/// A located library.
#[derive(Debug, Clone)]
pub struct Located {
    /// Its path.
    pub path: PathBuf,
    /// How it was found.
    pub source: Source,
}

/// Finds the ONNX Runtime library without loading it.
pub fn locate_onnxruntime() -> Result<Located> {
    if let Some(value) = std::env::var_os(ORT_DYLIB_ENV).filter(|v| !v.is_empty()) {
        let path = PathBuf::from(value);
        if !path.is_file() {
            bail!(
                "{ORT_DYLIB_ENV}={} does not name a file (expected libonnxruntime.so*)",
                path.display()
            );
        }
        return Ok(Located {
            path,
            source: Source::Environment,
        });
    }
    for root in search_roots() {
        let candidate = root.join(VENV_LINK);
        if candidate.is_file() {
            return Ok(Located {
                path: candidate,
                source: Source::Venv,
            });
        }
    }
    bail!(
        "no ONNX Runtime library: set {ORT_DYLIB_ENV} to a libonnxruntime.so, or run `make setup` in the \
         repository to create {VENV_LINK}"
    )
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

/// The folders searched for files of the repository: those above the executable (a `target/<profile>/dvo360`
/// inside it), then those above the working directory.
pub fn search_roots() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(Path::to_path_buf));
    }
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_path_buf));
    }
    roots
}
