//! The error type of dvo360-onnx.

use std::path::PathBuf;
use std::sync::Arc;

/// Everything that can go wrong loading or running a model. Each variant names the file or graph involved;
/// the underlying onnxruntime, I/O or JSON error, where there is one, is its [`std::error::Error::source`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OnnxError {
    /// The onnxruntime shared library could not be found or loaded.
    #[error("onnxruntime library {}: {message}", path.display())]
    Library {
        /// The library path tried.
        path: PathBuf,
        /// What went wrong.
        message: String,
        /// The loader's or onnxruntime's error, when the library would not load.
        #[source]
        source: Option<LibraryError>,
    },
    /// No onnxruntime library was found.
    #[error(
        "no onnxruntime library: set ORT_DYLIB_PATH to a libonnxruntime.so, or run `make setup` in the \
         repository to create .venv/ort/libonnxruntime.so"
    )]
    NoLibrary,
    /// `DVO360_MODELS` names a folder without the default model.
    #[error("DVO360_MODELS: {} has no model.json", dir.display())]
    ModelsEnv {
        /// The default model's folder under `DVO360_MODELS`.
        dir: PathBuf,
    },
    /// No default model was found under the search roots; the caller names a model folder instead.
    #[error(
        "no default model: models/{name}/model.json was not found above the executable, the working directory \
         or the other search folders"
    )]
    NoDefaultModel {
        /// The default model's name.
        name: &'static str,
    },
    /// A model named by a bare name that is neither a model folder here nor a shipped model.
    #[error(
        "model {name}: no folder of that name holding a model.json here, and no shipped model of that name \
         (shipped: {})",
        if shipped.is_empty() { "none found".to_string() } else { shipped.join(", ") }
    )]
    UnknownModel {
        /// The name given.
        name: String,
        /// The names of the shipped models found.
        shipped: Vec<String>,
    },
    /// A file of the model folder does not exist or cannot be read.
    #[error("{}: cannot read", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// `model.json` is not valid JSON.
    #[error("{}: not valid JSON", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// A value in `model.json`, or in an ONNX file's header, is not what this runtime supports.
    #[error("{}: {field}: expected {expected}, found {found}", path.display())]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// Which value, e.g. `dims.fmap` or `opset`.
        field: String,
        /// What is supported.
        expected: String,
        /// What the file holds.
        found: String,
    },
    /// `encoder_precision = int8` or `update_precision = int8` for a model folder without that 8-bit graph.
    #[error(
        "{}: {graph}_precision = int8, but model.json lists no 8-bit {graph} graph (graphs.{graph}_int8); make \
         one with `python -m export.quantize {}`, or use {graph}_precision = auto or f32",
        path.display(),
        dir.display()
    )]
    NoInt8Graph {
        /// `encoder` or `update`.
        graph: &'static str,
        /// The model's `model.json`.
        path: PathBuf,
        /// The model folder.
        dir: PathBuf,
    },
    /// An ONNX file is not a readable ONNX model.
    #[error("{}: not a valid ONNX model: {message}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// onnxruntime refused to build a session for a graph.
    #[error("{}: onnxruntime cannot load it", path.display())]
    Session {
        /// The file.
        path: PathBuf,
        /// onnxruntime's error.
        #[source]
        source: ort::Error,
    },
    /// The requested execution provider is not in the loaded onnxruntime library.
    #[error("execution provider {provider} is not available in the loaded onnxruntime (it has: {available})")]
    ProviderUnavailable {
        /// The provider requested.
        provider: &'static str,
        /// The providers the library has.
        available: String,
    },
    /// An execution-provider name that is not `auto`, `cpu` or `cuda`.
    #[error("unknown execution provider {name:?}: expected auto, cpu or cuda")]
    UnknownProvider {
        /// The name given.
        name: String,
    },
    /// Running a graph failed.
    #[error("{graph} graph: onnxruntime run failed")]
    Run {
        /// `encoder` or `update`.
        graph: &'static str,
        /// onnxruntime's error.
        #[source]
        source: ort::Error,
    },
    /// A graph did not return one of its outputs.
    #[error("{graph} graph: no output {output}")]
    MissingOutput {
        /// `encoder` or `update`.
        graph: &'static str,
        /// The output's name.
        output: String,
    },
    /// A graph returned an output of an unexpected shape.
    #[error("{graph} graph: output {output} has shape {found:?}, expected {expected:?}")]
    OutputShape {
        /// `encoder` or `update`.
        graph: &'static str,
        /// The output's name.
        output: &'static str,
        /// The shape required.
        expected: Vec<i64>,
        /// The shape returned.
        found: Vec<i64>,
    },
    /// Invalid inputs, as reported by dvo360-core.
    #[error(transparent)]
    Core(#[from] dvo360_core::Error),
}

/// Why the onnxruntime library would not load, shared: the environment is made once per process, and so is
/// its error.
pub type LibraryError = Arc<dyn std::error::Error + Send + Sync + 'static>;

/// Result with [`OnnxError`].
pub type Result<T, E = OnnxError> = std::result::Result<T, E>;
