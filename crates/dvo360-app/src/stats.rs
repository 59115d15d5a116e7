//! The statistics of a run: one schema, written by `dvo360 track --stats` and returned as `TrackResult.stats`.

use std::path::Path;
use std::time::Duration;

use dvo360_core::eval::Evaluation;
use dvo360_core::track::{Cause, HealthReport, HealthState, PoseSource, Timings, TrackConfig, TrackResult};
use serde::{Serialize, Serializer};

/// What the front end knows about a run besides the tracker's own counters.
#[derive(Clone, Copy, Debug)]
pub struct Run<'a> {
    /// The input tracked, when the front end read it (`None` for frames pushed one at a time).
    pub input: Option<&'a Path>,
    /// The model folder.
    pub model: &'a Path,
    /// `"cpu"` or `"gpu"`: the bundle-adjustment backend in use.
    pub backend: &'static str,
    /// The graphs the networks ran.
    pub graphs: Graphs,
    /// Wall time of the run.
    pub wall: Duration,
    /// Time spent reading and decoding frames, when the front end read them.
    pub read: Option<Duration>,
    /// Where loop closure kept remembered features ([`crate::AnyTracker::loop_feature_store`]; `None`:
    /// memory).
    pub loop_store: Option<&'a str>,
}

/// The graphs a run's networks ran, `"f32"` or `"int8"` each (`encoder_precision` and `update_precision`
/// resolved).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Graphs {
    /// The encoder's.
    pub encoder: &'static str,
    /// The update operator's.
    pub update: &'static str,
}

/// The run statistics. Field names are the keys of the JSON object and of the Python dict.
#[derive(Clone, Debug, Serialize)]
pub struct RunStats {
    /// The input tracked; absent for pushed frames.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input: Option<String>,
    /// The model folder.
    pub model: String,
    /// Every configuration field with its value as text, as `TrackConfig::set` reads it.
    #[serde(serialize_with = "fields_as_map")]
    pub config: Vec<(&'static str, String)>,
    /// `"cpu"` or `"gpu"`.
    pub ba: &'static str,
    /// The graphs the networks ran.
    pub graphs: Graphs,
    /// Frames pushed.
    pub frames: usize,
    /// Keyframes alive at the end.
    pub keyframes: usize,
    /// Keyframes ever accepted.
    pub keyframes_accepted: usize,
    /// Keyframes removed by culling.
    pub keyframes_culled: usize,
    /// Keyframes small flow would have culled, kept because the update matched the gap poorly.
    pub keyframes_kept_unmatched: usize,
    /// Frames rejected by the motion probe before initialisation.
    pub frames_rejected_by_probe: usize,
    /// Frames skipped as unusable from their pixels (black, saturated, without texture).
    pub frames_skipped_unusable: usize,
    /// Frames whose newest keyframe's edges had a low mean confidence.
    pub low_confidence_frames: usize,
    /// Frames tracked, registered poorly and withdrawn from the map (`recovery = on`).
    pub frames_withdrawn: usize,
    /// Predictions turned to the heading that the image alignment measured (`recovery = on`).
    pub headings_realigned: usize,
    /// The segments: one unless the map could not be recovered and fresh maps were started
    /// (`recovery = on`); each says which earlier segment it was joined to, if any.
    pub segments: Vec<dvo360_core::track::SegmentInfo>,
    /// The separate trajectories the segments make (joined segments count once).
    pub trajectories: usize,
    /// Registrations of keyframes against an ended segment's last keyframes.
    pub join_attempts: usize,
    /// Maps not yet initialised that began again at a frame unlike their first keyframes.
    pub maps_reseeded: usize,
    /// Frames per tracking state and pose source, and the spans of degraded and lost frames.
    pub health: Health,
    /// Loop closure (`loops = on`): candidates verified, loops closed, the memory, and every candidate with
    /// its score and what became of it.
    pub loops: LoopStats,
    /// Whether the initial optimisation ran.
    pub initialized: bool,
    /// Edges alive at the end.
    pub edges: usize,
    /// The most edges any update saw.
    pub max_edges: usize,
    /// Update + bundle-adjustment iterations.
    pub updates: usize,
    /// Bundle adjustments whose reduced system was not positive definite.
    pub ba_cholesky_failures: usize,
    /// Bundle adjustments rolled back.
    pub ba_rollbacks: usize,
    /// Bytes of the feature buffer.
    pub feature_buffer_bytes: usize,
    /// Peak resident memory of the process in bytes (Linux), if known.
    pub peak_memory_bytes: Option<u64>,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Frames per second of wall time.
    pub frames_per_s: f64,
    /// Milliseconds per module over the run.
    pub timing_ms: Timing,
    /// The same per frame.
    pub timing_ms_per_frame: Timing,
    /// The evaluation against ground truth, if there was one and it succeeded: the document of
    /// `dvo360 eval --json` (`ate`, `rpe.translation`, `rpe.rotation_deg` statistics, alignment, coverage).
    pub evaluation: Option<Evaluation>,
    /// Why the evaluation failed, if it did.
    pub evaluation_error: Option<String>,
}

/// The loop closure of a run.
#[derive(Clone, Debug, Serialize)]
pub struct LoopStats {
    /// Candidates registered against the remembered keyframes of the place they resemble.
    pub attempts: usize,
    /// Loops closed.
    pub closed: usize,
    /// Keyframes remembered at the end.
    pub remembered_keyframes: usize,
    /// Bytes they hold, wherever their features are.
    pub memory_bytes: usize,
    /// Of those, bytes of features kept in the store (`--loop-store`) rather than in memory.
    pub stored_bytes: usize,
    /// Where the features are kept: `memory`, or a file in a folder.
    pub store: String,
    /// Features the store could not take (kept in memory instead) or give back (their place left
    /// unverified).
    pub store_failures: usize,
    /// Keyframes not remembered because a remembered keyframe of an earlier pass held their place.
    pub known_places: usize,
    /// Every candidate verified, in order: the probe's and the candidate's frames, their signature
    /// similarity, whether the candidate was near in the estimated trajectory, the registration's
    /// confidence, whether the loop was closed or why not, and the correction at the probe
    /// (`[position, rotation_deg, scale]`).
    pub candidates: Vec<dvo360_core::track::LoopRecord>,
}

/// The tracking health of a run.
#[derive(Clone, Debug, Serialize)]
pub struct Health {
    /// Frames tracked well.
    pub tracking: usize,
    /// Frames registered poorly or recovering from a loss.
    pub degraded: usize,
    /// Frames not registered.
    pub lost: usize,
    /// Frames by where their pose comes from.
    pub poses: PoseCounts,
    /// Runs of consecutive degraded or lost frames, in order.
    pub spans: Vec<SpanStats>,
}

/// Frames by pose source.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct PoseCounts {
    /// Optimised (keyframes and culled keyframes).
    pub tracked: usize,
    /// Interpolated between posed frames.
    pub interpolated: usize,
    /// Extrapolated by the motion model.
    pub extrapolated: usize,
}

/// A run of degraded or lost frames.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SpanStats {
    /// `degraded` or `lost`.
    pub state: HealthState,
    /// Its first frame (0-based).
    pub first_frame: usize,
    /// Its last frame.
    pub last_frame: usize,
    /// Frames in it.
    pub frames: usize,
    /// Timestamp of its first frame, seconds.
    pub start_s: f64,
    /// Timestamp of its last frame, seconds.
    pub end_s: f64,
    /// What caused it (`black`, `saturated`, `textureless`, `frozen`, `low_confidence`, `reprojection`,
    /// `bundle_adjustment`, `fast_turn`, `jump`), if a frame of it had a cause.
    pub cause: Option<Cause>,
}

impl Health {
    /// The health of `report`, whose frames were taken at `timestamps`.
    #[must_use]
    pub fn new(report: &HealthReport, timestamps: &[f64]) -> Self {
        let at = |f: usize| timestamps.get(f).copied().unwrap_or(f64::NAN);
        Self {
            tracking: report.count(HealthState::Tracking),
            degraded: report.count(HealthState::Degraded),
            lost: report.count(HealthState::Lost),
            poses: PoseCounts {
                tracked: report.posed_by(PoseSource::Tracked),
                interpolated: report.posed_by(PoseSource::Interpolated),
                extrapolated: report.posed_by(PoseSource::Extrapolated),
            },
            spans: report
                .spans
                .iter()
                .map(|s| SpanStats {
                    state: s.state,
                    first_frame: s.first,
                    last_frame: s.last,
                    frames: s.frames(),
                    start_s: at(s.first),
                    end_s: at(s.last),
                    cause: s.cause,
                })
                .collect(),
        }
    }
}

/// Milliseconds spent in each module.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Timing {
    /// Reading and decoding frames; absent for pushed frames.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub read: Option<f64>,
    /// The encoder.
    pub encoder: f64,
    /// Patch selection and feature storage.
    pub patchify: f64,
    /// Reprojection and correlation.
    pub correlation: f64,
    /// The update operator.
    pub update: f64,
    /// Bundle adjustment.
    pub ba: f64,
    /// Everything else.
    pub bookkeeping: f64,
    /// Loop closure.
    pub loops: f64,
}

impl Timing {
    fn new(t: &Timings, read: Option<Duration>, per: f64) -> Self {
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / per;
        Self {
            read: read.map(ms),
            encoder: ms(t.encoder),
            patchify: ms(t.patchify),
            correlation: ms(t.correlation),
            update: ms(t.update),
            ba: ms(t.bundle_adjustment),
            bookkeeping: ms(t.bookkeeping),
            loops: ms(t.loops),
        }
    }
}

fn fields_as_map<S: Serializer>(fields: &[(&'static str, String)], serializer: S) -> Result<S::Ok, S::Error> {
    serializer.collect_map(fields.iter().map(|(k, v)| (k, v)))
}

/// Peak resident memory of this process in bytes (Linux), if known.
fn peak_memory() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

impl RunStats {
    /// The statistics of `run` with `config`, from the tracker's `result` (its counters, health and
    /// timestamps); no evaluation yet.
    #[must_use]
    pub fn new(run: &Run<'_>, config: &TrackConfig, result: &TrackResult) -> Self {
        let stats = &result.stats;
        let wall = run.wall.as_secs_f64();
        Self {
            input: run.input.map(|p| p.display().to_string()),
            model: run.model.display().to_string(),
            config: config.fields(),
            ba: run.backend,
            graphs: run.graphs,
            frames: stats.frames,
            keyframes: stats.keyframes,
            keyframes_accepted: stats.keyframes_accepted,
            keyframes_culled: stats.keyframes_culled,
            keyframes_kept_unmatched: stats.keyframes_kept_unmatched,
            frames_rejected_by_probe: stats.frames_rejected,
            frames_skipped_unusable: stats.frames_skipped,
            low_confidence_frames: stats.low_confidence_frames,
            frames_withdrawn: stats.frames_withdrawn,
            headings_realigned: stats.headings_realigned,
            segments: result.segments.clone(),
            trajectories: result.pieces().len(),
            join_attempts: stats.join_attempts,
            maps_reseeded: stats.maps_reseeded,
            health: Health::new(&result.health, &result.trajectory.timestamps),
            loops: LoopStats {
                attempts: stats.loop_attempts,
                closed: stats.loops_closed,
                remembered_keyframes: stats.loop_keyframes,
                memory_bytes: stats.loop_bytes,
                stored_bytes: stats.loop_stored_bytes,
                store: run.loop_store.unwrap_or("memory").to_owned(),
                store_failures: stats.loop_store_failures,
                known_places: stats.loop_known_places,
                candidates: result.loops.clone(),
            },
            initialized: stats.initialized,
            edges: stats.edges,
            max_edges: stats.max_edges,
            updates: stats.updates,
            ba_cholesky_failures: stats.ba_cholesky_failures,
            ba_rollbacks: stats.ba_rollbacks,
            feature_buffer_bytes: stats.feature_bytes,
            peak_memory_bytes: peak_memory(),
            wall_s: wall,
            frames_per_s: stats.frames as f64 / wall.max(1e-9),
            timing_ms: Timing::new(&stats.timings, run.read, 1.0),
            timing_ms_per_frame: Timing::new(&stats.timings, run.read, stats.frames.max(1) as f64),
            evaluation: None,
            evaluation_error: None,
        }
    }

    /// Records the evaluation, or why it failed.
    pub fn set_evaluation(&mut self, evaluation: Result<&Evaluation, String>) {
        match evaluation {
            Ok(e) => self.evaluation = Some(e.clone()),
            Err(reason) => self.evaluation_error = Some(reason),
        }
    }

    /// The statistics as pretty-printed JSON.
    pub fn to_json(&self) -> serde_json::Result<String> {
        serde_json::to_string_pretty(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schema_has_every_key() {
        let run = Run {
            input: Some(Path::new("in.mp4")),
            model: Path::new("models/m"),
            backend: "cpu",
            graphs: Graphs {
                encoder: "int8",
                update: "f32",
            },
            wall: Duration::from_secs(2),
            read: Some(Duration::from_millis(40)),
            loop_store: Some("a file in /tmp"),
        };
        let mut monitor_input = HealthReport::default();
        for (state, cause) in [
            (HealthState::Tracking, None),
            (HealthState::Lost, Some(Cause::Black)),
            (HealthState::Lost, Some(Cause::Black)),
            (HealthState::Degraded, None),
        ] {
            monitor_input.frames.push(dvo360_core::track::FrameHealth {
                state,
                cause,
                pose: if cause.is_some() {
                    PoseSource::Interpolated
                } else {
                    PoseSource::Tracked
                },
                ..Default::default()
            });
        }
        monitor_input.spans = vec![
            dvo360_core::track::Span {
                state: HealthState::Lost,
                first: 1,
                last: 2,
                cause: Some(Cause::Black),
            },
            dvo360_core::track::Span {
                state: HealthState::Degraded,
                first: 3,
                last: 3,
                cause: None,
            },
        ];
        let stats = TrackResult {
            trajectory: dvo360_core::trajectory::Trajectory::new(
                vec![0.0, 0.5, 1.0, 1.5],
                vec![dvo360_core::lie::Se3::identity(); 4],
            )
            .unwrap(),
            stats: dvo360_core::track::TrackStats {
                frames: 4,
                frames_skipped: 2,
                ..Default::default()
            },
            health: monitor_input,
            ..TrackResult::default()
        };
        let value: serde_json::Value = serde_json::from_str(
            &RunStats::new(&run, &TrackConfig::default(), &stats)
                .to_json()
                .unwrap(),
        )
        .unwrap();
        let keys: Vec<&str> = value.as_object().unwrap().keys().map(String::as_str).collect();
        let mut expected = vec![
            "input",
            "model",
            "config",
            "ba",
            "graphs",
            "frames",
            "keyframes",
            "keyframes_accepted",
            "keyframes_culled",
            "keyframes_kept_unmatched",
            "frames_rejected_by_probe",
            "frames_skipped_unusable",
            "low_confidence_frames",
            "frames_withdrawn",
            "headings_realigned",
            "segments",
            "trajectories",
            "join_attempts",
            "maps_reseeded",
            "health",
            "loops",
            "initialized",
            "edges",
            "max_edges",
            "updates",
            "ba_cholesky_failures",
            "ba_rollbacks",
            "feature_buffer_bytes",
            "peak_memory_bytes",
            "wall_s",
            "frames_per_s",
            "timing_ms",
            "timing_ms_per_frame",
            "evaluation",
            "evaluation_error",
        ];
        let mut keys = keys.clone();
        keys.sort_unstable();
        expected.sort_unstable();
        assert_eq!(keys, expected);
        assert_eq!(value["config"]["patches_per_frame"], "96");
        assert_eq!(value["frames_per_s"], 2.0);
        assert_eq!(value["graphs"]["encoder"], "int8");
        assert_eq!(value["graphs"]["update"], "f32");
        assert_eq!(value["timing_ms"]["read"], 40.0);
        assert_eq!(value["timing_ms_per_frame"]["read"], 10.0);
        assert!(value["evaluation"].is_null());
        assert_eq!(value["frames_skipped_unusable"], 2);
        let health = &value["health"];
        assert_eq!(
            (
                health["tracking"].as_u64(),
                health["degraded"].as_u64(),
                health["lost"].as_u64()
            ),
            (Some(1), Some(1), Some(2))
        );
        assert_eq!(health["poses"]["interpolated"], 2);
        assert_eq!(health["poses"]["tracked"], 2);
        assert_eq!(health["poses"]["extrapolated"], 0);
        let lost = &health["spans"][0];
        assert_eq!(lost["state"], "lost");
        assert_eq!(
            (
                lost["first_frame"].as_u64(),
                lost["last_frame"].as_u64(),
                lost["frames"].as_u64()
            ),
            (Some(1), Some(2), Some(2))
        );
        assert_eq!(
            (lost["start_s"].as_f64(), lost["end_s"].as_f64()),
            (Some(0.5), Some(1.0))
        );
        assert_eq!(lost["cause"], "black");
        assert!(health["spans"][1]["cause"].is_null());
        assert_eq!(health["spans"][1]["state"], "degraded");

        let pushed = Run {
            input: None,
            read: None,
            ..run
        };
        let value = serde_json::to_value(RunStats::new(&pushed, &TrackConfig::default(), &stats)).unwrap();
        assert!(value.get("input").is_none() && value["timing_ms"].get("read").is_none());
    }
}
