//! `synth.render`: rendered 360° sequences with ground truth, as numpy arrays.

use dvo360_core::lie::Se3;
use dvo360_synth::render::{
    Exposure, MotionBlur, MotionKind, ProceduralMotion, RenderSettings, Renderer, Scene, SceneKind,
};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use crate::error;

/// A rendered sequence: frames, inverse-range maps and ground-truth poses.
#[pyclass(module = "dvo360_rs", frozen)]
pub struct SynthSequence {
    /// RGB frames `[N, H, W, 3]`, `uint8`.
    #[pyo3(get)]
    frames: Py<PyAny>,
    /// `1/range` (1/m) per pixel `[N, H, W]`, `float32`, 0 for sky.
    #[pyo3(get)]
    inverse_range: Py<PyAny>,
    /// Frame times `[N]`, seconds (`index / fps`).
    #[pyo3(get)]
    timestamps: Py<PyArray1<f64>>,
    /// Ground-truth poses `[N, 7]`: `tx ty tz qx qy qz qw`, `world_from_cam`.
    #[pyo3(get)]
    poses: Py<PyArray2<f64>>,
    /// Exposure gain of each frame `[N]`.
    #[pyo3(get)]
    gains: Py<PyArray1<f64>>,
    count: usize,
}

#[pymethods]
impl SynthSequence {
    fn __len__(&self) -> usize {
        self.count
    }

    fn __repr__(&self) -> String {
        format!("SynthSequence(frames={})", self.count)
    }
}

/// Renders `frames` frames of `scene` along `motion` (the frames `dvo360 synth` writes for the same options).
#[pyfunction]
#[pyo3(signature = (
    *, frames=150, scene="room", motion="easy", size=(512, 256), seed=0, fps=30.0, exposure=false, blur=false
))]
#[allow(clippy::too_many_arguments)]
pub fn render(
    py: Python<'_>,
    frames: usize,
    scene: &str,
    motion: &str,
    size: (usize, usize),
    seed: u64,
    fps: f64,
    exposure: bool,
    blur: bool,
) -> PyResult<SynthSequence> {
    if frames == 0 {
        return Err(error::value("frames must be at least 1"));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(error::value(format!("fps = {fps}: expected a positive number")));
    }
    let (width, height) = size;
    let kind: SceneKind = scene.parse().map_err(error::core)?;
    let motion_kind: MotionKind = motion.parse().map_err(error::core)?;
    let settings = RenderSettings {
        width,
        height,
        fps,
        exposure: exposure.then(Exposure::default),
        motion_blur: blur.then(MotionBlur::default),
        seed,
        ..RenderSettings::default()
    };
    let renderer = Renderer::new(settings).map_err(error::core)?;
    let rendered = py.detach(|| {
        let scene = Scene::new(kind, seed);
        let motion = ProceduralMotion::new(&scene, motion_kind, seed);
        let mut rgb = Vec::with_capacity(frames * width * height * 3);
        let mut inverse_range = Vec::with_capacity(frames * width * height);
        let mut timestamps = Vec::with_capacity(frames);
        let mut poses = Vec::with_capacity(frames * 7);
        let mut gains = Vec::with_capacity(frames);
        for index in 0..frames {
            let frame = renderer.render_frame(&scene, &motion, index);
            rgb.extend_from_slice(&frame.rgb);
            inverse_range.extend_from_slice(&frame.inverse_range);
            timestamps.push(frame.time);
            poses.extend(Se3::to_array(&frame.world_from_cam));
            gains.push(frame.gain);
        }
        (rgb, inverse_range, timestamps, poses, gains)
    });
    let (rgb, inverse_range, timestamps, poses, gains) = rendered;
    let frames_array = PyArray1::from_vec(py, rgb)
        .reshape([frames, height, width, 3])
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let range_array = PyArray1::from_vec(py, inverse_range)
        .reshape([frames, height, width])
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(SynthSequence {
        frames: frames_array.into_any().unbind(),
        inverse_range: range_array.into_any().unbind(),
        timestamps: PyArray1::from_vec(py, timestamps).unbind(),
        poses: crate::arrays::matrix(py, poses, crate::arrays::POSE_COLUMNS)?.unbind(),
        gains: PyArray1::from_vec(py, gains).unbind(),
        count: frames,
    })
}
