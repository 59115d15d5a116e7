//! The optimisation step of an update (docs/pipeline.md §7.4, §8): choose the window of free poses, run ODBA over the
//! graph's edges and roll the state back when the result cannot be used.

use super::config::TrackConfig;
use super::keyframes::Keyframes;
use crate::ba::{BaParams, BundleAdjuster, Edge, HessianAssembly, Observations, Patch, ResidualParams};
use crate::camera::Intrinsics;
use crate::lie::Se3;

/// Damping of the reference's BA call (`lmbda = 1e-4`).
pub(super) const BA_LAMBDA: f64 = 1e-4;

/// What one optimisation did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Optimized {
    /// No pose was free to move.
    Skipped,
    /// The result was kept; `cholesky_failed` when the reduced system was not positive definite.
    Kept { cholesky_failed: bool },
    /// The call failed or left a non-finite state, which was restored.
    RolledBack,
}

/// The bundle adjuster with its buffers, reused across calls.
pub(super) struct Optimizer<A: HessianAssembly> {
    adjuster: BundleAdjuster<A>,
    /// The graph's edges shifted to the optimised window.
    edges: Vec<Edge>,
    /// The state before a call, restored if the call fails.
    saved_poses: Vec<Se3>,
    saved_patches: Vec<Patch>,
    /// The first free keyframe of the last call that ran, whose state before it is saved.
    saved_from: Option<usize>,
}

/// What an optimisation fits: the edges (global numbers) and the targets and weights the update gave them.
pub(super) struct Fit<'a> {
    pub edges: &'a [Edge],
    pub targets: &'a [[f64; 2]],
    pub weights: &'a [[f64; 2]],
}

impl<A: HessianAssembly> Optimizer<A> {
    pub(super) fn new(assembly: A) -> Self {
        Self {
            adjuster: BundleAdjuster::with_assembly(assembly),
            edges: Vec::new(),
            saved_poses: Vec::new(),
            saved_patches: Vec::new(),
            saved_from: None,
        }
    }

    /// Puts back the poses and patches from before the last call that ran (to withdraw the keyframe it
    /// optimised); false, with nothing changed, when there is none or the keyframes changed in number since.
    pub(super) fn restore(&mut self, keyframes: &mut Keyframes) -> bool {
        let Some(t0) = self.saved_from else {
            return false;
        };
        if t0 + self.saved_poses.len() != keyframes.len()
            || keyframes.patches().len() != self.saved_patches.len()
        {
            return false;
        }
        self.saved_from = None;
        let (poses, patches) = keyframes.state_mut(t0);
        poses.copy_from_slice(&self.saved_poses);
        patches.copy_from_slice(&self.saved_patches);
        true
    }

    /// Forgets the state before the last call (the keyframes were replaced or moved).
    pub(super) fn forget(&mut self) {
        self.saved_from = None;
    }

    /// Optimises the keyframes `t0..n` and the kept patches, holding earlier poses fixed: after
    /// initialisation `t0` trails the newest keyframe by `optimization_window` (and is at least `hold`, the
    /// first keyframe of a fast turn, while there is one), before it every pose but the first is free. Only
    /// the keyframes from the oldest one an edge reads are handed to the adjuster.
    pub(super) fn run(
        &mut self,
        keyframes: &mut Keyframes,
        fit: &Fit<'_>,
        intrinsics: &Intrinsics,
        config: &TrackConfig,
        initialized: bool,
        hold: Option<usize>,
    ) -> Optimized {
        let n = keyframes.len();
        let t0 = if initialized {
            n.saturating_sub(config.optimization_window)
                .max(1)
                .max(hold.unwrap_or(0))
        } else {
            1
        };
        if t0 >= n {
            self.saved_from = None;
            return Optimized::Skipped;
        }
        let oldest = fit.edges.iter().map(|e| e.source.min(e.target) as usize).min();
        let base = oldest.unwrap_or(0).min(t0);
        let (pose_shift, patch_shift) = (base as u32, keyframes.patch_offset() as u32);
        self.edges.clear();
        self.edges.extend(fit.edges.iter().map(|e| Edge {
            source: e.source - pose_shift,
            target: e.target - pose_shift,
            patch: e.patch - patch_shift,
        }));
        let mut params = BaParams::new(t0 - base, n - base);
        params.iterations = config.ba_iterations;
        params.residual = ResidualParams {
            mode: config.residual_mode,
            ..ResidualParams::default()
        };
        params.damping.depth = BA_LAMBDA;
        // Nothing here reads the cost of the returned state.
        params.final_cost = false;
        self.saved_poses.clear();
        self.saved_poses.extend_from_slice(&keyframes.poses()[t0..n]);
        self.saved_patches.clear();
        self.saved_patches.extend_from_slice(keyframes.patches());
        self.saved_from = Some(t0);
        let observations = Observations {
            edges: &self.edges,
            targets: fit.targets,
            weights: fit.weights,
        };
        let (poses, patches) = keyframes.state_mut(base);
        let result = self
            .adjuster
            .run(intrinsics, poses, patches, observations, &params);
        let free = &mut poses[t0 - base..];
        let finite = free.iter().all(|p| p.to_array().iter().all(|v| v.is_finite()))
            && patches.iter().all(|p| p.inverse_range.is_finite());
        match result {
            Ok(report) if finite => Optimized::Kept {
                cholesky_failed: report.cholesky_failed,
            },
            _ => {
                free.copy_from_slice(&self.saved_poses);
                patches.copy_from_slice(&self.saved_patches);
                Optimized::RolledBack
            }
        }
    }
}
