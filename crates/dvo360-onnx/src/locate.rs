//! Finding the files a run needs without being told: the default model shipped in `models/` and the
//! onnxruntime shared library that the set-up links into `.venv`.
//!
//! Both are searched in a list of root folders, normally [`search_roots`] (the folders above the executable,
//! then those above the working directory); the Python bindings add the folders above their own module.
//! Environment variables come first: [`MODELS_ENV`] for the models folder, [`ORT_DYLIB_ENV`] for the library.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::error::{OnnxError, Result};
use crate::networks::ORT_DYLIB_ENV;

/// Environment variable naming a models folder to use instead of the repository's `models/`.
pub const MODELS_ENV: &str = "DVO360_MODELS";

/// The default model: the best one shipped on the held-out validation table of its card, the learned
/// `das128` (better than the training-free `classic` with both the `default` and the `fast` configuration).
pub const DEFAULT_MODEL: &str = "das128";

/// Where the set-up links the onnxruntime library, relative to the repository root.
pub const VENV_LINK: &str = ".venv/ort/libonnxruntime.so";

/// The folders searched for files of the repository: those above the executable (a `target/<profile>/dvo360`
/// inside it), then those above the working directory.
#[must_use]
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

/// The folder of the default model: `$DVO360_MODELS/<default>`, else the first `models/<default>` holding a
/// `model.json` under one of `roots`.
pub fn default_model(roots: &[PathBuf]) -> Result<PathBuf> {
    if let Some(dir) = models_env() {
        let candidate = dir.join(DEFAULT_MODEL);
        if candidate.join("model.json").is_file() {
            return Ok(candidate);
        }
        return Err(OnnxError::ModelsEnv { dir: candidate });
    }
    shipped_model(DEFAULT_MODEL, roots).ok_or(OnnxError::NoDefaultModel { name: DEFAULT_MODEL })
}

/// The folder of the shipped model `name` (`classic`, `das128`, `lite64`, …): `$DVO360_MODELS/<name>` when
/// it holds a `model.json`, else the first `models/<name>` holding one under `roots`; `None` for a name
/// that is not one folder name, or that no such folder has.
#[must_use]
pub fn shipped_model(name: &str, roots: &[PathBuf]) -> Option<PathBuf> {
    let mut parts = Path::new(name).components();
    if !matches!(
        (parts.next(), parts.next()),
        (Some(std::path::Component::Normal(_)), None)
    ) {
        return None;
    }
    models_folders(roots)
        .map(|dir| dir.join(name))
        .find(|candidate| candidate.join("model.json").is_file())
}

/// The folders shipped models are looked for in, in order: `$DVO360_MODELS`, then `models` under each root.
fn models_folders(roots: &[PathBuf]) -> impl Iterator<Item = PathBuf> + '_ {
    models_env()
        .into_iter()
        .chain(roots.iter().map(|root| root.join("models")))
}

/// The names of the shipped models found from `roots`, sorted: the folders holding a `model.json` in
/// `$DVO360_MODELS`, else in the first `models` folder under `roots` that has any.
#[must_use]
pub fn shipped_models(roots: &[PathBuf]) -> Vec<String> {
    let names = |dir: PathBuf| -> Vec<String> {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Vec::new();
        };
        let mut names: Vec<String> = entries
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("model.json").is_file())
            .filter_map(|e| e.file_name().into_string().ok())
            .collect();
        names.sort();
        names
    };
    models_folders(roots)
        .map(names)
        .find(|n| !n.is_empty())
        .unwrap_or_default()
}

/// The models folder [`MODELS_ENV`] names, if it names one.
fn models_env() -> Option<PathBuf> {
    std::env::var_os(MODELS_ENV)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
}

/// How the onnxruntime library was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LibrarySource {
    /// [`ORT_DYLIB_ENV`].
    Environment,
    /// The set-up's link in `.venv` ([`VENV_LINK`]).
    Venv,
}

impl fmt::Display for LibrarySource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Environment => ORT_DYLIB_ENV,
            Self::Venv => VENV_LINK,
        })
    }
}

/// A located onnxruntime library.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LocatedLibrary {
    /// Its path.
    pub path: PathBuf,
    /// How it was found.
    pub source: LibrarySource,
}

/// Finds the onnxruntime library without loading it: [`ORT_DYLIB_ENV`] if set (it must name a file), else
/// the first [`VENV_LINK`] under one of `roots`.
pub fn locate_library(roots: &[PathBuf]) -> Result<LocatedLibrary> {
    if let Some(value) = std::env::var_os(ORT_DYLIB_ENV).filter(|v| !v.is_empty()) {
        let path = PathBuf::from(value);
        if !path.is_file() {
            return Err(OnnxError::Library {
                message: format!("{ORT_DYLIB_ENV} does not name a file (expected libonnxruntime.so*)"),
                path,
                source: None,
            });
        }
        return Ok(LocatedLibrary {
            path,
            source: LibrarySource::Environment,
        });
    }
    roots
        .iter()
        .map(|root| root.join(VENV_LINK))
        .find(|candidate| candidate.is_file())
        .map(|path| LocatedLibrary {
            path,
            source: LibrarySource::Venv,
        })
        .ok_or(OnnxError::NoLibrary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_without_the_files_find_nothing() {
        let roots = [PathBuf::from("/nonexistent/dvo360")];
        if std::env::var_os(MODELS_ENV).is_none() {
            let error = default_model(&roots).unwrap_err().to_string();
            let expected = format!("models/{DEFAULT_MODEL}/model.json");
            assert!(error.contains(&expected), "{error}");
        }
        if std::env::var_os(ORT_DYLIB_ENV).is_none() {
            assert!(matches!(locate_library(&roots), Err(OnnxError::NoLibrary)));
        }
    }

    /// The folders above this crate: the repository and those above it.
    fn repository_roots() -> Vec<PathBuf> {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .ancestors()
            .map(Path::to_path_buf)
            .collect()
    }

    #[test]
    fn shipped_models_are_found_by_name_only() {
        let roots = repository_roots();
        if std::env::var_os(MODELS_ENV).is_none() {
            for name in ["classic", "das128", "lite64"] {
                let model = shipped_model(name, &roots).unwrap();
                assert!(
                    model.ends_with(Path::new("models").join(name)),
                    "{}",
                    model.display()
                );
            }
        }
        for not_a_name in ["", "models/classic", "../classic", "/classic", "no-such-model"] {
            assert_eq!(shipped_model(not_a_name, &roots), None, "{not_a_name}");
        }
    }

    #[test]
    fn the_repository_is_found_above_the_crate() {
        let roots = repository_roots();
        if std::env::var_os(MODELS_ENV).is_none() {
            let model = default_model(&roots).unwrap();
            assert!(
                model.ends_with(Path::new("models").join(DEFAULT_MODEL)),
                "{}",
                model.display()
            );
        }
    }
}
