//! How far the camera moved: the pose prediction of a new frame (docs/pipeline.md §7.8), the flow magnitude that culls
//! keyframes (§7.7) and the motion probe that rejects frames before initialisation (§7.3 step 6).

use nalgebra::{UnitQuaternion, Vector3};

use super::config::{MotionModel, TrackConfig};
use super::correlation::PATCH;
use super::graph::PatchGraph;
use super::keyframes::Keyframes;
use crate::ba::ResidualMode;
use crate::camera::{FEATURE_STRIDE, Intrinsics, RangeGuard};
use crate::lie::Se3;

/// The predicted pose of the next keyframe from the live ones, `steps` of the last step's time after the newest:
/// 1 for the frame after it, as the reference predicts (whatever time the last two keyframes are apart), and
/// the time since the newest keyframe over the time between the last two when frames were skipped in between
/// ([`gap_steps`]). The identity for the first two, then the configuration's motion model: the last step
/// damped, and across a gap that damped step followed by whole ones; the last pose if the prediction is not
/// finite.
#[must_use]
pub(super) fn predict(poses: &[Se3], config: &TrackConfig, steps: f64) -> Se3 {
    let n = poses.len();
    if n <= 1 {
        return poses.first().copied().unwrap_or_else(Se3::identity);
    }
    let (p1, p2) = (poses[n - 1], poses[n - 2]);
    let predicted = match config.motion_model {
        MotionModel::Constant => p1,
        MotionModel::DampedLinear => {
            let factor = gap_steps(config.motion_damping, steps);
            Se3::exp(&((p1 * p2.inverse()).log() * factor)) * p1
        }
    };
    if predicted.to_array().iter().all(|v| v.is_finite()) {
        predicted
    } else {
        p1
    }
}

/// How many of the last step the damped linear motion model continues over `steps` of its time (a fraction
/// where the gap is shorter than the last step): the first damped by `damping`, as the reference predicts
/// every frame, and the rest whole. Damping every step of a gap would leave a camera that kept its
/// speed behind by `(1 − damping)` of the gap's motion: half of it, 20 cm after eight lost frames of a walk.
#[must_use]
pub(super) fn gap_steps(damping: f64, steps: f64) -> f64 {
    if steps <= 1.0 {
        damping * steps
    } else {
        damping + (steps - 1.0)
    }
}

/// A flow threshold of the configuration in feature pixels of an input `width` pixels wide
/// ([`TrackConfig::flow_thresholds`]).
#[must_use]
pub(super) fn flow_threshold(config: &TrackConfig, width: usize, threshold: f64) -> f64 {
    threshold * config.flow_threshold_scale(width / FEATURE_STRIDE)
}

/// The motion probe's statistic: the median length of the update's `(x, y)` corrections (non-finite ones
/// count as 0), interpolated like `torch.quantile`.
#[must_use]
pub(super) fn probe_statistic(delta: &[f32]) -> f64 {
    let mut norms: Vec<f64> = delta
        .chunks_exact(2)
        .map(|d| f64::from(d[0]).hypot(f64::from(d[1])))
        .map(|v| if v.is_finite() { v } else { 0.0 })
        .collect();
    norms.sort_by(f64::total_cmp);
    quantile(&norms, 0.5)
}

/// Mean flow magnitude (§7.7) over the nine pixels of every edge `a → b`: half the flow of the full relative
/// motion, half that of its translation alone; `None` without such edges.
#[must_use]
pub(super) fn flow_magnitude(
    keyframes: &Keyframes,
    graph: &PatchGraph,
    intrinsics: &Intrinsics,
    mode: ResidualMode,
    a: usize,
    b: usize,
) -> Option<f64> {
    const BETA: f64 = 0.5;
    let g = keyframes.pose(b) * keyframes.pose(a).inverse();
    let g_translation = Se3::new(UnitQuaternion::identity(), g.translation);
    let wrap = mode == ResidualMode::SeamAware;
    let project = |v: &Vector3<f64>| intrinsics.project(v, RangeGuard::REPROJECTION).pixel;
    let (mut sum, mut count) = (0.0, 0usize);
    for e in graph.edges() {
        if e.source as usize != a || e.target as usize != b {
            continue;
        }
        let patch = keyframes.patch(e.patch as usize);
        for p in 0..PATCH {
            for q in 0..PATCH {
                let (x, y) = (patch.x + q as f64 - 1.0, patch.y + p as f64 - 1.0);
                let point = intrinsics.backproject(x, y, patch.inverse_range);
                let here = project(&point);
                let dist = |there: [f64; 2]| {
                    let dx = there[0] - here[0];
                    let dx = if wrap { intrinsics.wrap_dx(dx) } else { dx };
                    dx.hypot(there[1] - here[1])
                };
                let flow = BETA * dist(project(&g.act(&point)))
                    + (1.0 - BETA) * dist(project(&g_translation.act(&point)));
                sum += flow;
                count += 1;
            }
        }
    }
    (count > 0).then(|| sum / count as f64)
}

/// Mean confidence (over both axes) the last update gave the edges between keyframes `a` and `b`, both ways;
/// `weights` holds one pair per edge of `graph`, in its order. `None` without such edges, or when `weights` is
/// not of this graph (of another length).
#[must_use]
pub(super) fn pair_confidence(graph: &PatchGraph, weights: &[[f64; 2]], a: usize, b: usize) -> Option<f64> {
    let edges = graph.edges();
    if edges.len() != weights.len() {
        return None;
    }
    let (mut sum, mut count) = (0.0, 0usize);
    for (e, w) in edges.iter().zip(weights) {
        let (i, j) = (e.source as usize, e.target as usize);
        if (i, j) == (a, b) || (i, j) == (b, a) {
            sum += 0.5 * (w[0] + w[1]);
            count += 1;
        }
    }
    (count > 0).then(|| sum / count as f64)
}

/// Whether culling keyframe `k` (between `before` and `after`) keeps a gap the update can match: the edges
/// between `before` and `after` were matched with at least `ratio` times the confidence of those between `k`
/// and `after` (§7.6). True where either confidence is unknown, and always with `ratio` 0.
#[must_use]
pub(super) fn gap_matched(
    graph: &PatchGraph,
    weights: &[[f64; 2]],
    (before, k, after): (usize, usize, usize),
    ratio: f64,
) -> bool {
    if ratio <= 0.0 {
        return true;
    }
    match (
        pair_confidence(graph, weights, before, after),
        pair_confidence(graph, weights, k, after),
    ) {
        (Some(gap), Some(step)) => gap >= ratio * step,
        _ => true,
    }
}

/// Linearly interpolated quantile of sorted values (`torch.quantile`).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_interpolates_like_torch() {
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        assert_eq!(quantile(&[1.0, 2.0, 3.0], 0.5), 2.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
    }

    #[test]
    fn culling_keeps_a_gap_the_update_matched_poorly() {
        // Four keyframes of two patches each, every patch connected to every keyframe.
        let mut graph = PatchGraph::new(1);
        graph.add(0..8, 0..4, 2);
        // Confidence of an edge: 0.8 between neighbours, 0.2 across one keyframe, 0.1 further, the two axes
        // apart so that their mean is what counts.
        let weights: Vec<[f64; 2]> = graph
            .edges()
            .iter()
            .map(|e| {
                let w = match e.source.abs_diff(e.target) {
                    0 | 1 => 0.8,
                    2 => 0.2,
                    _ => 0.1,
                };
                [w - 0.05, w + 0.05]
            })
            .collect();
        let close = |a, b| (pair_confidence(&graph, &weights, a, b).unwrap() - 0.8).abs() < 1e-12;
        assert!(close(1, 2) && close(2, 1));
        assert!((pair_confidence(&graph, &weights, 0, 2).unwrap() - 0.2).abs() < 1e-12);
        // Culling 1 leaves 0 and 2 matched at a quarter of the confidence of 1 and 2.
        assert!(!gap_matched(&graph, &weights, (0, 1, 2), 0.7));
        assert!(!gap_matched(&graph, &weights, (0, 1, 2), 0.26));
        assert!(gap_matched(&graph, &weights, (0, 1, 2), 0.24));
        assert!(
            gap_matched(&graph, &weights, (0, 1, 2), 0.0),
            "the reference culls on flow alone"
        );
        // A gap matched as well as a step is culled at any ratio up to 1.
        let even = vec![[0.5, 0.5]; weights.len()];
        assert!(gap_matched(&graph, &even, (0, 1, 2), 1.0));
        // Unknown confidences (no edges across the gap, or weights of another graph) leave it to the flow.
        assert_eq!(pair_confidence(&graph, &weights, 0, 9), None);
        assert!(gap_matched(&graph, &weights, (0, 1, 9), 0.7));
        assert_eq!(pair_confidence(&graph, &weights[1..], 0, 2), None);
        assert!(gap_matched(&graph, &weights[1..], (0, 1, 2), 0.7));
    }

    #[test]
    fn the_probe_reads_the_median_correction_and_ignores_non_finite_ones() {
        // Lengths 5, 0 (NaN), 1, 2: sorted 0 1 2 5, median 1.5.
        let delta = [3.0, 4.0, f32::NAN, 1.0, 0.0, 1.0, 2.0, 0.0];
        assert_eq!(probe_statistic(&delta), 1.5);
    }

    #[test]
    fn prediction_extrapolates_damped_and_falls_back_to_the_last_pose() {
        let mut config = TrackConfig {
            motion_model: MotionModel::DampedLinear,
            motion_damping: 0.5,
            ..TrackConfig::default()
        };
        assert_eq!(predict(&[], &config, 1.0), Se3::identity());
        let step = Se3::exp(&nalgebra::Vector6::new(0.2, 0.0, 0.0, 0.0, 0.0, 0.0));
        let poses = [Se3::identity(), step];
        let predicted = predict(&poses, &config, 1.0);
        let half = Se3::exp(&nalgebra::Vector6::new(0.3, 0.0, 0.0, 0.0, 0.0, 0.0));
        assert!((predicted.translation - half.translation).norm() < 1e-12);
        // Two frames skipped since the newest keyframe: the damped step, then two whole ones.
        let after_gap = predict(&poses, &config, 3.0);
        assert!((after_gap.translation.x - 0.7).abs() < 1e-12, "{after_gap:?}");
        assert_eq!(gap_steps(0.5, 1.0), 0.5);
        assert_eq!(gap_steps(0.5, 0.5), 0.25);
        assert_eq!(gap_steps(0.5, 9.0), 8.5);
        assert_eq!(gap_steps(1.0, 4.0), 4.0);
        config.motion_model = MotionModel::Constant;
        assert_eq!(predict(&poses, &config, 1.0), step);
    }
}
