//! What a run reports about itself: counters, wall time per stage, the confidence test of a new keyframe.

use std::time::Duration;

use crate::ba::Edge;

/// A frame whose edges' mean confidence is below this is counted as tracked with low confidence.
pub const LOW_CONFIDENCE: f64 = 0.1;

/// Wall time spent in each part of the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// Running the encoder.
    pub encoder: Duration,
    /// Choosing patches and storing the frame's features.
    pub patchify: Duration,
    /// Reprojection and correlation.
    pub correlation: Duration,
    /// Running the update operator.
    pub update: Duration,
    /// Bundle adjustment.
    pub bundle_adjustment: Duration,
    /// Everything else: motion model, edges, keyframe culling, trajectory.
    pub bookkeeping: Duration,
    /// Loop closure: candidates, their registrations and the pose graph ([`super::Loops::On`]).
    pub loops: Duration,
}

impl Timings {
    /// The sum of all parts.
    #[must_use]
    pub fn total(&self) -> Duration {
        self.encoder
            + self.patchify
            + self.correlation
            + self.update
            + self.bundle_adjustment
            + self.bookkeeping
            + self.loops
    }
}

/// Counters of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackStats {
    /// Frames pushed.
    pub frames: usize,
    /// Keyframes alive now.
    pub keyframes: usize,
    /// Keyframes ever accepted (including culled ones).
    pub keyframes_accepted: usize,
    /// Keyframes removed by culling.
    pub keyframes_culled: usize,
    /// Keyframes whose flow was small enough to cull, kept because the update matched the gap culling would
    /// leave poorly (`keyframe_match_ratio`).
    pub keyframes_kept_unmatched: usize,
    /// Frames rejected by the motion probe before initialisation.
    pub frames_rejected: usize,
    /// Frames skipped as unusable from their pixels (black, saturated, without texture).
    pub frames_skipped: usize,
    /// Frames tracked, registered poorly and withdrawn from the map ([`super::Recovery::On`]).
    pub frames_withdrawn: usize,
    /// Predictions turned to the heading the image alignment measured ([`super::Recovery::On`]).
    pub headings_realigned: usize,
    /// Segments started on a fresh map because the map could not be recovered ([`super::Recovery::On`]).
    pub segments_started: usize,
    /// Of those, segments joined to an earlier one.
    pub segments_joined: usize,
    /// Registrations of keyframes against an ended segment's anchors.
    pub join_attempts: usize,
    /// Maps not yet initialised that began again at a frame unlike their keyframes ([`super::Recovery::On`]).
    pub maps_reseeded: usize,
    /// Loop candidates registered against the keyframes of the place they resemble ([`super::Loops::On`]).
    pub loop_attempts: usize,
    /// Of those, loops closed.
    pub loops_closed: usize,
    /// Keyframes the loop closer remembers now.
    pub loop_keyframes: usize,
    /// Bytes they hold (wherever their features are).
    pub loop_bytes: usize,
    /// Of those, bytes of features in the store of [`super::Tracker::store_loop_features`].
    pub loop_stored_bytes: usize,
    /// Features that store could not take (kept in memory) or give back (their place left unverified).
    pub loop_store_failures: usize,
    /// Keyframes the loop closer did not remember because it held their place from an earlier pass.
    pub loop_known_places: usize,
    /// Edges alive now.
    pub edges: usize,
    /// The most edges any update saw.
    pub max_edges: usize,
    /// Update-operator + BA iterations run.
    pub updates: usize,
    /// BA calls whose reduced system was not positive definite.
    pub ba_cholesky_failures: usize,
    /// BA calls whose result was rejected (an error or a non-finite state) and rolled back.
    pub ba_rollbacks: usize,
    /// Frames after initialisation whose newest keyframe's edges had a mean confidence below
    /// [`LOW_CONFIDENCE`].
    pub low_confidence_frames: usize,
    /// Whether the initial optimisation has run.
    pub initialized: bool,
    /// Bytes held by the feature buffer.
    pub feature_bytes: usize,
    /// Time per module.
    pub timings: Timings,
}

/// Whether keyframe `newest` was tracked with low confidence: the mean of the per-axis weights of the edges
/// that touch it is below [`LOW_CONFIDENCE`], or no edge touches it. `weights` has one entry per edge.
#[must_use]
pub fn low_confidence(edges: &[Edge], weights: &[[f64; 2]], newest: usize) -> bool {
    let (mut sum, mut count) = (0.0, 0usize);
    for (e, &[wx, wy]) in edges.iter().zip(weights) {
        if e.source as usize == newest || e.target as usize == newest {
            sum += 0.5 * (wx + wy);
            count += 1;
        }
    }
    count == 0 || sum / (count as f64) < LOW_CONFIDENCE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_is_the_mean_weight_of_the_newest_keyframes_edges() {
        let edge = |source, target| Edge {
            source,
            target,
            patch: 0,
        };
        let edges = [edge(0, 1), edge(1, 2), edge(2, 0)];
        let weights = [[1.0, 1.0], [0.0, 0.1], [0.1, 0.0]];
        // Keyframe 2: edges 1 and 2, mean weight 0.05.
        assert!(low_confidence(&edges, &weights, 2));
        // Keyframe 1: edges 0 and 1, mean weight 0.525.
        assert!(!low_confidence(&edges, &weights, 1));
        // No edge touches keyframe 3.
        assert!(low_confidence(&edges, &weights, 3));
    }
}
