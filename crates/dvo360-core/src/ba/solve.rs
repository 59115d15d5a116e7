//! The Gauss–Newton step of ODBA (docs/pipeline.md §8.4–§8.5): Schur complement on the inverse ranges, the reference's
//! fixed damping, a dense Cholesky solve and the retractions.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{MatMut, Par};
use nalgebra::Vector6;

use super::assembly::{AssemblyInput, CpuAssembly, HessianAssembly, NormalEquations, PatchColumns};
use super::residual::ResidualParams;
use super::schur::ReducedSystem;
use super::{BaProblem, Observations, Patch, PoseWindow};
use crate::Result;
use crate::camera::Intrinsics;
use crate::lie::Se3;

/// The damping of the reference: `Q = 1/(C + depth)` on the inverse ranges, and
/// `S_ll ← S_ll + pose_relative · S_ll + pose_absolute` on the diagonal of the reduced pose system.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Damping {
    /// Added to `C` before inversion (reference `1e-4`).
    pub depth: f64,
    /// Multiplicative diagonal term on `S` (reference `1e-4`).
    pub pose_relative: f64,
    /// Additive diagonal term on `S` (reference `1.0`).
    pub pose_absolute: f64,
}

impl Default for Damping {
    fn default() -> Self {
        Self {
            depth: 1e-4,
            pose_relative: 1e-4,
            pose_absolute: 1.0,
        }
    }
}

/// Settings of one bundle-adjustment call. [`BaParams::new`] gives the reference's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaParams {
    /// Free poses `[t0, t1)`.
    pub window: PoseWindow,
    /// Gauss–Newton iterations, each re-linearising with the same targets and weights (reference 2).
    pub iterations: usize,
    /// Residual mode and mask thresholds.
    pub residual: ResidualParams,
    /// Damping.
    pub damping: Damping,
    /// An inverse range above this after an update is reset to [`Self::reset_inverse_range`] (reference 20).
    pub max_inverse_range: f64,
    /// Value an inverse range above [`Self::max_inverse_range`] is reset to (reference 1).
    pub reset_inverse_range: f64,
    /// Inverse ranges are floored at this (reference `1e-4`).
    pub min_inverse_range: f64,
    /// Parallelism of the edge passes. The result is identical for every choice; `Par::Seq` never
    /// allocates once warmed up, `Par::Rayon` may allocate inside rayon's scheduler.
    pub par: Par,
    /// Whether to measure the cost of the returned state ([`BaReport::cost_after`]): one more pass over the
    /// edges after the last iteration, a fifth of a two-iteration call. The tracker does not read it and
    /// turns it off; with no iterations the cost is measured either way.
    pub final_cost: bool,
}

impl BaParams {
    /// The reference settings with free poses `[t0, t1)`, two iterations and the seam-aware residual.
    #[must_use]
    pub fn new(t0: usize, t1: usize) -> Self {
        Self {
            window: PoseWindow { t0, t1 },
            iterations: 2,
            residual: ResidualParams::default(),
            damping: Damping::default(),
            max_inverse_range: 20.0,
            reset_inverse_range: 1.0,
            min_inverse_range: 1e-4,
            par: Par::rayon(0),
            final_cost: true,
        }
    }
}

/// What a bundle-adjustment call did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BaReport {
    /// Gauss–Newton iterations whose update was applied.
    pub iterations: usize,
    /// Cost at the first linearisation.
    pub cost_before: f64,
    /// Cost of the returned state; `None` when [`BaParams::final_cost`] was off.
    pub cost_after: Option<f64>,
    /// Edges rejected by the mask at the first linearisation.
    pub masked_edges: usize,
    /// Edges rejected by the mask in the returned state; `None` when [`BaParams::final_cost`] was off.
    pub masked_edges_after: Option<usize>,
    /// The reduced pose system was not positive definite (or produced a non-finite step). The iteration that
    /// failed applied nothing; earlier iterations' updates are kept, as in the reference.
    pub cholesky_failed: bool,
}

/// Runs ODBA with a pluggable [`HessianAssembly`]. Buffers grow to the largest problem seen and are reused,
/// so calls on a warmed-up adjuster do not allocate.
#[derive(Debug, Default)]
pub struct BundleAdjuster<A: HessianAssembly = CpuAssembly> {
    assembly: A,
    columns: PatchColumns,
    system: NormalEquations,
    workspace: Workspace,
}

#[derive(Default)]
struct Workspace {
    reduced: ReducedSystem,
    s: Vec<f64>,
    step_poses: Vec<f64>,
    step_depths: Vec<f64>,
    scratch: Option<(usize, MemBuffer)>,
}

impl std::fmt::Debug for Workspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workspace")
            .field("patches", &self.step_depths.len())
            .field("pose_dim", &self.step_poses.len())
            .finish()
    }
}

impl BundleAdjuster<CpuAssembly> {
    /// An adjuster with the CPU assembly.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }
}

impl<A: HessianAssembly> BundleAdjuster<A> {
    /// An adjuster with the given assembly backend.
    pub fn with_assembly(assembly: A) -> Self {
        Self {
            assembly,
            columns: PatchColumns::default(),
            system: NormalEquations::default(),
            workspace: Workspace::default(),
        }
    }

    /// The assembly backend.
    pub fn assembly_mut(&mut self) -> &mut A {
        &mut self.assembly
    }

    /// The normal equations of the last linearisation on the CPU side (not filled when the backend reduces
    /// on its own device, [`HessianAssembly::reduce`]).
    #[must_use]
    pub fn last_system(&self) -> &NormalEquations {
        &self.system
    }

    /// The reduced pose system of the last Gauss–Newton step, before the pose damping.
    #[must_use]
    pub fn last_reduced(&self) -> &ReducedSystem {
        &self.workspace.reduced
    }

    /// Runs `params.iterations` Gauss–Newton iterations, updating `poses` and the inverse ranges of the
    /// patches the edges touch in place.
    pub fn run(
        &mut self,
        intrinsics: &Intrinsics,
        poses: &mut [Se3],
        patches: &mut [Patch],
        observations: Observations<'_>,
        params: &BaParams,
    ) -> Result<BaReport> {
        observations
            .with_state(intrinsics, poses, patches)
            .validate(params.window)?;
        self.columns.rebuild(observations.edges, patches.len());
        let edges = observations.edges.len();

        let mut report = BaReport::default();
        for iteration in 0..params.iterations {
            let input = assembly_input(
                observations.with_state(intrinsics, poses, patches),
                params,
                &self.columns,
            );
            let on_device =
                self.assembly
                    .reduce(&input, params.damping.depth, &mut self.workspace.reduced)?;
            if !on_device {
                self.assembly.linearize(&input, &mut self.system)?;
                self.workspace.reduced.reduce(&self.system, params.damping.depth);
            }
            if iteration == 0 {
                report.cost_before = self.workspace.reduced.cost;
                report.masked_edges = edges - self.workspace.reduced.valid_edges;
            }
            if !self.solve_poses(&params.damping) {
                report.cholesky_failed = true;
                break;
            }
            let ws = &mut self.workspace;
            let applied = if on_device {
                self.assembly
                    .back_substitute(&ws.step_poses, params, &self.columns, poses, patches)?
            } else if ws
                .reduced
                .back_substitute(&self.system, &ws.step_poses, &mut ws.step_depths)
            {
                retract(
                    &ws.step_poses,
                    &ws.step_depths,
                    &self.columns,
                    poses,
                    patches,
                    params,
                );
                true
            } else {
                false
            };
            if !applied {
                report.cholesky_failed = true;
                break;
            }
            report.iterations += 1;
        }
        if params.final_cost || params.iterations == 0 {
            let after = self.assembly.cost(&assembly_input(
                observations.with_state(intrinsics, poses, patches),
                params,
                &self.columns,
            ))?;
            report.cost_after = Some(after.cost);
            report.masked_edges_after = Some(edges - after.valid_edges);
            if params.iterations == 0 {
                report.cost_before = after.cost;
                report.masked_edges = edges - after.valid_edges;
            }
        }
        Ok(report)
    }

    /// Damps the reduced system and solves it for the pose step by dense Cholesky; false if the factorisation
    /// failed or the step is not finite.
    fn solve_poses(&mut self, damping: &Damping) -> bool {
        let ws = &mut self.workspace;
        let n = ws.reduced.pose_dim();
        ws.s.clear();
        ws.s.extend_from_slice(&ws.reduced.s);
        ws.step_poses.clear();
        ws.step_poses.extend_from_slice(&ws.reduced.y);
        if n == 0 {
            return true;
        }
        for l in 0..n {
            let d = &mut ws.s[l * n + l];
            *d += damping.pose_relative * *d + damping.pose_absolute;
        }

        let scratch = match &mut ws.scratch {
            Some((dim, buffer)) if *dim >= n => buffer,
            slot => {
                let req = llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default())
                    .or(llt::solve::solve_in_place_scratch::<f64>(n, 1, Par::Seq));
                &mut slot.insert((n, MemBuffer::new(req))).1
            }
        };
        let stack = MemStack::new(scratch);
        let mut s = MatMut::from_column_major_slice_mut(&mut ws.s, n, n);
        if llt::factor::cholesky_in_place(
            s.as_mut(),
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        )
        .is_err()
        {
            return false;
        }
        let y = MatMut::from_column_major_slice_mut(&mut ws.step_poses, n, 1);
        llt::solve::solve_in_place(s.as_ref(), y, Par::Seq, stack);
        ws.step_poses.iter().all(|v| v.is_finite())
    }
}

/// The assembly input of `problem` under `params`.
fn assembly_input<'a>(
    problem: BaProblem<'a>,
    params: &'a BaParams,
    columns: &'a PatchColumns,
) -> AssemblyInput<'a> {
    AssemblyInput {
        problem,
        window: params.window,
        residual: &params.residual,
        columns,
        par: params.par,
    }
}

/// The retractions of docs/pipeline.md §8.5 on the CPU: `T ← exp(Δξ) T` for the free poses, and for each patch column
/// `d ← d + Δd`, reset to [`BaParams::reset_inverse_range`] above [`BaParams::max_inverse_range`], floored at
/// [`BaParams::min_inverse_range`].
pub fn retract(
    step_poses: &[f64],
    step_depths: &[f64],
    columns: &PatchColumns,
    poses: &mut [Se3],
    patches: &mut [Patch],
    params: &BaParams,
) {
    for (l, step) in step_poses.chunks_exact(6).enumerate() {
        let pose = &mut poses[params.window.t0 + l];
        *pose = pose.retract(&Vector6::from_column_slice(step));
    }
    for (&k, &step) in columns.patches.iter().zip(step_depths) {
        let patch = &mut patches[k as usize];
        patch.inverse_range = retract_inverse_range(patch.inverse_range, step, params);
    }
}

/// One inverse-range retraction: `d + Δd`, reset above the maximum, floored at the minimum.
#[must_use]
pub fn retract_inverse_range(inverse_range: f64, step: f64, params: &BaParams) -> f64 {
    let mut d = inverse_range + step;
    if d > params.max_inverse_range {
        d = params.reset_inverse_range;
    }
    d.max(params.min_inverse_range)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn back_substitute_without_a_device_reduction_is_an_error() {
        let mut cpu = CpuAssembly::new();
        let params = BaParams::new(0, 0);
        let err = cpu
            .back_substitute(&[], &params, &PatchColumns::default(), &mut [], &mut [])
            .unwrap_err();
        assert!(matches!(err, crate::Error::Backend { .. }), "{err}");
    }

    #[test]
    fn inverse_ranges_are_reset_above_the_maximum_and_floored() {
        let params = BaParams::new(0, 0);
        assert_eq!(retract_inverse_range(0.5, 0.25, &params), 0.75);
        assert_eq!(
            retract_inverse_range(19.0, 2.0, &params),
            params.reset_inverse_range
        );
        assert_eq!(
            retract_inverse_range(0.5, -1.0, &params),
            params.min_inverse_range
        );
    }
}
