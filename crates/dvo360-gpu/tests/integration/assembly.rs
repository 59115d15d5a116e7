//! The GPU assembly against the CPU assembly.
//!
//! Tolerances: the GPU computes in f32 and sums in another order, the CPU in f64. Dense `H` and `g` agree
//! within 1e-4 of their largest entry, and after a whole bundle-adjustment call the poses agree within 1e-5
//! (radians and scene units) and each inverse range within 1e-5 relative
//! ([`crate::assert_inverse_ranges_agree`]), on problems whose reprojections keep 4 rows (about 11°) clear of
//! the poles. Closer to a pole the longitude Jacobian grows like `1/cos φ` and f32 keeps fewer digits of
//! `X² + Z²`; there the agreement is 1e-3 (`near_the_poles_...`).

use dvo360_core::ba::{
    BaParams, BundleAdjuster, CpuAssembly, HessianAssembly, NormalEquations, Observations, PatchColumns,
    PoseWindow, ResidualMode, ResidualParams,
};
use dvo360_gpu::GpuAssembly;
use dvo360_synth::synthetic::{BaProblemData, BaSpec, pose_error};

fn dense(system: &NormalEquations) -> (Vec<f64>, Vec<f64>, usize) {
    let (h, g) = system.to_dense();
    let n = h.nrows();
    let hv = (0..n * n).map(|i| h[(i / n, i % n)]).collect();
    let gv = (0..n).map(|i| g[i]).collect();
    (hv, gv, n)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

#[test]
fn dense_systems_match_the_cpu() {
    let Some(context) = crate::context() else { return };
    let mut gpu = GpuAssembly::new(context);
    let mut cpu = CpuAssembly::new();
    let cases = [
        // (frames, patches per frame, lifetime, seam fraction, t0, t1, max residual)
        (6, 12, 3, 0.3, 1, 5, 128.0),
        (12, 64, 4, 0.2, 2, 12, 128.0),
        (12, 64, 4, 0.2, 0, 12, 1.5),
        (26, 96, 13, 0.05, 16, 26, 128.0),
    ];
    for (case, &(frames, m, lifetime, seam, t0, t1, max_residual)) in cases.iter().enumerate() {
        let data = BaProblemData::generate(&BaSpec {
            frames,
            patches_per_frame: m,
            lifetime,
            seam_fraction: seam,
            pole_clearance_px: 4.0,
            seed: 100 + case as u64,
            ..BaSpec::default()
        });
        assert!(data.seam_crossing_edges > 0, "case {case} should cross the seam");
        let (poses, patches) = data.perturbed(0, 0.03, 0.05, 0.3, case as u64);
        let weights: Vec<[f64; 2]> = (0..data.edges.len())
            .map(|e| [0.2 + (e % 5) as f64 * 0.2, 0.5 + (e % 3) as f64 * 0.25])
            .collect();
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
            let mut on_cpu = NormalEquations::default();
            let mut on_gpu = NormalEquations::default();
            cpu.linearize(
                &crate::seq_input(&problem, window, &residual, &columns),
                &mut on_cpu,
            )
            .unwrap();
            gpu.linearize(
                &crate::seq_input(&problem, window, &residual, &columns),
                &mut on_gpu,
            )
            .unwrap();
            assert_eq!(on_cpu.valid_edges, on_gpu.valid_edges, "case {case} {mode:?}");
            if max_residual < 10.0 {
                assert!(
                    on_cpu.valid_edges < data.edges.len(),
                    "case {case}: some edges should be masked"
                );
            }
            let (hc, gc, n) = dense(&on_cpu);
            let (hg, gg, _) = dense(&on_gpu);
            let (hs, gs) = (max_abs(&hc), max_abs(&gc));
            for i in 0..n * n {
                assert!(
                    (hc[i] - hg[i]).abs() <= 1e-4 * hs,
                    "case {case} {mode:?} H[{}]: {} vs {}",
                    i,
                    hc[i],
                    hg[i]
                );
            }
            for i in 0..n {
                assert!(
                    (gc[i] - gg[i]).abs() <= 1e-4 * gs,
                    "case {case} {mode:?} g[{i}]: {} vs {}",
                    gc[i],
                    gg[i]
                );
            }
            assert!(
                (on_cpu.cost - on_gpu.cost).abs() <= 1e-4 * on_cpu.cost.max(1e-12),
                "case {case} {mode:?}"
            );
        }
    }
}

#[test]
fn a_bundle_adjustment_call_matches_the_cpu() {
    let Some(context) = crate::context() else { return };
    // In the reference mode an edge across the seam keeps a residual of about the image width at the optimum;
    // its f32 gradient error then moves the solution, so that mode is compared on a problem clear of the seam.
    let clear = BaSpec {
        seam_clearance_px: 8.0,
        pole_clearance_px: 4.0,
        seed: 7,
        ..BaSpec::default()
    };
    let across = BaSpec {
        seam_fraction: 0.2,
        pole_clearance_px: 4.0,
        seed: 7,
        ..BaSpec::default()
    };
    for (mode, spec) in [
        (ResidualMode::Reference, clear),
        (ResidualMode::SeamAware, across),
    ] {
        let data = BaProblemData::generate(&spec);
        let mut params = BaParams::new(2, data.poses_true.len());
        params.residual.mode = mode;
        let mut cpu = BundleAdjuster::new();
        let mut gpu = BundleAdjuster::with_assembly(GpuAssembly::new(context.clone()));
        let (mut pc, mut dc) = data.perturbed(2, 0.02, 0.03, 0.2, 3);
        let (mut pg, mut dg) = (pc.clone(), dc.clone());
        let rc = cpu
            .run(&data.intrinsics, &mut pc, &mut dc, data.observations(), &params)
            .unwrap();
        let rg = gpu
            .run(&data.intrinsics, &mut pg, &mut dg, data.observations(), &params)
            .unwrap();
        assert!(!rc.cholesky_failed && !rg.cholesky_failed);
        assert_eq!(rc.masked_edges, rg.masked_edges, "{mode:?}");
        for (f, (a, b)) in pc.iter().zip(&pg).enumerate() {
            let (r, t) = pose_error(a, b);
            assert!(r < 1e-5 && t < 1e-5, "{mode:?} pose {f}: {r:.2e} rad, {t:.2e}");
        }
        crate::assert_inverse_ranges_agree(&dc, &dg, &format!("{mode:?}"));
    }
}

#[test]
fn near_the_poles_agreement_is_looser() {
    let Some(context) = crate::context() else { return };
    let data = BaProblemData::generate(&BaSpec {
        frames: 26,
        patches_per_frame: 96,
        lifetime: 13,
        seam_fraction: 0.05,
        seed: 103,
        ..BaSpec::default()
    });
    let (poses, patches) = data.perturbed(0, 0.03, 0.05, 0.3, 3);
    let problem = data.observations().with_state(&data.intrinsics, &poses, &patches);
    let window = PoseWindow { t0: 16, t1: 26 };
    let mut columns = PatchColumns::default();
    columns.rebuild(&data.edges, patches.len());
    let residual = ResidualParams::default();
    let (mut on_cpu, mut on_gpu) = (NormalEquations::default(), NormalEquations::default());
    CpuAssembly::new()
        .linearize(
            &crate::seq_input(&problem, window, &residual, &columns),
            &mut on_cpu,
        )
        .unwrap();
    GpuAssembly::new(context)
        .linearize(
            &crate::seq_input(&problem, window, &residual, &columns),
            &mut on_gpu,
        )
        .unwrap();
    let (hc, gc, n) = dense(&on_cpu);
    let (hg, gg, _) = dense(&on_gpu);
    let (hs, gs) = (max_abs(&hc), max_abs(&gc));
    let worst_h = (0..n * n).map(|i| (hc[i] - hg[i]).abs() / hs).fold(0.0, f64::max);
    let worst_g = (0..n).map(|i| (gc[i] - gg[i]).abs() / gs).fold(0.0, f64::max);
    assert!(
        worst_h < 1e-3 && worst_g < 1e-3,
        "H {worst_h:.2e}, g {worst_g:.2e}"
    );
}

#[test]
fn repeated_calls_are_deterministic() {
    let Some(context) = crate::context() else { return };
    let data = BaProblemData::generate(&BaSpec {
        seed: 9,
        ..BaSpec::default()
    });
    let (poses, patches) = data.perturbed(2, 0.02, 0.03, 0.2, 4);
    let problem = data.observations().with_state(&data.intrinsics, &poses, &patches);
    let window = PoseWindow { t0: 2, t1: 12 };
    let mut columns = PatchColumns::default();
    columns.rebuild(&data.edges, patches.len());
    let mut gpu = GpuAssembly::new(context);
    let residual = ResidualParams::default();
    let mut first = NormalEquations::default();
    let mut second = NormalEquations::default();
    gpu.linearize(
        &crate::seq_input(&problem, window, &residual, &columns),
        &mut first,
    )
    .unwrap();
    gpu.linearize(
        &crate::seq_input(&problem, window, &residual, &columns),
        &mut second,
    )
    .unwrap();
    assert_eq!(first.b, second.b);
    assert_eq!(first.e, second.e);
    assert_eq!(first.v, second.v);
    assert_eq!(first.u, second.u);
}
