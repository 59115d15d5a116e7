//! The pose graph: Jacobians against central differences, the profile solve against a dense one, a loop
//! that removes drift, and the errors of bad input.

use super::system::*;
use super::*;
use crate::testing::{random_se3, rng};
use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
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
