//! Segments (docs/pipeline.md §7.12): when recovery cannot bring the map back, a fresh map; joined to an earlier
//! one by a similarity as soon as one of its keyframes registers against both.
//!
//! A segment ends when [`super::recovery::WITHDRAW_LIMIT`] frames in a row were withdrawn and the next poorly
//! registered frame shows the scene of the frame before it (not noise): the map no longer explains what the
//! camera sees. The
//! frames so far keep the poses they have then; the newest keyframes of the ended segment are kept as its
//! [`Anchors`] (their poses, patches with inverse ranges, and features), and the frame starts a new map where
//! the last one ended, at a scale of its own.
//!
//! Once the new segment is initialised, its keyframes whose pictures resemble the newest anchor's (heading
//! signatures, [`JOIN_SIMILARITY`]) are registered against the anchors ([`Anchors::register`]): the keyframe's features are correlated with the anchors' patches and its patches
//! with the anchors' frames, the update operator runs from zero hidden states, and a bundle adjustment moves
//! only the keyframe's pose and the inverse ranges (the anchors' own edges hold their inverse ranges), from a
//! few starting poses ([`Anchors::starts`]). A registration is accepted when it converged (small
//! corrections), is confident against the anchors (a share of the ended segment's confidence), its patches'
//! inverse ranges in the two maps have one ratio (the scale between the maps, with a small spread), and no
//! other start that passes these tests ended elsewhere. The keyframe's two poses and that ratio give the
//! similarity that maps the new segment into the ended one's frame; the whole live map is moved by it and
//! tracking goes on in the old frame.
//!
//! A segment that is never joined stays a trajectory of its own ([`SegmentInfo`]).

use nalgebra::UnitQuaternion;
use serde::Serialize;

use super::config::TrackConfig;
use super::feature_buffer::FeatureRing;
use super::health::{Registration, VALID_REPROJECTION_MIN};
use super::keyframes::Keyframes;
use super::optimize::BA_LAMBDA;
use super::recovery::{Signature, median};
use super::update::{Sources, UpdateStage};
use crate::Result;
use crate::ba::{BaParams, BundleAdjuster, Edge, Observations, Patch, ResidualParams};
use crate::camera::Intrinsics;
use crate::lie::{Se3, Sim3};
use crate::net::{EdgeGraph, ModelDims, Networks};

/// Keyframes an ended segment keeps for joining (retirement keeps the newest three keyframes' patches).
pub const JOIN_ANCHORS: usize = 3;
/// A segment is joined to an earlier one only within this many frames of the earlier one's end.
pub const JOIN_FRAMES: usize = 300;
/// Registrations tried against one ended segment, at most.
pub const JOIN_ATTEMPTS: usize = 8;
/// A keyframe is registered against an ended segment only when its heading signature's similarity with the
/// newest anchor's is at least this (a picture of about the same place, at any heading).
pub const JOIN_SIMILARITY: f64 = 0.6;
/// Update iterations of one registration.
const JOIN_ITERATIONS: usize = 8;
/// A registration is confident when its mean confidence is at least this share of the ended segment's median.
pub const JOIN_CONFIDENCE_RATIO: f64 = 0.5;
/// The median absolute deviation of the logarithms of the inverse-range ratios, at most.
const JOIN_SCALE_SPREAD: f64 = 0.6;
/// A registration has converged when the update's mean correction on the probe's edges is at most this
/// (feature pixels).
const JOIN_MAX_DELTA: f64 = 0.5;
/// Two starts agree when their poses differ by less than this rotation (radians) ...
const JOIN_AGREE_ROTATION: f64 = 0.05;
/// ... and this share of the anchors' median range in translation.
const JOIN_AGREE_TRANSLATION: f64 = 0.1;
/// Ended segments whose anchors are kept.
pub(super) const SEGMENTS_KEPT: usize = 2;

/// A stretch of frames tracked on one map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct SegmentInfo {
    /// The first frame.
    pub first_frame: usize,
    /// One past the last frame.
    pub end_frame: usize,
    /// The earlier segment this one was joined to, by number: its poses are in that segment's frame and scale.
    pub joined_to: Option<usize>,
}

impl SegmentInfo {
    /// The frames of the segment.
    #[must_use]
    pub fn frames(&self) -> std::ops::Range<usize> {
        self.first_frame..self.end_frame
    }
}

/// The separate trajectories that `segments` make: each a segment with those joined to it, as the frame
/// numbers it covers, in the order of their first frames.
#[must_use]
pub fn pieces(segments: &[SegmentInfo]) -> Vec<Vec<usize>> {
    let root = |mut s: usize| {
        while let Some(to) = segments[s].joined_to.filter(|&t| t < s) {
            s = to;
        }
        s
    };
    let mut pieces: Vec<(usize, Vec<usize>)> = Vec::new();
    for (s, segment) in segments.iter().enumerate() {
        let r = root(s);
        match pieces.iter_mut().find(|(p, _)| *p == r) {
            Some((_, frames)) => frames.extend(segment.frames()),
            None => pieces.push((r, segment.frames().collect())),
        }
    }
    pieces.into_iter().map(|(_, frames)| frames).collect()
}

/// The newest keyframes of an ended segment, to register later keyframes against.
pub(super) struct Anchors {
    /// The segment they belong to.
    pub segment: usize,
    /// The first frame after it.
    pub end_frame: usize,
    /// The anchors, `0..a`; keyframe `a` is the probe during a registration.
    keyframes: Keyframes,
    /// Their features in slots `0..a`, the probe's in slot `a`.
    features: FeatureRing,
    /// Their timestamps.
    times: Vec<f64>,
    /// The ended segment's median registration confidence.
    confidence: f64,
    /// The newest anchor's heading signature.
    signature: Signature,
    /// Registrations tried so far.
    pub attempts: usize,
    /// Where registrations start.
    starts: Starts,
    update: UpdateStage,
    adjuster: BundleAdjuster,
}

/// Where the registrations of a probe against anchors start ([`Anchors::starts`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Starts {
    /// The probe's map began where the anchors' ended: at the newest anchor, carried on by the anchors'
    /// velocity, and along the probe map's path (joining segments).
    Continuation,
    /// The probe passes the anchors' place again, in the same map but at another time: at each anchor's
    /// position (loop closure).
    Revisit,
}

/// A keyframe of the live segment to register against anchors.
pub(super) struct Probe<'a> {
    /// Its frame number.
    pub frame: usize,
    /// The live feature ring and the probe's keyframe number in it.
    pub features: &'a FeatureRing,
    pub keyframe: usize,
    /// The feature grid's height.
    pub height: usize,
    /// Its patches and their colours in the live map.
    pub patches: &'a [Patch],
    pub colours: &'a [[u8; 3]],
    /// Its heading signature.
    pub signature: &'a Signature,
    /// Its pose in the live map, `cam_from_world`, and its timestamp.
    pub pose: Se3,
    pub time: f64,
    /// The live map's speed over its newest keyframes, distance per second in its own scale.
    pub speed: Option<f64>,
}

/// An accepted registration.
#[derive(Clone, Copy, Debug)]
pub(super) struct Joined {
    /// Maps the live segment's world into the anchors' world.
    pub world_old_from_world_new: Sim3,
    /// The accepted registration's mean confidence against the anchors.
    pub confidence: f64,
}

/// One start's result.
struct Attempt {
    pose: Se3,
    registration: Registration,
    /// The median of `ln(d_live / d_anchors)` over the probe's patches, and the median absolute deviation.
    log_scale: f64,
    spread: f64,
}

impl Anchors {
    /// Their features (slots `0..a`), for tests.
    #[cfg(test)]
    pub(super) fn features(&self) -> &FeatureRing {
        &self.features
    }

    /// The newest [`JOIN_ANCHORS`] keyframes of `keyframes` (segment `segment`, ended before frame `end_frame`)
    /// with their features; `confidence` is the segment's median registration confidence. `None` when fewer
    /// keyframes have their patches kept.
    pub(super) fn take(
        segment: usize,
        end_frame: usize,
        keyframes: &Keyframes,
        features: &FeatureRing,
        confidence: f64,
        signature: Signature,
        time_of: impl Fn(usize) -> f64,
    ) -> Option<Self> {
        let tail = keyframes.tail(JOIN_ANCHORS)?;
        let first = keyframes.len() - JOIN_ANCHORS;
        let times = tail.frames().iter().map(|&f| time_of(f)).collect();
        let features = features.tail(first, JOIN_ANCHORS, 1);
        Some(Self::new(
            segment,
            end_frame,
            (tail, features, times),
            confidence,
            signature,
            Starts::Continuation,
        ))
    }

    /// Anchors from their parts: `keyframes` (`a` of them) with their `features` in slots `0..a` and a spare
    /// slot `a` for the probe, and their timestamps.
    pub(super) fn new(
        segment: usize,
        end_frame: usize,
        (keyframes, features, times): (Keyframes, FeatureRing, Vec<f64>),
        confidence: f64,
        signature: Signature,
        starts: Starts,
    ) -> Self {
        Self {
            segment,
            end_frame,
            keyframes,
            features,
            times,
            confidence,
            signature,
            attempts: 0,
            starts,
            update: UpdateStage::default(),
            adjuster: BundleAdjuster::new(),
        }
    }

    /// Where registrations of `probe` start, `cam_from_world` in the anchors' frame, all with the probe's
    /// rotation (the live map began at the newest anchor's pose, and rotation does not depend on scale). For a
    /// continuation: at the newest anchor's position (a camera that barely moved); where the anchors' velocity
    /// carries it by the probe's time; and the live map's path since the newest anchor at the anchors' speed.
    /// For a revisit: at each anchor's position.
    fn starts(&self, probe: &Probe<'_>) -> Vec<Se3> {
        let a = self.keyframes.len();
        let centre = |pose: &Se3| pose.inverse().translation;
        let at = |c: nalgebra::Vector3<f64>| Se3::new(probe.pose.rotation, -(probe.pose.rotation * c));
        if self.starts == Starts::Revisit {
            return (0..a).map(|i| at(centre(&self.keyframes.pose(i)))).collect();
        }
        let last = centre(&self.keyframes.pose(a - 1));
        let mut starts = vec![at(last)];
        if a >= 2 {
            let before = centre(&self.keyframes.pose(a - 2));
            let dt = self.times[a - 1] - self.times[a - 2];
            if dt > 0.0 {
                let velocity = (last - before) / dt;
                starts.push(at(last + velocity * (probe.time - self.times[a - 1])));
                let speed = velocity.norm();
                if let Some(live) = probe.speed.filter(|&v| v > 0.0 && speed > 0.0) {
                    starts.push(at(last + (centre(&probe.pose) - last) * (speed / live)));
                }
            }
        }
        starts
    }

    /// Whether `probe` is worth registering: its picture is like the newest anchor's.
    pub(super) fn resembles(&self, probe: &Probe<'_>) -> bool {
        self.signature
            .similarity(probe.signature)
            .is_some_and(|s| s >= JOIN_SIMILARITY)
    }

    /// Registers `probe` against the anchors from several starts ([`Anchors::starts`]); the similarity into
    /// the anchors' frame when the registration is accepted.
    pub(super) fn register<N: Networks>(
        &mut self,
        networks: &mut N,
        dims: ModelDims,
        probe: &Probe<'_>,
        intrinsics: &Intrinsics,
        config: &TrackConfig,
    ) -> Result<Option<Joined>> {
        self.attempts += 1;
        let a = self.keyframes.len();
        self.features.copy_from(a, probe.features, probe.keyframe);
        let saved: Vec<Patch> = self.keyframes.patches().to_vec();
        let m = config.patches_per_frame;
        let depth = median(saved.iter().map(|p| p.inverse_range)).unwrap_or(1.0);
        let mut edges = Vec::with_capacity((a * a + 2 * a) * m);
        for i in 0..a {
            for k in i * m..(i + 1) * m {
                for j in (0..=a).filter(|&j| j != i) {
                    edges.push(edge(i, j, k));
                }
            }
        }
        for k in a * m..(a + 1) * m {
            for j in 0..a {
                edges.push(edge(a, j, k));
            }
        }
        let structure = EdgeGraph::from_edges(&edges)?;
        let starts = self.starts(probe);
        let mut attempts = Vec::with_capacity(starts.len());
        for start in starts {
            let patches: Vec<Patch> = probe
                .patches
                .iter()
                .map(|p| Patch {
                    inverse_range: depth,
                    ..*p
                })
                .collect();
            self.keyframes
                .push_keyframe(probe.frame, start, &patches, probe.colours);
            let attempt = self.solve(networks, dims, &edges, &structure, probe, intrinsics, config);
            self.keyframes.withdraw_newest();
            self.keyframes.state_mut(0).1.copy_from_slice(&saved);
            if let Some(attempt) = attempt? {
                attempts.push(attempt);
            }
        }
        Ok(self.accept(&attempts, probe, depth))
    }

    /// The update and the pose-only bundle adjustment of one start.
    #[allow(clippy::too_many_arguments)]
    fn solve<N: Networks>(
        &mut self,
        networks: &mut N,
        dims: ModelDims,
        edges: &[Edge],
        structure: &EdgeGraph,
        probe: &Probe<'_>,
        intrinsics: &Intrinsics,
        config: &TrackConfig,
    ) -> Result<Option<Attempt>> {
        let a = self.keyframes.len() - 1;
        let mut net = vec![0.0f32; edges.len() * dims.hidden];
        let mut params = BaParams::new(a, a + 1);
        params.iterations = config.ba_iterations;
        params.residual = ResidualParams {
            mode: config.residual_mode,
            ..ResidualParams::default()
        };
        params.damping.depth = BA_LAMBDA;
        // Nothing here reads the cost of the returned state.
        params.final_cost = false;
        let mut failed = false;
        for _ in 0..JOIN_ITERATIONS {
            let sources = Sources::new(&self.keyframes, &self.features, intrinsics, config);
            self.update.correlate(edges, &sources)?;
            let outputs = self.update.run(networks, &net, structure, dims)?;
            net.copy_from_slice(&outputs.net);
            self.update.fit_targets();
            let observations = Observations {
                edges,
                targets: self.update.targets(),
                weights: self.update.weights(),
            };
            let (poses, patches) = self.keyframes.state_mut(0);
            let report = self
                .adjuster
                .run(intrinsics, poses, patches, observations, &params);
            let finite = poses[a].to_array().iter().all(|v| v.is_finite())
                && patches.iter().all(|p| p.inverse_range.is_finite());
            match report {
                Ok(report) if finite => failed |= report.cholesky_failed,
                _ => return Ok(None),
            }
        }
        let valid = self.update.valid(probe.height);
        let registration = Registration::measure(
            edges,
            self.update.weights(),
            self.update.deltas(),
            &valid,
            a,
            failed,
        );
        let (registered, _) = self.keyframes.keyframe_patches(a);
        let ratios: Vec<f64> = registered
            .iter()
            .zip(probe.patches)
            .map(|(old, new)| (new.inverse_range / old.inverse_range).ln())
            .filter(|r| r.is_finite())
            .collect();
        let Some(log_scale) = median(ratios.iter().copied()) else {
            return Ok(None);
        };
        let spread = median(ratios.iter().map(|r| (r - log_scale).abs())).unwrap_or(f64::INFINITY);
        Ok(Some(Attempt {
            pose: self.keyframes.pose(a),
            registration,
            log_scale,
            spread,
        }))
    }

    /// The accepted registration among `attempts`, if any: the most confident of those that converged,
    /// confident and with one scale, when no other such start ended elsewhere.
    fn accept(&self, attempts: &[Attempt], probe: &Probe<'_>, depth: f64) -> Option<Joined> {
        let good = |t: &&Attempt| {
            t.registration.valid >= VALID_REPROJECTION_MIN
                && !t.registration.ba_failed
                && t.registration.confidence >= JOIN_CONFIDENCE_RATIO * self.confidence
                && t.spread <= JOIN_SCALE_SPREAD
                && t.registration.delta <= JOIN_MAX_DELTA
        };
        let good: Vec<&Attempt> = attempts.iter().filter(good).collect();
        let first = *good
            .iter()
            .max_by(|a, b| a.registration.confidence.total_cmp(&b.registration.confidence))?;
        let range = 1.0 / depth;
        let agree = |t: &&&Attempt| {
            let delta = t.pose * first.pose.inverse();
            delta.rotation.angle() < JOIN_AGREE_ROTATION
                && delta.translation.norm() < JOIN_AGREE_TRANSLATION * range
        };
        if !good.iter().all(|t| agree(&t)) {
            return None;
        }
        // Ranges in the old map are `scale` times those in the live one.
        let scale = first.log_scale.exp();
        let world_old_from_world_new = Sim3::from_se3(&first.pose.inverse())
            * Sim3::new(scale, UnitQuaternion::identity(), nalgebra::Vector3::zeros())
            * Sim3::from_se3(&probe.pose);
        Some(Joined {
            world_old_from_world_new,
            confidence: first.registration.confidence,
        })
    }
}

fn edge(source: usize, target: usize, patch: usize) -> Edge {
    let index = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
    Edge {
        source: index(source),
        target: index(target),
        patch: index(patch),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn segment(first_frame: usize, end_frame: usize, joined_to: Option<usize>) -> SegmentInfo {
        SegmentInfo {
            first_frame,
            end_frame,
            joined_to,
        }
    }

    #[test]
    fn joined_segments_make_one_piece() {
        assert_eq!(pieces(&[segment(0, 3, None)]), vec![vec![0, 1, 2]]);
        // Segment 2 joined to 0 over 1, which stays a piece of its own.
        let segments = [segment(0, 2, None), segment(2, 4, None), segment(4, 6, Some(0))];
        assert_eq!(pieces(&segments), vec![vec![0, 1, 4, 5], vec![2, 3]]);
        // A chain of joins.
        let segments = [
            segment(0, 1, None),
            segment(1, 2, Some(0)),
            segment(2, 3, Some(1)),
        ];
        assert_eq!(pieces(&segments), vec![vec![0, 1, 2]]);
        assert!(pieces(&[]).is_empty());
    }

    #[test]
    fn the_median_takes_the_upper_middle() {
        assert_eq!(median([3.0, 1.0, 2.0].into_iter()), Some(2.0));
        assert_eq!(median([4.0, 1.0].into_iter()), Some(4.0));
        assert_eq!(median(std::iter::empty()), None);
    }
}
