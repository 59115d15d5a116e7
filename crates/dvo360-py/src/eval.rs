//! `evaluate`: ATE and RPE of an estimate against ground truth, as `dvo360 eval --json` reports them.

use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use dvo360_core::eval::{Alignment, DEFAULT_MAX_DT, EvalOptions, evaluate as core_evaluate};
use dvo360_core::trajectory::{Trajectory, euroc, tum};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::error;
use crate::track::TrackResult;

/// A trajectory file: EuRoC CSV if its name ends in `.csv`, TUM otherwise (as `dvo360 eval` reads them).
fn load(path: &std::path::Path) -> PyResult<Trajectory> {
    let name = path.display().to_string();
    let file = File::open(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(format!("{name}: no such file")),
        _ => PyOSError::new_err(format!("cannot open {name}: {e}")),
    })?;
    let reader = BufReader::new(file);
    let is_csv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let trajectory = if is_csv {
        euroc::read(reader, &name)
    } else {
        tum::read(reader, &name)
    }
    .map_err(error::core)?;
    if trajectory.is_empty() {
        return Err(error::value(format!("{name}: no poses found")));
    }
    Ok(trajectory)
}

/// A trajectory from a path, a `TrackResult` or a `(timestamps, poses)` pair.
fn trajectory(what: &str, object: &Bound<'_, PyAny>) -> PyResult<Trajectory> {
    if let Ok(result) = object.cast::<TrackResult>() {
        return Ok(result.get().trajectory().clone());
    }
    if let Ok(pair) = object.cast::<PyTuple>()
        && pair.len() == 2
    {
        return crate::arrays::to_trajectory(what, &pair.get_item(0)?, &pair.get_item(1)?);
    }
    if let Ok(path) = object.extract::<PathBuf>() {
        return load(&path);
    }
    Err(PyTypeError::new_err(format!(
        "{what}: expected a path to a TUM or EuRoC file, a TrackResult or a (timestamps, poses) tuple"
    )))
}

/// Evaluates `est` against `gt`; returns the report `dvo360 eval --json` writes.
#[pyfunction]
#[pyo3(signature = (gt, est, *, align="sim3", delta=1, max_dt=DEFAULT_MAX_DT))]
pub fn evaluate<'py>(
    py: Python<'py>,
    gt: &Bound<'py, PyAny>,
    est: &Bound<'py, PyAny>,
    align: &str,
    delta: usize,
    max_dt: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let alignment = match align {
        "sim3" => Alignment::Sim3,
        "se3" => Alignment::Se3,
        "none" => Alignment::None,
        _ => {
            return Err(error::value(format!(
                "align = {align:?}: expected \"sim3\", \"se3\" or \"none\""
            )));
        }
    };
    if delta == 0 {
        return Err(error::value("delta must be at least 1 (frames)"));
    }
    let reference = trajectory("gt", gt)?;
    let estimate = trajectory("est", est)?;
    let options = EvalOptions {
        alignment,
        delta,
        max_dt,
    };
    let evaluation = py
        .detach(|| core_evaluate(&reference, &estimate, &options))
        .map_err(error::core)?;
    crate::runtime::warn_runtime(
        py,
        dvo360_app::outputs::partial_pairing_warning(&reference, &estimate, &evaluation),
    )?;
    let report = serde_json::to_string(&evaluation)
        .map_err(|e| PyRuntimeError::new_err(format!("formatting the evaluation: {e}")))?;
    py.import("json")?.call_method1("loads", (report,))
}
