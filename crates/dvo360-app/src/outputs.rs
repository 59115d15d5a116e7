//! The files a run writes (trajectory, KITTI poses, points, plot, statistics, per-frame table), checked before
//! the first frame and written after the last, the same for `dvo360 track` and every item of `dvo360 batch`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use dvo360_core::eval::{EvalOptions, Evaluation, Statistics, evaluate};
use dvo360_core::net::{FeatureMaps, Networks};
use dvo360_core::track::{TrackResult, Transition};
use dvo360_core::trajectory::{Trajectory, euroc, kitti, tum};
use dvo360_io::{Frame, FrameSource};
use dvo360_onnx::OnnxNetworks;

use crate::{AnyTracker, RunStats, plot, ply};

/// Where a run's outputs go; `None` skips one. The trajectory is always written.
#[derive(Clone, Debug, Default)]
pub struct Outputs {
    /// The trajectory, TUM format.
    pub trajectory: PathBuf,
    /// The trajectory as KITTI 3×4 matrices.
    pub kitti: Option<PathBuf>,
    /// The patch points as a binary PLY.
    pub ply: Option<PathBuf>,
    /// A PNG plot of the trajectory.
    pub plot: Option<PathBuf>,
    /// The run statistics, JSON.
    pub stats: Option<PathBuf>,
    /// A CSV table with a row per frame.
    pub frames_csv: Option<PathBuf>,
}

impl Outputs {
    /// The outputs with the command-line flag that names each.
    fn named(&self) -> Vec<(&'static str, &Path)> {
        [
            ("--out", Some(self.trajectory.as_path())),
            ("--kitti", self.kitti.as_deref()),
            ("--ply", self.ply.as_deref()),
            ("--plot", self.plot.as_deref()),
            ("--stats", self.stats.as_deref()),
            ("--frames-csv", self.frames_csv.as_deref()),
        ]
        .into_iter()
        .filter_map(|(flag, path)| path.map(|p| (flag, p)))
        .collect()
    }

    /// Checks every output path before the first frame, so that a typo does not cost a run: each names a file
    /// (not a folder) in an existing folder where a file can be created, and no two name the same file.
    ///
    /// # Errors
    /// The first path that fails, named with its flag and what was expected.
    pub fn check(&self) -> Result<()> {
        let outputs = self.named();
        for (i, &(flag, path)) in outputs.iter().enumerate() {
            check_output(flag, path)?;
            if let Some((other, _)) = outputs[..i].iter().find(|(_, p)| same_file(p, path)) {
                bail!(
                    "{flag} {}: {other} names the same file; expected a file of its own",
                    path.display()
                );
            }
        }
        Ok(())
    }

    /// Writes `result` to every output, with `stats` (and the evaluation against `reference`, when given) in
    /// the statistics; `input` titles the plot. Returns the evaluation, or why it failed (e.g. an estimate
    /// that never moved cannot be aligned): the plot and the statistics are written either way, the latter with
    /// the reason.
    ///
    /// # Errors
    /// A file that cannot be written.
    pub fn write(
        &self,
        input: &str,
        stats: &RunStats,
        result: &TrackResult,
        reference: Option<&Trajectory>,
    ) -> Result<Evaluated> {
        write_text(&self.trajectory, &tum::format(&result.trajectory))?;
        let pieces = result.pieces();
        if pieces.len() > 1 {
            for (k, frames) in pieces.iter().enumerate() {
                let piece = Trajectory::new(
                    frames.iter().map(|&f| result.trajectory.timestamps[f]).collect(),
                    frames.iter().map(|&f| result.trajectory.poses[f]).collect(),
                )?;
                write_text(&segment_path(&self.trajectory, k + 1), &tum::format(&piece))?;
            }
        }
        if let Some(path) = &self.kitti {
            write_text(path, &kitti::format(&result.trajectory))?;
        }
        if let Some(path) = &self.ply {
            ply::write_ply(path, &result.points)?;
        }
        if let Some(path) = &self.frames_csv {
            let table = crate::health::frames_csv(&result.health, &result.trajectory.timestamps);
            write_text(path, &table)?;
        }
        let (evaluation, evaluation_error) = match reference {
            Some(reference) => match evaluate(reference, &result.trajectory, &EvalOptions::default()) {
                Ok(e) => (Some(e), None),
                Err(e) => (
                    None,
                    Some(anyhow::Error::new(e).context("evaluating against the ground truth")),
                ),
            },
            None => (None, None),
        };
        if let Some(path) = &self.plot {
            write_plot(path, input, result, reference, evaluation.as_ref())?;
        }
        if let Some(path) = &self.stats {
            let mut stats = stats.clone();
            match (&evaluation, &evaluation_error) {
                (Some(e), _) => stats.set_evaluation(Ok(e)),
                (None, Some(error)) => stats.set_evaluation(Err(format!("{error:#}"))),
                (None, None) => {}
            }
            let text = stats.to_json().context("formatting the statistics")?;
            write_text(path, &(text + "\n"))?;
        }
        Ok(Evaluated {
            evaluation,
            error: evaluation_error,
        })
    }
}

/// The evaluation against the ground truth after [`Outputs::write`].
#[derive(Debug, Default)]
pub struct Evaluated {
    /// The evaluation, when ground truth was given and it succeeded.
    pub evaluation: Option<Evaluation>,
    /// Why it failed, when it did.
    pub error: Option<anyhow::Error>,
}

impl Evaluated {
    /// The evaluation, or its failure as the error.
    ///
    /// # Errors
    /// The evaluation failed.
    pub fn into_result(self) -> Result<Option<Evaluation>> {
        match self.error {
            Some(error) => Err(error),
            None => Ok(self.evaluation),
        }
    }
}

/// The plot of `result`, with `reference` brought into the estimate's frame by `evaluation`'s alignment.
fn write_plot(
    path: &Path,
    input: &str,
    result: &TrackResult,
    reference: Option<&Trajectory>,
    evaluation: Option<&Evaluation>,
) -> Result<()> {
    let aligned = match (reference, evaluation) {
        (Some(reference), Some(e)) => Some(Trajectory {
            timestamps: reference.timestamps.clone(),
            // The alignment maps the estimate onto the reference; its inverse brings the reference into the
            // estimate's frame.
            poses: reference
                .poses
                .iter()
                .map(|p| e.transform.inverse().act_pose(p))
                .collect(),
        }),
        _ => None,
    };
    let mut lines = vec![format!("{input}  ({} frames)", result.trajectory.len())];
    if let Some(e) = evaluation {
        let length = path_length(reference.unwrap_or(&result.trajectory));
        lines.push(format!(
            "ATE {:.4} m ({:.2} % of {:.2} m path)",
            e.ate.rmse,
            ate_percent(e, length),
            length
        ));
    }
    plot::write_plot(path, &result.trajectory, aligned.as_ref(), &lines)
}

/// The length of `trajectory`'s path, metres (or the estimate's units).
#[must_use]
pub fn path_length(trajectory: &Trajectory) -> f64 {
    trajectory
        .positions()
        .windows(2)
        .map(|p| (p[1] - p[0]).norm())
        .sum()
}

/// The ATE of `evaluation` as a percentage of a path `length` long.
#[must_use]
pub fn ate_percent(evaluation: &Evaluation, length: f64) -> f64 {
    100.0 * evaluation.ate.rmse / length.max(f64::MIN_POSITIVE)
}

/// Below this share of the poses that could pair (the fewer of the estimate's and the ground truth's) paired by
/// time, an evaluation is said to cover only part of the run.
const PAIRED_SHARE: f64 = 0.9;

/// A warning for an evaluation that compared only part of the poses: fewer than nine in ten of those that
/// could pair found a ground-truth pose within `max_dt` of their time. It says how far apart both
/// trajectories' poses are, which names the usual cause (frames timed at another rate than the ground truth:
/// an image folder is timed by `--fps`, 30 frames/s unless it says otherwise). `None` when most poses paired.
#[must_use]
pub fn partial_pairing_warning(
    reference: &Trajectory,
    estimate: &Trajectory,
    evaluation: &Evaluation,
) -> Option<String> {
    let could = reference.len().min(estimate.len());
    if could == 0 || evaluation.matched as f64 >= PAIRED_SHARE * could as f64 {
        return None;
    }
    let spacing = |t: &Trajectory| match median_step(&t.timestamps) {
        Some(step) if step > 0.0 => format!("{step:.4} s apart ({:.3} per second)", 1.0 / step),
        _ => "at one time".to_owned(),
    };
    Some(format!(
        "only {} of the {} estimated poses are within {} s of a ground-truth pose, and ATE and RPE are \
         measured on those alone: the estimate's poses are {}, the ground truth's {} (an image folder's \
         frames are timed by --fps, 30 per second by default)",
        evaluation.matched,
        estimate.len(),
        evaluation.options.max_dt,
        spacing(estimate),
        spacing(reference),
    ))
}

/// The median step between consecutive timestamps (`None` for fewer than two).
fn median_step(timestamps: &[f64]) -> Option<f64> {
    let steps: Vec<f64> = timestamps.windows(2).map(|t| t[1] - t[0]).collect();
    Statistics::of(&steps).map(|s| s.median)
}

/// Writes `text` to `path`.
///
/// # Errors
/// The file cannot be created or written; the message names it.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = BufWriter::new(file);
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .with_context(|| format!("writing {}", path.display()))
}

/// Reads a trajectory: EuRoC CSV for a `.csv` name, TUM otherwise.
///
/// # Errors
/// The file cannot be opened or parsed, or holds no pose; the message names it.
pub fn load_trajectory(path: &Path) -> Result<Trajectory> {
    let file = File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let name = path.display().to_string();
    let reader = std::io::BufReader::new(file);
    let is_csv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let trajectory = if is_csv {
        euroc::read(reader, &name)?
    } else {
        tum::read(reader, &name)?
    };
    if trajectory.is_empty() {
        bail!("{name}: no poses found");
    }
    Ok(trajectory)
}

/// Whether two output paths name the same file (compared through their existing folders).
fn same_file(a: &Path, b: &Path) -> bool {
    let canonical = |p: &Path| {
        let folder = parent_folder(p);
        folder
            .canonicalize()
            .ok()
            .map(|f| f.join(p.file_name().unwrap_or_default()))
    };
    a == b || matches!((canonical(a), canonical(b)), (Some(x), Some(y)) if x == y)
}

/// The folder an output file goes to (`.` for a bare file name).
fn parent_folder(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Checks that `path` (the value of `flag`) can be written, without leaving a file behind.
fn check_output(flag: &str, path: &Path) -> Result<()> {
    let shown = path.display();
    if path.is_dir() || path.as_os_str().is_empty() || path.file_name().is_none() {
        bail!("{flag} {shown}: is a folder; expected a file name");
    }
    let folder = parent_folder(path);
    if !folder.is_dir() {
        bail!(
            "{flag} {shown}: the folder {} does not exist; expected an existing folder",
            folder.display()
        );
    }
    let existed = path.exists();
    // Opening for appending neither truncates an existing file nor writes to it.
    std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .with_context(|| format!("{flag} {shown}: cannot be written"))?;
    if !existed {
        std::fs::remove_file(path).with_context(|| format!("{flag} {shown}: cannot be written"))?;
    }
    Ok(())
}

/// How a run over a frame source ended.
#[derive(Debug)]
pub enum Ending {
    /// Every frame was tracked.
    Complete,
    /// The stop flag was raised.
    Interrupted,
    /// A frame could not be read or tracked; the frames before it were.
    Failed(anyhow::Error),
}

/// What [`track_source`] hands back: the tracker after the last frame, how the loop ended, and the time spent
/// reading frames.
pub struct Tracked {
    /// The tracker, ready for `finish` or `partial_result`.
    pub tracker: AnyTracker,
    /// How the loop ended.
    pub ending: Ending,
    /// Time spent reading and decoding frames.
    pub read: Duration,
}

/// Frames decoded ahead of the tracker by default (`--read-ahead`).
pub const DEFAULT_READ_AHEAD: usize = 2;

/// Pushes every frame of `source` into `tracker` until the source ends, a frame fails (named with `input`
/// and its index and time), or `stop` is raised. `on_frame` sees the tracker and the frame after each push,
/// with the change of tracking state when there was one. The returned read time is the time the tracker
/// waited for frames (with a [`ReadAhead`](dvo360_io::ReadAhead) source, only what decoding ahead did not
/// hide).
///
/// With `encoder` (the tracker's model, loaded a second time), frame `k + 1` is encoded on a thread of its own
/// while frame `k` is tracked ([`Tracker::push_encoded`](dvo360_core::track::Tracker::push_encoded)); the
/// trajectory is the same, bit for bit.
pub fn track_source(
    tracker: AnyTracker,
    source: &mut dyn FrameSource,
    encoder: Option<OnnxNetworks>,
    input: &str,
    stop: &AtomicBool,
    on_frame: impl FnMut(&AnyTracker, &Frame, Option<Transition>),
) -> Tracked {
    let next = || source.next_frame();
    match encoder {
        Some(encoder) => track_frames_encoded_ahead(tracker, next, encoder, input, stop, on_frame),
        None => track_frames(tracker, next, input, stop, on_frame),
    }
}

/// Opens `path` for [`track_source`]: decoded `read_ahead` frames ahead on a reader thread
/// ([`ReadAhead`](dvo360_io::ReadAhead)), or read when asked for with 0. The frames are the same either way,
/// so the trajectory is too, bit for bit.
///
/// # Errors
/// Those of [`dvo360_io::open`].
pub fn open_source(
    path: &Path,
    options: &dvo360_io::SourceOptions,
    read_ahead: usize,
) -> dvo360_io::Result<Box<dyn FrameSource>> {
    Ok(if read_ahead == 0 {
        Box::new(dvo360_io::open(path, options)?)
    } else {
        Box::new(dvo360_io::ReadAhead::open(path, options, read_ahead)?)
    })
}

/// The loop of [`track_source`] over frames from `next`.
fn track_frames(
    mut tracker: AnyTracker,
    mut next: impl FnMut() -> dvo360_io::Result<Option<Frame>>,
    input: &str,
    stop: &AtomicBool,
    mut on_frame: impl FnMut(&AnyTracker, &Frame, Option<Transition>),
) -> Tracked {
    let mut read = Duration::ZERO;
    let ending = loop {
        if stop.load(Ordering::SeqCst) {
            break Ending::Interrupted;
        }
        let t = Instant::now();
        let frame = match next() {
            Ok(Some(frame)) => frame,
            Ok(None) => break Ending::Complete,
            Err(error) => break Ending::Failed(error.into()),
        };
        read += t.elapsed();
        if let Err(error) = tracker.push(crate::frame_rgb(&frame), frame.timestamp_secs) {
            break failed_on(error, input, &frame);
        }
        let transition = tracker.transition();
        on_frame(&tracker, &frame, transition);
    };
    Tracked {
        tracker,
        ending,
        read,
    }
}

/// How the loop ends when frame `frame` of `input` failed with `error`.
fn failed_on(error: impl std::error::Error + Send + Sync + 'static, input: &str, frame: &Frame) -> Ending {
    Ending::Failed(anyhow::Error::new(error).context(crate::frame_context(input, frame)))
}

/// A frame on its way through the encoder thread, with the maps it was encoded into.
type Encoded = (Frame, FeatureMaps, dvo360_onnx::Result<()>);

/// [`track_frames`] with every frame encoded by `encoder` on a thread of its own, one frame ahead of the
/// tracker: the next frame is read and encoded while the current one is tracked. Frames are pushed in order
/// and each with its own maps, so the outcome is the serial loop's. A failed read ends the loop after the
/// frames read before it, as there.
fn track_frames_encoded_ahead(
    mut tracker: AnyTracker,
    mut next: impl FnMut() -> dvo360_io::Result<Option<Frame>>,
    mut encoder: OnnxNetworks,
    input: &str,
    stop: &AtomicBool,
    mut on_frame: impl FnMut(&AnyTracker, &Frame, Option<Transition>),
) -> Tracked {
    // Capacity one each way: one frame waits while one is encoded, and one encoded frame waits while one is
    // tracked, so at most four frames are held.
    let (to_encoder, frames) = std::sync::mpsc::sync_channel::<(Frame, FeatureMaps)>(1);
    let (to_tracker, encoded) = std::sync::mpsc::sync_channel::<Encoded>(1);
    std::thread::scope(|scope| {
        scope.spawn(move || {
            for (frame, mut maps) in frames {
                let result = encoder.encode(&crate::frame_rgb(&frame), &mut maps);
                if to_tracker.send((frame, maps, result)).is_err() {
                    break;
                }
            }
        });
        let mut read = Duration::ZERO;
        let mut in_flight = 0usize;
        let mut read_failure = None;
        let mut spare = FeatureMaps::default();
        // Reads a frame and hands it to the encoder with a buffer for its maps: `Ok(false)` once the source
        // has ended, the error when it failed.
        let mut read_one = |in_flight: &mut usize, spare: FeatureMaps| {
            let t = Instant::now();
            let frame = next();
            read += t.elapsed();
            match frame {
                Ok(Some(frame)) => {
                    // The encoder thread only stops once `frames` is dropped, below.
                    if to_encoder.send((frame, spare)).is_ok() {
                        *in_flight += 1;
                    }
                    Ok(true)
                }
                Ok(None) => Ok(false),
                Err(error) => Err(error),
            }
        };
        let mut reading = true;
        let ending = loop {
            if stop.load(Ordering::SeqCst) {
                break Ending::Interrupted;
            }
            if reading {
                match read_one(&mut in_flight, std::mem::take(&mut spare)) {
                    Ok(more) => reading = more,
                    Err(error) => {
                        read_failure = Some(error);
                        reading = false;
                    }
                }
            }
            if in_flight == 0 {
                break match read_failure.take() {
                    Some(error) => Ending::Failed(error.into()),
                    None => Ending::Complete,
                };
            }
            // One frame ahead: the first pass reads a second frame before waiting for the first.
            if reading && in_flight < 2 {
                continue;
            }
            let Ok((frame, mut maps, result)) = encoded.recv() else {
                break Ending::Failed(anyhow::anyhow!("{input}: the encoder thread stopped"));
            };
            in_flight -= 1;
            if let Err(error) = result {
                break failed_on(error, input, &frame);
            }
            if let Err(error) =
                tracker.push_encoded(crate::frame_rgb(&frame), frame.timestamp_secs, &mut maps)
            {
                break failed_on(error, input, &frame);
            }
            spare = maps;
            let transition = tracker.transition();
            on_frame(&tracker, &frame, transition);
        };
        drop(to_encoder);
        drop(encoded);
        Tracked {
            tracker,
            ending,
            read,
        }
    })
}

/// Where separate trajectory `k` (from 1) of a run whose segments could not all be joined is written, next to
/// `trajectory`: `NAME.segment-K.EXT`.
#[must_use]
pub fn segment_path(trajectory: &Path, k: usize) -> PathBuf {
    let stem = trajectory
        .file_stem()
        .map_or_else(|| "trajectory".into(), |s| s.to_string_lossy().into_owned());
    let name = match trajectory.extension() {
        Some(ext) => format!("{stem}.segment-{k}.{}", ext.to_string_lossy()),
        None => format!("{stem}.segment-{k}"),
    };
    trajectory.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dvo360_core::lie::Se3;

    /// `n` poses along a line, `rate` per second.
    fn line(n: usize, rate: f64) -> Trajectory {
        Trajectory {
            timestamps: (0..n).map(|i| i as f64 / rate).collect(),
            poses: (0..n)
                .map(|i| {
                    let (x, half_turn) = (i as f64, 0.005 * i as f64);
                    Se3::from_array([
                        0.3 * x,
                        0.01 * x * x,
                        0.0,
                        0.0,
                        half_turn.sin(),
                        0.0,
                        half_turn.cos(),
                    ])
                })
                .collect(),
        }
    }

    #[test]
    fn an_evaluation_of_poses_timed_at_another_rate_is_said_to_cover_part_of_the_run() {
        let truth = line(60, 5.0);
        // The frames of a 5 frames/s video timed at 30 per second: one pose in six has a partner.
        let wrong = line(60, 30.0);
        let e = evaluate(&truth, &wrong, &EvalOptions::default()).unwrap();
        assert_eq!(e.matched, 10);
        let warning = partial_pairing_warning(&truth, &wrong, &e).unwrap();
        for part in [
            "only 10 of the 60 estimated poses",
            "within 0.01 s",
            "0.0333 s apart (30.000 per second)",
            "0.2000 s apart (5.000 per second)",
            "--fps",
        ] {
            assert!(warning.contains(part), "{warning:?} lacks {part:?}");
        }
        let right = line(60, 5.0);
        let e = evaluate(&truth, &right, &EvalOptions::default()).unwrap();
        assert_eq!(partial_pairing_warning(&truth, &right, &e), None);
        // A shorter estimate (a run stopped early) pairs all it has: no warning.
        let early = line(40, 5.0);
        let e = evaluate(&truth, &early, &EvalOptions::default()).unwrap();
        assert_eq!(partial_pairing_warning(&truth, &early, &e), None);
        // Nine in ten is enough, fewer is not.
        let mut gaps = line(60, 5.0);
        gaps.timestamps[..5].iter_mut().for_each(|t| *t += 0.05);
        let e = evaluate(&truth, &gaps, &EvalOptions::default()).unwrap();
        assert_eq!(
            (e.matched, partial_pairing_warning(&truth, &gaps, &e)),
            (55, None)
        );
        gaps.timestamps[5..7].iter_mut().for_each(|t| *t += 0.05);
        let e = evaluate(&truth, &gaps, &EvalOptions::default()).unwrap();
        assert_eq!(e.matched, 53);
        assert!(partial_pairing_warning(&truth, &gaps, &e).is_some());
    }

    #[test]
    fn segment_trajectories_are_named_after_the_trajectory() {
        assert_eq!(
            segment_path(Path::new("out/run.tum"), 2),
            PathBuf::from("out/run.segment-2.tum")
        );
        assert_eq!(
            segment_path(Path::new("poses"), 1),
            PathBuf::from("poses.segment-1")
        );
    }
}
