//! The GPU reduction (Schur complement and its right-hand side) and the GPU back-substitution and retractions
//! against the CPU path.
//!
//! Tolerances: the GPU computes in f32 and sums in another order, the CPU in f64. `S` agrees within 1e-4 of
//! its largest entry and `y` within 1e-4 of its largest entry (measured: about 2e-7), on problems whose
//! reprojections keep 4 rows clear of the poles (see `assembly.rs`). For one given pose step the retracted
//! poses agree within 1e-5 (radians and scene units) and each inverse range within 1e-5 of `|d| + |Δd|`.
//! After whole bundle-adjustment calls the poses agree within 1e-5 and the inverse ranges as
//! [`crate::assert_inverse_ranges_agree`] states.

use dvo360_core::ba::{
    BaParams, BundleAdjuster, CpuAssembly, HessianAssembly, NormalEquations, Observations, Patch,
    PatchColumns, PoseWindow, ReducedSystem, ResidualMode, ResidualParams, retract,
};
use dvo360_core::lie::Se3;
use dvo360_gpu::GpuAssembly;
use dvo360_synth::synthetic::{BaProblemData, BaSpec, pose_error};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Weights that differ per edge and per axis.
fn weights(edges: usize) -> Vec<[f64; 2]> {
    (0..edges)
        .map(|e| [0.2 + (e % 5) as f64 * 0.2, 0.5 + (e % 3) as f64 * 0.25])
        .collect()
}

/// The CPU reduction of `problem`: linearised by [`CpuAssembly`], reduced in f64.
fn cpu_reduction(
    problem: &dvo360_core::ba::BaProblem<'_>,
    window: PoseWindow,
    residual: &ResidualParams,
    columns: &PatchColumns,
    depth_damping: f64,
) -> (NormalEquations, ReducedSystem) {
    let mut system = NormalEquations::default();
    CpuAssembly::new()
        .linearize(&crate::seq_input(problem, window, residual, columns), &mut system)
        .unwrap();
    let mut reduced = ReducedSystem::default();
    reduced.reduce(&system, depth_damping);
    (system, reduced)
}

#[test]
fn reduced_systems_match_the_cpu() {
    let Some(context) = crate::context() else { return };
    let mut gpu = GpuAssembly::new(context);
    // (frames, patches per frame, lifetime, seam fraction, t0, t1, max residual, seed); every problem has
    // self-edges (a patch is observed in its own frame) and, with t0 > 0, edges between fixed and free poses.
    let cases = [
        (4, 24, 3, 0.5, 0, 4, 128.0, 100),
        (6, 12, 3, 0.3, 1, 5, 128.0, 100),
        (12, 64, 4, 0.2, 2, 12, 128.0, 101),
        (12, 64, 4, 0.2, 0, 12, 1.5, 102),
        (18, 48, 6, 0.1, 6, 18, 2.0, 104),
        (26, 96, 13, 0.05, 16, 26, 128.0, 103),
    ];
    for (case, &(frames, m, lifetime, seam, t0, t1, max_residual, seed)) in cases.iter().enumerate() {
        let data = BaProblemData::generate(&BaSpec {
            frames,
            patches_per_frame: m,
            lifetime,
            seam_fraction: seam,
            pole_clearance_px: 4.0,
            seed,
            ..BaSpec::default()
        });
        assert!(data.seam_crossing_edges > 0, "case {case} should cross the seam");
        assert!(data.edges.iter().any(|e| e.source == e.target));
        let (poses, patches) = data.perturbed(t0, 0.03, 0.05, 0.3, case as u64);
        let weights = weights(data.edges.len());
        let observations = Observations {
            edges: &data.edges,
            targets: &data.targets,
            weights: &weights,
        };
        let problem = observations.with_state(&data.intrinsics, &poses, &patches);
        let window = PoseWindow { t0, t1 };
        let mut columns = PatchColumns::default();
        columns.rebuild(&data.edges, patches.len());
        for mode in [ResidualMode::Reference, ResidualMode::SeamAware] {
            let residual = ResidualParams {
                mode,
                max_residual,
                ..ResidualParams::default()
            };
            for depth_damping in [1e-4, 1e-2] {
                let (_, cpu) = cpu_reduction(&problem, window, &residual, &columns, depth_damping);
                let mut on_gpu = ReducedSystem::default();
                let reduced = gpu
                    .reduce(
                        &crate::seq_input(&problem, window, &residual, &columns),
                        depth_damping,
                        &mut on_gpu,
                    )
                    .unwrap();
                assert!(reduced);
                let label = format!("case {case} {mode:?} λ_d {depth_damping}");
                assert_eq!(on_gpu.free_poses, t1 - t0, "{label}");
                assert_eq!(on_gpu.valid_edges, cpu.valid_edges, "{label}");
                if max_residual < 10.0 {
                    assert!(
                        cpu.valid_edges < data.edges.len(),
                        "{label}: some edges should be masked"
                    );
                }
                assert!(
                    (on_gpu.cost - cpu.cost).abs() <= 1e-4 * cpu.cost.max(1e-12),
                    "{label}: cost {} vs {}",
                    on_gpu.cost,
                    cpu.cost
                );
                let (ss, ys) = (max_abs(&cpu.s), max_abs(&cpu.y));
                let n = cpu.pose_dim();
                for (i, (a, b)) in cpu.s.iter().zip(&on_gpu.s).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-4 * ss,
                        "{label} S[{}, {}]: {a} vs {b} (largest {ss})",
                        i % n,
                        i / n
                    );
                }
                for (i, (a, b)) in cpu.y.iter().zip(&on_gpu.y).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-4 * ys,
                        "{label} y[{i}]: {a} vs {b} (largest {ys})"
                    );
                }
                // Both triangles are written from one value.
                for c in 0..n {
                    for r in 0..c {
                        assert_eq!(on_gpu.s[c * n + r], on_gpu.s[r * n + c], "{label}");
                    }
                }
            }
        }
    }
}

#[test]
fn a_window_without_free_poses_reduces_to_the_cost_alone() {
    let Some(context) = crate::context() else { return };
    let data = BaProblemData::generate(&BaSpec {
        seed: 5,
        ..BaSpec::default()
    });
    let (poses, patches) = data.perturbed(0, 0.02, 0.03, 0.2, 5);
    let problem = data.observations().with_state(&data.intrinsics, &poses, &patches);
    let window = PoseWindow { t0: 4, t1: 4 };
    let mut columns = PatchColumns::default();
    columns.rebuild(&data.edges, patches.len());
    let residual = ResidualParams::default();
    let (_, cpu) = cpu_reduction(&problem, window, &residual, &columns, 1e-4);
    let mut on_gpu = ReducedSystem::default();
    GpuAssembly::new(context)
        .reduce(
            &crate::seq_input(&problem, window, &residual, &columns),
            1e-4,
            &mut on_gpu,
        )
        .unwrap();
    assert!(on_gpu.s.is_empty() && on_gpu.y.is_empty());
    assert_eq!(on_gpu.valid_edges, cpu.valid_edges);
    assert!((on_gpu.cost - cpu.cost).abs() <= 1e-4 * cpu.cost);
}

#[test]
fn repeated_reductions_are_deterministic() {
    let Some(context) = crate::context() else { return };
    let data = BaProblemData::generate(&BaSpec {
        frames: 18,
        patches_per_frame: 48,
        lifetime: 6,
        seed: 11,
        ..BaSpec::default()
    });
    let (poses, patches) = data.perturbed(4, 0.02, 0.03, 0.2, 4);
    let problem = data.observations().with_state(&data.intrinsics, &poses, &patches);
    let window = PoseWindow { t0: 4, t1: 18 };
    let mut columns = PatchColumns::default();
    columns.rebuild(&data.edges, patches.len());
    let residual = ResidualParams::default();
    let mut gpu = GpuAssembly::new(context);
    let mut first = ReducedSystem::default();
    let mut second = ReducedSystem::default();
    gpu.reduce(
        &crate::seq_input(&problem, window, &residual, &columns),
        1e-4,
        &mut first,
    )
    .unwrap();
    gpu.reduce(
        &crate::seq_input(&problem, window, &residual, &columns),
        1e-4,
        &mut second,
    )
    .unwrap();
    assert_eq!(first.s, second.s);
    assert_eq!(first.y, second.y);
    assert_eq!(first.cost, second.cost);
}

/// A problem with a perturbed state, its columns, and a pose step of the given size per free pose: `(τ, ω)`
/// with `|τ_i| ≤ translation` and `‖ω‖` drawn in `rotation`.
struct StepCase {
    data: BaProblemData,
    poses: Vec<Se3>,
    patches: Vec<Patch>,
    columns: PatchColumns,
    params: BaParams,
    step: Vec<f64>,
}

fn step_case(seed: u64, t0: usize, translation: f64, rotation: (f64, f64)) -> StepCase {
    let data = BaProblemData::generate(&BaSpec {
        frames: 12,
        patches_per_frame: 48,
        lifetime: 5,
        seam_fraction: 0.2,
        pole_clearance_px: 4.0,
        seed,
        ..BaSpec::default()
    });
    let frames = data.poses_true.len();
    let (poses, patches) = data.perturbed(t0, 0.02, 0.03, 0.2, seed);
    let mut columns = PatchColumns::default();
    columns.rebuild(&data.edges, patches.len());
    let params = BaParams::new(t0, frames);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut step = Vec::new();
    for _ in t0..frames {
        for _ in 0..3 {
            step.push(rng.random_range(-translation..translation));
        }
        let axis = nalgebra::Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize();
        let omega = axis * rng.random_range(rotation.0..rotation.1);
        step.extend_from_slice(omega.as_slice());
    }
    StepCase {
        data,
        poses,
        patches,
        columns,
        params,
        step,
    }
}

#[test]
fn retractions_of_a_given_step_match_the_cpu() {
    let Some(context) = crate::context() else { return };
    let mut gpu = GpuAssembly::new(context);
    // Rotation steps below the quaternion exp's Taylor switch (θ² < 1e-8), in the series range of V, and
    // in its closed-form range (θ ≥ 0.5); with fixed poses and without. An inverse range agrees within 1e-5
    // of |d| + |Δd| (the step's own f32 error scales with it), and equals the CPU's exactly where both clamp.
    let mut clamped = (0usize, 0usize);
    for (seed, t0, translation, rotation) in [
        (21, 0, 1e-3, (0.0, 5e-5)),
        (22, 3, 0.05, (1e-3, 0.1)),
        (23, 5, 0.3, (0.5, 1.5)),
        (24, 2, 2.0, (0.2, 0.8)),
    ] {
        let mut case = step_case(seed, t0, translation, rotation);
        // Some inverse ranges start next to the clamps, so that the steps carry them past.
        for (k, patch) in case.patches.iter_mut().enumerate() {
            if k % 7 == 3 {
                patch.inverse_range = case.params.max_inverse_range - 0.02;
            } else if k % 7 == 5 {
                patch.inverse_range = 2.0 * case.params.min_inverse_range;
            }
        }
        let start = case.patches.clone();
        let problem = case
            .data
            .observations()
            .with_state(&case.data.intrinsics, &case.poses, &case.patches);
        let depth = case.params.damping.depth;
        let (system, cpu) = cpu_reduction(
            &problem,
            case.params.window,
            &case.params.residual,
            &case.columns,
            depth,
        );
        let mut on_gpu = ReducedSystem::default();
        gpu.reduce(
            &crate::seq_input(&problem, case.params.window, &case.params.residual, &case.columns),
            depth,
            &mut on_gpu,
        )
        .unwrap();

        let mut step_depths = Vec::new();
        assert!(cpu.back_substitute(&system, &case.step, &mut step_depths));
        let (mut poses_cpu, mut patches_cpu) = (case.poses.clone(), case.patches.clone());
        retract(
            &case.step,
            &step_depths,
            &case.columns,
            &mut poses_cpu,
            &mut patches_cpu,
            &case.params,
        );
        let applied = gpu
            .back_substitute(
                &case.step,
                &case.params,
                &case.columns,
                &mut case.poses,
                &mut case.patches,
            )
            .unwrap();
        assert!(applied, "seed {seed}");
        for (f, (a, b)) in poses_cpu.iter().zip(&case.poses).enumerate() {
            let (r, t) = pose_error(a, b);
            assert!(r < 1e-5 && t < 1e-5, "seed {seed} pose {f}: {r:.2e} rad, {t:.2e}");
            if f < t0 {
                assert_eq!(a, b, "seed {seed}: fixed pose {f} moved");
            }
        }
        for (&k, &step) in case.columns.patches.iter().zip(&step_depths) {
            let k = k as usize;
            let (a, b) = (patches_cpu[k].inverse_range, case.patches[k].inverse_range);
            let scale = start[k].inverse_range.abs() + step.abs();
            let unclamped = start[k].inverse_range + step;
            let p = &case.params;
            let clear = |bound: f64| (unclamped - bound).abs() > 1e-4 * scale;
            if unclamped > p.max_inverse_range && clear(p.max_inverse_range) {
                assert_eq!(b, p.reset_inverse_range, "seed {seed} patch {k}: reset");
                clamped.0 += 1;
            } else if unclamped < p.min_inverse_range && clear(p.min_inverse_range) {
                assert_eq!(b, p.min_inverse_range, "seed {seed} patch {k}: floor");
                clamped.1 += 1;
            } else if clear(p.max_inverse_range) && clear(p.min_inverse_range) {
                assert!(
                    (a - b).abs() <= 1e-5 * scale,
                    "seed {seed} patch {k}: {a} vs {b} (from {} by {step})",
                    start[k].inverse_range
                );
            }
        }
    }
    assert!(clamped.0 > 0 && clamped.1 > 0, "{clamped:?} reset / floored");
}

#[test]
fn a_step_that_is_not_finite_changes_nothing() {
    let Some(context) = crate::context() else { return };
    let mut gpu = GpuAssembly::new(context);
    let mut case = step_case(31, 2, 0.01, (0.0, 0.01));
    let problem = case
        .data
        .observations()
        .with_state(&case.data.intrinsics, &case.poses, &case.patches);
    let mut reduced = ReducedSystem::default();
    gpu.reduce(
        &crate::seq_input(&problem, case.params.window, &case.params.residual, &case.columns),
        case.params.damping.depth,
        &mut reduced,
    )
    .unwrap();
    let huge = vec![1e38; case.step.len()];
    let (poses, patches) = (case.poses.clone(), case.patches.clone());
    let applied = gpu
        .back_substitute(
            &huge,
            &case.params,
            &case.columns,
            &mut case.poses,
            &mut case.patches,
        )
        .unwrap();
    assert!(!applied);
    assert_eq!(poses, case.poses);
    assert_eq!(patches, case.patches);
}

fn fails(gpu: &mut GpuAssembly, case: &mut StepCase, step: &[f64], params: &BaParams, needle: &str) {
    let err = gpu
        .back_substitute(step, params, &case.columns, &mut case.poses, &mut case.patches)
        .unwrap_err();
    let message = dvo360_core::ErrorChain(&err).to_string();
    assert!(message.contains(needle), "{message}");
}

#[test]
fn back_substitution_needs_a_matching_reduction() {
    let Some(context) = crate::context() else { return };
    let mut gpu = GpuAssembly::new(context);
    let mut case = step_case(41, 2, 0.01, (0.0, 0.01));
    let params = case.params;
    let step = case.step.clone();
    fails(
        &mut gpu,
        &mut case,
        &step,
        &params,
        "without a matching reduction",
    );

    let (data, poses, patches) = (case.data.clone(), case.poses.clone(), case.patches.clone());
    let problem = data.observations().with_state(&data.intrinsics, &poses, &patches);
    let mut reduced = ReducedSystem::default();
    gpu.reduce(
        &crate::seq_input(&problem, params.window, &params.residual, &case.columns),
        params.damping.depth,
        &mut reduced,
    )
    .unwrap();
    fails(&mut gpu, &mut case, &step[..6], &params, "pose step");
    let mut other = params;
    other.window.t0 += 1;
    fails(
        &mut gpu,
        &mut case,
        &step[6..],
        &other,
        "without a matching reduction",
    );

    // A linearisation or a cost pass overwrites what the back-substitution reads.
    let mut system = NormalEquations::default();
    gpu.linearize(
        &crate::seq_input(&problem, params.window, &params.residual, &case.columns),
        &mut system,
    )
    .unwrap();
    fails(
        &mut gpu,
        &mut case,
        &step,
        &params,
        "without a matching reduction",
    );
}

#[test]
fn bundle_adjustment_calls_match_the_cpu() {
    let Some(context) = crate::context() else { return };
    let mut gpu = BundleAdjuster::with_assembly(GpuAssembly::new(context));
    // (frames, patches per frame, lifetime, t0, seam fraction, iterations): every problem has self-edges;
    // fixed poses where t0 > 0, none free in the last (only inverse ranges move). One adjuster serves every
    // size, so its buffers are reused by smaller problems after larger ones.
    for (case, &(frames, m, lifetime, t0, seam, iterations)) in [
        (12, 64, 4, 2, 0.2, 2),
        (6, 16, 3, 1, 0.3, 3),
        (20, 48, 8, 8, 0.1, 2),
        (12, 64, 4, 2, 0.2, 2),
        (6, 16, 3, 6, 0.3, 2),
    ]
    .iter()
    .enumerate()
    {
        let data = BaProblemData::generate(&BaSpec {
            frames,
            patches_per_frame: m,
            lifetime,
            seam_fraction: seam,
            pole_clearance_px: 4.0,
            seed: 50 + case as u64,
            ..BaSpec::default()
        });
        let mut params = BaParams::new(t0, frames);
        params.iterations = iterations;
        let mut cpu = BundleAdjuster::new();
        let (mut pc, mut dc) = data.perturbed(t0, 0.02, 0.03, 0.2, case as u64);
        let (mut pg, mut dg) = (pc.clone(), dc.clone());
        let rc = cpu
            .run(&data.intrinsics, &mut pc, &mut dc, data.observations(), &params)
            .unwrap();
        let rg = gpu
            .run(&data.intrinsics, &mut pg, &mut dg, data.observations(), &params)
            .unwrap();
        assert!(!rc.cholesky_failed && !rg.cholesky_failed, "case {case}");
        assert_eq!(rc.iterations, rg.iterations, "case {case}");
        assert_eq!(rc.masked_edges, rg.masked_edges, "case {case}");
        assert!(
            (rc.cost_before - rg.cost_before).abs() <= 1e-4 * rc.cost_before,
            "case {case}"
        );
        for (f, (a, b)) in pc.iter().zip(&pg).enumerate() {
            let (r, t) = pose_error(a, b);
            assert!(r < 1e-5 && t < 1e-5, "case {case} pose {f}: {r:.2e} rad, {t:.2e}");
        }
        crate::assert_inverse_ranges_agree(&dc, &dg, &format!("case {case}"));
        // The reduced system the adjuster solved last came from the GPU.
        assert_eq!(gpu.last_reduced().free_poses, frames - t0);
        assert!(gpu.last_system().b.is_empty());
    }
}
