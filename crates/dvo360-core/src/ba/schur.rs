//! The reduced pose system of docs/pipeline.md §8.4: the inverse ranges eliminated from the normal equations by the
//! Schur complement,
//!
//! `S = B − E diag(Q) Eᵀ`, `y = v − E Q u`, `Q_k = 1/(C_k + λ_d)`,
//!
//! and the back-substitution `Δd = Q (u − Eᵀ Δξ)` once the damped `S Δξ = y` is solved. [`ReducedSystem`] is
//! what a backend that eliminates on its own device ([`super::HessianAssembly::reduce`]) hands back.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use super::assembly::NormalEquations;

/// The reduced pose system `S Δξ = y` of one Gauss–Newton step, before the pose damping of
/// [`super::Damping`] is added to the diagonal of `S`.
#[derive(Clone, Debug, Default)]
pub struct ReducedSystem {
    /// Number of free poses `N_p`.
    pub free_poses: usize,
    /// `S`, `6N_p × 6N_p`, column-major, symmetric (both triangles stored).
    pub s: Vec<f64>,
    /// `y`, `6N_p`.
    pub y: Vec<f64>,
    /// `Σ μ_e Σ_a ω_{e,a} r_{e,a}²` at the linearisation point.
    pub cost: f64,
    /// Number of edges that passed the mask.
    pub valid_edges: usize,
    /// `Q` per patch column, kept for the back-substitution (CPU reduction only).
    pub(crate) q: Vec<f64>,
    /// Scratch: `E diag(Q)`.
    eq: Vec<f64>,
}

impl ReducedSystem {
    /// Zeroes `S` and `y` and sizes them for `free_poses`, reusing capacity.
    pub fn reset(&mut self, free_poses: usize) {
        let n = 6 * free_poses;
        self.free_poses = free_poses;
        self.s.clear();
        self.s.resize(n * n, 0.0);
        self.y.clear();
        self.y.resize(n, 0.0);
        self.q.clear();
        self.cost = 0.0;
        self.valid_edges = 0;
    }

    /// Dimension `6 N_p` of the pose system.
    #[must_use]
    pub fn pose_dim(&self) -> usize {
        6 * self.free_poses
    }

    /// `S` as a matrix view.
    #[must_use]
    pub fn s(&self) -> MatRef<'_, f64> {
        let n = self.pose_dim();
        MatRef::from_column_major_slice(&self.s, n, n)
    }

    /// Eliminates the inverse ranges of `system` on the CPU, in f64, with depth damping `depth_damping`
    /// (`λ_d`). This is the reduction [`super::BundleAdjuster`] performs for backends that do not reduce
    /// themselves.
    pub fn reduce(&mut self, system: &NormalEquations, depth_damping: f64) {
        let n = system.pose_dim();
        let k = system.patches;
        self.free_poses = system.free_poses;
        self.cost = system.cost;
        self.valid_edges = system.valid_edges;
        self.q.clear();
        self.q.extend(system.c.iter().map(|c| 1.0 / (c + depth_damping)));
        self.s.clear();
        self.y.clear();
        if n == 0 {
            return;
        }

        self.eq.clear();
        self.eq.extend_from_slice(&system.e);
        for (column, q) in self.eq.chunks_exact_mut(n).zip(&self.q) {
            for value in column {
                *value *= q;
            }
        }
        self.s.extend_from_slice(&system.b);
        self.y.extend_from_slice(&system.v);
        let eq = MatRef::from_column_major_slice(&self.eq, n, k);
        let e = system.e();
        let u = MatRef::from_column_major_slice(&system.u, k, 1);
        let s = MatMut::from_column_major_slice_mut(&mut self.s, n, n);
        matmul(s, Accum::Add, eq, e.transpose(), -1.0, Par::Seq);
        let y = MatMut::from_column_major_slice_mut(&mut self.y, n, 1);
        matmul(y, Accum::Add, eq, u, -1.0, Par::Seq);
    }

    /// The inverse-range step `Δd = Q (u − Eᵀ Δξ)` for the pose step `step_poses`, written into `step_depths`
    /// (one per patch column), after [`ReducedSystem::reduce`] of the same `system`. False when a step is not
    /// finite.
    pub fn back_substitute(
        &self,
        system: &NormalEquations,
        step_poses: &[f64],
        step_depths: &mut Vec<f64>,
    ) -> bool {
        let n = system.pose_dim();
        let k = system.patches;
        step_depths.clear();
        step_depths.extend_from_slice(&system.u);
        if n > 0 {
            let dxi = MatRef::from_column_major_slice(step_poses, n, 1);
            let dd = MatMut::from_column_major_slice_mut(step_depths, k, 1);
            matmul(dd, Accum::Add, system.e().transpose(), dxi, -1.0, Par::Seq);
        }
        for (d, q) in step_depths.iter_mut().zip(&self.q) {
            *d *= q;
        }
        step_depths.iter().all(|d| d.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    /// A random symmetric block system with `C > 0`.
    fn random_system(free_poses: usize, patches: usize, seed: u64) -> NormalEquations {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut system = NormalEquations::default();
        system.reset(free_poses, patches);
        let n = system.pose_dim();
        for c in 0..n {
            for r in 0..=c {
                let value = rng.random_range(-1.0..1.0) + if r == c { 4.0 } else { 0.0 };
                system.b[c * n + r] = value;
                system.b[r * n + c] = value;
            }
        }
        for value in system.e.iter_mut().chain(&mut system.v).chain(&mut system.u) {
            *value = rng.random_range(-1.0..1.0);
        }
        for value in &mut system.c {
            *value = rng.random_range(0.5..2.0);
        }
        system
    }

    #[test]
    fn the_reduction_and_back_substitution_solve_the_full_system() {
        // Undamped on the poses, the reduced solution is the solution of the full system with C + λ_d:
        // H (Δξ, Δd) = g within 1e-10 of the largest |g|.
        for (free_poses, patches, seed) in [(1, 3, 1), (3, 20, 2), (5, 60, 3)] {
            let mut system = random_system(free_poses, patches, seed);
            let depth = 1e-2;
            let mut reduced = ReducedSystem::default();
            reduced.reduce(&system, depth);
            let n = reduced.pose_dim();
            let s = nalgebra::DMatrix::from_column_slice(n, n, &reduced.s);
            let y = nalgebra::DVector::from_column_slice(&reduced.y);
            let step_poses: Vec<f64> = s.lu().solve(&y).unwrap().iter().copied().collect();
            let mut step_depths = Vec::new();
            assert!(reduced.back_substitute(&system, &step_poses, &mut step_depths));
            for c in &mut system.c {
                *c += depth;
            }
            let (h, g) = system.to_dense();
            let dim = n + patches;
            let x = |r: usize| if r < n { step_poses[r] } else { step_depths[r - n] };
            let (mut residual, mut scale) = (0.0f64, 0.0f64);
            for r in 0..dim {
                let hx: f64 = (0..dim).map(|c| h[(r, c)] * x(c)).sum();
                residual = residual.max((hx - g[r]).abs());
                scale = scale.max(g[r].abs());
            }
            assert!(residual <= 1e-10 * scale, "{residual:e} of {scale}");
        }
    }

    #[test]
    fn without_free_poses_the_step_is_u_times_q() {
        let system = random_system(0, 5, 4);
        let mut reduced = ReducedSystem::default();
        reduced.reduce(&system, 1e-4);
        assert!(reduced.s.is_empty() && reduced.y.is_empty());
        let mut step = Vec::new();
        assert!(reduced.back_substitute(&system, &[], &mut step));
        for (k, d) in step.iter().enumerate() {
            assert_eq!(*d, system.u[k] * (1.0 / (system.c[k] + 1e-4)));
        }
    }
}
