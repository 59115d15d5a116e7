//! The two-level correlation of the tracking loop (docs/pipeline.md §5.2) at the bundle-adjustment benchmark's
//! edge counts: random 128-d features on a 128×64 feature grid (a 512×256 frame), reprojections spread over the
//! grid and straddling the seam, seam-aware mode. Four variants in one run: the portable kernel on `f32` maps
//! (pulp's dispatch), the native kernel on `f32` maps, the widening native kernel on bfloat16 maps (AVX2) and
//! the fastest native kernel on bfloat16 maps (AVX-512's bfloat16 dot products where the CPU has them); the two
//! bfloat16 ones again at the light model's 64 channels (`correlation_64`).

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dvo360_benches::{BA_SIZES, criterion_config, smoke};
use dvo360_core::net::FMAP_DIM;
use dvo360_core::synthetic::rng;
use dvo360_core::track::CorrelationMode;
use dvo360_core::track::correlation::{
    CORR_DIM, CorrEdge, Kernel, PATCH_PIXELS, bf16_dot_kernel_available, correlate_with,
    native_kernel_available,
};
use dvo360_core::track::features::{Bf16, FramePyramid, PyramidRef};
use rand::RngExt;

fn correlation(c: &mut Criterion) {
    if !native_kernel_available() {
        eprintln!("correlation: no native kernel on this CPU, the native rows run the portable kernel");
    }
    if !bf16_dot_kernel_available() {
        eprintln!("correlation: no AVX-512 BF16 on this CPU, bf16_native runs the widening kernel");
    }
    // The reference width, every variant; the light model's (`models/lite64`), the two bfloat16 kernels.
    width(
        c,
        "correlation",
        FMAP_DIM,
        &[
            "f32_portable",
            "f32_native",
            "bf16_avx2",
            "bf16_widening",
            "bf16_native",
        ],
    );
    width(
        c,
        "correlation_64",
        64,
        &["bf16_avx2", "bf16_widening", "bf16_native"],
    );
}

/// The benchmark group `name` over features `channels` wide, the `variants` named.
fn width(c: &mut Criterion, name: &str, channels: usize, variants: &[&str]) {
    let (h, w) = (64, 128);
    let mut r = rng(7);
    let frames: Vec<FramePyramid> = (0..4)
        .map(|_| {
            let chw: Vec<f32> = (0..channels * h * w)
                .map(|_| r.random_range(-1.0f32..1.0))
                .collect();
            let mut p = FramePyramid::default();
            p.fill(&chw, channels, h, w).unwrap_or_else(|e| panic!("{e}"));
            p
        })
        .collect();
    let rounded: Vec<FramePyramid<Bf16>> = frames
        .iter()
        .map(|f| {
            let mut p = FramePyramid::default();
            p.fill_rounded(f);
            p
        })
        .collect();
    let patches: Vec<f32> = (0..256 * PATCH_PIXELS * channels)
        .map(|_| r.random_range(-1.0f32..1.0))
        .collect();
    let mut group = c.benchmark_group(name);
    let sizes: Vec<usize> = if smoke() {
        vec![64]
    } else {
        BA_SIZES.iter().map(|&(e, _)| e).collect()
    };
    for edges in sizes {
        let coords: Vec<[[f32; 2]; PATCH_PIXELS]> = (0..edges)
            .map(|_| {
                let (x, y) = (
                    r.random_range(-2.0f32..w as f32 + 2.0),
                    r.random_range(1.0f32..h as f32 - 2.0),
                );
                std::array::from_fn(|i| [x + (i % 3) as f32, y + (i / 3) as f32])
            })
            .collect();
        let stride = PATCH_PIXELS * channels;
        let patch = |e: usize| &patches[(e % 256) * stride..(e % 256 + 1) * stride];
        let f32_edges: Vec<CorrEdge<'_>> = (0..edges)
            .map(|e| {
                let frame = PyramidRef::F32(&frames[e % frames.len()]);
                CorrEdge {
                    patch: patch(e),
                    frame,
                    coords: &coords[e],
                }
            })
            .collect();
        let bf16_edges: Vec<CorrEdge<'_>> = (0..edges)
            .map(|e| {
                let frame = PyramidRef::Bf16(&rounded[e % rounded.len()]);
                CorrEdge {
                    patch: patch(e),
                    frame,
                    coords: &coords[e],
                }
            })
            .collect();
        let mut out = vec![0.0f32; edges * CORR_DIM];
        group.throughput(Throughput::Elements(edges as u64));
        let all = [
            ("f32_portable", &f32_edges, Kernel::Portable),
            ("f32_native", &f32_edges, Kernel::Native),
            ("bf16_avx2", &bf16_edges, Kernel::NativeAvx2),
            ("bf16_widening", &bf16_edges, Kernel::NativeWidening),
            ("bf16_native", &bf16_edges, Kernel::Native),
        ];
        for (name, list, kernel) in all.into_iter().filter(|(n, ..)| variants.contains(n)) {
            group.bench_with_input(BenchmarkId::new(name, edges), &edges, |b, _| {
                b.iter(|| {
                    correlate_with(black_box(list), CorrelationMode::SeamAware, kernel, &mut out)
                        .unwrap_or_else(|e| panic!("{e}"));
                });
            });
        }
    }
    group.finish();
}

fn config() -> Criterion {
    criterion_config(10, Duration::from_secs(3))
}

criterion_group! {
    name = benches;
    config = config();
    targets = correlation
}
criterion_main!(benches);
