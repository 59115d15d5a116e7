//! `track()` over a video, image folder or image list, the streaming `Odometry`, and their result.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use dvo360_app::{AnyTracker, DEFAULT_CONFIG, Graphs, Run, RunStats};
use dvo360_core::net::FrameRgb;
use dvo360_core::track::{FrameOutcome, TrackConfig};
use dvo360_core::trajectory::{Trajectory, tum};
use dvo360_io::{DEFAULT_MAX_SIZE, FrameSource, Size, SourceOptions, WorkingSize};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyOSError, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::runtime::{ModelChoice, load_config, parse_ba, start_tracker};
use crate::{arrays, error};

/// The result of a run: a pose for every frame, the patch points and the run's statistics.
#[pyclass(module = "dvo360_rs", frozen)]
pub struct TrackResult {
    /// Timestamps `[N]`, seconds.
    #[pyo3(get)]
    timestamps: Py<PyArray1<f64>>,
    /// Poses `[N, 7]`: `tx ty tz qx qy qz qw`, `world_from_cam`.
    #[pyo3(get)]
    poses: Py<PyArray2<f64>>,
    /// World points `[P, 3]` of the keyframes' patch centres.
    #[pyo3(get)]
    points: Py<PyArray2<f64>>,
    /// Their colours `[P, 3]`, `uint8` RGB.
    #[pyo3(get)]
    colors: Py<PyArray2<u8>>,
    /// Configuration, backend, counters and timings: the keys of `dvo360 track --stats`.
    #[pyo3(get)]
    stats: Py<PyDict>,
    trajectory: Trajectory,
}

impl TrackResult {
    /// The trajectory behind `timestamps` and `poses`.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }
}

#[pymethods]
impl TrackResult {
    /// Writes the trajectory in TUM format (`timestamp tx ty tz qx qy qz qw`, `world_from_cam`).
    fn save_tum(&self, path: PathBuf) -> PyResult<()> {
        std::fs::write(&path, tum::format(&self.trajectory))
            .map_err(|e| PyOSError::new_err(format!("cannot write {}: {e}", path.display())))
    }

    fn __len__(&self) -> usize {
        self.trajectory.len()
    }

    fn __repr__(&self) -> String {
        format!("TrackResult(frames={})", self.trajectory.len())
    }
}

/// What a finished or partial run hands to Python.
struct Outcome {
    result: dvo360_core::track::TrackResult,
    config: TrackConfig,
    backend: &'static str,
    graphs: Graphs,
    model: PathBuf,
    wall: Duration,
    /// Reading and decoding, when `track()` read the frames.
    read: Option<Duration>,
    /// Where loop closure kept remembered features.
    loop_store: Option<String>,
}

impl Outcome {
    /// Runs the tracker's final iterations and keeps what the result object reports.
    fn finish(tracker: AnyTracker, model: PathBuf, wall: Duration, read: Option<Duration>) -> PyResult<Self> {
        let config = tracker.config().clone();
        let backend = tracker.backend();
        let graphs = tracker.graphs();
        let loop_store = tracker.loop_feature_store();
        let result = tracker.finish().map_err(error::core)?;
        Ok(Self {
            result,
            config,
            backend,
            graphs,
            model,
            wall,
            read,
            loop_store,
        })
    }

    fn into_result(self, py: Python<'_>, input: Option<&Path>) -> PyResult<TrackResult> {
        let (timestamps, poses) = arrays::trajectory(py, &self.result.trajectory)?;
        let (points, colors) = arrays::points(py, &self.result.points)?;
        let run = Run {
            input,
            model: &self.model,
            backend: self.backend,
            graphs: self.graphs,
            wall: self.wall,
            read: self.read,
            loop_store: self.loop_store.as_deref(),
        };
        let json = RunStats::new(&run, &self.config, &self.result)
            .to_json()
            .map_err(|e| PyRuntimeError::new_err(format!("formatting the statistics: {e}")))?;
        let stats = py
            .import("json")?
            .call_method1("loads", (json,))?
            .cast_into::<PyDict>()?;
        Ok(TrackResult {
            timestamps: timestamps.unbind(),
            poses: poses.unbind(),
            points: points.unbind(),
            colors: colors.unbind(),
            stats: stats.unbind(),
            trajectory: self.result.trajectory,
        })
    }
}

/// `size` as `"WxH"` or `(width, height)`.
fn parse_size(size: &Bound<'_, PyAny>) -> PyResult<Size> {
    if let Ok((width, height)) = size.extract::<(usize, usize)>() {
        return Ok(Size::new(width, height));
    }
    let text: String = size
        .extract()
        .map_err(|_| error::value("size: expected \"WxH\" or (width, height)"))?;
    Size::from_str(&text).map_err(error::io)
}

/// Tracks a video file, a folder of images or a `.txt` list of images and returns a pose for every frame.
///
/// `config` is a preset name (`"default"`, `"fast"`) or a TOML file; the default is the preset `"default"`,
/// as for `dvo360 track`. `overrides` then sets single fields. Frames are resized to `size` if given, else to
/// the reference's size (videos halved) shrunk to fit `max_size` (`None`: no limit), as `dvo360 track` does. With `ba="auto"` and no hardware GPU the
/// bundle adjustment runs on the CPU and a `RuntimeWarning` says so. `loop_store` is where loop closure keeps
/// the features of the keyframes it remembers, as `dvo360 track --loop-store`: a folder (for a file without a
/// name there), `"memory"`, or `None` for the temporary folder.
#[pyfunction]
#[pyo3(signature = (
    path, *, model=None, config=PathBuf::from(DEFAULT_CONFIG), overrides=None, size=None,
    max_size=Some((DEFAULT_MAX_SIZE.width, DEFAULT_MAX_SIZE.height)), ba="auto", provider="auto", threads=0,
    fps=30.0, allow_aspect=false, loop_store=None
))]
#[pyo3(
    text_signature = "(path, *, model=None, config='default', overrides=None, size=None, max_size=(1024, 512), \
                         ba='auto', provider='auto', threads=0, fps=30.0, allow_aspect=False, loop_store=None)"
)]
#[allow(clippy::too_many_arguments)]
pub fn track(
    py: Python<'_>,
    path: PathBuf,
    model: Option<PathBuf>,
    config: PathBuf,
    overrides: Option<&Bound<'_, PyDict>>,
    size: Option<&Bound<'_, PyAny>>,
    max_size: Option<(usize, usize)>,
    ba: &str,
    provider: &str,
    threads: usize,
    fps: f64,
    allow_aspect: bool,
    loop_store: Option<PathBuf>,
) -> PyResult<TrackResult> {
    let config = load_config(&config, overrides)?;
    let ba = parse_ba(ba)?;
    let choice = ModelChoice::new(py, model, provider, threads)?;
    let options = SourceOptions {
        size: WorkingSize::choose(
            size.map(parse_size).transpose()?,
            max_size.map(|(w, h)| Size::new(w, h)),
        ),
        allow_aspect,
        fps,
        ..SourceOptions::default()
    };
    let input = path.display().to_string();
    let (tracker, model) = start_tracker(py, &choice, config, ba, loop_store)?;
    let outcome = py.detach(|| -> PyResult<Outcome> {
        let started = Instant::now();
        let mut tracker = tracker;
        let mut read = Duration::ZERO;
        let mut source = dvo360_io::open(&path, &options).map_err(error::io)?;
        loop {
            let t = Instant::now();
            let Some(frame) = source.next_frame().map_err(error::io)? else {
                break;
            };
            read += t.elapsed();
            Python::attach(|py| py.check_signals())?;
            tracker
                .push(dvo360_app::frame_rgb(&frame), frame.timestamp_secs)
                .map_err(|e| error::core_in(&dvo360_app::frame_context(&input, &frame), e))?;
        }
        Outcome::finish(tracker, model, started.elapsed(), Some(read))
    })?;
    outcome.into_result(py, Some(&path))
}

/// Streaming odometry: push frames from any source, read the trajectory at any time.
#[pyclass(module = "dvo360_rs")]
pub struct Odometry {
    /// `None` once finished or closed.
    tracker: Mutex<Option<AnyTracker>>,
    model: PathBuf,
    started: Instant,
}

impl Odometry {
    fn lock(&self) -> PyResult<MutexGuard<'_, Option<AnyTracker>>> {
        self.tracker
            .lock()
            .map_err(|_| PyRuntimeError::new_err("Odometry: a previous call panicked; create a new one"))
    }

    /// Runs `f` on the open tracker without the GIL.
    fn with_tracker<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut AnyTracker) -> PyResult<T> + Send,
    ) -> PyResult<T> {
        py.detach(|| {
            let mut guard = self.lock()?;
            let tracker = guard.as_mut().ok_or_else(|| {
                PyRuntimeError::new_err("Odometry is closed (finish() or close() was called)")
            })?;
            f(tracker)
        })
    }
}

#[pymethods]
impl Odometry {
    /// Loads the model and prepares a tracker; see `track` for the options (the default `config` is the
    /// preset `"default"`).
    #[new]
    #[pyo3(signature = (
        *, model=None, config=PathBuf::from(DEFAULT_CONFIG), overrides=None, ba="auto", provider="auto", threads=0,
        loop_store=None
    ))]
    #[pyo3(
        text_signature = "(*, model=None, config='default', overrides=None, ba='auto', provider='auto', threads=0, \
                          loop_store=None)"
    )]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: Option<PathBuf>,
        config: PathBuf,
        overrides: Option<&Bound<'_, PyDict>>,
        ba: &str,
        provider: &str,
        threads: usize,
        loop_store: Option<PathBuf>,
    ) -> PyResult<Self> {
        let config = load_config(&config, overrides)?;
        let ba = parse_ba(ba)?;
        let choice = ModelChoice::new(py, model, provider, threads)?;
        let (tracker, model) = start_tracker(py, &choice, config, ba, loop_store)?;
        Ok(Self {
            tracker: Mutex::new(Some(tracker)),
            model,
            started: Instant::now(),
        })
    }

    /// Tracks one RGB frame `[H, W, 3]` `uint8` taken at `timestamp` seconds (after the previous one's).
    /// Returns whether it became a keyframe (`False`: rejected by the motion probe before initialisation, or
    /// skipped as unusable: black, saturated or without texture).
    fn push(&self, py: Python<'_>, image: &Bound<'_, PyAny>, timestamp: f64) -> PyResult<bool> {
        let (width, height, data) = arrays::image(image)?;
        self.with_tracker(py, |tracker| {
            let frame = FrameRgb {
                width,
                height,
                data: &data,
            };
            let outcome = tracker.push(frame, timestamp).map_err(error::core)?;
            Ok(outcome == FrameOutcome::Keyframe)
        })
    }

    /// The poses so far: `(timestamps [N], poses [N, 7])`, before the final iterations of `finish()`.
    fn trajectory<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let trajectory = self.with_tracker(py, |t| t.trajectory().map_err(error::core))?;
        let (timestamps, poses) = arrays::trajectory(py, &trajectory)?;
        PyTuple::new(py, [timestamps.into_any(), poses.into_any()])
    }

    /// The patch points so far, world frame, `[P, 3]`.
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let points = self.with_tracker(py, |t| Ok(t.points()))?;
        Ok(arrays::points(py, &points)?.0)
    }

    /// Frames pushed so far.
    #[getter]
    fn frames(&self, py: Python<'_>) -> PyResult<usize> {
        self.with_tracker(py, |t| Ok(t.frames()))
    }

    /// Runs the final iterations and returns the result; the odometry is closed afterwards.
    fn finish(&self, py: Python<'_>) -> PyResult<TrackResult> {
        let wall = self.started.elapsed();
        let outcome = py.detach(|| -> PyResult<Outcome> {
            let tracker = self.lock()?.take().ok_or_else(|| {
                PyRuntimeError::new_err("Odometry is closed (finish() or close() was called)")
            })?;
            Outcome::finish(tracker, self.model.clone(), wall, None)
        })?;
        outcome.into_result(py, None)
    }

    /// Releases the tracker and its networks; later calls raise `RuntimeError`.
    fn close(&self) -> PyResult<()> {
        self.lock()?.take();
        Ok(())
    }

    /// Whether `finish()` or `close()` was called.
    #[getter]
    fn closed(&self) -> PyResult<bool> {
        Ok(self.lock()?.is_none())
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    #[pyo3(signature = (*_exc))]
    fn __exit__(&self, _exc: &Bound<'_, PyTuple>) -> PyResult<bool> {
        self.close()?;
        Ok(false)
    }
}
