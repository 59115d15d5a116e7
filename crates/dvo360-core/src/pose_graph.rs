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

use nalgebra::{SMatrix, SVector, UnitQuaternion};

use crate::lie::Sim3;
use crate::{Error, Result};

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
struct Layout {
    /// Vertex of each variable.
    vertex: Vec<usize>,
    /// Variable of each vertex, `None` for a fixed one.
    variable: Vec<Option<usize>>,
    /// First non-zero block column of each block row of `H` (and of its Cholesky factor).
    first: Vec<usize>,
    /// Offset of each block row in the profile storage; one more entry, the total.
    start: Vec<usize>,
}

impl Layout {
    fn new(fixed: &[bool], edges: &[GraphEdge]) -> Self {
        let free: Vec<usize> = (0..fixed.len()).filter(|&v| !fixed[v]).collect();
        let mut local = vec![None; fixed.len()];
        for (k, &v) in free.iter().enumerate() {
            local[v] = Some(k);
        }
        let mut adjacency = vec![Vec::new(); free.len()];
        for e in edges {
            if let (Some(a), Some(b)) = (local[e.from], local[e.to]) {
                adjacency[a].push(b);
                adjacency[b].push(a);
            }
        }
        for neighbours in &mut adjacency {
            neighbours.sort_unstable();
            neighbours.dedup();
        }
        let order = reverse_cuthill_mckee(&adjacency);
        let mut position = vec![0; free.len()];
        for (p, &k) in order.iter().enumerate() {
            position[k] = p;
        }
        let mut variable = vec![None; fixed.len()];
        for (k, &v) in free.iter().enumerate() {
            variable[v] = Some(position[k]);
        }
        let first: Vec<usize> = order
            .iter()
            .enumerate()
            .map(|(p, &k)| adjacency[k].iter().map(|&q| position[q]).fold(p, usize::min))
            .collect();
        let mut start = Vec::with_capacity(first.len() + 1);
        start.push(0);
        for (p, &f) in first.iter().enumerate() {
            start.push(start[p] + p - f + 1);
        }
        Self {
            vertex: order.iter().map(|&k| free[k]).collect(),
            variable,
            first,
            start,
        }
    }

    fn len(&self) -> usize {
        self.vertex.len()
    }

    /// Storage index of block `(p, q)`, `first[p] ≤ q ≤ p`.
    fn block(&self, p: usize, q: usize) -> usize {
        self.start[p] + q - self.first[p]
    }

    /// `S ← S · exp(δ)` on the free vertices.
    fn retract(&self, vertices: &[Sim3], step: &[Vector7]) -> Vec<Sim3> {
        let mut out = vertices.to_vec();
        for (&v, delta) in self.vertex.iter().zip(step) {
            let s = vertices[v] * Sim3::exp(delta);
            out[v] = Sim3::new(
                s.scale,
                UnitQuaternion::new_normalize(s.rotation.into_inner()),
                s.translation,
            );
        }
        out
    }
}

/// Reverse Cuthill–McKee: breadth-first from a far vertex of each component, neighbours by degree, reversed.
/// Returns the local indices in elimination order.
fn reverse_cuthill_mckee(adjacency: &[Vec<usize>]) -> Vec<usize> {
    let n = adjacency.len();
    let mut seeds: Vec<usize> = (0..n).collect();
    seeds.sort_by_key(|&k| adjacency[k].len());
    let mut visited = vec![false; n];
    let mut order = Vec::with_capacity(n);
    let breadth_first = |root: usize, visited: &mut [bool], order: &mut Vec<usize>| {
        let begin = order.len();
        visited[root] = true;
        order.push(root);
        let mut head = begin;
        while head < order.len() {
            let k = order[head];
            head += 1;
            let mut next: Vec<usize> = adjacency[k].iter().copied().filter(|&q| !visited[q]).collect();
            next.sort_by_key(|&q| adjacency[q].len());
            for q in next {
                visited[q] = true;
                order.push(q);
            }
        }
        begin
    };
    for &seed in &seeds {
        if visited[seed] {
            continue;
        }
        // A first sweep finds a vertex far from the seed (the last one reached); the order restarts there.
        let begin = breadth_first(seed, &mut visited, &mut order);
        let root = order.last().copied().unwrap_or(seed);
        for &k in &order[begin..] {
            visited[k] = false;
        }
        order.truncate(begin);
        breadth_first(root, &mut visited, &mut order);
    }
    order.reverse();
    order
}

/// The undamped normal equations `H δ = −g` of the free vertices: the lower block profile of `H` and `g`.
struct NormalEquations<'a> {
    layout: &'a Layout,
    hessian: Vec<Matrix7>,
    gradient: Vec<Vector7>,
}

/// The damped diagonal entry `h + λ max(h, MIN_DIAGONAL)`.
fn damped(h: f64, lambda: f64) -> f64 {
    h + lambda * h.max(MIN_DIAGONAL)
}

impl<'a> NormalEquations<'a> {
    fn assemble(layout: &'a Layout, vertices: &[Sim3], edges: &[GraphEdge]) -> Self {
        let mut hessian = vec![Matrix7::zeros(); layout.start[layout.len()]];
        let mut gradient = vec![Vector7::zeros(); layout.len()];
        for e in edges {
            let (a, b) = (layout.variable[e.from], layout.variable[e.to]);
            if a.is_none() && b.is_none() {
                continue;
            }
            let lin = linearize(e, vertices);
            let information = e.information.diagonal();
            let weighted = information.component_mul(&lin.residual);
            let (_, slope) = e.kernel.eval(lin.residual.dot(&weighted));
            let w = Matrix7::from_diagonal(&(information * slope));
            for (var, jac) in [(a, &lin.from), (b, &lin.to)] {
                if let Some(p) = var {
                    hessian[layout.block(p, p)] += jac.transpose() * w * jac;
                    gradient[p] += jac.transpose() * (weighted * slope);
                }
            }
            if let (Some(p), Some(q)) = (a, b) {
                let (row, column, jr, jc) = if p > q {
                    (p, q, &lin.from, &lin.to)
                } else {
                    (q, p, &lin.to, &lin.from)
                };
                hessian[layout.block(row, column)] += jr.transpose() * w * jc;
            }
        }
        Self {
            layout,
            hessian,
            gradient,
        }
    }

    fn gradient_max(&self) -> f64 {
        self.gradient.iter().map(|g| g.amax()).fold(0.0, f64::max)
    }

    /// Solves `(H + λ D) δ = −g` by the block profile Cholesky; `None` if the damped `H` is not positive
    /// definite to working precision. `δ` is indexed by variable.
    fn solve(&self, lambda: f64) -> Option<Vec<Vector7>> {
        let layout = self.layout;
        let n = layout.len();
        let mut l = self.hessian.clone();
        for p in 0..n {
            let block = &mut l[layout.block(p, p)];
            for k in 0..7 {
                block[(k, k)] = damped(block[(k, k)], lambda);
            }
        }
        // Row by row: L_pq = (H_pq − Σ_k L_pk L_qkᵀ) L_qq⁻ᵀ, then L_pp = chol(H_pp − Σ_k L_pk L_pkᵀ).
        for p in 0..n {
            let fp = layout.first[p];
            for q in fp..p {
                let mut a = l[layout.block(p, q)];
                for k in fp.max(layout.first[q])..q {
                    a -= l[layout.block(p, k)] * l[layout.block(q, k)].transpose();
                }
                let solved = l[layout.block(q, q)].solve_lower_triangular(&a.transpose())?;
                l[layout.block(p, q)] = solved.transpose();
            }
            let mut d = l[layout.block(p, p)];
            for k in fp..p {
                let b = l[layout.block(p, k)];
                d -= b * b.transpose();
            }
            l[layout.block(p, p)] = d.cholesky()?.unpack();
        }
        // L y = −g, then Lᵀ δ = y.
        let mut x: Vec<Vector7> = self.gradient.iter().map(|g| -g).collect();
        for p in 0..n {
            let mut y = x[p];
            for q in layout.first[p]..p {
                y -= l[layout.block(p, q)] * x[q];
            }
            x[p] = l[layout.block(p, p)].solve_lower_triangular(&y)?;
        }
        for p in (0..n).rev() {
            let xp = l[layout.block(p, p)].tr_solve_lower_triangular(&x[p])?;
            x[p] = xp;
            for q in layout.first[p]..p {
                x[q] -= l[layout.block(p, q)].transpose() * xp;
            }
        }
        x.iter().all(|v| v.iter().all(|c| c.is_finite())).then_some(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{random_se3, rng};
    use nalgebra::{DMatrix, DVector, Vector3};
    use rand::RngExt;

    fn random_tangent(rng: &mut impl RngExt, scale: f64) -> Vector7 {
        Vector7::from_fn(|_, _| rng.random_range(-scale..scale))
    }

    fn random_sim3(rng: &mut impl RngExt) -> Sim3 {
        let t = random_se3(rng, 3.0, 2.0);
        Sim3::new(rng.random_range(0.5..2.0), t.rotation, t.translation)
    }

    fn distance(a: &Sim3, b: &Sim3) -> f64 {
        (a.matrix() - b.matrix()).norm()
    }

    /// `r_ij` as a function of the right perturbations of `i` and `j`.
    fn perturbed_residual(edge: &GraphEdge, si: &Sim3, sj: &Sim3, di: &Vector7, dj: &Vector7) -> Vector7 {
        let vertices = [*si * Sim3::exp(di), *sj * Sim3::exp(dj)];
        GraphEdge {
            from: 0,
            to: 1,
            ..*edge
        }
        .residual(&vertices)
    }

    /// Each analytic Jacobian block against central differences at residuals of norm 0.05–0.3.
    ///
    /// Tolerance: `2e-6 (1 + ‖J‖)` for the differences (step 1e-5) plus the truncation of the `J_r⁻¹`
    /// series, `‖ad r‖⁴ / 360` (twice the leading `‖ad r‖⁴ / 720`; the ad³ term of the series is zero, so
    /// the error is fourth order, tighter than a `‖r‖³` scaling), times `‖Adj(S_j⁻¹ S_i)‖` for the `i`
    /// block (Frobenius norms). Dropping the quadratic term or flipping the sign of the linear one exceeds
    /// it. Measured: the largest error is 1.2e-4 ‖ad r‖⁴ (the bound allows 1/360 = 2.8e-3).
    #[test]
    fn jacobians_match_central_differences() {
        let mut rng = rng(60);
        let h = 1e-5;
        let mut worst_ratio: f64 = 0.0;
        for trial in 0..60 {
            let si = random_sim3(&mut rng);
            let z = random_sim3(&mut rng);
            let norm = 0.05 + 0.25 * (trial as f64 / 59.0);
            let r0 = random_tangent(&mut rng, 1.0).normalize() * norm;
            let sj = si * z * Sim3::exp(&r0);
            let edge = GraphEdge::new(0, 1, z);
            let lin = linearize(&edge, &[si, sj]);
            assert!((lin.residual - r0).norm() < 1e-9);
            let ad4 = Sim3::ad(&lin.residual).norm().powi(4);
            let zero = Vector7::zeros();
            let mut fd_from = Matrix7::zeros();
            let mut fd_to = Matrix7::zeros();
            for k in 0..7 {
                let e = Vector7::from_fn(|i, _| if i == k { h } else { 0.0 });
                fd_from.set_column(
                    k,
                    &((perturbed_residual(&edge, &si, &sj, &e, &zero)
                        - perturbed_residual(&edge, &si, &sj, &-e, &zero))
                        / (2.0 * h)),
                );
                fd_to.set_column(
                    k,
                    &((perturbed_residual(&edge, &si, &sj, &zero, &e)
                        - perturbed_residual(&edge, &si, &sj, &zero, &-e))
                        / (2.0 * h)),
                );
            }
            let adj = (sj.inverse() * si).adjoint().norm();
            for (analytic, fd, factor) in [(lin.from, fd_from, adj), (lin.to, fd_to, 1.0)] {
                let error = (analytic - fd).amax();
                let tolerance = 2e-6 * (1.0 + fd.norm()) + ad4 / 360.0 * factor;
                assert!(
                    error < tolerance,
                    "trial {trial}: ‖r‖ = {norm:.3}, error {error:.3e} > tolerance {tolerance:.3e}"
                );
                worst_ratio = worst_ratio.max(error / (ad4 * factor));
            }
        }
        // The measured truncation error per ‖ad r‖⁴, below the bound's 1/360.
        assert!(
            worst_ratio < 1.0 / 360.0,
            "worst error / ‖ad r‖⁴ = {worst_ratio:.3e}"
        );
    }

    /// A small random graph: a chain plus loop edges, residuals of a few tenths, mixed kernels and
    /// information.
    fn random_graph(rng: &mut impl RngExt, n: usize) -> PoseGraph {
        let truth: Vec<Sim3> = (0..n).map(|_| random_sim3(rng)).collect();
        let noisy = truth
            .iter()
            .map(|s| *s * Sim3::exp(&random_tangent(rng, 0.1)))
            .collect();
        let mut graph = PoseGraph::new(noisy).unwrap();
        graph.fix(0).unwrap();
        let mut pairs: Vec<(usize, usize)> = (0..n - 1).map(|i| (i, i + 1)).collect();
        pairs.extend([(0, n - 1), (2, n - 2), (n / 2, 1)]);
        for (k, (i, j)) in pairs.into_iter().enumerate() {
            let measurement = truth[i].inverse() * truth[j] * Sim3::exp(&random_tangent(rng, 0.05));
            let information = if k % 2 == 0 {
                Information::Scalar(rng.random_range(0.5..3.0))
            } else {
                Information::Diagonal(Vector7::from_fn(|_, _| rng.random_range(0.2..5.0)))
            };
            let kernel = match k % 3 {
                0 => Kernel::None,
                1 => Kernel::Huber { width: 0.1 },
                _ => Kernel::Cauchy { width: 0.2 },
            };
            graph
                .add_edge(GraphEdge {
                    from: i,
                    to: j,
                    measurement,
                    information,
                    kernel,
                })
                .unwrap();
        }
        graph
    }

    /// The assembled gradient `g = Σ Jᵀ ρ' Λ r` is the derivative of the cost `½ Σ ρ(rᵀ Λ r)` (kernels
    /// included), to the `O(‖ad r‖⁴)` accuracy of the Jacobians: relative tolerance 1e-3.
    #[test]
    fn gradient_matches_cost_differences() {
        let mut rng = rng(61);
        let graph = random_graph(&mut rng, 7);
        let layout = Layout::new(&graph.fixed, &graph.edges);
        let system = NormalEquations::assemble(&layout, &graph.vertices, &graph.edges);
        let h = 1e-6;
        for p in 0..layout.len() {
            let mut fd = Vector7::zeros();
            for k in 0..7 {
                let mut step = vec![Vector7::zeros(); layout.len()];
                step[p][k] = h;
                let plus = total_cost(&layout.retract(&graph.vertices, &step), &graph.edges);
                step[p][k] = -h;
                let minus = total_cost(&layout.retract(&graph.vertices, &step), &graph.edges);
                fd[k] = (plus - minus) / (2.0 * h);
            }
            let error = (system.gradient[p] - fd).norm();
            assert!(
                error < 1e-3 * fd.norm() + 1e-7,
                "variable {p}: {error:.3e} vs ‖g‖ {:.3e}",
                fd.norm()
            );
        }
    }

    #[test]
    fn a_graph_of_its_own_ground_truth_does_not_move() {
        let mut rng = rng(62);
        let n = 12;
        let truth: Vec<Sim3> = (0..n).map(|_| random_sim3(&mut rng)).collect();
        let mut graph = PoseGraph::new(truth.clone()).unwrap();
        graph.fix(3).unwrap();
        for (i, j) in (0..n - 1).map(|i| (i, i + 1)).chain([(n - 1, 0), (2, 9), (5, 1)]) {
            let mut edge = GraphEdge::new(i, j, truth[i].inverse() * truth[j]);
            edge.kernel = Kernel::Cauchy { width: 0.1 };
            edge.information = Information::Diagonal(Vector7::from_fn(|k, _| 1.0 + k as f64));
            graph.add_edge(edge).unwrap();
        }
        assert!(graph.cost() < 1e-20, "cost {}", graph.cost());
        let report = graph.optimize(&PoseGraphParams::default()).unwrap();
        assert!(report.converged, "{report:?}");
        assert!(report.final_cost < 1e-20, "{report:?}");
        for (s, t) in graph.vertices().iter().zip(&truth) {
            assert!(distance(s, t) < 1e-10, "moved by {}", distance(s, t));
        }
        assert!(graph.residual_norms().iter().all(|&r| r < 1e-10));
    }

    /// Ground truth on a circle, heading along the path (rotation about the vertical `z`).
    fn circle(n: usize, radius: f64) -> Vec<Sim3> {
        (0..n)
            .map(|k| {
                let theta = std::f64::consts::TAU * k as f64 / n as f64;
                Sim3::new(
                    1.0,
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta + std::f64::consts::FRAC_PI_2),
                    Vector3::new(radius * theta.cos(), radius * theta.sin(), 0.0),
                )
            })
            .collect()
    }

    fn mean_position_error(estimate: &[Sim3], truth: &[Sim3]) -> f64 {
        estimate
            .iter()
            .zip(truth)
            .map(|(e, t)| (e.translation - t.translation).norm())
            .sum::<f64>()
            / truth.len() as f64
    }

    /// The drifting loop: 40 keyframes on a circle of radius 4 m; each odometry edge biased by 0.5° of yaw
    /// and +1.5 % of scale, plus uniform noise of ±0.002 per tangent component; the initial vertices chain
    /// the biased odometry from the fixed vertex 0 at its truth; one exact loop edge (39 → 0) of weight 100.
    /// Returns the graph, the truth and the loop edge's index.
    fn drifting_loop(seed: u64) -> (PoseGraph, Vec<Sim3>, usize) {
        let mut rng = rng(seed);
        let n = 40;
        let truth = circle(n, 4.0);
        let bias = Sim3::new(
            1.015,
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5_f64.to_radians()),
            Vector3::zeros(),
        );
        let odometry: Vec<Sim3> = (0..n - 1)
            .map(|k| truth[k].inverse() * truth[k + 1] * bias * Sim3::exp(&random_tangent(&mut rng, 0.002)))
            .collect();
        let mut initial = vec![truth[0]];
        for z in &odometry {
            let last = initial[initial.len() - 1];
            initial.push(last * *z);
        }
        let mut graph = PoseGraph::new(initial).unwrap();
        graph.fix(0).unwrap();
        for (k, z) in odometry.iter().enumerate() {
            graph.add_edge(GraphEdge::new(k, k + 1, *z)).unwrap();
        }
        let mut closure = GraphEdge::new(n - 1, 0, truth[n - 1].inverse() * truth[0]);
        closure.information = Information::Scalar(100.0);
        graph.add_edge(closure).unwrap();
        (graph, truth, n - 1)
    }

    /// Measured (seed 63): cost 356.6 → 0.0057 in 5 iterations; mean position error 1.639 m before,
    /// 0.0123 m after (ratio 0.0075); scale of the last vertex 1.777 before, 1.0001 after; loop-edge residual
    /// norm 2.67 before, 1.7e-4 after. Bounds: ratio < 1/4, last scale within 5 % of 1, loop residual below
    /// a tenth of its initial value.
    #[test]
    fn a_loop_closure_removes_the_drift() {
        let (mut graph, truth, closure) = drifting_loop(63);
        let before = mean_position_error(graph.vertices(), &truth);
        let scale_before = graph.vertices()[truth.len() - 1].scale;
        let loop_before = graph.residual_norms()[closure];
        let report = graph.optimize(&PoseGraphParams::default()).unwrap();
        let after = mean_position_error(graph.vertices(), &truth);
        let scale_after = graph.vertices()[truth.len() - 1].scale;
        let norms = graph.residual_norms();
        println!(
            "{report:?}\nmean position error {before:.4} m -> {after:.4} m (ratio {:.4}); last scale \
             {scale_before:.4} -> {scale_after:.4}; loop residual {loop_before:.4} -> {:.2e}",
            after / before,
            norms[closure]
        );
        assert!(report.converged, "{report:?}");
        assert!(report.final_cost < report.initial_cost);
        assert!(
            distance(&graph.vertices()[0], &truth[0]) < 1e-15,
            "the fixed vertex moved"
        );
        assert!(after < before / 4.0, "mean position error {before} -> {after}");
        assert!((scale_after - 1.0).abs() < 0.05, "last scale {scale_after}");
        assert!(norms[closure] < 0.1 * loop_before);
    }

    /// Expands the profile of `H` to a dense matrix and solves the damped system by dense Cholesky.
    fn dense_solve(system: &NormalEquations<'_>, lambda: f64) -> Option<Vec<Vector7>> {
        let layout = system.layout;
        let n = layout.len();
        let mut h = DMatrix::zeros(7 * n, 7 * n);
        for p in 0..n {
            for q in layout.first[p]..=p {
                let b = system.hessian[layout.block(p, q)];
                h.fixed_view_mut::<7, 7>(7 * p, 7 * q).copy_from(&b);
                h.fixed_view_mut::<7, 7>(7 * q, 7 * p).copy_from(&b.transpose());
            }
        }
        for k in 0..7 * n {
            h[(k, k)] = damped(h[(k, k)], lambda);
        }
        let g = DVector::from_iterator(7 * n, system.gradient.iter().flat_map(|g| g.iter().copied()));
        let x = h.cholesky()?.solve(&-g);
        Some((0..n).map(|p| x.fixed_rows::<7>(7 * p).into_owned()).collect())
    }

    /// The dense `H` and `g` of a graph, assembled from the edge linearisations in vertex order (fixed
    /// vertices dropped), independently of the profile layout.
    fn dense_system(graph: &PoseGraph) -> (DMatrix<f64>, DVector<f64>, Vec<usize>) {
        let free: Vec<usize> = (0..graph.vertices.len()).filter(|&v| !graph.fixed[v]).collect();
        let index = |v: usize| free.iter().position(|&f| f == v);
        let mut h = DMatrix::zeros(7 * free.len(), 7 * free.len());
        let mut g = DVector::zeros(7 * free.len());
        for e in &graph.edges {
            let lin = linearize(e, &graph.vertices);
            let info = e.information.diagonal();
            let slope = e
                .kernel
                .eval(lin.residual.dot(&info.component_mul(&lin.residual)))
                .1;
            let w = Matrix7::from_diagonal(&(info * slope));
            let blocks = [(index(e.from), lin.from), (index(e.to), lin.to)];
            for &(a, ja) in &blocks {
                let Some(a) = a else { continue };
                let mut ga = g.fixed_rows_mut::<7>(7 * a);
                ga += ja.transpose() * w * lin.residual;
                for &(b, jb) in &blocks {
                    if let Some(b) = b {
                        let mut hab = h.fixed_view_mut::<7, 7>(7 * a, 7 * b);
                        hab += ja.transpose() * w * jb;
                    }
                }
            }
        }
        (h, g, free)
    }

    /// Tolerance: profile and dense steps agree to 1e-10 relative (both are exact Cholesky solves of a
    /// well-conditioned damped system); the assembled blocks to 1e-12 relative.
    #[test]
    fn profile_and_dense_solves_agree() {
        let mut rng = rng(64);
        let mut graph = random_graph(&mut rng, 9);
        graph.fix(5).unwrap();
        let layout = Layout::new(&graph.fixed, &graph.edges);
        let system = NormalEquations::assemble(&layout, &graph.vertices, &graph.edges);
        // The assembly matches an independent dense one.
        let (h, g, free) = dense_system(&graph);
        for (a, &va) in free.iter().enumerate() {
            let p = layout.variable[va].unwrap();
            assert!((g.fixed_rows::<7>(7 * a) - system.gradient[p]).norm() < 1e-12 * (1.0 + g.norm()));
            for (b, &vb) in free.iter().enumerate() {
                let q = layout.variable[vb].unwrap();
                let expected = h.fixed_view::<7, 7>(7 * a, 7 * b).into_owned();
                let stored = if q <= p {
                    if q >= layout.first[p] {
                        system.hessian[layout.block(p, q)]
                    } else {
                        Matrix7::zeros()
                    }
                } else if p >= layout.first[q] {
                    system.hessian[layout.block(q, p)].transpose()
                } else {
                    Matrix7::zeros()
                };
                assert!(
                    (stored - expected).norm() < 1e-12 * (1.0 + h.norm()),
                    "block ({va}, {vb})"
                );
            }
        }
        for lambda in [1e-8, 1e-3, 1.0] {
            let sparse = system.solve(lambda).unwrap();
            let dense = dense_solve(&system, lambda).unwrap();
            let scale: f64 = dense.iter().map(Vector7::norm_squared).sum::<f64>().sqrt();
            for (s, d) in sparse.iter().zip(&dense) {
                assert!(
                    (s - d).norm() < 1e-10 * scale,
                    "λ = {lambda}: {:.3e}",
                    (s - d).norm()
                );
            }
        }
        // Levenberg–Marquardt with either solver reaches the same minimum.
        let params = PoseGraphParams::default();
        let mut dense_graph = graph.clone();
        let report = graph.optimize(&params).unwrap();
        let dense_report = dense_graph
            .optimize_with(&params, |system: &NormalEquations<'_>, lambda| {
                dense_solve(system, lambda)
            })
            .unwrap();
        assert!(report.converged && dense_report.converged);
        assert!(report.final_cost < report.initial_cost);
        assert!((report.final_cost - dense_report.final_cost).abs() < 1e-12 * report.initial_cost);
        for (s, d) in graph.vertices().iter().zip(dense_graph.vertices()) {
            assert!(distance(s, d) < 1e-7, "{}", distance(s, d));
        }
    }

    /// The profile of a long chain with one loop edge stays narrow under reverse Cuthill–McKee.
    #[test]
    fn the_profile_of_a_loop_is_a_narrow_band() {
        let n = 2000;
        let mut edges: Vec<GraphEdge> = (0..n - 1)
            .map(|i| GraphEdge::new(i, i + 1, Sim3::identity()))
            .collect();
        edges.push(GraphEdge::new(n - 1, 1, Sim3::identity()));
        let mut fixed = vec![false; n];
        fixed[0] = true;
        let layout = Layout::new(&fixed, &edges);
        let blocks = layout.start[layout.len()];
        assert!(blocks <= 3 * (n - 1), "{blocks} blocks for {} variables", n - 1);
        let mut seen = vec![false; n];
        for &v in &layout.vertex {
            assert!(!seen[v] && v != 0);
            seen[v] = true;
        }
    }

    #[test]
    fn bad_inputs_are_clear_errors() {
        let vertices = vec![Sim3::identity(); 3];
        let mut graph = PoseGraph::new(vertices).unwrap();
        let err = graph
            .add_edge(GraphEdge::new(0, 3, Sim3::identity()))
            .unwrap_err();
        assert!(
            matches!(
                err,
                Error::EdgeOutOfRange {
                    edge: 0,
                    field: "to",
                    index: 3,
                    len: 3
                }
            ),
            "{err}"
        );
        let mut nan = Sim3::identity();
        nan.translation.y = f64::NAN;
        let err = graph.add_edge(GraphEdge::new(0, 1, nan)).unwrap_err();
        assert!(matches!(err, Error::NonFinite { index: 0, .. }), "{err}");
        let mut edge = GraphEdge::new(0, 1, Sim3::identity());
        edge.kernel = Kernel::Cauchy { width: 0.0 };
        assert!(matches!(
            graph.add_edge(edge).unwrap_err(),
            Error::InvalidPoseGraphInput { .. }
        ));
        edge.kernel = Kernel::None;
        edge.information = Information::Scalar(-1.0);
        assert!(matches!(
            graph.add_edge(edge).unwrap_err(),
            Error::InvalidPoseGraphInput { .. }
        ));
        assert!(matches!(
            graph
                .add_edge(GraphEdge::new(1, 1, Sim3::identity()))
                .unwrap_err(),
            Error::InvalidPoseGraphInput { .. }
        ));
        assert!(graph.edges().is_empty(), "a rejected edge was kept");
        graph.add_edge(GraphEdge::new(0, 1, Sim3::identity())).unwrap();
        let err = graph.optimize(&PoseGraphParams::default()).unwrap_err();
        assert!(matches!(err, Error::NoFixedVertex { vertices: 3 }), "{err}");
        assert!(err.to_string().contains("no fixed vertex"));
        assert!(matches!(
            graph.fix(7).unwrap_err(),
            Error::VertexOutOfRange { index: 7, len: 3 }
        ));
        graph.fix(0).unwrap();
        let params = PoseGraphParams {
            lambda_factor: 1.0,
            ..PoseGraphParams::default()
        };
        assert!(matches!(
            graph.optimize(&params).unwrap_err(),
            Error::InvalidOption { .. }
        ));
        let mut bad = Sim3::identity();
        bad.scale = 0.0;
        assert!(matches!(
            PoseGraph::new(vec![bad]).unwrap_err(),
            Error::InvalidPoseGraphInput { .. }
        ));
    }
}
