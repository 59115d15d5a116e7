//! The Gauss–Newton step of ODBA (spec §8.4–§8.5): Schur complement on the inverse ranges, the reference's
//! fixed damping, a dense Cholesky solve and the retractions.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use nalgebra::Vector6;

use super::assembly::{CpuAssembly, HessianAssembly, NormalEquations, PatchColumns};
use super::residual::ResidualParams;
use super::{Observations, Patch, PoseWindow};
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
    /// Cost of the returned state.
    pub cost_after: f64,
    /// Edges rejected by the mask at the first linearisation.
    pub masked_edges: usize,
    /// Edges rejected by the mask in the returned state.
    pub masked_edges_after: usize,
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
    q: Vec<f64>,
    eq: Vec<f64>,
    s: Vec<f64>,
    step_poses: Vec<f64>,
    step_depths: Vec<f64>,
    scratch: Option<(usize, MemBuffer)>,
}

impl std::fmt::Debug for Workspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workspace")
            .field("patches", &self.q.len())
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

    /// The normal equations of the last linearisation.
    #[must_use]
    pub fn last_system(&self) -> &NormalEquations {
        &self.system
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
            self.assembly.linearize(
                &observations.with_state(intrinsics, poses, patches),
                params.window,
                &params.residual,
                &self.columns,
                params.par,
                &mut self.system,
            )?;
            if iteration == 0 {
                report.cost_before = self.system.cost;
                report.masked_edges = edges - self.system.valid_edges;
            }
            if !self.solve(&params.damping) {
                report.cholesky_failed = true;
                break;
            }
            self.retract(poses, patches, params);
            report.iterations += 1;
        }
        let after = self.assembly.cost(
            &observations.with_state(intrinsics, poses, patches),
            &params.residual,
            &self.columns,
            params.par,
        )?;
        report.cost_after = after.cost;
        report.masked_edges_after = edges - after.valid_edges;
        if params.iterations == 0 {
            report.cost_before = after.cost;
            report.masked_edges = report.masked_edges_after;
        }
        Ok(report)
    }

    /// Solves the damped normal equations for the step; false if the Cholesky factorisation failed or the step
    /// is not finite.
    fn solve(&mut self, damping: &Damping) -> bool {
        let sys = &self.system;
        let ws = &mut self.workspace;
        let n = sys.pose_dim();
        let k = sys.patches;

        ws.q.clear();
        ws.q.extend(sys.c.iter().map(|c| 1.0 / (c + damping.depth)));
        ws.step_depths.clear();
        ws.step_depths.extend_from_slice(&sys.u);
        ws.step_poses.clear();
        if n == 0 {
            for (d, q) in ws.step_depths.iter_mut().zip(&ws.q) {
                *d *= q;
            }
            return ws.step_depths.iter().all(|d| d.is_finite());
        }

        // EQ = E diag(Q); S = B − EQ Eᵀ; y = v − EQ u.
        ws.eq.clear();
        ws.eq.extend_from_slice(&sys.e);
        for (column, q) in ws.eq.chunks_exact_mut(n).zip(&ws.q) {
            for value in column {
                *value *= q;
            }
        }
        ws.s.clear();
        ws.s.extend_from_slice(&sys.b);
        ws.step_poses.extend_from_slice(&sys.v);
        let eq = MatRef::from_column_major_slice(&ws.eq, n, k);
        let e = sys.e();
        let u = MatRef::from_column_major_slice(&sys.u, k, 1);
        {
            let s = MatMut::from_column_major_slice_mut(&mut ws.s, n, n);
            matmul(s, Accum::Add, eq, e.transpose(), -1.0, Par::Seq);
            let y = MatMut::from_column_major_slice_mut(&mut ws.step_poses, n, 1);
            matmul(y, Accum::Add, eq, u, -1.0, Par::Seq);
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
        if !ws.step_poses.iter().all(|v| v.is_finite()) {
            return false;
        }

        // Δd = Q (u − Eᵀ Δξ).
        let dxi = MatRef::from_column_major_slice(&ws.step_poses, n, 1);
        let dd = MatMut::from_column_major_slice_mut(&mut ws.step_depths, k, 1);
        matmul(dd, Accum::Add, e.transpose(), dxi, -1.0, Par::Seq);
        for (d, q) in ws.step_depths.iter_mut().zip(&ws.q) {
            *d *= q;
        }
        ws.step_depths.iter().all(|d| d.is_finite())
    }

    fn retract(&self, poses: &mut [Se3], patches: &mut [Patch], params: &BaParams) {
        let ws = &self.workspace;
        for (l, step) in ws.step_poses.chunks_exact(6).enumerate() {
            let pose = &mut poses[params.window.t0 + l];
            *pose = pose.retract(&Vector6::from_column_slice(step));
        }
        for (&k, &step) in self.columns.patches.iter().zip(&ws.step_depths) {
            let patch = &mut patches[k as usize];
            let mut d = patch.inverse_range + step;
            if d > params.max_inverse_range {
                d = params.reset_inverse_range;
            }
            patch.inverse_range = d.max(params.min_inverse_range);
        }
    }
}
