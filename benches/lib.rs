//! Shared set-up for the dvo360 benchmarks (see `README.md` in this folder).

use dvo360_core::ba::{AssemblyInput, PatchColumns, PoseWindow, ResidualParams};
use dvo360_synth::synthetic::{BaProblemData, BaSpec};
use faer::Par;

/// Bundle-adjustment problem sizes `(edges, patches per frame)`: a fast-config-sized graph, a mid-sized one
/// and the default config's steady state (about 45 k edges with 96 patches per frame and lifetime 13).
pub const BA_SIZES: [(usize, usize); 3] = [(2_400, 12), (13_500, 48), (45_000, 96)];

/// Keyframes in every benchmark problem; the last [`FREE_POSES`] are optimised.
pub const FRAMES: usize = 26;

/// Free poses of every benchmark problem (the optimisation window of the default config).
pub const FREE_POSES: usize = 10;

/// True when `DVO360_BENCH_SMOKE` is set: benches shrink so that CI can run them as a smoke test.
#[must_use]
pub fn smoke() -> bool {
    std::env::var_os("DVO360_BENCH_SMOKE").is_some()
}

/// The benchmark problem with `edges` edges and `patches_per_frame` patches per keyframe, seeded.
#[must_use]
pub fn ba_problem(edges: usize, patches_per_frame: usize) -> BaProblemData {
    BaProblemData::generate(&BaSpec {
        frames: FRAMES,
        patches_per_frame,
        lifetime: 13,
        feature_height: 64,
        seam_fraction: 0.02,
        max_edges: edges,
        seed: 2024,
        ..BaSpec::default()
    })
}

/// Runs `f` on the assembly input of [`ba_problem`]`(edges, patches_per_frame)`, perturbed, with the last
/// [`FREE_POSES`] poses free, the default residual and parallelism `par`.
pub fn with_assembly_input<R>(
    edges: usize,
    patches_per_frame: usize,
    par: Par,
    f: impl FnOnce(&AssemblyInput<'_>) -> R,
) -> R {
    let data = ba_problem(edges, patches_per_frame);
    let (poses, patches) = data.perturbed(FRAMES - FREE_POSES, 0.01, 0.02, 0.1, 1);
    let residual = ResidualParams::default();
    let mut columns = PatchColumns::default();
    columns.rebuild(&data.edges, patches.len());
    f(&AssemblyInput {
        problem: data.observations().with_state(&data.intrinsics, &poses, &patches),
        window: PoseWindow {
            t0: FRAMES - FREE_POSES,
            t1: FRAMES,
        },
        residual: &residual,
        columns: &columns,
        par,
    })
}

/// The criterion settings of every bench: `samples` samples over `measure` (after criterion's warm-up), or a
/// few milliseconds of each under [`smoke`].
#[must_use]
pub fn criterion_config(samples: usize, measure: std::time::Duration) -> criterion::Criterion {
    let c = criterion::Criterion::default();
    if smoke() {
        c.sample_size(10)
            .warm_up_time(std::time::Duration::from_millis(50))
            .measurement_time(std::time::Duration::from_millis(100))
    } else {
        c.sample_size(samples).measurement_time(measure)
    }
}
