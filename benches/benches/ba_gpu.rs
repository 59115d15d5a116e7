//! ODBA with the GPU backend (`dvo360-gpu`) next to the CPU one, at the edge counts of
//! `dvo360_benches::BA_SIZES`: the assembly alone (dense normal equations read back), the assembly with the
//! Schur complement (only the reduced pose system read back), and a whole bundle-adjustment call (2
//! Gauss–Newton iterations, 10 free poses; on the GPU: assembly, Schur complement, back-substitution and
//! retractions, the pose system solved on the host; and, for comparison, with the GPU assembly alone and
//! everything after it on the host). Uses the best Vulkan adapter present (lavapipe on
//! machines without a GPU) and prints which; prints a notice and measures nothing when there is none.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dvo360_benches::{
    BA_SIZES, FRAMES, FREE_POSES, ba_problem, criterion_config, smoke, with_assembly_input,
};
use dvo360_core::ba::{
    AssemblyInput, BaParams, BundleAdjuster, CostSummary, CpuAssembly, HessianAssembly, NormalEquations,
    ReducedSystem,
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

/// Runs `f` on the assembly inputs of the GPU (sequential on the host) and of the CPU (all cores) for the
/// benchmark problem with `edges` edges and `m` patches per frame.
fn with_inputs(edges: usize, m: usize, f: impl FnOnce(&AssemblyInput<'_>, &AssemblyInput<'_>)) {
    with_assembly_input(edges, m, Par::Seq, |on_gpu| {
        let on_cpu = AssemblyInput {
            par: Par::rayon(0),
            ..*on_gpu
        };
        f(on_gpu, &on_cpu);
    });
}

fn assembly(c: &mut Criterion) {
    let Some(context) = context() else { return };
    let mut group = c.benchmark_group("ba_assembly_gpu_vs_cpu");
    let mut gpu = GpuAssembly::new(context);
    let mut cpu = CpuAssembly::new();
    for &(edges, m) in sizes() {
        with_inputs(edges, m, |on_gpu, on_cpu| {
            let mut system = NormalEquations::default();
            group.throughput(Throughput::Elements(edges as u64));
            group.bench_with_input(BenchmarkId::new("gpu", edges), &edges, |b, _| {
                b.iter(|| black_box(gpu.linearize(on_gpu, &mut system)));
            });
            group.bench_with_input(BenchmarkId::new("cpu", edges), &edges, |b, _| {
                b.iter(|| black_box(cpu.linearize(on_cpu, &mut system)));
            });
        });
    }
    group.finish();
}

fn reduction(c: &mut Criterion) {
    let Some(context) = context() else { return };
    let mut group = c.benchmark_group("ba_reduce_gpu_vs_cpu");
    let mut gpu = GpuAssembly::new(context);
    let mut cpu = CpuAssembly::new();
    let depth_damping = 1e-4;
    for &(edges, m) in sizes() {
        with_inputs(edges, m, |on_gpu, on_cpu| {
            let mut system = NormalEquations::default();
            let mut reduced = ReducedSystem::default();
            group.throughput(Throughput::Elements(edges as u64));
            group.bench_with_input(BenchmarkId::new("gpu", edges), &edges, |b, _| {
                b.iter(|| black_box(gpu.reduce(on_gpu, depth_damping, &mut reduced)));
            });
            group.bench_with_input(BenchmarkId::new("cpu", edges), &edges, |b, _| {
                b.iter(|| {
                    let linearized = cpu.linearize(on_cpu, &mut system);
                    reduced.reduce(&system, depth_damping);
                    black_box(linearized)
                });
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

/// The GPU assembly alone behind the trait: the adjuster reads `B`, `E`, `C`, `v`, `u` back and reduces,
/// solves and retracts on the host, as before the Schur and retraction kernels existed.
struct AssemblyOnly(GpuAssembly);

impl HessianAssembly for AssemblyOnly {
    fn linearize(&mut self, input: &AssemblyInput<'_>, out: &mut NormalEquations) -> dvo360_core::Result<()> {
        self.0.linearize(input, out)
    }

    fn cost(&mut self, input: &AssemblyInput<'_>) -> dvo360_core::Result<CostSummary> {
        self.0.cost(input)
    }
}

fn ba_call_assembly_only(c: &mut Criterion) {
    let Some(context) = context() else { return };
    let mut group = c.benchmark_group("ba_call_gpu_assembly_only");
    let mut ba = BundleAdjuster::with_assembly(AssemblyOnly(GpuAssembly::new(context)));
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

criterion_group! { name = benches; config = config(); targets = assembly, reduction, ba_call, ba_call_assembly_only }
criterion_main!(benches);
