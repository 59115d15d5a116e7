//! Conversions between numpy arrays and the core's types, with the checks that give clear messages.

use dvo360_core::lie::Se3;
use dvo360_core::trajectory::Trajectory;
use numpy::{PyArray1, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError};
use pyo3::prelude::*;

use crate::error;

/// Timestamps `[N]` and poses `[N, 7]`.
pub type TrajectoryArrays<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

/// World positions `[P, 3]` and colours `[P, 3]`.
pub type PointArrays<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<u8>>);

/// Columns of a pose row: `tx ty tz qx qy qz qw`.
pub const POSE_COLUMNS: usize = 7;

/// `values` (row-major, `columns` per row) as a 2-D array.
pub fn matrix<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
    columns: usize,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    let rows = values.len() / columns.max(1);
    PyArray1::from_vec(py, values)
        .reshape([rows, columns])
        .map_err(|e| PyRuntimeError::new_err(format!("shaping an array to ({rows}, {columns}): {e}")))
}

/// The timestamps `[N]` and poses `[N, 7]` (`tx ty tz qx qy qz qw`, `world_from_cam`) of a trajectory.
pub fn trajectory<'py>(py: Python<'py>, trajectory: &Trajectory) -> PyResult<TrajectoryArrays<'py>> {
    let timestamps = PyArray1::from_slice(py, &trajectory.timestamps);
    let poses = trajectory.poses.iter().flat_map(Se3::to_array).collect();
    Ok((timestamps, matrix(py, poses, POSE_COLUMNS)?))
}

/// The world positions `[P, 3]` and colours `[P, 3]` (`u8` RGB) of patch points.
pub fn points<'py>(py: Python<'py>, points: &[([f64; 3], [u8; 3])]) -> PyResult<PointArrays<'py>> {
    let xyz = points.iter().flat_map(|(x, _)| *x).collect();
    let rgb = points.iter().flat_map(|(_, c)| *c).collect();
    Ok((matrix(py, xyz, 3)?, matrix(py, rgb, 3)?))
}

/// Checks that `object` is a C-contiguous numpy array of dtype `T` with `ndim` dimensions, of which those
/// given in `fixed` (`(axis, length)`) have that length; `shape` names the expected shape in messages.
pub fn checked<'a, 'py, T: numpy::Element>(
    object: &'a Bound<'py, PyAny>,
    what: &str,
    ndim: usize,
    fixed: &[(usize, usize)],
    shape: &str,
) -> PyResult<&'a Bound<'py, PyUntypedArray>> {
    let py = object.py();
    let expected_dtype = numpy::dtype::<T>(py);
    let array = object.cast::<PyUntypedArray>().map_err(|_| {
        let type_name = object
            .get_type()
            .name()
            .map_or_else(|_| "?".to_owned(), |n| n.to_string());
        PyTypeError::new_err(format!(
            "{what}: expected a numpy.ndarray of shape {shape} and dtype {expected_dtype}, got {type_name}"
        ))
    })?;
    let dtype = array.dtype();
    if !dtype.is_equiv_to(&expected_dtype) {
        return Err(error::value(format!(
            "{what}: dtype {dtype}, expected {expected_dtype} (convert with .astype(numpy.{expected_dtype}))"
        )));
    }
    let found = array.shape();
    if found.len() != ndim || fixed.iter().any(|&(axis, len)| found[axis] != len) {
        return Err(error::value(format!(
            "{what}: shape {}, expected {shape}",
            shape_text(found)
        )));
    }
    if !array.is_c_contiguous() {
        return Err(error::value(format!(
            "{what}: the array is not C-contiguous (pass numpy.ascontiguousarray({what}))"
        )));
    }
    Ok(array)
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// An RGB frame `[H, W, 3]` `uint8`, copied: `(width, height, bytes)`.
pub fn image(object: &Bound<'_, PyAny>) -> PyResult<(usize, usize, Vec<u8>)> {
    let array = checked::<u8>(object, "image", 3, &[(2, 3)], "(H, W, 3)")?;
    let shape = array.shape();
    let (height, width) = (shape[0], shape[1]);
    let typed = array.cast::<numpy::PyArray3<u8>>()?;
    let data = typed.readonly().as_slice()?.to_vec();
    Ok((width, height, data))
}

/// A trajectory from timestamps `[N]` and poses `[N, 7]` (`float64`); quaternions are normalised.
pub fn to_trajectory(
    what: &str,
    timestamps: &Bound<'_, PyAny>,
    poses: &Bound<'_, PyAny>,
) -> PyResult<Trajectory> {
    let t = checked::<f64>(timestamps, &format!("{what} timestamps"), 1, &[], "(N,)")?;
    let p = checked::<f64>(poses, &format!("{what} poses"), 2, &[(1, POSE_COLUMNS)], "(N, 7)")?;
    let timestamps = t.cast::<PyArray1<f64>>()?.readonly().as_slice()?.to_vec();
    let rows = p.cast::<PyArray2<f64>>()?.readonly().as_slice()?.to_vec();
    if rows.len() != POSE_COLUMNS * timestamps.len() {
        return Err(error::value(format!(
            "{what}: {} timestamps but {} poses",
            timestamps.len(),
            rows.len() / POSE_COLUMNS
        )));
    }
    let mut out = Vec::with_capacity(timestamps.len());
    for (i, row) in rows.chunks_exact(POSE_COLUMNS).enumerate() {
        let mut v = [0.0; POSE_COLUMNS];
        v.copy_from_slice(row);
        if v.iter().any(|x| !x.is_finite()) || v[3..].iter().all(|&q| q == 0.0) {
            return Err(error::value(format!(
                "{what} poses: row {i} is not finite or has a zero quaternion"
            )));
        }
        out.push(Se3::from_array(v));
    }
    Trajectory::new(timestamps, out).map_err(error::core)
}
