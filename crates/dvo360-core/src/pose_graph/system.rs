//! The normal equations of the free vertices in 7×7 blocks: their profile (skyline) layout after a reverse
//! Cuthill–McKee ordering, assembly, and the exact block Cholesky that solves a damped step.

use nalgebra::UnitQuaternion;

use super::{GraphEdge, MIN_DIAGONAL, Matrix7, Vector7, linearize};
use crate::lie::Sim3;

pub(super) struct Layout {
    /// Vertex of each variable.
    pub(super) vertex: Vec<usize>,
    /// Variable of each vertex, `None` for a fixed one.
    pub(super) variable: Vec<Option<usize>>,
    /// First non-zero block column of each block row of `H` (and of its Cholesky factor).
    pub(super) first: Vec<usize>,
    /// Offset of each block row in the profile storage; one more entry, the total.
    pub(super) start: Vec<usize>,
}

impl Layout {
    pub(super) fn new(fixed: &[bool], edges: &[GraphEdge]) -> Self {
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

    pub(super) fn len(&self) -> usize {
        self.vertex.len()
    }

    /// Storage index of block `(p, q)`, `first[p] ≤ q ≤ p`.
    pub(super) fn block(&self, p: usize, q: usize) -> usize {
        self.start[p] + q - self.first[p]
    }

    /// `S ← S · exp(δ)` on the free vertices.
    pub(super) fn retract(&self, vertices: &[Sim3], step: &[Vector7]) -> Vec<Sim3> {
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
pub(super) fn reverse_cuthill_mckee(adjacency: &[Vec<usize>]) -> Vec<usize> {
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
pub(super) struct NormalEquations<'a> {
    pub(super) layout: &'a Layout,
    pub(super) hessian: Vec<Matrix7>,
    pub(super) gradient: Vec<Vector7>,
}

/// The damped diagonal entry `h + λ max(h, MIN_DIAGONAL)`.
pub(super) fn damped(h: f64, lambda: f64) -> f64 {
    h + lambda * h.max(MIN_DIAGONAL)
}

impl<'a> NormalEquations<'a> {
    pub(super) fn assemble(layout: &'a Layout, vertices: &[Sim3], edges: &[GraphEdge]) -> Self {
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

    pub(super) fn gradient_max(&self) -> f64 {
        self.gradient.iter().map(|g| g.amax()).fold(0.0, f64::max)
    }

    /// Solves `(H + λ D) δ = −g` by the block profile Cholesky; `None` if the damped `H` is not positive
    /// definite to working precision. `δ` is indexed by variable.
    pub(super) fn solve(&self, lambda: f64) -> Option<Vec<Vector7>> {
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
