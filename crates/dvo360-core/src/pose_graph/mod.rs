//! Sim(3) pose-graph optimisation: corrects the drift of a monocular trajectory (position, rotation and
//! scale) from loop closures.
//!
//! # Problem
//!
//! Vertices are keyframe poses `S_k` (`world_from_cam` similarities, [`Sim3`]). An edge `(i, j, Z_ij)`
//! measures `S_i⁻¹ S_j` (`cam_i_from_cam_j`, whose scale is the scale of `j`'s units relative to `i`'s).
//! Its residual is
//!
//! `r_ij = log(Z_ij⁻¹ · S_i⁻¹ · S_j) ∈ R⁷`, tangent order `(τ, ω, σ)` as in [`crate::lie`],
//!
//! and the cost minimised is `F = ½ Σ_ij ρ_ij(r_ijᵀ Λ_ij r_ij)`, with a per-edge [`Information`] `Λ_ij` (a
//! scalar weight or a diagonal in `(τ, ω, σ)`, so that scale and rotation can be weighed differently) and
//! a per-edge robust [`Kernel`] `ρ_ij`. Vertices marked fixed ([`PoseGraph::fix`]) are held; at least one
//! must be, because `F` is invariant to a similarity applied to the whole graph.
//!
//! # Retraction and Jacobians
//!
//! Unlike the odometry (left retraction), the pose graph perturbs on the **right**: `S ← S · exp(δ)`, so a
//! step is expressed in each keyframe's own frame. With `E = Z⁻¹ S_i⁻¹ S_j` and `r = log E`,
//!
//! - `∂r/∂δ_j = J_r⁻¹(r)`, from `log(E exp(δ)) ≈ r + J_r⁻¹(r) δ`;
//! - `∂r/∂δ_i = −J_r⁻¹(r) · Adj(S_j⁻¹ S_i)`, from `exp(−δ) S_i⁻¹ S_j = S_i⁻¹ S_j · exp(−Adj(S_j⁻¹ S_i) δ)`.
//!
//! `J_r⁻¹(r) = Σ_k B_k (−ad r)^k / k! = I + ½ ad(r) + (1/12) ad(r)² − (1/720) ad(r)⁴ + …` (Bernoulli
//! numbers, [`Sim3::ad`] the algebra's adjoint) is truncated after the quadratic term. As `B_3 = 0`, the
//! truncation error is `O(‖ad r‖⁴)`, about `‖ad r‖⁴ / 720`: of order `10⁻⁴` for `‖r‖ ≤ 0.3`. The cost, which
//! decides whether a step is accepted, is exact; the approximate gradient differs from the true one only at
//! that order, so it slows convergence where residuals are large (inconsistent loops) and moves the minimum
//! found negligibly where they are small.
//!
//! # Solver
//!
//! Levenberg–Marquardt on the normal equations `(H + λ D) δ = −g` of the free vertices, in 7×7 blocks,
//! with robust kernels by iteratively reweighted least squares (`ρ'` scales `Λ`, no second-order term) and
//! Marquardt's damping `D = diag(H)` (floored at `10⁻⁶`, so that an isolated vertex stays solvable). A step
//! is accepted only when the exact cost falls, after which `λ` shrinks by [`PoseGraphParams::lambda_factor`];
//! otherwise `λ` grows by it and the step is solved again.
//!
//! The system is factored by an exact block **profile (skyline) Cholesky**: the free vertices are ordered by
//! reverse Cuthill–McKee, and each block row of the factor is stored from its first non-zero block to the
//! diagonal, which holds all the fill. For the graphs of a trajectory — a chain of odometry edges plus a few
//! loop edges — the profile is a narrow band plus one short row segment per loop, so memory and time grow
//! about linearly with the number of keyframes, and no dense `7n × 7n` matrix is built. (faer's sparse
//! Cholesky needs its `sparse` cargo feature, which the workspace does not enable.)
//!
//! [`Sim3`]: crate::lie::Sim3
//! [`Sim3::ad`]: crate::lie::Sim3::ad
//! [`Information`]: crate::pose_graph::Information
//! [`Kernel`]: crate::pose_graph::Kernel
//! [`PoseGraph::fix`]: crate::pose_graph::PoseGraph::fix
//! [`PoseGraphParams::lambda_factor`]: crate::pose_graph::PoseGraphParams::lambda_factor

use nalgebra::{SMatrix, SVector};

use crate::lie::Sim3;
use crate::{Error, Result};
use system::{Layout, NormalEquations};

type Vector7 = SVector<f64, 7>;
type Matrix7 = SMatrix<f64, 7, 7>;

/// Floor of the Marquardt damping `D = diag(H)`, so that vertices with no information stay solvable.
const MIN_DIAGONAL: f64 = 1e-6;
/// `λ` never shrinks below this.
const MIN_LAMBDA: f64 = 1e-12;

/// The information (inverse covariance) `Λ` of an edge residual `(τ, ω, σ)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Information {
    /// `w I`: one weight `w ≥ 0` for all seven components.
    Scalar(f64),
    /// `diag(λ)`, entries `≥ 0` in the tangent order `(τ, ω, σ)`.
    Diagonal(SVector<f64, 7>),
}

impl Default for Information {
    fn default() -> Self {
        Self::Scalar(1.0)
    }
}

impl Information {
    fn diagonal(&self) -> Vector7 {
        match *self {
            Self::Scalar(w) => Vector7::repeat(w),
            Self::Diagonal(d) => d,
        }
    }
}

/// The robust kernel `ρ` applied to an edge's squared weighted residual `s = rᵀ Λ r`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Kernel {
    /// Least squares, `ρ(s) = s`.
    #[default]
    None,
    /// Huber: `ρ(s) = s` for `s ≤ width²`, else `2 width √s − width²` (quadratic, then linear in `√s`).
    Huber {
        /// Weighted residual norm where the kernel turns linear (`> 0`).
        width: f64,
    },
    /// Cauchy: `ρ(s) = width² ln(1 + s / width²)`.
    Cauchy {
        /// Scale of the weighted residual norm (`> 0`).
        width: f64,
    },
}

impl Kernel {
    /// `(ρ(s), ρ'(s))`.
    fn eval(self, s: f64) -> (f64, f64) {
        match self {
            Self::None => (s, 1.0),
            Self::Huber { width } => {
                if s <= width * width {
                    (s, 1.0)
                } else {
                    let norm = s.sqrt();
                    (2.0 * width * norm - width * width, width / norm)
                }
            }
            Self::Cauchy { width } => {
                let b = width * width;
                (b * (s / b).ln_1p(), 1.0 / (1.0 + s / b))
            }
        }
    }
}

/// An edge: the measured `cam_from_cam` similarity `Z = S_from⁻¹ S_to`, its information and kernel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraphEdge {
    /// Vertex `i`.
    pub from: usize,
    /// Vertex `j` (not `i`).
    pub to: usize,
    /// The measured `S_i⁻¹ S_j`.
    pub measurement: Sim3,
    /// Information of the residual.
    pub information: Information,
    /// Robust kernel.
    pub kernel: Kernel,
}

impl GraphEdge {
    /// An edge of unit information without a robust kernel.
    #[must_use]
    pub fn new(from: usize, to: usize, measurement: Sim3) -> Self {
        Self {
            from,
            to,
            measurement,
            information: Information::default(),
            kernel: Kernel::None,
        }
    }

    /// `r = log(Z⁻¹ S_i⁻¹ S_j)`.
    fn residual(&self, vertices: &[Sim3]) -> Vector7 {
        (self.measurement.inverse() * vertices[self.from].inverse() * vertices[self.to]).log()
    }

    /// `½ ρ(rᵀ Λ r)`.
    fn cost(&self, vertices: &[Sim3]) -> f64 {
        let r = self.residual(vertices);
        0.5 * self
            .kernel
            .eval(r.dot(&self.information.diagonal().component_mul(&r)))
            .0
    }
}

/// Levenberg–Marquardt settings of [`PoseGraph::optimize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGraphParams {
    /// Most linearisations (outer iterations).
    pub max_iterations: usize,
    /// Initial damping `λ` (`> 0`).
    pub initial_lambda: f64,
    /// Factor by which `λ` grows after a rejected step and shrinks after an accepted one (`> 1`).
    pub lambda_factor: f64,
    /// Stop when `λ` would exceed this without a step that lowers the cost.
    pub max_lambda: f64,
    /// Stop after an accepted step that lowers the cost by less than this fraction.
    pub relative_tolerance: f64,
    /// Stop when every entry of the gradient is at most this in magnitude.
    pub gradient_tolerance: f64,
}

impl Default for PoseGraphParams {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            initial_lambda: 1e-4,
            lambda_factor: 10.0,
            max_lambda: 1e10,
            relative_tolerance: 1e-10,
            gradient_tolerance: 1e-12,
        }
    }
}

impl PoseGraphParams {
    fn validate(&self) -> Result<()> {
        let checks = [
            (
                "initial_lambda",
                self.initial_lambda,
                self.initial_lambda > 0.0,
                "finite and > 0",
            ),
            (
                "lambda_factor",
                self.lambda_factor,
                self.lambda_factor > 1.0,
                "finite and > 1",
            ),
            (
                "max_lambda",
                self.max_lambda,
                self.max_lambda >= self.initial_lambda,
                "finite and >= initial_lambda",
            ),
            (
                "relative_tolerance",
                self.relative_tolerance,
                self.relative_tolerance >= 0.0,
                "finite and >= 0",
            ),
            (
                "gradient_tolerance",
                self.gradient_tolerance,
                self.gradient_tolerance >= 0.0,
                "finite and >= 0",
            ),
        ];
        for (option, value, ok, expected) in checks {
            if !(ok && value.is_finite()) {
                return Err(Error::InvalidOption {
                    option,
                    value,
                    expected,
                });
            }
        }
        Ok(())
    }
}

/// Why [`PoseGraph::optimize`] stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// Every gradient entry is within [`PoseGraphParams::gradient_tolerance`] (also: nothing is free).
    Gradient,
    /// An accepted step lowered the cost by less than [`PoseGraphParams::relative_tolerance`].
    RelativeDecrease,
    /// No step lowers the cost up to [`PoseGraphParams::max_lambda`]: a minimum to the cost's precision.
    NoDecrease,
    /// [`PoseGraphParams::max_iterations`] linearisations were done.
    MaxIterations,
}

/// What [`PoseGraph::optimize`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGraphReport {
    /// Cost `½ Σ ρ(rᵀ Λ r)` before.
    pub initial_cost: f64,
    /// Cost after.
    pub final_cost: f64,
    /// Linearisations done.
    pub iterations: usize,
    /// Whether it stopped at a minimum (every [`Termination`] but [`Termination::MaxIterations`]).
    pub converged: bool,
    /// Why it stopped.
    pub termination: Termination,
}

/// A Sim(3) pose graph: vertices, their fixed flags and the edges.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraph {
    vertices: Vec<Sim3>,
    fixed: Vec<bool>,
    edges: Vec<GraphEdge>,
}

fn finite_sim3(s: &Sim3) -> bool {
    s.scale.is_finite()
        && s.rotation.coords.iter().all(|c| c.is_finite())
        && s.translation.iter().all(|c| c.is_finite())
}

impl PoseGraph {
    /// A graph of free vertices (`world_from_cam`) and no edges.
    ///
    /// # Errors
    ///
    /// [`Error::NonFinite`] for a vertex with a non-finite entry, [`Error::InvalidPoseGraphInput`] for a
    /// scale that is not positive.
    pub fn new(vertices: Vec<Sim3>) -> Result<Self> {
        for (index, s) in vertices.iter().enumerate() {
            if !finite_sim3(s) {
                return Err(Error::NonFinite {
                    what: "pose-graph vertex",
                    index,
                });
            }
            if s.scale <= 0.0 {
                return Err(Error::InvalidPoseGraphInput {
                    what: "vertex scale",
                    index,
                    value: s.scale.to_string(),
                    expected: "> 0",
                });
            }
        }
        Ok(Self {
            fixed: vec![false; vertices.len()],
            vertices,
            edges: Vec::new(),
        })
    }

    /// Holds vertex `k` at its current value.
    ///
    /// # Errors
    ///
    /// [`Error::VertexOutOfRange`] if there is no vertex `k`.
    pub fn fix(&mut self, k: usize) -> Result<()> {
        let len = self.fixed.len();
        let flag = self
            .fixed
            .get_mut(k)
            .ok_or(Error::VertexOutOfRange { index: k, len })?;
        *flag = true;
        Ok(())
    }

    /// Whether vertex `k` is fixed (`false` if there is none).
    #[must_use]
    pub fn is_fixed(&self, k: usize) -> bool {
        self.fixed.get(k).copied().unwrap_or(false)
    }

    /// Adds an edge.
    ///
    /// # Errors
    ///
    /// [`Error::EdgeOutOfRange`] for a vertex index that does not exist, [`Error::NonFinite`] for a
    /// non-finite measurement or information, [`Error::InvalidPoseGraphInput`] for an edge from a vertex to
    /// itself, a measurement scale that is not positive, a negative information entry or a kernel width
    /// that is not positive and finite.
    pub fn add_edge(&mut self, edge: GraphEdge) -> Result<()> {
        let index = self.edges.len();
        let len = self.vertices.len();
        for (field, vertex) in [("from", edge.from), ("to", edge.to)] {
            if vertex >= len {
                return Err(Error::EdgeOutOfRange {
                    edge: index,
                    field,
                    index: vertex,
                    len,
                });
            }
        }
        let invalid = |what, value: String, expected| Error::InvalidPoseGraphInput {
            what,
            index,
            value,
            expected,
        };
        if edge.from == edge.to {
            return Err(invalid(
                "edge to",
                edge.to.to_string(),
                "a vertex other than `from`",
            ));
        }
        if !finite_sim3(&edge.measurement) {
            return Err(Error::NonFinite {
                what: "pose-graph edge measurement",
                index,
            });
        }
        if edge.measurement.scale <= 0.0 {
            return Err(invalid(
                "edge measurement scale",
                edge.measurement.scale.to_string(),
                "> 0",
            ));
        }
        let information = edge.information.diagonal();
        if information.iter().any(|w| !w.is_finite()) {
            return Err(Error::NonFinite {
                what: "pose-graph edge information",
                index,
            });
        }
        if let Some(w) = information.iter().find(|w| **w < 0.0) {
            return Err(invalid("edge information", w.to_string(), ">= 0"));
        }
        if let Kernel::Huber { width } | Kernel::Cauchy { width } = edge.kernel
            && !(width > 0.0 && width.is_finite())
        {
            return Err(invalid("edge kernel width", width.to_string(), "finite and > 0"));
        }
        self.edges.push(edge);
        Ok(())
    }

    /// The vertices (`world_from_cam`), optimised after [`Self::optimize`].
    #[must_use]
    pub fn vertices(&self) -> &[Sim3] {
        &self.vertices
    }

    /// The edges, in the order added.
    #[must_use]
    pub fn edges(&self) -> &[GraphEdge] {
        &self.edges
    }

    /// The cost `½ Σ ρ(rᵀ Λ r)` at the current vertices.
    #[must_use]
    pub fn cost(&self) -> f64 {
        total_cost(&self.vertices, &self.edges)
    }

    /// The residual `log(Z⁻¹ S_i⁻¹ S_j)` of edge `edge` at the current vertices (`None` if there is none).
    #[must_use]
    pub fn residual(&self, edge: usize) -> Option<SVector<f64, 7>> {
        self.edges.get(edge).map(|e| e.residual(&self.vertices))
    }

    /// The unweighted residual norm `‖r‖` of each edge, in edge order: a loop edge whose norm stays large
    /// after [`Self::optimize`] is inconsistent with the rest of the graph.
    #[must_use]
    pub fn residual_norms(&self) -> Vec<f64> {
        self.edges
            .iter()
            .map(|e| e.residual(&self.vertices).norm())
            .collect()
    }

    /// Minimises the cost over the free vertices by Levenberg–Marquardt (see the [module docs](self)).
    ///
    /// # Errors
    ///
    /// [`Error::NoFixedVertex`] if no vertex is fixed, [`Error::InvalidOption`] for a setting out of range.
    pub fn optimize(&mut self, params: &PoseGraphParams) -> Result<PoseGraphReport> {
        self.optimize_with(params, |system: &NormalEquations<'_>, lambda| {
            system.solve(lambda)
        })
    }

    /// [`Self::optimize`] with the linear solver `solve(system, λ)` (tests compare it with a dense solve).
    fn optimize_with(
        &mut self,
        params: &PoseGraphParams,
        solve: impl Fn(&NormalEquations<'_>, f64) -> Option<Vec<Vector7>>,
    ) -> Result<PoseGraphReport> {
        params.validate()?;
        if !self.fixed.iter().any(|&f| f) {
            return Err(Error::NoFixedVertex {
                vertices: self.vertices.len(),
            });
        }
        let layout = Layout::new(&self.fixed, &self.edges);
        let initial_cost = self.cost();
        let mut cost = initial_cost;
        let mut lambda = params.initial_lambda;
        let mut iterations = 0;
        let termination = loop {
            let system = NormalEquations::assemble(&layout, &self.vertices, &self.edges);
            if system.gradient_max() <= params.gradient_tolerance {
                break Termination::Gradient;
            }
            if iterations == params.max_iterations {
                break Termination::MaxIterations;
            }
            iterations += 1;
            let accepted = loop {
                if let Some(step) = solve(&system, lambda) {
                    let candidate = layout.retract(&self.vertices, &step);
                    let candidate_cost = total_cost(&candidate, &self.edges);
                    if candidate_cost < cost {
                        lambda = (lambda / params.lambda_factor).max(MIN_LAMBDA);
                        break Some((candidate, candidate_cost));
                    }
                }
                lambda *= params.lambda_factor;
                if lambda > params.max_lambda {
                    break None;
                }
            };
            let Some((candidate, candidate_cost)) = accepted else {
                break Termination::NoDecrease;
            };
            self.vertices = candidate;
            let decrease = (cost - candidate_cost) / cost;
            cost = candidate_cost;
            if decrease < params.relative_tolerance {
                break Termination::RelativeDecrease;
            }
        };
        Ok(PoseGraphReport {
            initial_cost,
            final_cost: cost,
            iterations,
            converged: termination != Termination::MaxIterations,
            termination,
        })
    }
}

fn total_cost(vertices: &[Sim3], edges: &[GraphEdge]) -> f64 {
    edges.iter().map(|e| e.cost(vertices)).sum()
}

/// `I + ½ ad(r) + (1/12) ad(r)²`, the right Jacobian inverse of Sim(3) up to `O(‖ad r‖⁴)`.
fn right_jacobian_inverse(r: &Vector7) -> Matrix7 {
    let ad = Sim3::ad(r);
    Matrix7::identity() + ad * 0.5 + ad * ad / 12.0
}

/// An edge's residual and its Jacobians with respect to the right perturbations of `from` and `to`.
struct Linearization {
    residual: Vector7,
    from: Matrix7,
    to: Matrix7,
}

fn linearize(edge: &GraphEdge, vertices: &[Sim3]) -> Linearization {
    let relative = vertices[edge.from].inverse() * vertices[edge.to];
    let residual = (edge.measurement.inverse() * relative).log();
    let to = right_jacobian_inverse(&residual);
    Linearization {
        residual,
        from: -to * relative.inverse().adjoint(),
        to,
    }
}

/// The free vertices in elimination order and the block profile of the factor.
mod system;
#[cfg(test)]
mod tests;
