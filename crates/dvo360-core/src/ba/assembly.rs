//! Hessian assembly: linearise every edge and accumulate the normal equations of docs/pipeline.md §8.3.
//!
//! The assembly is a trait so that other backends (a GPU one) can be swapped in and cross-tested against
//! [`CpuAssembly`] through [`NormalEquations::to_dense`].

use faer::{Col, Mat, MatMut, MatRef, Par};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::residual::{RelativePose, ResidualParams, linearize_edge, residual_of};
use super::schur::ReducedSystem;
use super::solve::BaParams;
use super::{BaProblem, Patch, PoseWindow};
use crate::lie::Se3;
use crate::{Error, Result};

/// The distinct patches of an edge list, in increasing patch index, and each edge's column among them.
///
/// Column `κ(e)` is the rank of `kk_e` in the sorted unique patch indices, as in the reference.
#[derive(Clone, Debug, Default)]
pub struct PatchColumns {
    /// Patch index of each column, increasing.
    pub patches: Vec<u32>,
    /// Column of each edge.
    pub of_edge: Vec<u32>,
    /// Scratch: column of each patch slot, `u32::MAX` when unused.
    slot_column: Vec<u32>,
}

impl PatchColumns {
    /// Rebuilds the columns for `edges`, whose patch indices must be `< patch_count` (not checked here).
    /// Runs in `O(edges + patch_count)` and reuses its buffers.
    pub fn rebuild(&mut self, edges: &[super::Edge], patch_count: usize) {
        self.slot_column.clear();
        self.slot_column.resize(patch_count, u32::MAX);
        for edge in edges {
            self.slot_column[edge.patch as usize] = 0;
        }
        self.patches.clear();
        for (slot, column) in self.slot_column.iter_mut().enumerate() {
            if *column != u32::MAX {
                *column = self.patches.len() as u32;
                self.patches.push(slot as u32);
            }
        }
        self.of_edge.clear();
        self.of_edge
            .extend(edges.iter().map(|edge| self.slot_column[edge.patch as usize]));
    }

    /// Number of columns (distinct patches).
    #[must_use]
    pub fn len(&self) -> usize {
        self.patches.len()
    }

    /// True when there are no edges.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.patches.is_empty()
    }
}

/// The normal equations of one Gauss–Newton step, in the reference's block form:
///
/// `[[B, E], [Eᵀ, diag(C)]] · (Δξ, Δd) = (v, u)`
///
/// with `B` (`6N_p × 6N_p`) over the free poses, `E` (`6N_p × K`), and `C`, `u` per patch column.
/// All matrices are column-major.
#[derive(Clone, Debug, Default)]
pub struct NormalEquations {
    /// Number of free poses `N_p`.
    pub free_poses: usize,
    /// Number of patch columns `K`.
    pub patches: usize,
    /// `B`, `6N_p × 6N_p`, symmetric.
    pub b: Vec<f64>,
    /// `E`, `6N_p × K`.
    pub e: Vec<f64>,
    /// Diagonal of the depth block, `K`.
    pub c: Vec<f64>,
    /// Pose right-hand side, `6N_p`.
    pub v: Vec<f64>,
    /// Depth right-hand side, `K`.
    pub u: Vec<f64>,
    /// `Σ μ_e Σ_a ω_{e,a} r_{e,a}²` at the linearisation point.
    pub cost: f64,
    /// Number of edges that passed the mask.
    pub valid_edges: usize,
}

impl NormalEquations {
    /// Zeroes the system and sizes it for `free_poses` and `patches`, reusing capacity.
    pub fn reset(&mut self, free_poses: usize, patches: usize) {
        let n = 6 * free_poses;
        self.free_poses = free_poses;
        self.patches = patches;
        for (buffer, len) in [
            (&mut self.b, n * n),
            (&mut self.e, n * patches),
            (&mut self.c, patches),
            (&mut self.v, n),
            (&mut self.u, patches),
        ] {
            buffer.clear();
            buffer.resize(len, 0.0);
        }
        self.cost = 0.0;
        self.valid_edges = 0;
    }

    /// Dimension `6 N_p` of the pose block.
    #[must_use]
    pub fn pose_dim(&self) -> usize {
        6 * self.free_poses
    }

    /// `B` as a matrix view.
    #[must_use]
    pub fn b(&self) -> MatRef<'_, f64> {
        let n = self.pose_dim();
        MatRef::from_column_major_slice(&self.b, n, n)
    }

    /// `B` as a mutable matrix view.
    pub fn b_mut(&mut self) -> MatMut<'_, f64> {
        let n = self.pose_dim();
        MatMut::from_column_major_slice_mut(&mut self.b, n, n)
    }

    /// `E` as a matrix view.
    #[must_use]
    pub fn e(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.e, self.pose_dim(), self.patches)
    }

    /// The full symmetric system `(H, g)` with `H = [[B, E], [Eᵀ, diag(C)]]` and `g = (v, u)`, poses first.
    /// Allocates; meant for cross-checking backends.
    #[must_use]
    pub fn to_dense(&self) -> (Mat<f64>, Col<f64>) {
        let n = self.pose_dim();
        let dim = n + self.patches;
        let b = self.b();
        let e = self.e();
        let h = Mat::from_fn(dim, dim, |r, c| match (r < n, c < n) {
            (true, true) => b[(r, c)],
            (true, false) => e[(r, c - n)],
            (false, true) => e[(c, r - n)],
            (false, false) if r == c => self.c[r - n],
            (false, false) => 0.0,
        });
        let g = Col::from_fn(dim, |r| if r < n { self.v[r] } else { self.u[r - n] });
        (h, g)
    }
}

/// Residual cost of a state without Jacobians.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CostSummary {
    /// `Σ μ_e Σ_a ω_{e,a} r_{e,a}²`.
    pub cost: f64,
    /// Edges that passed the mask.
    pub valid_edges: usize,
}

/// What every [`HessianAssembly`] pass reads: the problem at its current state and how to linearise it.
#[derive(Clone, Copy, Debug)]
pub struct AssemblyInput<'a> {
    /// The problem at its current state.
    pub problem: BaProblem<'a>,
    /// The poses that are free; [`HessianAssembly::cost`] does not use it.
    pub window: PoseWindow,
    /// Residual mode and mask thresholds.
    pub residual: &'a ResidualParams,
    /// Patch column of each edge of `problem`.
    pub columns: &'a PatchColumns,
    /// The parallelism the implementation may use on the CPU.
    pub par: Par,
}

/// A way of building the normal equations of a bundle-adjustment problem.
pub trait HessianAssembly {
    /// Linearises every edge of `input.problem` at its current state and writes the normal equations into
    /// `out` (which the implementation resets). Only poses in `input.window` are free.
    fn linearize(&mut self, input: &AssemblyInput<'_>, out: &mut NormalEquations) -> Result<()>;

    /// The residual cost of `input.problem` at its current state.
    fn cost(&mut self, input: &AssemblyInput<'_>) -> Result<CostSummary>;

    /// Linearises like [`HessianAssembly::linearize`] and eliminates the inverse ranges on the backend's own
    /// device (docs/pipeline.md §8.4) with depth damping `depth_damping`, writing the undamped reduced pose system, the
    /// cost and the valid-edge count into `out` and keeping `E`, `C`, `u` for
    /// [`HessianAssembly::back_substitute`]. Returns `Ok(false)` without touching `out` when the backend does
    /// not reduce itself: then the adjuster linearises with [`HessianAssembly::linearize`] and reduces on the
    /// CPU ([`ReducedSystem::reduce`]). This is the default.
    fn reduce(
        &mut self,
        input: &AssemblyInput<'_>,
        depth_damping: f64,
        out: &mut ReducedSystem,
    ) -> Result<bool> {
        let _ = (input, depth_damping, out);
        Ok(false)
    }

    /// Called only after [`HessianAssembly::reduce`] returned `Ok(true)`: back-substitutes the pose step
    /// `step_poses` (`6N_p`, the solution of the damped reduced system) for the inverse-range step
    /// `Δd = Q (u − Eᵀ Δξ)` and retracts, in place, the free poses (`T ← exp(Δξ) T`) and the inverse ranges of
    /// the patch columns with the clamps of `params` (docs/pipeline.md §8.5, as [`super::retract`] does). Returns
    /// `Ok(false)`, changing nothing, when an inverse-range step is not finite. The default, for backends that
    /// do not reduce, reports the misuse as an error.
    fn back_substitute(
        &mut self,
        step_poses: &[f64],
        params: &BaParams,
        columns: &PatchColumns,
        poses: &mut [Se3],
        patches: &mut [Patch],
    ) -> Result<bool> {
        let _ = (step_poses, params, columns, poses, patches);
        Err(Error::Backend {
            backend: "assembly",
            source: "back_substitute needs a reduction on the device (reduce returned false)".into(),
        })
    }
}

/// Edges per work unit. Fixed, so that the summation order, and therefore the result, does not depend on the
/// number of threads.
const EDGE_CHUNK: usize = 2048;

/// Per-edge terms of the columns of `E`, `C` and `u`: `E` rows of the (at most two) free poses, `C`, `u`.
type EdgeTerms = [f64; 14];

/// Partial sums of one chunk of edges.
#[derive(Clone, Debug, Default)]
struct ChunkSums {
    b: Vec<f64>,
    v: Vec<f64>,
    cost: f64,
    valid: usize,
}

/// The reference CPU assembly.
///
/// Edges are processed in fixed chunks (in parallel under [`Par::Rayon`]); each chunk sums its own `B`
/// (upper triangle only), `v` and cost, and writes its edges' `E`, `C`, `u` terms, which are then added into
/// their columns in edge order. The result is deterministic and the same for every thread count. A self-edge
/// (`i = j`) adds its two pose Jacobians as one, which equals the four block terms of the reference.
#[derive(Clone, Debug, Default)]
pub struct CpuAssembly {
    poses: Vec<(Matrix3<f64>, Vector3<f64>)>,
    /// `G_ij` of every frame pair `(i, j)` an edge joins, at `i · poses + j` (other entries are stale): the
    /// tracker's edges join a few hundred pairs.
    relatives: Vec<RelativePose>,
    /// Which entries of `relatives` the edges use.
    pairs: Vec<bool>,
    bearings: Vec<Vector3<f64>>,
    chunks: Vec<ChunkSums>,
    terms: Vec<EdgeTerms>,
    costs: Vec<CostSummary>,
}

impl CpuAssembly {
    /// A new assembly with empty scratch buffers.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    fn prepare(&mut self, problem: &BaProblem<'_>, columns: &PatchColumns) {
        self.poses.clear();
        self.poses
            .extend(problem.poses.iter().map(|t| (t.rotation_matrix(), t.translation)));
        let n = self.poses.len();
        self.pairs.clear();
        self.pairs.resize(n * n, false);
        for edge in problem.edges {
            self.pairs[edge.source as usize * n + edge.target as usize] = true;
        }
        let unset = RelativePose {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        };
        self.relatives.resize(n * n, unset);
        for pair in (0..n * n).filter(|&pair| self.pairs[pair]) {
            self.relatives[pair] = RelativePose::between(&self.poses[pair / n], &self.poses[pair % n]);
        }
        self.bearings.clear();
        self.bearings.extend(columns.patches.iter().map(|&k| {
            let patch = &problem.patches[k as usize];
            problem.intrinsics.pixel_to_bearing(patch.x, patch.y)
        }));
    }

    /// `G_ij` of `edge`, from [`CpuAssembly::prepare`].
    #[inline]
    fn relative(&self, edge: &super::Edge) -> &RelativePose {
        &self.relatives[edge.source as usize * self.poses.len() + edge.target as usize]
    }
}

/// Free-pose slots of an edge's source and target. A self-edge with a free pose is reported once, as source.
fn slots(window: PoseWindow, edge: &super::Edge) -> (Option<usize>, Option<usize>) {
    let fi = window.free_index(edge.source as usize);
    let fj = window.free_index(edge.target as usize);
    if fi.is_some() && fi == fj {
        (fi, None)
    } else {
        (fi, fj)
    }
}

/// Adds `w · aᵀ b` to the 6×6 block at `(row, col)` of the column-major `n × n` matrix `m`, upper triangle
/// only when the block is on the diagonal.
#[inline(always)]
fn add_block(
    m: &mut [f64],
    n: usize,
    row: usize,
    col: usize,
    a: &[[f64; 6]; 2],
    b: &[[f64; 6]; 2],
    w: [f64; 2],
) {
    let diagonal = row == col;
    for c in 0..6 {
        let column = &mut m[(col + c) * n + row..(col + c) * n + row + 6];
        let (b0, b1) = (w[0] * b[0][c], w[1] * b[1][c]);
        let rows = if diagonal { c + 1 } else { 6 };
        for r in 0..rows {
            column[r] += a[0][r] * b0 + a[1][r] * b1;
        }
    }
}

#[inline(always)]
fn rows_of(j: &super::residual::PoseJacobian) -> [[f64; 6]; 2] {
    let mut out = [[0.0; 6]; 2];
    for c in 0..6 {
        out[0][c] = j[(0, c)];
        out[1][c] = j[(1, c)];
    }
    out
}

/// Runs `f` on every `(chunk index, item)` pair, in parallel under `Par::Rayon`.
fn for_each_chunk<T: Send>(par: Par, items: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
    match par {
        Par::Seq => items.iter_mut().enumerate().for_each(|(c, item)| f(c, item)),
        Par::Rayon(_) => items.par_iter_mut().enumerate().for_each(|(c, item)| f(c, item)),
    }
}

impl CpuAssembly {
    /// Linearises the edges of chunk `chunk`, summing into `sums` and writing `terms` (one per edge).
    fn linearize_chunk(
        &self,
        input: &AssemblyInput<'_>,
        chunk: usize,
        sums: &mut ChunkSums,
        terms: &mut [EdgeTerms],
    ) {
        let AssemblyInput {
            problem,
            window,
            residual,
            columns,
            ..
        } = *input;
        let problem = &problem;
        let n = 6 * window.len();
        sums.b.clear();
        sums.b.resize(n * n, 0.0);
        sums.v.clear();
        sums.v.resize(n, 0.0);
        sums.cost = 0.0;
        sums.valid = 0;
        let first = chunk * EDGE_CHUNK;
        for (offset, term) in terms.iter_mut().enumerate() {
            let index = first + offset;
            let edge = &problem.edges[index];
            *term = [0.0; 14];
            let column = columns.of_edge[index] as usize;
            let relative = self.relative(edge);
            let d = problem.patches[edge.patch as usize].inverse_range;
            let lin = linearize_edge(
                &problem.intrinsics,
                relative,
                &self.bearings[column],
                d,
                problem.targets[index],
                residual,
            );
            if !lin.valid {
                continue;
            }
            let w = problem.weights[index];
            let r = lin.residual;
            sums.cost += w[0] * r[0] * r[0] + w[1] * r[1] * r[1];
            sums.valid += 1;

            let jd = lin.inverse_range;
            term[12] = w[0] * jd[0] * jd[0] + w[1] * jd[1] * jd[1];
            term[13] = w[0] * r[0] * jd[0] + w[1] * r[1] * jd[1];

            let (fi, fj) = slots(window, edge);
            let mut ji = rows_of(&lin.source);
            let jj = rows_of(&lin.target);
            if fi.is_some() && fj.is_none() && window.free_index(edge.target as usize) == fi {
                // A self-edge moves source and target together: its Jacobian is the sum of the two.
                for a in 0..2 {
                    for c in 0..6 {
                        ji[a][c] += jj[a][c];
                    }
                }
            }
            for (half, (slot, jac)) in [(fi, &ji), (fj, &jj)].into_iter().enumerate() {
                let Some(p) = slot else { continue };
                for c in 0..6 {
                    sums.v[6 * p + c] += w[0] * r[0] * jac[0][c] + w[1] * r[1] * jac[1][c];
                    term[6 * half + c] = w[0] * jd[0] * jac[0][c] + w[1] * jd[1] * jac[1][c];
                }
                add_block(&mut sums.b, n, 6 * p, 6 * p, jac, jac, w);
            }
            if let (Some(pi), Some(pj)) = (fi, fj) {
                // Upper triangle: the block whose row index is the smaller one.
                if pi < pj {
                    add_block(&mut sums.b, n, 6 * pi, 6 * pj, &ji, &jj, w);
                } else {
                    add_block(&mut sums.b, n, 6 * pj, 6 * pi, &jj, &ji, w);
                }
            }
        }
    }
}

impl HessianAssembly for CpuAssembly {
    fn linearize(&mut self, input: &AssemblyInput<'_>, out: &mut NormalEquations) -> Result<()> {
        let AssemblyInput {
            problem,
            window,
            columns,
            par,
            ..
        } = *input;
        let problem = &problem;
        let edges = problem.edges.len();
        out.reset(window.len(), columns.len());
        let n = out.pose_dim();
        self.prepare(problem, columns);
        let chunk_count = edges.div_ceil(EDGE_CHUNK);
        if self.chunks.len() < chunk_count {
            self.chunks.resize_with(chunk_count, ChunkSums::default);
        }
        self.terms.resize(edges, [0.0; 14]);

        let mut chunks = std::mem::take(&mut self.chunks);
        let mut terms = std::mem::take(&mut self.terms);
        {
            let this = &*self;
            let pairs = chunks[..chunk_count].iter_mut().zip(terms.chunks_mut(EDGE_CHUNK));
            match par {
                Par::Seq => pairs.enumerate().for_each(|(c, (sums, t))| {
                    this.linearize_chunk(input, c, sums, t);
                }),
                Par::Rayon(_) => chunks[..chunk_count]
                    .par_iter_mut()
                    .zip(terms.par_chunks_mut(EDGE_CHUNK))
                    .enumerate()
                    .for_each(|(c, (sums, t))| {
                        this.linearize_chunk(input, c, sums, t);
                    }),
            }
        }

        for sums in &chunks[..chunk_count] {
            for (acc, value) in out.b.iter_mut().zip(&sums.b) {
                *acc += value;
            }
            for (acc, value) in out.v.iter_mut().zip(&sums.v) {
                *acc += value;
            }
            out.cost += sums.cost;
            out.valid_edges += sums.valid;
        }
        for (index, (edge, term)) in problem.edges.iter().zip(&terms).enumerate() {
            let column = columns.of_edge[index] as usize;
            out.c[column] += term[12];
            out.u[column] += term[13];
            let e_column = &mut out.e[column * n..(column + 1) * n];
            let (fi, fj) = slots(window, edge);
            for (half, slot) in [fi, fj].into_iter().enumerate() {
                if let Some(p) = slot {
                    for c in 0..6 {
                        e_column[6 * p + c] += term[6 * half + c];
                    }
                }
            }
        }
        self.chunks = chunks;
        self.terms = terms;

        // Mirror the upper triangle into the lower one.
        for c in 0..n {
            for r in c + 1..n {
                out.b[c * n + r] = out.b[r * n + c];
            }
        }
        Ok(())
    }

    fn cost(&mut self, input: &AssemblyInput<'_>) -> Result<CostSummary> {
        let AssemblyInput {
            problem,
            residual,
            columns,
            par,
            ..
        } = *input;
        let problem = &problem;
        self.prepare(problem, columns);
        let chunk_count = problem.edges.len().div_ceil(EDGE_CHUNK);
        self.costs.clear();
        self.costs.resize(chunk_count, CostSummary::default());
        let mut costs = std::mem::take(&mut self.costs);
        let this = &*self;
        for_each_chunk(par, &mut costs, |chunk, summary| {
            let first = chunk * EDGE_CHUNK;
            let last = (first + EDGE_CHUNK).min(problem.edges.len());
            for index in first..last {
                let edge = &problem.edges[index];
                let relative = this.relative(edge);
                let patch = &problem.patches[edge.patch as usize];
                let point_source = this.bearings[columns.of_edge[index] as usize] / patch.inverse_range;
                let point_target = relative.rotation * point_source + relative.translation;
                let (r, _, valid) = residual_of(
                    &problem.intrinsics,
                    &point_target,
                    problem.targets[index],
                    residual,
                );
                if valid {
                    let w = problem.weights[index];
                    summary.cost += w[0] * r[0] * r[0] + w[1] * r[1] * r[1];
                    summary.valid_edges += 1;
                }
            }
        });
        let total = costs.iter().fold(CostSummary::default(), |acc, c| CostSummary {
            cost: acc.cost + c.cost,
            valid_edges: acc.valid_edges + c.valid_edges,
        });
        self.costs = costs;
        Ok(total)
    }
}
