//! What a tracker is built from: the configuration, the model (with its onnxruntime library) and the
//! bundle-adjustment backend, each chosen the way `dvo360 track` chooses it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use dvo360_core::ba::{CpuAssembly, HessianAssembly};
use dvo360_core::net::{FrameRgb, Networks};
use dvo360_core::track::{FrameOutcome, TrackConfig, TrackResult, TrackStats, Tracker};
use dvo360_core::trajectory::Trajectory;
use dvo360_gpu::{AdapterChoice, GpuAssembly, GpuContext};
use dvo360_onnx::{ExecutionProvider, OnnxConfig, OnnxNetworks, locate};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError};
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
    let name = config.display().to_string();
    let mut out = if config.is_file() {
        let text = std::fs::read_to_string(config)
            .map_err(|e| PyOSError::new_err(format!("reading the configuration {name}: {e}")))?;
        TrackConfig::from_toml(&text, &name).map_err(|e| error::value(format!("{name}: {e}")))?
    } else if config.extension().is_some_and(|e| e == "toml") {
        return Err(PyFileNotFoundError::new_err(format!(
            "configuration file {name} does not exist"
        )));
    } else {
        TrackConfig::preset(&name).map_err(error::core)?
    };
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

/// Where the bundle adjustment's normal equations are assembled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ba {
    /// A hardware GPU if one exists, else the CPU.
    Auto,
    /// The CPU.
    Cpu,
    /// The GPU through wgpu, any adapter.
    Gpu,
}

impl Ba {
    /// From `"auto" | "cpu" | "gpu"`.
    pub fn parse(name: &str) -> PyResult<Self> {
        match name {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "gpu" => Ok(Self::Gpu),
            _ => Err(error::value(format!(
                "ba = {name:?}: expected \"auto\", \"cpu\" or \"gpu\""
            ))),
        }
    }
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

    /// Loads the networks (without the GIL) and says which folder they came from.
    pub fn load(&self) -> PyResult<(OnnxNetworks, PathBuf)> {
        let dir = match &self.dir {
            Some(dir) => dir.clone(),
            None => locate::default_model(&self.roots)
                .map_err(|e| PyFileNotFoundError::new_err(format!("{e}; pass model=DIR")))?,
        };
        let config = OnnxConfig {
            intra_op_threads: self.threads,
            execution_provider: self.provider,
            library: locate::locate_library(&self.roots).ok().map(|l| l.path),
        };
        let networks = OnnxNetworks::load(&dir, &config).map_err(error::onnx)?;
        Ok((networks, dir))
    }
}

/// A tracker on either bundle-adjustment backend.
pub enum AnyTracker {
    /// CPU assembly.
    Cpu(Box<Tracker<OnnxNetworks, CpuAssembly>>),
    /// GPU assembly.
    Gpu(Box<Tracker<OnnxNetworks, GpuAssembly>>),
}

macro_rules! each {
    ($self:expr, $t:ident => $body:expr) => {
        match $self {
            AnyTracker::Cpu($t) => $body,
            AnyTracker::Gpu($t) => $body,
        }
    };
}

impl AnyTracker {
    /// A tracker with `networks` and the chosen backend (`auto` falls back to the CPU without a hardware GPU).
    pub fn new(config: TrackConfig, networks: OnnxNetworks, ba: Ba) -> PyResult<Self> {
        let gpu = match ba {
            Ba::Cpu => None,
            Ba::Gpu => Some(GpuContext::new(AdapterChoice::Any).map_err(|e| error::gpu(&e))?),
            Ba::Auto => GpuContext::new(AdapterChoice::Hardware).ok(),
        };
        Ok(match gpu {
            None => Self::Cpu(Box::new(build(config, networks, CpuAssembly::default())?)),
            Some(context) => Self::Gpu(Box::new(build(
                config,
                networks,
                GpuAssembly::new(Arc::new(context)),
            )?)),
        })
    }

    /// `"cpu"` or `"gpu"`: the backend in use.
    pub fn backend(&self) -> &'static str {
        match self {
            Self::Cpu(_) => "cpu",
            Self::Gpu(_) => "gpu",
        }
    }

    /// [`Tracker::push`].
    pub fn push(&mut self, image: FrameRgb<'_>, timestamp: f64) -> dvo360_core::Result<FrameOutcome> {
        each!(self, t => t.push(image, timestamp))
    }

    /// [`Tracker::trajectory`].
    pub fn trajectory(&self) -> dvo360_core::Result<Trajectory> {
        each!(self, t => t.trajectory())
    }

    /// [`Tracker::points`].
    pub fn points(&self) -> Vec<([f64; 3], [u8; 3])> {
        each!(self, t => t.points())
    }

    /// [`Tracker::stats`].
    pub fn stats(&self) -> TrackStats {
        each!(self, t => t.stats())
    }

    /// [`Tracker::config`].
    pub fn config(&self) -> &TrackConfig {
        each!(self, t => t.config())
    }

    /// [`Tracker::frames`].
    pub fn frames(&self) -> usize {
        each!(self, t => t.frames())
    }

    /// [`Tracker::finish`].
    pub fn finish(self) -> dvo360_core::Result<TrackResult> {
        each!(self, t => t.finish())
    }
}

fn build<N: Networks, A: HessianAssembly>(
    config: TrackConfig,
    networks: N,
    assembly: A,
) -> PyResult<Tracker<N, A>> {
    Tracker::with_assembly(config, networks, assembly).map_err(error::core)
}
