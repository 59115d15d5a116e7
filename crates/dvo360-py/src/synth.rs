//! `synth.render`: rendered 360° sequences with ground truth, as numpy arrays.

use dvo360_app::synth::{EffectSwitches, SynthOptions};
use dvo360_core::lie::Se3;
use dvo360_synth::render::{MotionKind, SceneKind};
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
    *, frames=150, scene="room", motion="easy", size=(512, 256), seed=0, fps=30.0, exposure=false, blur=false,
    auto_exposure=false, noise=None, vignetting=None, seam=false, nadir=None, jpeg=None, camera_effects=false,
    static_start=0.0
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
    auto_exposure: bool,
    noise: Option<f64>,
    vignetting: Option<f64>,
    seam: bool,
    nadir: Option<f64>,
    jpeg: Option<u8>,
    camera_effects: bool,
    static_start: f64,
) -> PyResult<SynthSequence> {
    if frames == 0 {
        return Err(error::value("frames must be at least 1"));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(error::value(format!("fps = {fps}: expected a positive number")));
    }
    if !(static_start.is_finite() && static_start >= 0.0) {
        return Err(error::value(format!(
            "static_start = {static_start}: expected seconds ≥ 0"
        )));
    }
    if let Some(q) = jpeg
        && !(1..=100).contains(&q)
    {
        return Err(error::value(format!("jpeg = {q}: expected a quality in 1..=100")));
    }
    if exposure && auto_exposure {
        return Err(error::value("exposure and auto_exposure exclude each other"));
    }
    let (width, height) = size;
    let scene_kind: SceneKind = scene.parse().map_err(error::core)?;
    let motion_kind: MotionKind = motion.parse().map_err(error::core)?;
    let switches = EffectSwitches {
        exposure,
        auto_exposure,
        noise,
        vignetting,
        seam,
        nadir,
        jpeg,
        camera_effects,
    };
    let options = SynthOptions {
        scene: scene_kind,
        motion: motion_kind,
        size,
        fps,
        seed,
        exposure: switches.exposure(),
        blur,
        effects: switches.effects(),
        jpeg: switches.jpeg(),
        static_start,
    };
    let renderer = options.renderer().map_err(error::core)?;
    let rendered = py.detach(|| -> Result<_, String> {
        let scene = options.build_scene();
        let motion = options.build_motion(&scene);
        let mut rgb = Vec::with_capacity(frames * width * height * 3);
        let mut inverse_range = Vec::with_capacity(frames * width * height);
        let mut timestamps = Vec::with_capacity(frames);
        let mut poses = Vec::with_capacity(frames * 7);
        let mut gains = Vec::with_capacity(frames);
        for index in 0..frames {
            let mut frame = renderer.render_frame(&scene, &motion, index);
            options.compress(&mut frame)?;
            rgb.extend_from_slice(&frame.rgb);
            inverse_range.extend_from_slice(&frame.inverse_range);
            timestamps.push(frame.time);
            poses.extend(Se3::to_array(&frame.world_from_cam));
            gains.push(frame.gain);
        }
        Ok((rgb, inverse_range, timestamps, poses, gains))
    });
    let (rgb, inverse_range, timestamps, poses, gains) = rendered.map_err(PyRuntimeError::new_err)?;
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
