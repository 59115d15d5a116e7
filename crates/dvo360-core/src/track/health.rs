//! Tracking health (docs/pipeline.md §7.10): whether a frame can be tracked at all, judged from its pixels, how
//! well a tracked frame registered, judged from what the update and the bundle adjustment report, and a state
//! per frame (`tracking`, `degraded`, `lost`) with hysteresis, so that one poor frame does not flip the state
//! back and forth.
//!
//! The image check runs before the encoder: a frame that is black, saturated, without texture or a repeat of
//! the previous frame (a frozen picture) is not made a keyframe, none of its patches enter the bundle
//! adjustment, and its pose is interpolated between the frames around it (or extrapolated by the motion model
//! when no frame follows).

use serde::Serialize;

use crate::ba::Edge;

/// A sample darker than this (luma, 0–255) counts as black.
pub const BLACK_LUMA: f64 = 16.0;
/// A sample brighter than this (luma, 0–255) counts as saturated.
pub const SATURATED_LUMA: f64 = 240.0;
/// A frame is black (or saturated) when at least this share of its samples are.
pub const UNUSABLE_SHARE: f64 = 0.95;
/// A frame whose texture (mean absolute luma difference between neighbouring samples) is below this has
/// nothing to track. The rendered scenes (room, street, forest) are at 10 to 16.
pub const TEXTURE_MIN: f64 = 1.0;
/// Spacing of the samples in pixels: the stride of the feature grid.
const SAMPLE_STRIDE: usize = 4;

/// A tracked frame whose patches' reprojections land inside the image for less than this share of its
/// edges registers poorly.
pub const VALID_REPROJECTION_MIN: f64 = 0.5;
/// Consecutive poorly registered frames after which tracking counts as lost.
pub const LOST_AFTER: usize = 5;
/// Consecutive well registered frames after which a degraded or lost state returns to tracking.
pub const RECOVER_AFTER: usize = 3;

/// Statistics of a frame's luma, sampled on the feature grid.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ImageStats {
    /// Mean luma, 0–255.
    pub mean: f64,
    /// Share of samples darker than [`BLACK_LUMA`].
    pub black: f64,
    /// Share of samples brighter than [`SATURATED_LUMA`].
    pub saturated: f64,
    /// Mean absolute luma difference between neighbouring samples (columns wrap around the seam).
    pub texture: f64,
}

impl ImageStats {
    /// The statistics of an 8-bit RGB image of `height` × `width` pixels (`rgb` holds at least
    /// `3 · height · width` bytes; the tracker checks this first).
    #[must_use]
    pub fn measure(rgb: &[u8], height: usize, width: usize) -> Self {
        let (rows, columns) = (height / SAMPLE_STRIDE, width / SAMPLE_STRIDE);
        if rows == 0 || columns == 0 || rgb.len() < 3 * height * width {
            return Self::default();
        }
        let luma = |r: usize, c: usize| {
            let i =
                ((r * SAMPLE_STRIDE + SAMPLE_STRIDE / 2) * width + c * SAMPLE_STRIDE + SAMPLE_STRIDE / 2) * 3;
            (77.0 * f64::from(rgb[i]) + 150.0 * f64::from(rgb[i + 1]) + 29.0 * f64::from(rgb[i + 2])) / 256.0
        };
        let (mut sum, mut black, mut saturated, mut dx, mut dy) = (0.0, 0usize, 0usize, 0.0, 0.0);
        let mut above = vec![0.0; columns];
        for r in 0..rows {
            let mut left = luma(r, columns - 1);
            for (c, up) in above.iter_mut().enumerate() {
                let v = luma(r, c);
                sum += v;
                black += usize::from(v < BLACK_LUMA);
                saturated += usize::from(v > SATURATED_LUMA);
                dx += (v - left).abs();
                if r > 0 {
                    dy += (v - *up).abs();
                }
                left = v;
                *up = v;
            }
        }
        let samples = (rows * columns) as f64;
        let texture = if rows > 1 {
            0.5 * (dx / samples + dy / ((rows - 1) * columns) as f64)
        } else {
            dx / samples
        };
        Self {
            mean: sum / samples,
            black: black as f64 / samples,
            saturated: saturated as f64 / samples,
            texture,
        }
    }

    /// Why a frame with these statistics cannot be tracked, if it cannot.
    #[must_use]
    pub fn unusable(&self) -> Option<Cause> {
        if self.black >= UNUSABLE_SHARE {
            Some(Cause::Black)
        } else if self.saturated >= UNUSABLE_SHARE {
            Some(Cause::Saturated)
        } else if self.texture < TEXTURE_MIN {
            Some(Cause::Textureless)
        } else {
            None
        }
    }
}

/// Whether a frame repeats the one before it: the RGB samples on the feature grid (every
/// `SAMPLE_STRIDE`-th pixel of every `SAMPLE_STRIDE`-th row) equal the previous frame's. A stalled feed or a
/// duplicated frame repeats exactly; a camera standing still does not (sensor noise, compression), and no
/// rendered sequence of the renderer repeats a frame unless a fault says so.
#[derive(Clone, Debug, Default)]
pub(super) struct Repeats {
    previous: Vec<u8>,
    current: Vec<u8>,
}

impl Repeats {
    /// Samples an 8-bit RGB image of `height` × `width` pixels and says whether it repeats the previous one
    /// sampled (of the same size; the first frame repeats nothing).
    pub(super) fn check(&mut self, rgb: &[u8], height: usize, width: usize) -> bool {
        self.current.clear();
        if rgb.len() >= 3 * height * width {
            for y in (SAMPLE_STRIDE / 2..height).step_by(SAMPLE_STRIDE) {
                for x in (SAMPLE_STRIDE / 2..width).step_by(SAMPLE_STRIDE) {
                    let i = 3 * (y * width + x);
                    self.current.extend_from_slice(&rgb[i..i + 3]);
                }
            }
        }
        let repeated = !self.current.is_empty() && self.current == self.previous;
        std::mem::swap(&mut self.current, &mut self.previous);
        repeated
    }
}

/// The tracking state of a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HealthState {
    /// Registered well, and so were the frames before it.
    #[default]
    Tracking,
    /// Registered poorly, or recovering from a loss: its pose is less certain.
    Degraded,
    /// Not registered: an unusable frame, or one of a run of poorly registered frames.
    Lost,
}

impl HealthState {
    /// `tracking`, `degraded` or `lost`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Tracking => "tracking",
            Self::Degraded => "degraded",
            Self::Lost => "lost",
        }
    }
}

/// Why a frame was judged unusable or poorly registered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    /// Almost every pixel is black.
    Black,
    /// Almost every pixel is saturated.
    Saturated,
    /// The image has no texture to match.
    Textureless,
    /// The update's mean confidence in the frame's edges is below [`super::LOW_CONFIDENCE`].
    LowConfidence,
    /// Too few of the frame's patch reprojections land inside the image.
    Reprojection,
    /// The bundle adjustment failed (a system that was not positive definite, or a rolled-back result).
    BundleAdjustment,
    /// The picture repeats the previous frame's exactly: the feed stalled while the camera went on.
    Frozen,
    /// The camera turned faster than the update can follow: the prediction was turned to the heading the
    /// pictures measure (§7.11). The frame is degraded, but a run of such frames is never counted as lost.
    FastTurn,
    /// The camera moved several times as far from the frame before as between the frames around it: frames
    /// are missing (a dropped chunk of a recording, a cut). Found on the trajectory once the run ends
    /// ([`HealthReport::mark_jumps`]); the frame is degraded.
    Jump,
    /// Before initialisation, the picture is unlike both the frame before it and the map's newest keyframes
    /// (noise, a flash): it is not taken as a keyframe (§7.11).
    Incoherent,
}

impl Cause {
    /// The cause in words, as the front ends print it.
    #[must_use]
    pub fn describe(self) -> &'static str {
        match self {
            Self::Black => "black frame",
            Self::Saturated => "saturated frame",
            Self::Textureless => "frame without texture",
            Self::LowConfidence => "low update confidence",
            Self::Reprojection => "few valid reprojections",
            Self::BundleAdjustment => "bundle adjustment failed",
            Self::Frozen => "frozen picture (a repeat of the previous frame)",
            Self::FastTurn => "fast turn (prediction turned to the measured heading)",
            Self::Jump => "jump (the camera moved several times as far as around it: frames missing?)",
            Self::Incoherent => "picture unlike the frames before it (noise, a flash)",
        }
    }

    /// The cause's snake-case name, as the statistics write it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Black => "black",
            Self::Saturated => "saturated",
            Self::Textureless => "textureless",
            Self::LowConfidence => "low_confidence",
            Self::Reprojection => "reprojection",
            Self::BundleAdjustment => "bundle_adjustment",
            Self::Frozen => "frozen",
            Self::FastTurn => "fast_turn",
            Self::Jump => "jump",
            Self::Incoherent => "incoherent",
        }
    }

    /// Whether the frame was unusable from its pixels alone (and so skipped).
    #[must_use]
    pub fn is_unusable(self) -> bool {
        matches!(
            self,
            Self::Black | Self::Saturated | Self::Textureless | Self::Frozen
        )
    }
}

/// Where a frame's output pose comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// Optimised: a keyframe, or a culled keyframe relative to the keyframe before it.
    #[default]
    Tracked,
    /// Between the posed frames around it (probe-rejected or skipped frames).
    Interpolated,
    /// Extrapolated by the motion model (skipped frames that no posed frame follows), or copied from the first
    /// posed frame (skipped frames before it).
    Extrapolated,
}

impl PoseSource {
    /// `tracked`, `interpolated` or `extrapolated`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Tracked => "tracked",
            Self::Interpolated => "interpolated",
            Self::Extrapolated => "extrapolated",
        }
    }
}

/// What the tracker measured of one tracked frame's registration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Registration {
    /// Mean per-axis confidence of the edges touching the frame's keyframe (0 without edges).
    pub confidence: f64,
    /// Mean length of the update's corrections on those edges, feature pixels.
    pub delta: f64,
    /// Share of those edges whose patch-centre reprojection is finite and inside the image.
    pub valid: f64,
    /// Whether a bundle adjustment of this frame failed or was rolled back.
    pub ba_failed: bool,
}

impl Registration {
    /// The measurements of keyframe `newest` from the last update's `edges`, their `weights`, `deltas`
    /// (`(x, y)` per edge) and `valid` flags (one per edge).
    #[must_use]
    pub fn measure(
        edges: &[Edge],
        weights: &[[f64; 2]],
        deltas: &[f32],
        valid: &[bool],
        newest: usize,
        ba_failed: bool,
    ) -> Self {
        let (mut confidence, mut delta, mut inside, mut count) = (0.0, 0.0, 0usize, 0usize);
        for (k, (e, (&[wx, wy], &ok))) in edges.iter().zip(weights.iter().zip(valid)).enumerate() {
            if e.source as usize != newest && e.target as usize != newest {
                continue;
            }
            confidence += 0.5 * (wx + wy);
            if let Some(d) = deltas.get(2 * k..2 * k + 2) {
                let length = f64::from(d[0]).hypot(f64::from(d[1]));
                delta += if length.is_finite() { length } else { 0.0 };
            }
            inside += usize::from(ok);
            count += 1;
        }
        if count == 0 {
            return Self {
                ba_failed,
                ..Self::default()
            };
        }
        let n = count as f64;
        Self {
            confidence: confidence / n,
            delta: delta / n,
            valid: inside as f64 / n,
            ba_failed,
        }
    }

    /// Why the frame registered poorly, if it did.
    #[must_use]
    pub fn poor(&self) -> Option<Cause> {
        if self.ba_failed {
            Some(Cause::BundleAdjustment)
        } else if self.valid < VALID_REPROJECTION_MIN {
            Some(Cause::Reprojection)
        } else if self.confidence < super::stats::LOW_CONFIDENCE {
            Some(Cause::LowConfidence)
        } else {
            None
        }
    }
}

/// The health of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameHealth {
    /// Its state after the hysteresis.
    pub state: HealthState,
    /// Why it was unusable or poorly registered, if it was.
    pub cause: Option<Cause>,
    /// Where its pose comes from (set when the trajectory is made).
    pub pose: PoseSource,
    /// Its image statistics.
    pub image: ImageStats,
    /// Its registration, when it was tracked after initialisation.
    pub registration: Option<Registration>,
}

/// A run of consecutive frames in the same state other than [`HealthState::Tracking`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Span {
    /// `degraded` or `lost`.
    pub state: HealthState,
    /// The first frame of the run (0-based).
    pub first: usize,
    /// The last frame of the run.
    pub last: usize,
    /// The cause of the run's first frame that had one.
    pub cause: Option<Cause>,
}

impl Span {
    /// Frames in the run.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.last + 1 - self.first
    }
}

/// A change of state at a frame, as the front ends report it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// The frame where the new state starts.
    pub frame: usize,
    /// The state before it.
    pub from: HealthState,
    /// The state from it on.
    pub to: HealthState,
    /// The span that ended with the previous frame, if the previous state was not tracking.
    pub ended: Option<Span>,
    /// The cause of the frame, if it had one.
    pub cause: Option<Cause>,
}

/// The hysteresis over frames: unusable frames are lost at once, [`LOST_AFTER`] poorly registered frames in a
/// row are lost, a poorly registered frame is degraded, and [`RECOVER_AFTER`] well registered frames in a row
/// return to tracking (the first of them, after a loss, is degraded).
#[derive(Clone, Debug, Default)]
pub(super) struct HealthMonitor {
    frames: Vec<FrameHealth>,
    spans: Vec<Span>,
    state: HealthState,
    poor_run: usize,
    good_run: usize,
    last: Option<Transition>,
}

impl HealthMonitor {
    /// Records frame number `frames()` with its image statistics, its cause (unusable or poorly registered)
    /// and its registration; returns its state.
    pub(super) fn record(
        &mut self,
        image: ImageStats,
        cause: Option<Cause>,
        registration: Option<Registration>,
    ) -> HealthState {
        let previous = self.state;
        let state = match cause {
            Some(c) if c.is_unusable() => {
                self.poor_run = 0;
                self.good_run = 0;
                HealthState::Lost
            }
            Some(Cause::FastTurn) => {
                self.good_run = 0;
                if previous == HealthState::Lost {
                    HealthState::Lost
                } else {
                    HealthState::Degraded
                }
            }
            Some(_) => {
                self.poor_run += 1;
                self.good_run = 0;
                if self.poor_run >= LOST_AFTER || previous == HealthState::Lost {
                    HealthState::Lost
                } else {
                    HealthState::Degraded
                }
            }
            None => {
                self.poor_run = 0;
                self.good_run += 1;
                match previous {
                    HealthState::Tracking => HealthState::Tracking,
                    _ if self.good_run >= RECOVER_AFTER => HealthState::Tracking,
                    _ => HealthState::Degraded,
                }
            }
        };
        let frame = self.frames.len();
        self.frames.push(FrameHealth {
            state,
            cause,
            pose: PoseSource::Tracked,
            image,
            registration,
        });
        self.last = None;
        if state != previous {
            let ended = if previous == HealthState::Tracking {
                None
            } else {
                self.spans.last().copied()
            };
            if state != HealthState::Tracking {
                self.spans.push(Span {
                    state,
                    first: frame,
                    last: frame,
                    cause,
                });
            }
            self.last = Some(Transition {
                frame,
                from: previous,
                to: state,
                ended,
                cause,
            });
        } else if let Some(span) = self.spans.last_mut()
            && state != HealthState::Tracking
        {
            span.last = frame;
            span.cause = span.cause.or(cause);
        }
        self.state = state;
        state
    }

    /// The change of state the last recorded frame made, if it made one.
    pub(super) fn transition(&self) -> Option<Transition> {
        self.last
    }

    /// Every frame's health so far.
    pub(super) fn frames(&self) -> &[FrameHealth] {
        &self.frames
    }

    /// The runs of degraded and lost frames so far.
    pub(super) fn spans(&self) -> &[Span] {
        &self.spans
    }
}

/// The health of a run: every frame's, the spans of degraded and lost frames, and counts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HealthReport {
    /// One entry per frame pushed.
    pub frames: Vec<FrameHealth>,
    /// Runs of consecutive frames in the same state other than tracking, in order.
    pub spans: Vec<Span>,
}

/// A frame's step from the frame before is a jump when it is at least this many times the median step around it
/// ([`jumps`]). Steps of a walk vary by less than 1.5 times from frame to frame; six frames left out of a
/// 30 frames/s walk make one step seven times the others.
pub const JUMP_FACTOR: f64 = 4.0;
/// The steps around a frame are those of the frames within this many before and after it.
const JUMP_WINDOW: usize = 8;
/// The median step around a frame counts as at least this share of the whole trajectory's median step, so that
/// the first step after a stop is no jump.
const JUMP_FLOOR: f64 = 0.25;

/// The frames of a trajectory, by camera centre of every frame, whose step from the frame before is at least
/// [`JUMP_FACTOR`] times the median of the other steps within [`JUMP_WINDOW`] frames (floored at
/// [`JUMP_FLOOR`] of the median of all steps). Non-finite centres take no part.
#[must_use]
pub fn jumps(centres: &[nalgebra::Vector3<f64>]) -> Vec<usize> {
    let steps: Vec<Option<f64>> = centres
        .windows(2)
        .map(|c| Some((c[1] - c[0]).norm()).filter(|d| d.is_finite()))
        .collect();
    let moving = |s: &[Option<f64>]| {
        s.iter()
            .flatten()
            .copied()
            .filter(|&d| d > 0.0)
            .collect::<Vec<f64>>()
    };
    let Some(overall) = super::recovery::median(moving(&steps).into_iter()) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (i, step) in steps.iter().enumerate() {
        let Some(step) = *step else { continue };
        let (lo, hi) = (
            i.saturating_sub(JUMP_WINDOW),
            (i + JUMP_WINDOW + 1).min(steps.len()),
        );
        let around: Vec<f64> = moving(&steps[lo..i])
            .into_iter()
            .chain(moving(&steps[i + 1..hi]))
            .collect();
        let Some(local) = super::recovery::median(around.into_iter()) else {
            continue;
        };
        if step >= JUMP_FACTOR * local.max(JUMP_FLOOR * overall) {
            out.push(i + 1);
        }
    }
    out
}

impl HealthReport {
    /// Marks the frames `jumps` ([`jumps`]) with [`Cause::Jump`]: a frame tracked well becomes a degraded span
    /// of its own, a frame already in a span gives it its cause if it had none.
    pub fn mark_jumps(&mut self, jumps: &[usize]) {
        for &frame in jumps {
            let Some(health) = self.frames.get_mut(frame) else {
                continue;
            };
            if health.state == HealthState::Tracking {
                health.state = HealthState::Degraded;
                health.cause = Some(Cause::Jump);
                let at = self.spans.partition_point(|s| s.first < frame);
                self.spans.insert(
                    at,
                    Span {
                        state: HealthState::Degraded,
                        first: frame,
                        last: frame,
                        cause: Some(Cause::Jump),
                    },
                );
            } else {
                health.cause = health.cause.or(Some(Cause::Jump));
                if let Some(span) = self
                    .spans
                    .iter_mut()
                    .find(|s| s.first <= frame && frame <= s.last)
                {
                    span.cause = span.cause.or(Some(Cause::Jump));
                }
            }
        }
    }

    /// Frames in `state`.
    #[must_use]
    pub fn count(&self, state: HealthState) -> usize {
        self.frames.iter().filter(|f| f.state == state).count()
    }

    /// Frames whose pose came from `source`.
    #[must_use]
    pub fn posed_by(&self, source: PoseSource) -> usize {
        self.frames.iter().filter(|f| f.pose == source).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(value: u8, height: usize, width: usize) -> Vec<u8> {
        vec![value; 3 * height * width]
    }

    #[test]
    fn black_saturated_and_flat_frames_are_unusable_and_a_textured_one_is_not() {
        let (h, w) = (32, 64);
        assert_eq!(
            ImageStats::measure(&uniform(0, h, w), h, w).unusable(),
            Some(Cause::Black)
        );
        assert_eq!(
            ImageStats::measure(&uniform(255, h, w), h, w).unusable(),
            Some(Cause::Saturated)
        );
        let grey = ImageStats::measure(&uniform(128, h, w), h, w);
        assert_eq!((grey.mean, grey.texture), (128.0 * 256.0 / 256.0, 0.0));
        assert_eq!(grey.unusable(), Some(Cause::Textureless));
        // Vertical stripes of 0 and 200 every 4 pixels: each sample differs from its left neighbour by 200
        // (columns wrap, 16 samples a row), not from the one above.
        let mut stripes = uniform(0, h, w);
        for y in 0..h {
            for x in 0..w {
                if (x / 4) % 2 == 1 {
                    stripes[(y * w + x) * 3..(y * w + x) * 3 + 3].fill(200);
                }
            }
        }
        let s = ImageStats::measure(&stripes, h, w);
        assert!((s.texture - 0.5 * 200.0 * 256.0 / 256.0).abs() < 1e-9, "{s:?}");
        assert_eq!((s.black, s.saturated), (0.5, 0.0));
        assert_eq!(s.unusable(), None);
        // A short buffer is no frame.
        assert_eq!(ImageStats::measure(&[0; 5], h, w), ImageStats::default());
    }

    #[test]
    fn registration_reads_only_the_newest_keyframes_edges() {
        let edge = |source, target| Edge {
            source,
            target,
            patch: 0,
        };
        let edges = [edge(0, 1), edge(1, 2), edge(2, 0)];
        let weights = [[1.0, 1.0], [0.2, 0.4], [0.4, 0.2]];
        let deltas = [9.0, 9.0, 3.0, 4.0, 0.0, f32::NAN];
        let valid = [false, true, false];
        let r = Registration::measure(&edges, &weights, &deltas, &valid, 2, false);
        assert!((r.confidence - 0.3).abs() < 1e-12, "{r:?}");
        assert!((r.delta - 2.5).abs() < 1e-12, "{r:?}");
        assert_eq!(r.valid, 0.5);
        assert_eq!(r.poor(), None);
        let none = Registration::measure(&edges, &weights, &deltas, &valid, 5, false);
        assert_eq!(none.poor(), Some(Cause::Reprojection));
        let failed = Registration { ba_failed: true, ..r };
        assert_eq!(failed.poor(), Some(Cause::BundleAdjustment));
        let doubtful = Registration {
            confidence: 0.05,
            ..r
        };
        assert_eq!(doubtful.poor(), Some(Cause::LowConfidence));
    }

    #[test]
    fn states_follow_the_hysteresis_and_spans_record_where_they_were() {
        let mut m = HealthMonitor::default();
        let image = ImageStats::default();
        let poor = Some(Cause::LowConfidence);
        // 0–1 good, 2 poor, 3 good ×3 (3–5), 6–8 black, 9–12 good, 13–18 poor ×6.
        let causes: Vec<Option<Cause>> = [None, None, poor, None, None, None]
            .into_iter()
            .chain([Some(Cause::Black); 3])
            .chain([None; 4])
            .chain([poor; 6])
            .collect();
        let states: Vec<HealthState> = causes.iter().map(|&c| m.record(image, c, None)).collect();
        use HealthState::{Degraded as D, Lost as L, Tracking as T};
        assert_eq!(states, [T, T, D, D, D, T, L, L, L, D, D, T, T, D, D, D, D, L, L]);
        let span = |state, first, last, cause| Span {
            state,
            first,
            last,
            cause,
        };
        assert_eq!(
            m.spans(),
            [
                span(D, 2, 4, poor),
                span(L, 6, 8, Some(Cause::Black)),
                span(D, 9, 10, None),
                span(D, 13, 16, poor),
                span(L, 17, 18, poor),
            ]
        );
        assert_eq!(m.frames().len(), 19);
        assert_eq!(m.transition(), None, "frame 18 stays lost");
    }

    #[test]
    fn a_repeated_picture_is_frozen_and_a_changed_one_is_not() {
        let (h, w) = (32, 64);
        let mut repeats = Repeats::default();
        let mut picture: Vec<u8> = (0..3 * h * w).map(|i| (i * 7 % 251) as u8).collect();
        assert!(!repeats.check(&picture, h, w), "the first frame repeats nothing");
        assert!(repeats.check(&picture, h, w));
        assert!(repeats.check(&picture, h, w));
        // One sampled pixel changes: not a repeat; the next frame is compared with the changed one.
        picture[3 * (2 * w + 2)] ^= 1;
        assert!(!repeats.check(&picture, h, w));
        assert!(repeats.check(&picture, h, w));
        // A short buffer is no frame, and repeats nothing.
        assert!(!repeats.check(&[0; 5], h, w));
        assert!(!repeats.check(&[0; 5], h, w));
        assert!(Cause::Frozen.is_unusable() && !Cause::FastTurn.is_unusable());
    }

    #[test]
    fn fast_turns_are_degraded_but_never_lost() {
        let mut m = HealthMonitor::default();
        let image = ImageStats::default();
        let turn = Some(Cause::FastTurn);
        let causes = [None, turn, turn, turn, turn, turn, turn, None, None, None];
        let states: Vec<HealthState> = causes.iter().map(|&c| m.record(image, c, None)).collect();
        use HealthState::{Degraded as D, Tracking as T};
        assert_eq!(states, [T, D, D, D, D, D, D, D, D, T]);
        assert_eq!(m.spans().len(), 1);
        assert_eq!((m.spans()[0].first, m.spans()[0].last), (1, 8));
        assert_eq!(m.spans()[0].cause, turn);
        // Poorly registered frames around a turn still count up to a loss, the turn neither adds nor resets.
        let poor = Some(Cause::LowConfidence);
        let causes = [poor, poor, turn, poor, poor, poor];
        let states: Vec<HealthState> = causes.iter().map(|&c| m.record(image, c, None)).collect();
        assert_eq!(states.last(), Some(&HealthState::Lost));
        assert_eq!(m.record(image, turn, None), HealthState::Lost);
    }

    #[test]
    fn a_transition_names_the_span_it_ends() {
        let mut m = HealthMonitor::default();
        let image = ImageStats::default();
        m.record(image, None, None);
        assert_eq!(m.transition(), None);
        m.record(image, Some(Cause::Saturated), None);
        let t = m.transition().unwrap();
        assert_eq!(
            (t.frame, t.from, t.to, t.ended),
            (1, HealthState::Tracking, HealthState::Lost, None)
        );
        m.record(image, Some(Cause::Saturated), None);
        m.record(image, None, None);
        let t = m.transition().unwrap();
        assert_eq!((t.frame, t.to), (3, HealthState::Degraded));
        assert_eq!(t.ended.map(|s| (s.first, s.last, s.frames())), Some((1, 2, 2)));
        let report = HealthReport {
            frames: m.frames().to_vec(),
            spans: m.spans().to_vec(),
        };
        assert_eq!(report.count(HealthState::Lost), 2);
        assert_eq!(report.count(HealthState::Degraded), 1);
        assert_eq!(report.posed_by(PoseSource::Tracked), 4);
    }

    #[test]
    fn a_step_several_times_those_around_it_is_a_jump_and_a_stop_is_not() {
        let walk = |steps: &[f64]| {
            let mut centres = vec![nalgebra::Vector3::zeros()];
            for &d in steps {
                let last = centres[centres.len() - 1];
                centres.push(last + nalgebra::Vector3::new(d, 0.0, 0.0));
            }
            centres
        };
        // A walk with 15 % wobble, and one step seven times as long (six frames left out) at frame 31.
        let mut steps: Vec<f64> = (0..60)
            .map(|i| 0.017 * (1.0 + 0.15 * (f64::from(i) * 0.7).sin()))
            .collect();
        assert!(jumps(&walk(&steps)).is_empty());
        steps[30] = 0.118;
        assert_eq!(jumps(&walk(&steps)), [31]);
        // Standing still, then walking off; a slow start: no jump.
        let stop_go: Vec<f64> = (0..60)
            .map(|i| if (20..30).contains(&i) { 0.0 } else { 0.02 })
            .chain((0..10).map(|i| 0.002 * f64::from(i)))
            .collect();
        assert!(jumps(&walk(&stop_go)).is_empty());

        let mut report = HealthReport {
            frames: vec![FrameHealth::default(); 62],
            spans: vec![Span {
                state: HealthState::Lost,
                first: 40,
                last: 44,
                cause: None,
            }],
        };
        for f in &mut report.frames[40..=44] {
            f.state = HealthState::Lost;
        }
        report.mark_jumps(&[31, 42]);
        assert_eq!(report.frames[31].state, HealthState::Degraded);
        assert_eq!(report.frames[31].cause, Some(Cause::Jump));
        assert_eq!(report.spans.len(), 2);
        assert_eq!((report.spans[0].first, report.spans[0].last), (31, 31));
        assert_eq!(report.spans[1].cause, Some(Cause::Jump));
        assert_eq!(report.frames[42].state, HealthState::Lost);
    }
}
