//! The two-level correlation of the tracking loop (docs/pipeline.md §5.2) at the bundle-adjustment benchmark's edge counts:
//! random 128-d features on a 128×64 feature grid (a 512×256 frame), reprojections spread over the grid and
//! straddling the seam, seam-aware mode.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dvo360_benches::{BA_SIZES, criterion_config, smoke};
use dvo360_core::net::FMAP_DIM;
use dvo360_core::synthetic::rng;
use dvo360_core::track::CorrelationMode;
use dvo360_core::track::correlation::{CORR_DIM, CorrEdge, PATCH_PIXELS, correlate};
use dvo360_core::track::features::FramePyramid;
use rand::RngExt;

fn correlation(c: &mut Criterion) {
    let (h, w) = (64, 128);
    let mut r = rng(7);
    let frames: Vec<FramePyramid> = (0..4)
        .map(|_| {
            let chw: Vec<f32> = (0..FMAP_DIM * h * w)
                .map(|_| r.random_range(-1.0f32..1.0))
                .collect();
            let mut p = FramePyramid::default();
            p.fill(&chw, FMAP_DIM, h, w).unwrap_or_else(|e| panic!("{e}"));
            p
        })
        .collect();
    let patches: Vec<f32> = (0..256 * PATCH_PIXELS * FMAP_DIM)
        .map(|_| r.random_range(-1.0f32..1.0))
        .collect();
    let mut group = c.benchmark_group("correlation");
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
        let stride = PATCH_PIXELS * FMAP_DIM;
        let list: Vec<CorrEdge<'_>> = (0..edges)
            .map(|e| CorrEdge {
                patch: &patches[(e % 256) * stride..(e % 256 + 1) * stride],
                frame: &frames[e % frames.len()],
                coords: &coords[e],
            })
            .collect();
        let mut out = vec![0.0f32; edges * CORR_DIM];
        group.throughput(Throughput::Elements(edges as u64));
        group.bench_with_input(BenchmarkId::from_parameter(edges), &edges, |b, _| {
            b.iter(|| {
                correlate(black_box(&list), CorrelationMode::SeamAware, &mut out)
                    .unwrap_or_else(|e| panic!("{e}"));
            });
        });
    }
    group.finish();
}

fn config() -> Criterion {
    criterion_config(20, Duration::from_secs(4))
}

criterion_group! {
    name = benches;
    config = config();
    targets = correlation
}
criterion_main!(benches);
