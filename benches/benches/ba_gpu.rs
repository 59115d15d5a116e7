//! ODBA with the GPU assembly (`dvo360-gpu`) next to the CPU one, at the edge counts of
//! `dvo360_benches::BA_SIZES`: the assembly alone and a whole bundle-adjustment call (2 Gauss–Newton
//! iterations, 10 free poses). Uses the best Vulkan adapter present (lavapipe on machines without a GPU) and
//! prints which; prints a notice and measures nothing when there is none.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dvo360_benches::{BA_SIZES, FRAMES, FREE_POSES, ba_problem, criterion_config, smoke};
use dvo360_core::ba::{
    BaParams, BundleAdjuster, CpuAssembly, HessianAssembly, NormalEquations, PatchColumns, PoseWindow,
    ResidualParams,
};
use dvo360_gpu::{AdapterChoice, GpuAssembly, GpuContext};
use faer::Par;

fn sizes() -> &'static [(usize, usize)] {
    if smoke() { &BA_SIZES[..1] } else { &BA_SIZES }
}

fn context() -> Option<Arc<GpuContext>> {
    match GpuContext::new(AdapterChoice::Any) {
        Ok(context) => {
            eprintln!(
                "adapter: {} ({:?})",
                context.adapter_info.name, context.adapter_info.device_type
            );
            Some(Arc::new(context))
        }
        Err(err) => {
            eprintln!("no GPU benchmarks: {err}");
            None
        }
    }
}

fn assembly(c: &mut Criterion) {
    let Some(context) = context() else { return };
    let mut group = c.benchmark_group("ba_assembly_gpu_vs_cpu");
    let mut gpu = GpuAssembly::new(context);
    let mut cpu = CpuAssembly::new();
    for &(edges, m) in sizes() {
        let data = ba_problem(edges, m);
        let (poses, patches) = data.perturbed(FRAMES - FREE_POSES, 0.01, 0.02, 0.1, 1);
        let problem = data.observations().with_state(&data.intrinsics, &poses, &patches);
        let window = PoseWindow {
            t0: FRAMES - FREE_POSES,
            t1: FRAMES,
        };
        let residual = ResidualParams::default();
        let mut columns = PatchColumns::default();
        columns.rebuild(&data.edges, patches.len());
        let mut system = NormalEquations::default();
        group.throughput(Throughput::Elements(edges as u64));
        group.bench_with_input(BenchmarkId::new("gpu", edges), &edges, |b, _| {
            b.iter(|| black_box(gpu.linearize(&problem, window, &residual, &columns, Par::Seq, &mut system)));
        });
        group.bench_with_input(BenchmarkId::new("cpu", edges), &edges, |b, _| {
            b.iter(|| {
                black_box(cpu.linearize(&problem, window, &residual, &columns, Par::rayon(0), &mut system))
            });
        });
    }
    group.finish();
}

fn ba_call(c: &mut Criterion) {
    let Some(context) = context() else { return };
    let mut group = c.benchmark_group("ba_call_gpu");
    let mut ba = BundleAdjuster::with_assembly(GpuAssembly::new(context));
    for &(edges, m) in sizes() {
        let data = ba_problem(edges, m);
        let (poses0, patches0) = data.perturbed(FRAMES - FREE_POSES, 0.01, 0.02, 0.1, 1);
        let params = BaParams::new(FRAMES - FREE_POSES, FRAMES);
        let (mut poses, mut patches) = (poses0.clone(), patches0.clone());
        group.throughput(Throughput::Elements(edges as u64));
        group.bench_with_input(BenchmarkId::from_parameter(edges), &edges, |b, _| {
            b.iter(|| {
                poses.copy_from_slice(&poses0);
                patches.copy_from_slice(&patches0);
                black_box(ba.run(
                    &data.intrinsics,
                    &mut poses,
                    &mut patches,
                    data.observations(),
                    &params,
                ))
            });
        });
    }
    group.finish();
}

fn config() -> Criterion {
    criterion_config(20, Duration::from_secs(4))
}

criterion_group! { name = benches; config = config(); targets = assembly, ba_call }
criterion_main!(benches);
