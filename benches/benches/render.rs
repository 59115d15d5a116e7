//! The scene renderer: frames per second at 512×256 (rotated-grid supersampling on edges, no blur, no
//! exposure drift) for each scene, walking its easy motion so that every sample renders a different view.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dvo360_benches::{criterion_config, smoke};
use dvo360_synth::render::{MotionKind, ProceduralMotion, RenderSettings, Renderer, Scene, SceneKind};

/// Frames of the motion cycled through: five seconds at 30 frames/s.
const VIEWS: usize = 150;

fn render(c: &mut Criterion) {
    let (width, height) = if smoke() { (128, 64) } else { (512, 256) };
    let settings = RenderSettings {
        width,
        height,
        ..RenderSettings::default()
    };
    let Ok(renderer) = Renderer::new(settings) else {
        panic!("{width}x{height} is a valid render size");
    };
    let mut group = c.benchmark_group(format!("render_{width}x{height}"));
    group.throughput(Throughput::Elements(1));
    for kind in SceneKind::ALL {
        let scene = Scene::new(kind, 0);
        let motion = ProceduralMotion::new(&scene, MotionKind::Easy, 0);
        let mut index = 0;
        group.bench_with_input(BenchmarkId::from_parameter(kind), &kind, |b, _| {
            b.iter(|| {
                index = (index + 1) % VIEWS;
                black_box(renderer.render_frame(&scene, &motion, index))
            });
        });
    }
    group.finish();
}

fn config() -> Criterion {
    criterion_config(30, Duration::from_secs(5))
}

criterion_group! { name = benches; config = config(); targets = render }
criterion_main!(benches);
