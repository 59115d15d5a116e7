//! ODBA, the omnidirectional bundle adjustment of 360DVO (docs/pipeline.md §8), on the CPU.
//!
//! Given keyframe poses (`cam_from_world`), patches (centre pixel and inverse range on the feature grid),
//! edges `(i, j, k)` with a target pixel and a per-axis confidence each, it runs Gauss–Newton on
//!
//! `Σ_e Σ_{a∈{x,y}} μ_e ω_{e,a} (target_{e,a} − π_a(T_j T_i⁻¹ X(p_k, d_k)))²`
//!
//! over the poses in `[t0, t1)` and the inverse ranges of every patch the edges touch. Each iteration:
//! 1. linearises every edge ([`residual`]) and accumulates `B, E, C, v, u` ([`assembly`]);
//! 2. eliminates the inverse ranges (Schur complement, [`schur`]), damps the pose system and solves it by
//!    dense Cholesky ([`solve`]);
//! 3. back-substitutes the inverse-range step and retracts poses (`T ← exp(Δξ) T`) and inverse ranges
//!    (`d ← d + Δd`, reset to 1 above 20, floored at `1e-4`).
//!
//! A backend may do steps 1, 2 (without the damping) and 3 on its own device
//! ([`HessianAssembly::reduce`], [`HessianAssembly::back_substitute`]); only the small pose system is then
//! solved on the CPU.

pub mod assembly;
pub mod residual;
pub mod schur;
pub mod solve;

pub use assembly::{AssemblyInput, CostSummary, CpuAssembly, HessianAssembly, NormalEquations, PatchColumns};
pub use residual::{EdgeLinearization, ResidualMode, ResidualParams, linearize_edge};
pub use schur::ReducedSystem;
pub use solve::{BaParams, BaReport, BundleAdjuster, Damping, retract, retract_inverse_range};

use crate::camera::Intrinsics;
use crate::lie::Se3;
use crate::{Error, Result};

/// A patch as the bundle adjustment sees it: its centre on the feature grid and its inverse range, which
/// the reference keeps constant over the 3×3 patch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Patch {
    /// Centre column (feature pixels).
    pub x: f64,
    /// Centre row (feature pixels).
    pub y: f64,
    /// Inverse Euclidean range `d = 1/ρ` in the source frame.
    pub inverse_range: f64,
}

/// An edge ("factor"): patch `patch`, which lives in keyframe `source`, observed in keyframe `target`.
/// These are the reference's `ii`, `jj` and `kk`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Edge {
    /// Source keyframe `i` (the patch's own frame).
    pub source: u32,
    /// Target keyframe `j`.
    pub target: u32,
    /// Patch index `k`.
    pub patch: u32,
}

impl Edge {
    /// Edges from the reference's three index columns `ii` (source), `jj` (target) and `kk` (patch), as the
    /// Python side and the fixtures store them. Fails when the lengths differ or an index is negative or does
    /// not fit 32 bits.
    pub fn from_columns(ii: &[i64], jj: &[i64], kk: &[i64]) -> Result<Vec<Self>> {
        for (what, len) in [("edge jj", jj.len()), ("edge kk", kk.len())] {
            if len != ii.len() {
                return Err(Error::LengthMismatch {
                    what,
                    expected: ii.len(),
                    found: len,
                });
            }
        }
        let index = |edge: usize, field: &'static str, value: i64| {
            u32::try_from(value).map_err(|_| Error::EdgeOutOfRange {
                edge,
                field,
                index: usize::try_from(value).unwrap_or(usize::MAX),
                len: u32::MAX as usize,
            })
        };
        (0..ii.len())
            .map(|e| {
                Ok(Self {
                    source: index(e, "source", ii[e])?,
                    target: index(e, "target", jj[e])?,
                    patch: index(e, "patch", kk[e])?,
                })
            })
            .collect()
    }
}

/// The poses `[t0, t1)` that the optimisation may move; all others are held fixed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PoseWindow {
    /// First free pose.
    pub t0: usize,
    /// One past the last free pose.
    pub t1: usize,
}

impl PoseWindow {
    /// Number of free poses `N_p = t1 − t0` (0 when the window is empty).
    #[must_use]
    pub fn len(&self) -> usize {
        self.t1.saturating_sub(self.t0)
    }

    /// True when no pose is free.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Position of `pose` among the free poses, if it is free.
    #[must_use]
    pub fn free_index(&self, pose: usize) -> Option<usize> {
        (pose >= self.t0 && pose < self.t1).then(|| pose - self.t0)
    }
}

/// The measurements of a bundle-adjustment call: edges and, per edge, a target pixel and a confidence.
#[derive(Clone, Copy, Debug)]
pub struct Observations<'a> {
    /// Edges.
    pub edges: &'a [Edge],
    /// Target pixel of each edge (feature pixels).
    pub targets: &'a [[f64; 2]],
    /// Confidence of each edge per axis; weights the squared residual directly.
    pub weights: &'a [[f64; 2]],
}

impl<'a> Observations<'a> {
    /// The problem these observations pose at the state `(poses, patches)`.
    #[must_use]
    pub fn with_state<'s>(
        &self,
        intrinsics: &Intrinsics,
        poses: &'s [Se3],
        patches: &'s [Patch],
    ) -> BaProblem<'s>
    where
        'a: 's,
    {
        BaProblem {
            intrinsics: *intrinsics,
            poses,
            patches,
            edges: self.edges,
            targets: self.targets,
            weights: self.weights,
        }
    }
}

/// A read-only view of a bundle-adjustment problem at its current state.
#[derive(Clone, Copy, Debug)]
pub struct BaProblem<'a> {
    /// Feature-grid intrinsics (`K/4`); the reference uses frame 0's for every edge.
    pub intrinsics: Intrinsics,
    /// Keyframe poses, `cam_from_world`.
    pub poses: &'a [Se3],
    /// Patches, indexed by the edges' `patch`.
    pub patches: &'a [Patch],
    /// Edges.
    pub edges: &'a [Edge],
    /// Target pixel of each edge (feature pixels).
    pub targets: &'a [[f64; 2]],
    /// Confidence of each edge per axis; weights the squared residual directly.
    pub weights: &'a [[f64; 2]],
}

impl BaProblem<'_> {
    /// Checks that every index is in range, the per-edge inputs have one entry per edge and are finite, and
    /// the window fits the poses.
    pub fn validate(&self, window: PoseWindow) -> Result<()> {
        let edges = self.edges.len();
        for (what, found) in [("targets", self.targets.len()), ("weights", self.weights.len())] {
            if found != edges {
                return Err(Error::LengthMismatch {
                    what,
                    expected: edges,
                    found,
                });
            }
        }
        if window.t0 > window.t1 || window.t1 > self.poses.len() {
            return Err(Error::InvalidWindow {
                t0: window.t0,
                t1: window.t1,
                poses: self.poses.len(),
            });
        }
        for (index, edge) in self.edges.iter().enumerate() {
            for (field, value, len) in [
                ("source", edge.source, self.poses.len()),
                ("target", edge.target, self.poses.len()),
                ("patch", edge.patch, self.patches.len()),
            ] {
                if value as usize >= len {
                    return Err(Error::EdgeOutOfRange {
                        edge: index,
                        field,
                        index: value as usize,
                        len,
                    });
                }
            }
            let [t, w] = [self.targets[index], self.weights[index]];
            if !(t[0].is_finite() && t[1].is_finite()) {
                return Err(Error::NonFinite {
                    what: "target",
                    index,
                });
            }
            if !(w[0].is_finite() && w[1].is_finite()) {
                return Err(Error::NonFinite {
                    what: "weight",
                    index,
                });
            }
        }
        for (index, pose) in self.poses.iter().enumerate() {
            if !pose.to_array().iter().all(|v| v.is_finite()) {
                return Err(Error::NonFinite { what: "pose", index });
            }
        }
        for (index, patch) in self.patches.iter().enumerate() {
            if !(patch.x.is_finite() && patch.y.is_finite() && patch.inverse_range.is_finite()) {
                return Err(Error::NonFinite { what: "patch", index });
            }
        }
        Ok(())
    }
}
