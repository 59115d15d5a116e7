//! Recovery after poorly registered frames (docs/pipeline.md §7.11).
//!
//! Two mechanisms, both off with [`super::config::Recovery::Off`]:
//!
//! - **Heading re-alignment.** A turn of a 360° camera about its vertical axis shifts the equirectangular
//!   picture circularly along the columns, whatever the scene. Each frame's matching map, averaged over the
//!   rows of a latitude band, gives a signature of `channels × columns`; the circular cross-correlation of two
//!   signatures peaks at the column shift between them. When the motion model's prediction of a new frame
//!   disagrees with that peak by several columns, and the peak is clearly better than the prediction's shift,
//!   the prediction is turned to the measured heading ([`Headings::realign`]). A camera spun faster than the
//!   correlation radius per frame, or a motion model carried away by a fault, then starts from a heading the
//!   update operator can refine.
//! - **Withdrawal.** A new keyframe that registers far worse than the keyframes before it (a mean update
//!   confidence under [`WITHDRAW_CONFIDENCE_RATIO`] times their median, or too few valid reprojections), that
//!   matches nothing the map holds (under [`MATCH_NOTHING_RATIO`] times the median) or whose picture is unlike
//!   the newest keyframe's (a signature similarity under [`UNLIKE_SIMILARITY`]: noise, a flash, a hand over the
//!   lens), while the map before it registered well, is taken out again before it can
//!   pull the map ([`Withdrawals`]; not after frames skipped as unusable, when the map is stale anyway): the poses and patches from before its updates
//!   are restored, its edges dropped, and its pose interpolated like a skipped frame's. The next frame is
//!   predicted from the last good keyframes across the gap. After [`WITHDRAW_LIMIT`] frames in a row are
//!   withdrawn the map counts as unable to explain the pictures ([`Verdict::Exhausted`]): a poorly registered
//!   frame that looks like the frame before it (a coherent scene, not noise: [`Headings::coherent`]) then starts
//!   a new segment on a fresh map (§7.12, [`super::segments`]).

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};

use super::health::{Registration, VALID_REPROJECTION_MIN};
use crate::lie::Se3;
use crate::net::FeatureMaps;

/// Frames withdrawn in a row before the map counts as lost ([`Verdict::Exhausted`]).
pub const WITHDRAW_LIMIT: usize = 10;
/// A frame whose signature's best circular correlation with the previous frame's is at least this shows the
/// same scene (consecutive frames of a walk: 0.9 and more; noise frames against each other: under 0.2).
pub const COHERENT_SIMILARITY: f64 = 0.5;
/// A new keyframe is withdrawn when its mean update confidence is below this share of the median of the
/// last kept keyframes'. Confidence falls gradually in a hard stretch (fast motion, little texture: to about
/// half), to about 0.4 on the first frame after a jump of a few frames, and at once to a quarter or less on
/// frames that match nothing.
pub const WITHDRAW_CONFIDENCE_RATIO: f64 = 0.3;
/// A new keyframe whose mean update confidence is below this share of the median matches nothing the map
/// holds, and is withdrawn whatever its picture looks like to the signature: a textured card held over the lens
/// falls to 0.15–0.17 of the median at once, while its signature can resemble the room it hides.
pub const MATCH_NOTHING_RATIO: f64 = 0.2;
/// Kept keyframes whose confidences the median is taken over.
const CONFIDENCE_HISTORY: usize = 8;
/// The confidence test applies once this many keyframes' confidences are known (initialisation gives those
/// of its keyframes).
const CONFIDENCE_HISTORY_MIN: usize = 3;
/// A picture whose signature's best circular correlation with the newest keyframe's is below this is unlike
/// it. Consecutive pictures of a walk are at 0.9 and more, whatever their heading, and still at about 0.4
/// across a jump of six frames in a small room; a textured card held over the lens is at about 0.26 against
/// the room it hides, noise against a scene at 0.05–0.2.
pub const UNLIKE_SIMILARITY: f64 = 0.3;
/// Before initialisation, a run of frames alike each other and unlike the map's keyframes is left out for at most
/// this long (seconds) from its first frame: a hand or a card over the lens for up to a second, not a new scene.
pub const INCOHERENT_RUN_SECONDS: f64 = 1.0;
/// A prediction is re-aligned only when its heading is at least this many feature columns from the
/// alignment's peak (at 128 columns, about 11°).
pub const REALIGN_COLUMNS: f64 = 4.0;
/// ... and the peak's normalised correlation is at least this ...
pub const REALIGN_MIN_SCORE: f64 = 0.5;
/// ... and exceeds the correlation at the prediction's shift by at least this.
pub const REALIGN_MARGIN: f64 = 0.15;
/// The signature averages the rows within this latitude (degrees) of the horizon, where a turn about the
/// vertical axis moves the picture most and the poles' stretched rows are left out.
const BAND_LATITUDE_DEG: f64 = 60.0;
/// Signatures kept, of the newest keyframes.
const KEPT: usize = 4;

/// A frame's heading signature: per channel, the mean of its matching map over the band's rows, per column,
/// with the channel's mean over the columns removed; scaled to unit norm. Empty when the map is flat.
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Signature {
    columns: usize,
    values: Vec<f32>,
}

impl Signature {
    /// The signature of a `channels × height × width` matching map.
    pub(super) fn measure(encoded: &FeatureMaps, channels: usize) -> Self {
        let (h, w) = (encoded.height, encoded.width);
        if h == 0 || w == 0 || encoded.fmap.len() < channels * h * w {
            return Self::default();
        }
        // Row r covers latitude 90° − (r + 0.5)·180°/h.
        let band = |r: usize| (90.0 - (r as f64 + 0.5) * 180.0 / h as f64).abs() <= BAND_LATITUDE_DEG;
        let rows: Vec<usize> = (0..h).filter(|&r| band(r)).collect();
        let mut values = vec![0.0f32; channels * w];
        for (c, out) in values.chunks_exact_mut(w).enumerate() {
            let plane = &encoded.fmap[c * h * w..(c + 1) * h * w];
            for &r in &rows {
                for (o, &v) in out.iter_mut().zip(&plane[r * w..(r + 1) * w]) {
                    *o += v;
                }
            }
            let mean = out.iter().map(|&v| f64::from(v)).sum::<f64>() / w as f64;
            for o in out.iter_mut() {
                *o -= mean as f32;
            }
        }
        let norm = values
            .iter()
            .map(|&v| f64::from(v) * f64::from(v))
            .sum::<f64>()
            .sqrt();
        if !(norm.is_finite() && norm > 1e-12) {
            return Self::default();
        }
        for v in &mut values {
            *v = (f64::from(*v) / norm) as f32;
        }
        Self { columns: w, values }
    }

    /// Bytes it holds.
    pub(super) fn bytes(&self) -> usize {
        std::mem::size_of_val(self.values.as_slice())
    }

    /// The peak of the normalised circular correlation with `later` ([`Signature::scores`]); `None` when
    /// either is empty.
    pub(super) fn similarity(&self, later: &Self) -> Option<f64> {
        peak(&self.scores(later)).map(|(_, score)| score)
    }

    /// The normalised circular correlation of `self` (the earlier frame) with `later` for every column shift
    /// `d` in `0..columns`: the score of "`later` at column `x + d` shows what `self` showed at `x`". Empty when
    /// either signature is empty or their sizes differ.
    pub(super) fn scores(&self, later: &Self) -> Vec<f64> {
        let w = self.columns;
        if w == 0 || later.columns != w || later.values.len() != self.values.len() {
            return Vec::new();
        }
        let mut scores = vec![0.0f64; w];
        for (a, b) in self.values.chunks_exact(w).zip(later.values.chunks_exact(w)) {
            for (d, score) in scores.iter_mut().enumerate() {
                // Column x of `a` meets column x + d of `b`, wrapping at the seam: two contiguous runs.
                let (head, tail) = a.split_at(w - d);
                let dot = |p: &[f32], q: &[f32]| p.iter().zip(q).map(|(u, v)| u * v).sum::<f32>();
                *score += f64::from(dot(head, &b[d..]) + dot(tail, &b[..d]));
            }
        }
        scores
    }
}

/// The best shift of `scores` (one per column shift, circular), refined to a fraction of a column by a parabola
/// through the peak and its neighbours, with its score.
pub(super) fn peak(scores: &[f64]) -> Option<(f64, f64)> {
    let w = scores.len();
    let (best, &score) = scores.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    if w < 3 {
        return Some((best as f64, score));
    }
    let (left, right) = (scores[(best + w - 1) % w], scores[(best + 1) % w]);
    let curvature = left - 2.0 * score + right;
    let offset = if curvature < -1e-12 {
        (0.5 * (left - right) / curvature).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some((best as f64 + offset, score))
}

/// The score at a fractional circular `shift`, interpolated linearly.
pub(super) fn score_at(scores: &[f64], shift: f64) -> f64 {
    let w = scores.len();
    if w == 0 {
        return 0.0;
    }
    let s = shift.rem_euclid(w as f64);
    let i = s.floor() as usize % w;
    let t = s - s.floor();
    (1.0 - t) * scores[i] + t * scores[(i + 1) % w]
}

/// `x` wrapped into `[−period/2, period/2)`.
fn wrap(x: f64, period: f64) -> f64 {
    (x + 0.5 * period).rem_euclid(period) - 0.5 * period
}

/// The heading of `cam_b_from_cam_a` about the camera's vertical (y) axis: the longitude that the direction
/// straight ahead in `a` has in `b`.
pub(super) fn heading(cam_b_from_cam_a: &Se3) -> f64 {
    let ahead = cam_b_from_cam_a.rotation * Vector3::z();
    ahead.x.atan2(ahead.z)
}

/// The signatures of the newest keyframes, by frame, and of the frame being pushed.
#[derive(Clone, Debug, Default)]
pub(super) struct Headings {
    candidate: Signature,
    /// The signature of the frame measured before the candidate.
    previous: Signature,
    kept: VecDeque<(usize, Signature)>,
}

/// A re-alignment of a prediction: its heading turned by `turn` radians.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Realignment {
    /// The turned prediction, `cam_from_world`.
    pub pose: Se3,
    /// The turn about the camera's vertical axis, radians.
    pub turn: f64,
}

impl Headings {
    /// Measures the signature of the frame being pushed.
    pub(super) fn measure(&mut self, encoded: &FeatureMaps, channels: usize) {
        self.previous = std::mem::replace(&mut self.candidate, Signature::measure(encoded, channels));
    }

    /// The frame being pushed, number `frame`, became a keyframe.
    pub(super) fn keep(&mut self, frame: usize) {
        if self.kept.len() == KEPT {
            self.kept.pop_front();
        }
        self.kept.push_back((frame, self.candidate.clone()));
    }

    /// Whether the frame being pushed shows the scene of the frame measured before it: the best circular
    /// correlation of their signatures is at least [`COHERENT_SIMILARITY`].
    pub(super) fn coherent(&self) -> bool {
        self.previous
            .similarity(&self.candidate)
            .is_some_and(|s| s >= COHERENT_SIMILARITY)
    }

    /// The signature of the frame being pushed.
    pub(super) fn candidate(&self) -> &Signature {
        &self.candidate
    }

    /// The signature of keyframe `frame`, if kept.
    pub(super) fn kept(&self, frame: usize) -> Option<&Signature> {
        self.kept.iter().find(|(f, _)| *f == frame).map(|(_, s)| s)
    }

    /// Forgets the keyframes' signatures (a new segment starts), keeping the frames'.
    pub(super) fn clear_kept(&mut self) {
        self.kept.clear();
    }

    /// Forgets the keyframes' signatures but keyframe `frame`'s (a map begins again at that keyframe).
    pub(super) fn keep_only(&mut self, frame: usize) {
        self.kept.retain(|(f, _)| *f == frame);
    }

    /// The peak of the normalised circular correlation between the signatures of keyframes `earlier` and
    /// `later` (by frame): near 1 for two pictures of the same place at any heading, near 0 for a picture
    /// unlike the other. `None` when either signature is not kept or is empty.
    pub(super) fn similarity(&self, earlier: usize, later: usize) -> Option<f64> {
        self.kept(earlier)?.similarity(self.kept(later)?)
    }

    /// The frame `frame` is no keyframe any more (withdrawn).
    pub(super) fn forget(&mut self, frame: usize) {
        self.kept.retain(|(f, _)| *f != frame);
    }

    /// `predicted` (`cam_from_world` of the frame being pushed) turned to the heading the signatures measure
    /// against keyframe `frame` at `keyframe_pose`, if the prediction is off by at least [`REALIGN_COLUMNS`]
    /// columns and the measured heading scores clearly better; `columns_per_radian` is `f_x` of the feature
    /// grid.
    pub(super) fn realign(
        &self,
        frame: usize,
        keyframe_pose: &Se3,
        predicted: &Se3,
        columns_per_radian: f64,
    ) -> Option<Realignment> {
        let (_, keyframe) = self.kept.iter().find(|(f, _)| *f == frame)?;
        let scores = keyframe.scores(&self.candidate);
        let (best, best_score) = peak(&scores)?;
        let w = scores.len() as f64;
        let predicted_shift = heading(&(*predicted * keyframe_pose.inverse())) * columns_per_radian;
        let off = wrap(best - predicted_shift, w);
        let predicted_score = score_at(&scores, predicted_shift);
        if off.abs() < REALIGN_COLUMNS
            || best_score < REALIGN_MIN_SCORE
            || best_score - predicted_score < REALIGN_MARGIN
        {
            return None;
        }
        let turn = off / columns_per_radian;
        let yaw = Se3::new(
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), turn),
            Vector3::zeros(),
        );
        Some(Realignment {
            pose: yaw * *predicted,
            turn,
        })
    }
}

/// The withdrawal rule's state: the confidences of the last kept keyframes, whether the newest of them
/// registered well, and how many frames in a row were withdrawn.
#[derive(Clone, Debug, Default)]
pub(super) struct Withdrawals {
    /// Mean update confidences of the last kept keyframes, oldest first.
    confidences: VecDeque<f64>,
    /// The newest kept keyframe registered well (or initialisation just ran).
    map_good: bool,
    /// Frames withdrawn since the last kept keyframe.
    run: usize,
}

impl Withdrawals {
    /// Initialisation ran, its keyframes registered with `confidences`: the map counts as good.
    pub(super) fn initialized(&mut self, confidences: impl IntoIterator<Item = f64>) {
        self.map_good = true;
        self.run = 0;
        self.confidences.clear();
        for c in confidences {
            self.remember(c);
        }
    }

    fn remember(&mut self, confidence: f64) {
        if self.confidences.len() == CONFIDENCE_HISTORY {
            self.confidences.pop_front();
        }
        self.confidences.push_back(confidence);
    }

    /// Whether `registration` is far worse than the last kept keyframes': too few valid reprojections, or a
    /// confidence under [`WITHDRAW_CONFIDENCE_RATIO`] times their median.
    fn poor(&self, registration: &Registration) -> bool {
        registration.valid < VALID_REPROJECTION_MIN || self.below(registration, WITHDRAW_CONFIDENCE_RATIO)
    }

    /// Whether `registration`'s confidence is under `ratio` times the last kept keyframes' median, once that
    /// is known.
    fn below(&self, registration: &Registration, ratio: f64) -> bool {
        match self.median() {
            Some(median) if self.confidences.len() >= CONFIDENCE_HISTORY_MIN => {
                registration.confidence < ratio * median
            }
            _ => false,
        }
    }

    /// What becomes of a new keyframe with `registration`, whose picture is `unlike()` the newest keyframe's or
    /// not; records a keep or a withdrawal. `unlike` is asked only of a poorly registered keyframe before the
    /// limit that does not match nothing ([`MATCH_NOTHING_RATIO`]). After
    /// [`Verdict::Exhausted`] nothing is recorded: the caller says what it did ([`Withdrawals::kept`],
    /// [`Withdrawals::withdrawn`]).
    pub(super) fn judge(&mut self, registration: &Registration, unlike: impl FnOnce() -> bool) -> Verdict {
        if self.poor(registration) && self.map_good {
            if self.run >= WITHDRAW_LIMIT {
                return Verdict::Exhausted;
            }
            if self.below(registration, MATCH_NOTHING_RATIO) || unlike() {
                self.run += 1;
                return Verdict::Withdraw;
            }
        }
        self.kept(registration);
        Verdict::Keep
    }

    /// A keyframe with `registration` was kept: it ends a run of withdrawals, and the map is good again only
    /// if it registered well.
    pub(super) fn kept(&mut self, registration: &Registration) {
        self.map_good = !self.poor(registration);
        self.run = 0;
        self.remember(registration.confidence);
    }

    /// One more frame was withdrawn beyond the limit.
    pub(super) fn withdrawn(&mut self) {
        self.run += 1;
    }

    /// The median confidence of the last kept keyframes, once known.
    pub(super) fn median(&self) -> Option<f64> {
        median(self.confidences.iter().copied())
    }
}

/// The median of `values` (the upper one of an even count); `None` when empty.
pub(super) fn median(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut sorted: Vec<f64> = values.collect();
    sorted.sort_by(f64::total_cmp);
    sorted.get(sorted.len() / 2).copied()
}

/// The withdrawal rule's decision on a new keyframe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Verdict {
    /// It stays in the map.
    Keep,
    /// It is taken out again.
    Withdraw,
    /// It registered poorly after [`WITHDRAW_LIMIT`] frames in a row were withdrawn: the map does not explain
    /// the pictures any more, whether this one looks like the map or not.
    Exhausted,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    /// A random smooth matching map of `channels × h × w`, and the same map turned by `shift` columns.
    fn maps(channels: usize, h: usize, w: usize, shift: usize, seed: u64) -> (FeatureMaps, FeatureMaps) {
        let mut rng = StdRng::seed_from_u64(seed);
        let fmap: Vec<f32> = (0..channels * h * w)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut turned = vec![0.0; fmap.len()];
        for c in 0..channels {
            for r in 0..h {
                for x in 0..w {
                    turned[(c * h + r) * w + (x + shift) % w] = fmap[(c * h + r) * w + x];
                }
            }
        }
        let map = |fmap| FeatureMaps {
            height: h,
            width: w,
            fmap,
            imap: Vec::new(),
        };
        (map(fmap), map(turned))
    }

    #[test]
    fn the_correlation_peaks_at_the_column_shift_of_a_turn() {
        for shift in [0, 1, 17, 64, 127] {
            let (a, b) = maps(8, 16, 128, shift, 5 + shift as u64);
            let scores = Signature::measure(&a, 8).scores(&Signature::measure(&b, 8));
            let (best, score) = peak(&scores).unwrap();
            assert!((best - shift as f64).abs() < 0.5, "shift {shift}: peak at {best}");
            // A turned copy correlates perfectly (unit-norm signatures), to f32 rounding.
            assert!((score - 1.0).abs() < 1e-4, "shift {shift}: score {score}");
        }
    }

    #[test]
    fn a_flat_map_has_no_signature_and_no_peak() {
        let flat = FeatureMaps {
            height: 8,
            width: 16,
            fmap: vec![0.25; 4 * 8 * 16],
            imap: Vec::new(),
        };
        let s = Signature::measure(&flat, 4);
        assert_eq!(s, Signature::default());
        assert!(peak(&s.scores(&s)).is_none());
    }

    #[test]
    fn the_heading_is_the_turn_about_the_vertical_axis() {
        for angle in [-3.0, -0.4, 0.0, 0.3, 1.5, 3.1] {
            let g = Se3::new(
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle),
                Vector3::new(0.3, -0.1, 2.0),
            );
            assert!((heading(&g) - angle).abs() < 1e-12, "{angle}");
        }
    }

    #[test]
    fn a_prediction_off_by_a_quarter_turn_is_turned_back_and_a_close_one_is_left() {
        let (w, channels) = (128usize, 8usize);
        let fx = w as f64 / (2.0 * std::f64::consts::PI);
        // The candidate is the keyframe turned by 32 columns: a quarter turn, +π/2 of heading.
        let (a, b) = maps(channels, 16, w, 32, 9);
        let mut headings = Headings::default();
        headings.measure(&a, channels);
        headings.keep(7);
        headings.measure(&b, channels);
        let keyframe = Se3::new(
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.1),
            Vector3::new(1.0, 0.0, 0.5),
        );
        let turned = |angle: f64| {
            Se3::new(
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle),
                Vector3::zeros(),
            ) * keyframe
        };
        // Predicted straight ahead: turned by π/2.
        let r = headings.realign(7, &keyframe, &keyframe, fx).unwrap();
        assert!((r.turn - std::f64::consts::FRAC_PI_2).abs() < 1e-3, "{}", r.turn);
        let relative = heading(&(r.pose * keyframe.inverse()));
        assert!(
            (relative - std::f64::consts::FRAC_PI_2).abs() < 1e-3,
            "{relative}"
        );
        // Predicted within a column of the truth: left alone.
        assert!(headings.realign(7, &keyframe, &turned(1.55), fx).is_none());
        // An unknown keyframe: nothing to compare with.
        assert!(headings.realign(8, &keyframe, &keyframe, fx).is_none());
        // A candidate unlike the keyframe (another random map) scores low everywhere: left alone.
        let (c, _) = maps(channels, 16, w, 0, 99);
        headings.measure(&c, channels);
        assert!(headings.realign(7, &keyframe, &keyframe, fx).is_none());
    }

    fn registration(confidence: f64, valid: f64) -> Registration {
        Registration {
            confidence,
            delta: 1.0,
            valid,
            ba_failed: false,
        }
    }

    #[test]
    fn withdrawals_stop_at_the_limit_and_wait_for_a_good_registration() {
        use Verdict::{Exhausted, Keep, Withdraw};
        let (good, poor) = (registration(0.2, 1.0), registration(0.05, 1.0));
        let unlike = || true;
        let mut w = Withdrawals::default();
        // Before initialisation the map is not trusted.
        assert_eq!(w.judge(&registration(0.2, 0.1), unlike), Keep);
        w.initialized([]);
        // The confidence test needs a history; too few valid reprojections does not.
        assert_eq!(w.judge(&poor, unlike), Keep);
        assert_eq!(w.judge(&registration(0.2, 0.3), unlike), Withdraw);
        // Initialisation gives the history.
        w.initialized([0.2; CONFIDENCE_HISTORY_MIN]);
        assert_eq!(w.median(), Some(0.2));
        for _ in 0..WITHDRAW_LIMIT {
            assert_eq!(w.judge(&poor, unlike), Withdraw);
        }
        // The limit: nothing is recorded until the caller says what it did.
        assert_eq!(w.judge(&poor, unlike), Exhausted);
        assert_eq!(w.judge(&poor, || false), Exhausted);
        w.withdrawn();
        assert_eq!(w.judge(&poor, unlike), Exhausted);
        // Kept: the map is poor from now on until a frame registers well.
        w.kept(&poor);
        assert_eq!(w.judge(&registration(0.02, 1.0), unlike), Keep);
        assert_eq!(w.judge(&good, unlike), Keep);
        assert_eq!(w.judge(&registration(0.01, 1.0), unlike), Withdraw);
        assert_eq!(w.judge(&good, unlike), Keep);
        // A poorly registered picture like the newest keyframe's is kept, unless it matches nothing.
        assert_eq!(w.judge(&registration(0.05, 1.0), || false), Keep);
        assert_eq!(w.judge(&good, unlike), Keep);
        assert_eq!(w.judge(&registration(0.035, 1.0), || false), Withdraw);
        assert_eq!(w.judge(&good, unlike), Keep);
        // The similarity is asked only of a poor registration.
        assert_eq!(w.judge(&good, || unreachable!()), Keep);
    }

    #[test]
    fn consecutive_pictures_of_a_scene_are_coherent_and_noise_is_not() {
        let channels = 8;
        let mut headings = Headings::default();
        let (a, turned) = maps(channels, 16, 64, 9, 3);
        headings.measure(&a, channels);
        // Nothing measured before the first frame.
        assert!(!headings.coherent());
        headings.measure(&turned, channels);
        assert!(headings.coherent());
        let (noise, _) = maps(channels, 16, 64, 0, 4);
        headings.measure(&noise, channels);
        assert!(!headings.coherent());
        // Keeping a frame leaves its signature for the next comparison; clearing forgets only the keyframes.
        headings.keep(5);
        headings.clear_kept();
        assert!(headings.similarity(5, 5).is_none());
        headings.measure(&noise, channels);
        assert!(headings.coherent());
    }

    #[test]
    fn a_gradual_fall_of_confidence_is_kept_and_a_sudden_one_withdrawn() {
        let mut w = Withdrawals::default();
        w.initialized([]);
        let unlike = || true;
        // A hard stretch: each frame a little less confident than the ones before.
        let mut confidence = 0.2;
        for _ in 0..30 {
            confidence *= 0.95;
            assert_eq!(
                w.judge(&registration(confidence, 1.0), unlike),
                Verdict::Keep,
                "{confidence}"
            );
        }
        // Then a frame at a quarter of the recent median.
        assert_eq!(
            w.judge(&registration(0.25 * confidence, 1.0), unlike),
            Verdict::Withdraw
        );
        // Withdrawn frames do not enter the history: the next one is measured against the same median.
        assert_eq!(
            w.judge(&registration(0.28 * confidence, 1.0), unlike),
            Verdict::Withdraw
        );
        assert_eq!(
            w.judge(&registration(0.5 * confidence, 1.0), unlike),
            Verdict::Keep
        );
    }
}
