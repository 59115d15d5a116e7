//! What a tracker is built from: the configuration, the model (with its onnxruntime library) and the
//! bundle-adjustment backend, each chosen through dvo360-app the way `dvo360 track` chooses it.

use std::path::{Path, PathBuf};

use dvo360_app::loop_store::LoopStore;
use dvo360_app::{AnyTracker, BaChoice, Backend, ConfigError};
use dvo360_core::track::TrackConfig;
use dvo360_onnx::{ExecutionProvider, OnnxNetworks, locate};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeWarning};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};

use crate::error;

/// The folders searched for `models/` and `.venv/ort/`: those above this module's file (inside the
/// repository's `.venv` after the set-up), then those above the executable and the working directory.
pub fn search_roots(py: Python<'_>) -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = py
        .import("dvo360_rs._native")
        .and_then(|m| m.getattr("__file__"))
        .and_then(|f| f.extract::<PathBuf>())
        .map(|file| file.ancestors().skip(1).map(Path::to_path_buf).collect())
        .unwrap_or_default();
    roots.extend(locate::search_roots());
    roots
}

/// A configuration from a preset name or a TOML file, then `overrides` (field → value) applied in order.
pub fn load_config(config: &Path, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<TrackConfig> {
    let mut out = dvo360_app::load_config(config).map_err(|e| match e {
        ConfigError::Missing(_) => PyFileNotFoundError::new_err(e.to_string()),
        ConfigError::Read { .. } => PyOSError::new_err(e.to_string()),
        ConfigError::File { .. } => error::value(e.to_string()),
        ConfigError::Preset(inner) => error::core(inner),
    })?;
    if let Some(overrides) = overrides {
        for (key, value) in overrides.iter() {
            let key: String = key
                .extract()
                .map_err(|_| error::value("overrides: keys must be field names (str)"))?;
            let text = if value.is_instance_of::<PyBool>() {
                value.extract::<bool>()?.to_string()
            } else if value.is_instance_of::<PyInt>()
                || value.is_instance_of::<PyFloat>()
                || value.is_instance_of::<PyString>()
            {
                value.str()?.to_string()
            } else {
                return Err(error::value(format!(
                    "overrides[{key:?}]: expected a number, a bool or a name, got {}",
                    value.get_type().name()?
                )));
            };
            out.set(&key, &text).map_err(error::core)?;
        }
    }
    Ok(out)
}

/// `ba` from `"auto" | "cpu" | "gpu"`.
pub fn parse_ba(name: &str) -> PyResult<BaChoice> {
    name.parse()
        .map_err(|e: dvo360_app::backend::UnknownBa| error::value(e.to_string()))
}

/// How to build the networks.
#[derive(Clone, Debug)]
pub struct ModelChoice {
    /// The model folder; `None`: the default model.
    pub dir: Option<PathBuf>,
    /// Where the graphs run.
    pub provider: ExecutionProvider,
    /// onnxruntime intra-op threads (0: one per core).
    pub threads: usize,
    /// Search roots for the default model and the library.
    pub roots: Vec<PathBuf>,
}

impl ModelChoice {
    /// From the Python arguments.
    pub fn new(py: Python<'_>, dir: Option<PathBuf>, provider: &str, threads: usize) -> PyResult<Self> {
        Ok(Self {
            dir,
            provider: provider.parse().map_err(error::onnx)?,
            threads,
            roots: search_roots(py),
        })
    }

    /// Loads the networks with the graphs `config` picks (without the GIL) and says which folder they came
    /// from.
    pub fn load(&self, config: &TrackConfig) -> PyResult<(OnnxNetworks, PathBuf)> {
        let dir = dvo360_app::models::model_dir(self.dir.as_deref(), &self.roots)
            .map_err(|e| PyFileNotFoundError::new_err(format!("{e}; pass model=DIR")))?;
        let networks =
            dvo360_app::models::load_networks(&dir, self.provider, self.threads, config, &self.roots)
                .map_err(error::onnx)?;
        Ok((networks, dir))
    }
}

/// A tracker on the backend `ba` asks for, keeping remembered features in `loop_store` (`None`: as the
/// command line does by default, an unnamed file in the temporary folder, or memory where none can be made
/// there). Call without the GIL; the messages of a fall-back to the CPU or to memory are returned for
/// [`warn_runtime`], which needs the GIL.
fn build_tracker(
    config: TrackConfig,
    networks: OnnxNetworks,
    ba: BaChoice,
    loop_store: Option<&LoopStore>,
) -> PyResult<(AnyTracker, Vec<String>)> {
    let mut warnings = Vec::new();
    let backend =
        Backend::select(ba, |message| warnings.push(message.to_owned())).map_err(|e| error::gpu(&e))?;
    let mut tracker = AnyTracker::new(config, networks, &backend).map_err(error::core)?;
    LoopStore::apply_chosen(loop_store, &mut tracker, "loop_store", |m| {
        warnings.push(m.to_owned())
    })
    .map_err(|e| PyOSError::new_err(format!("{e:#}")))?;
    Ok((tracker, warnings))
}

/// Loads the networks of `choice` and builds the tracker on the `ba` backend with the GIL released
/// ([`build_tracker`]), then warns if the bundle adjustment fell back to the CPU or the remembered features to
/// memory. Returns the tracker and the model folder it loaded.
pub fn start_tracker(
    py: Python<'_>,
    choice: &ModelChoice,
    config: TrackConfig,
    ba: BaChoice,
    loop_store: Option<PathBuf>,
) -> PyResult<(AnyTracker, PathBuf)> {
    let loop_store = loop_store.map(|path| match path.to_str() {
        Some("memory") => LoopStore::Memory,
        _ => LoopStore::Folder(path),
    });
    let (tracker, model, warnings) = py.detach(|| -> PyResult<_> {
        let (networks, model) = choice.load(&config)?;
        let (tracker, warnings) = build_tracker(config, networks, ba, loop_store.as_ref())?;
        Ok((tracker, model, warnings))
    })?;
    for warning in warnings {
        warn_runtime(py, Some(warning))?;
    }
    Ok((tracker, model))
}

/// Reports `message` (a fall-back to the CPU, an evaluation of part of a run: what `dvo360` prints) as a
/// `RuntimeWarning`.
pub(crate) fn warn_runtime(py: Python<'_>, fallback: Option<String>) -> PyResult<()> {
    match fallback {
        Some(message) => {
            let message = std::ffi::CString::new(message).map_err(|e| error::value(e.to_string()))?;
            PyErr::warn(py, py.get_type::<PyRuntimeWarning>().as_any(), &message, 1)
        }
        None => Ok(()),
    }
}
