//! Bundle adjustment on synthetic problems with exact targets.
//!
//! Tolerances: with exact targets the optimum is the ground truth; after convergence the free poses must be
//! within 1e-6 rad / 1e-6 (scene units, the scene spans about 3 units) and every inverse range within 1e-6
//! relative. The assembly is checked against a brute-force `JᵀWJ` to 1e-9 relative (f64, different order).

use dvo360_core::Error;
use dvo360_core::ba::{
    AssemblyInput, BaParams, BundleAdjuster, CpuAssembly, Edge, HessianAssembly, Observations, PatchColumns,
    PoseWindow, ResidualMode, linearize_edge, residual::RelativePose,
};
use dvo360_synth::synthetic::{BaProblemData, BaSpec, pose_error};
use faer::Par;

struct Outcome {
    max_rotation: f64,
    max_translation: f64,
    max_depth_rel: f64,
    final_cost: f64,
}

fn solve(data: &BaProblemData, mode: ResidualMode, t0: usize, iterations: usize, seed: u64) -> Outcome {
    let (mut poses, mut patches) = data.perturbed(t0, 0.03, 0.05, 0.3, seed);
    let mut params = BaParams::new(t0, data.poses_true.len());
    params.residual.mode = mode;
    params.iterations = iterations;
    let mut ba = BundleAdjuster::new();
    let report = ba
        .run(
            &data.intrinsics,
            &mut poses,
            &mut patches,
            data.observations(),
            &params,
        )
        .unwrap();
    assert!(!report.cholesky_failed);
    let (mut max_rotation, mut max_translation) = (0.0f64, 0.0f64);
    for (est, truth) in poses.iter().zip(&data.poses_true) {
        let (r, t) = pose_error(est, truth);
        max_rotation = max_rotation.max(r);
        max_translation = max_translation.max(t);
    }
    let max_depth_rel = patches
        .iter()
        .zip(&data.patches_true)
        .map(|(a, b)| ((a.inverse_range - b.inverse_range) / b.inverse_range).abs())
        .fold(0.0, f64::max);
    Outcome {
        max_rotation,
        max_translation,
        max_depth_rel,
        final_cost: report.cost_after.unwrap(),
    }
}

fn converged(o: &Outcome) -> bool {
    o.max_rotation < 1e-6 && o.max_translation < 1e-6 && o.max_depth_rel < 1e-6
}

fn clear_of_seam() -> BaProblemData {
    // 12 poses (2 fixed, 10 free), 64 patches each, every reprojection at least 8 px from the seam.
    let data = BaProblemData::generate(&BaSpec {
        seam_clearance_px: 8.0,
        seed: 7,
        ..BaSpec::default()
    });
    assert!(data.patches_true.len() >= 500);
    data
}

fn across_seam() -> BaProblemData {
    let data = BaProblemData::generate(&BaSpec {
        seam_fraction: 0.3,
        seed: 8,
        ..BaSpec::default()
    });
    assert!(data.patches_true.len() >= 500);
    assert!(
        data.seam_crossing_edges > 50,
        "only {} seam-crossing edges",
        data.seam_crossing_edges
    );
    data
}

#[test]
fn converges_to_ground_truth_in_both_modes_away_from_the_seam() {
    let data = clear_of_seam();
    for mode in [ResidualMode::Reference, ResidualMode::SeamAware] {
        let o = solve(&data, mode, 2, 30, 1);
        assert!(
            converged(&o),
            "{mode:?}: rot {:.2e} trans {:.2e} depth {:.2e}",
            o.max_rotation,
            o.max_translation,
            o.max_depth_rel
        );
        assert!(o.final_cost < 1e-12, "{mode:?}: cost {}", o.final_cost);
    }
}

#[test]
fn only_seam_aware_converges_when_reprojections_cross_the_seam() {
    let data = across_seam();
    let seam_aware = solve(&data, ResidualMode::SeamAware, 2, 30, 2);
    assert!(
        converged(&seam_aware),
        "rot {:.2e} trans {:.2e} depth {:.2e}",
        seam_aware.max_rotation,
        seam_aware.max_translation,
        seam_aware.max_depth_rel
    );
    // Without the wrap a crossing edge has a residual of about the image width (128 px here), just under the
    // mask's 128 px threshold, so it pulls the solution away from the truth.
    let reference = solve(&data, ResidualMode::Reference, 2, 30, 2);
    assert!(!converged(&reference));
    assert!(reference.final_cost > 1.0);
}

#[test]
fn one_call_reduces_the_cost() {
    let data = across_seam();
    let (mut poses, mut patches) = data.perturbed(2, 0.03, 0.05, 0.3, 3);
    let params = BaParams::new(2, data.poses_true.len());
    let report = BundleAdjuster::new()
        .run(
            &data.intrinsics,
            &mut poses,
            &mut patches,
            data.observations(),
            &params,
        )
        .unwrap();
    assert_eq!(report.iterations, 2);
    let after = report.cost_after.unwrap();
    assert!(after < 0.1 * report.cost_before, "{report:?}");
    assert_eq!(report.masked_edges_after, Some(0), "{report:?}");
}

#[test]
fn without_the_final_cost_the_call_changes_the_state_the_same_way() {
    // The tracker turns the last pass off: the poses and inverse ranges it returns are the same bit for bit,
    // only the cost of the returned state is not measured.
    let data = across_seam();
    let (poses0, patches0) = data.perturbed(2, 0.03, 0.05, 0.3, 3);
    let run = |params: &BaParams| {
        let (mut poses, mut patches) = (poses0.clone(), patches0.clone());
        let report = BundleAdjuster::new()
            .run(
                &data.intrinsics,
                &mut poses,
                &mut patches,
                data.observations(),
                params,
            )
            .unwrap();
        (poses, patches, report)
    };
    let mut params = BaParams::new(2, data.poses_true.len());
    let with = run(&params);
    params.final_cost = false;
    let without = run(&params);
    assert_eq!(with.0, without.0);
    assert_eq!(with.1, without.1);
    assert_eq!(with.2.cost_before, without.2.cost_before);
    assert_eq!(with.2.iterations, without.2.iterations);
    assert!(with.2.cost_after.is_some() && with.2.masked_edges_after.is_some());
    assert_eq!((without.2.cost_after, without.2.masked_edges_after), (None, None));
    // With no iterations the cost is measured either way: it is the only thing such a call returns.
    params.iterations = 0;
    let (_, _, report) = run(&params);
    assert_eq!(report.cost_after, Some(report.cost_before));
}

#[test]
fn fixed_poses_do_not_move() {
    let data = clear_of_seam();
    let (mut poses, mut patches) = data.perturbed(0, 0.03, 0.05, 0.3, 4);
    let before = poses.clone();
    let params = BaParams::new(5, 9);
    BundleAdjuster::new()
        .run(
            &data.intrinsics,
            &mut poses,
            &mut patches,
            data.observations(),
            &params,
        )
        .unwrap();
    for (f, (a, b)) in poses.iter().zip(&before).enumerate() {
        assert_eq!(a == b, !(5..9).contains(&f), "pose {f}");
    }
}

#[test]
fn identical_inputs_give_identical_outputs() {
    let data = across_seam();
    let run = || {
        let (mut poses, mut patches) = data.perturbed(2, 0.03, 0.05, 0.3, 5);
        let params = BaParams::new(2, data.poses_true.len());
        let report = BundleAdjuster::new()
            .run(
                &data.intrinsics,
                &mut poses,
                &mut patches,
                data.observations(),
                &params,
            )
            .unwrap();
        (poses, patches, report)
    };
    let (p1, d1, r1) = run();
    let (p2, d2, r2) = run();
    assert_eq!(p1, p2);
    assert_eq!(d1, d2);
    assert_eq!(r1, r2);
}

#[test]
fn assembly_matches_brute_force_normal_equations() {
    // Every edge kind: fixed and free poses, self-edges, seam crossings, masked edges (shrunk threshold).
    let data = BaProblemData::generate(&BaSpec {
        frames: 6,
        patches_per_frame: 12,
        lifetime: 3,
        seam_fraction: 0.3,
        seed: 9,
        ..BaSpec::default()
    });
    let (poses, patches) = data.perturbed(1, 0.05, 0.1, 0.3, 6);
    let weights: Vec<[f64; 2]> = (0..data.edges.len())
        .map(|e| [0.1 + (e % 7) as f64, 1.0 + (e % 3) as f64])
        .collect();
    let observations = Observations {
        edges: &data.edges,
        targets: &data.targets,
        weights: &weights,
    };
    let problem = observations.with_state(&data.intrinsics, &poses, &patches);
    let window = PoseWindow { t0: 1, t1: 5 };
    for mode in [ResidualMode::Reference, ResidualMode::SeamAware] {
        let mut residual = dvo360_core::ba::ResidualParams {
            mode,
            ..Default::default()
        };
        residual.max_residual = 1.5;
        let mut columns = PatchColumns::default();
        columns.rebuild(&data.edges, patches.len());
        let mut system = dvo360_core::ba::NormalEquations::default();
        let input = AssemblyInput {
            problem,
            window,
            residual: &residual,
            columns: &columns,
            par: Par::Seq,
        };
        CpuAssembly::new().linearize(&input, &mut system).unwrap();
        let (h, g) = system.to_dense();

        let np = window.len();
        let dim = 6 * np + columns.len();
        let mut h_ref = vec![0.0; dim * dim];
        let mut g_ref = vec![0.0; dim];
        let mut masked = 0;
        for (e, edge) in data.edges.iter().enumerate() {
            let rel = RelativePose::between(
                &(
                    poses[edge.source as usize].rotation_matrix(),
                    poses[edge.source as usize].translation,
                ),
                &(
                    poses[edge.target as usize].rotation_matrix(),
                    poses[edge.target as usize].translation,
                ),
            );
            let patch = patches[edge.patch as usize];
            let bearing = data.intrinsics.pixel_to_bearing(patch.x, patch.y);
            let lin = linearize_edge(
                &data.intrinsics,
                &rel,
                &bearing,
                patch.inverse_range,
                data.targets[e],
                &residual,
            );
            if !lin.valid {
                masked += 1;
                continue;
            }
            for a in 0..2 {
                let mut row = vec![0.0; dim];
                for (pose, jac) in [(edge.source, &lin.source), (edge.target, &lin.target)] {
                    if let Some(p) = window.free_index(pose as usize) {
                        for c in 0..6 {
                            row[6 * p + c] += jac[(a, c)];
                        }
                    }
                }
                row[6 * np + columns.of_edge[e] as usize] += lin.inverse_range[a];
                let w = weights[e][a];
                for r in 0..dim {
                    g_ref[r] += w * row[r] * lin.residual[a];
                    for c in 0..dim {
                        h_ref[r * dim + c] += w * row[r] * row[c];
                    }
                }
            }
        }
        assert!(masked > 0, "the shrunk threshold should mask some edges");
        assert_eq!(system.valid_edges, data.edges.len() - masked);
        let scale = h_ref.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for r in 0..dim {
            // The depth block of JᵀWJ is diagonal: one column per patch.
            for c in 0..dim {
                let diff = (h[(r, c)] - h_ref[r * dim + c]).abs();
                assert!(
                    diff <= 1e-9 * scale,
                    "{mode:?} H[{r},{c}]: {} vs {}",
                    h[(r, c)],
                    h_ref[r * dim + c]
                );
            }
            let gscale = g_ref.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!((g[r] - g_ref[r]).abs() <= 1e-9 * gscale, "{mode:?} g[{r}]");
        }
    }
}

#[test]
fn every_thread_count_gives_the_same_bits() {
    // Enough edges for several work chunks.
    let data = BaProblemData::generate(&BaSpec {
        patches_per_frame: 200,
        lifetime: 6,
        seed: 11,
        ..BaSpec::default()
    });
    assert!(data.edges.len() > 3 * 2048);
    let run = |par: Par| {
        let (mut poses, mut patches) = data.perturbed(2, 0.03, 0.05, 0.3, 12);
        let mut params = BaParams::new(2, data.poses_true.len());
        params.par = par;
        let report = BundleAdjuster::new()
            .run(
                &data.intrinsics,
                &mut poses,
                &mut patches,
                data.observations(),
                &params,
            )
            .unwrap();
        (poses, patches, report)
    };
    let seq = run(Par::Seq);
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let par = pool.install(|| run(Par::rayon(threads)));
        assert_eq!(seq.0, par.0, "{threads} threads");
        assert_eq!(seq.1, par.1, "{threads} threads");
        assert_eq!(seq.2, par.2, "{threads} threads");
    }
}

#[test]
fn warmed_up_calls_do_not_allocate() {
    let data = across_seam();
    let (mut poses, mut patches) = data.perturbed(2, 0.03, 0.05, 0.3, 7);
    let mut params = BaParams::new(2, data.poses_true.len());
    params.par = Par::Seq;
    let mut ba = BundleAdjuster::new();
    ba.run(
        &data.intrinsics,
        &mut poses,
        &mut patches,
        data.observations(),
        &params,
    )
    .unwrap();
    let before = crate::allocations_on_this_thread();
    ba.run(
        &data.intrinsics,
        &mut poses,
        &mut patches,
        data.observations(),
        &params,
    )
    .unwrap();
    assert_eq!(crate::allocations_on_this_thread(), before);
}

#[test]
fn a_non_positive_system_is_reported_and_leaves_the_state() {
    let data = clear_of_seam();
    let (mut poses, mut patches) = data.perturbed(2, 0.03, 0.05, 0.3, 8);
    let (poses0, patches0) = (poses.clone(), patches.clone());
    // Negative confidences make B indefinite; the fixed damping cannot rescue it.
    let weights = vec![[-50.0, -50.0]; data.edges.len()];
    let observations = Observations {
        edges: &data.edges,
        targets: &data.targets,
        weights: &weights,
    };
    let report = BundleAdjuster::new()
        .run(
            &data.intrinsics,
            &mut poses,
            &mut patches,
            observations,
            &BaParams::new(2, 12),
        )
        .unwrap();
    assert!(report.cholesky_failed);
    assert_eq!(report.iterations, 0);
    assert_eq!(poses, poses0);
    assert_eq!(patches, patches0);
}

#[test]
fn bad_inputs_are_errors() {
    let data = clear_of_seam();
    let (mut poses, mut patches) = data.perturbed(2, 0.0, 0.0, 0.0, 9);
    let mut ba = BundleAdjuster::new();
    let mut run = |edges: &[Edge], targets: &[[f64; 2]], params: BaParams| {
        let weights = vec![[1.0, 1.0]; targets.len()];
        let obs = Observations {
            edges,
            targets,
            weights: &weights,
        };
        ba.run(&data.intrinsics, &mut poses, &mut patches, obs, &params)
    };
    let edge = |source, target, patch| Edge {
        source,
        target,
        patch,
    };
    let p = BaParams::new(2, 12);
    assert!(matches!(
        run(&[edge(0, 12, 0)], &[[0.0, 0.0]], p),
        Err(Error::EdgeOutOfRange {
            edge: 0,
            field: "target",
            index: 12,
            len: 12
        })
    ));
    assert!(matches!(
        run(&[edge(0, 1, 100_000)], &[[0.0, 0.0]], p),
        Err(Error::EdgeOutOfRange { field: "patch", .. })
    ));
    assert!(matches!(
        run(&[edge(0, 1, 0)], &[], p),
        Err(Error::LengthMismatch {
            what: "targets",
            expected: 1,
            found: 0
        })
    ));
    assert!(matches!(
        run(&[edge(0, 1, 0)], &[[0.0, 0.0]], BaParams::new(5, 13)),
        Err(Error::InvalidWindow {
            t0: 5,
            t1: 13,
            poses: 12
        })
    ));
    assert!(matches!(
        run(&[edge(0, 1, 0)], &[[f64::NAN, 0.0]], p),
        Err(Error::NonFinite {
            what: "target",
            index: 0
        })
    ));
    let message = run(&[edge(3, 1, 0)], &[[0.0, 0.0]], BaParams::new(2, 20))
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("[2, 20)") && message.contains("12 poses"),
        "{message}"
    );
}

#[test]
fn empty_window_updates_depths_only() {
    let data = clear_of_seam();
    let (mut poses, mut patches) = data.perturbed(0, 0.0, 0.0, 0.3, 10);
    let before = patches.clone();
    let report = BundleAdjuster::new()
        .run(
            &data.intrinsics,
            &mut poses,
            &mut patches,
            data.observations(),
            &BaParams::new(12, 12),
        )
        .unwrap();
    assert!(report.cost_after.unwrap() < report.cost_before);
    assert_eq!(poses, data.poses_true.clone());
    assert_ne!(patches, before);
}
