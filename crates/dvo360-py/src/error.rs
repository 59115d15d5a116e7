//! Every error of the crates below becomes a Python exception carrying its message, followed by its causes:
//! `FileNotFoundError` for missing inputs, `ValueError` for inputs that are wrong, `OSError` for failed reads, `RuntimeError` for
//! failures while running.

use dvo360_core::ErrorChain;
use pyo3::PyErr;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};

/// A dvo360-core error: the backends' failures are run-time errors, everything else a wrong input.
pub fn core(error: dvo360_core::Error) -> PyErr {
    core_in("", error)
}

/// A dvo360-core error, its message after `context` (none when empty).
pub fn core_in(context: &str, error: dvo360_core::Error) -> PyErr {
    use dvo360_core::Error as E;
    let message = if context.is_empty() {
        ErrorChain(&error).to_string()
    } else {
        format!("{context}: {}", ErrorChain(&error))
    };
    match error {
        E::Backend { .. } => PyRuntimeError::new_err(message),
        E::TrajectoryRead { .. } => PyOSError::new_err(message),
        _ => PyValueError::new_err(message),
    }
}

/// A dvo360-onnx error.
pub fn onnx(error: dvo360_onnx::OnnxError) -> PyErr {
    use dvo360_onnx::OnnxError as E;
    let message = ErrorChain(&error).to_string();
    match error {
        E::Core(inner) => core(inner),
        E::Read { ref path, .. } if !path.exists() => PyFileNotFoundError::new_err(message),
        E::Read { .. } => PyOSError::new_err(message),
        E::NoLibrary | E::NoDefaultModel { .. } | E::ModelsEnv { .. } => {
            PyFileNotFoundError::new_err(message)
        }
        E::Json { .. } | E::Mismatch { .. } | E::Corrupt { .. } | E::UnknownProvider { .. } => {
            PyValueError::new_err(message)
        }
        _ => PyRuntimeError::new_err(message),
    }
}

/// A dvo360-io error.
pub fn io(error: dvo360_io::Error) -> PyErr {
    use dvo360_io::Error as E;
    match error {
        E::NotFound { .. } | E::ListedFileMissing { .. } => PyFileNotFoundError::new_err(error.to_string()),
        E::Read { .. } => PyOSError::new_err(error.to_string()),
        E::NoImages { .. }
        | E::ListSyntax { .. }
        | E::Image { .. }
        | E::NotVideo { .. }
        | E::NoVideoStream { .. }
        | E::NoFrames { .. }
        | E::TooSmall { .. }
        | E::Aspect { .. }
        | E::SizeChanged { .. }
        | E::InvalidOption { .. } => PyValueError::new_err(error.to_string()),
        _ => PyRuntimeError::new_err(error.to_string()),
    }
}

/// A dvo360-gpu error: no adapter, or a failure on the device.
pub fn gpu(error: &dvo360_gpu::GpuError) -> PyErr {
    PyRuntimeError::new_err(format!("GPU bundle adjustment: {}", ErrorChain(error)))
}

/// A `ValueError` with `message`.
pub fn value(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}
