//! ODBA on the CPU: one bundle-adjustment call as the tracker makes it (2 Gauss–Newton iterations, 10 free
//! poses, no cost pass after the last) and the Hessian assembly alone, at the edge counts of
//! `dvo360_benches::BA_SIZES`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dvo360_benches::{
    BA_SIZES, FRAMES, FREE_POSES, ba_problem, criterion_config, smoke, with_assembly_input,
};
use dvo360_core::ba::{BaParams, BundleAdjuster, CpuAssembly, HessianAssembly, NormalEquations};
use faer::Par;

fn sizes() -> &'static [(usize, usize)] {
    if smoke() { &BA_SIZES[..1] } else { &BA_SIZES }
}

fn ba_call(c: &mut Criterion) {
    for (name, par) in [("ba_call", Par::rayon(0)), ("ba_call_seq", Par::Seq)] {
        ba_call_with(c, name, par);
    }
}

fn ba_call_with(c: &mut Criterion, name: &str, par: Par) {
    let mut group = c.benchmark_group(name);
    for &(edges, m) in sizes() {
        let data = ba_problem(edges, m);
        assert_eq!(data.edges.len(), edges);
        let (poses0, patches0) = data.perturbed(FRAMES - FREE_POSES, 0.01, 0.02, 0.1, 1);
        let mut params = BaParams::new(FRAMES - FREE_POSES, FRAMES);
        params.par = par;
        // As the tracker calls it: nothing there reads the cost of the returned state.
        params.final_cost = false;
        let mut ba = BundleAdjuster::new();
        let (mut poses, mut patches) = (poses0.clone(), patches0.clone());
        group.throughput(Throughput::Elements(edges as u64));
        group.bench_with_input(BenchmarkId::from_parameter(edges), &edges, |b, _| {
            b.iter(|| {
                // Restart from the same noisy state each time so every sample does the same work.
                poses.copy_from_slice(&poses0);
                patches.copy_from_slice(&patches0);
                let report = ba.run(
                    &data.intrinsics,
                    &mut poses,
                    &mut patches,
                    data.observations(),
                    &params,
                );
                black_box(report)
            });
        });
    }
    group.finish();
}

fn assembly(c: &mut Criterion) {
    let mut group = c.benchmark_group("ba_assembly");
    let mut cpu = CpuAssembly::new();
    for &(edges, m) in sizes() {
        with_assembly_input(edges, m, Par::rayon(0), |input| {
            let mut system = NormalEquations::default();
            group.throughput(Throughput::Elements(edges as u64));
            group.bench_with_input(BenchmarkId::from_parameter(edges), &edges, |b, _| {
                b.iter(|| black_box(cpu.linearize(input, &mut system)));
            });
        });
    }
    group.finish();
}

fn config() -> Criterion {
    criterion_config(50, Duration::from_secs(4))
}

criterion_group! { name = benches; config = config(); targets = ba_call, assembly }
criterion_main!(benches);
