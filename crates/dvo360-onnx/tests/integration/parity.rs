//! Rust onnxruntime against the Python onnxruntime outputs in `tests/data/onnx_parity` (written by
//! `python -m export.fixtures onnx_parity`, one CPU thread): `models/classic`, the random-init model
//! (`python -m export --random-init 0`) and a random-init model of other widths (`... --dim 64 --fmap-dim 32`,
//! whose update reads the first 64 columns of the fixtures' `net` and `inp`), both re-exported here into a
//! temporary folder (the export is deterministic). Tolerance: 1e-5 of each tensor's largest magnitude.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use dvo360_core::ba::Edge;
use dvo360_core::net::{
    EdgeGraph, FeatureMaps, FrameRgb, HIDDEN_DIM, ModelDims, Networks, UpdateInput, UpdateOutput,
};
use dvo360_core::track::{TrackConfig, Tracker};
use dvo360_onnx::{ActiveProvider, OnnxNetworks};
use dvo360_synth::render::{MotionKind, ProceduralMotion, RenderSettings, Renderer, Scene, SceneKind};

use crate::common::{bytes_u8, config, f32s, i64s, relative_error, root};

const TOLERANCE: f32 = 1e-5;
const CASES: [&str; 3] = ["update0", "update1", "update2"];

/// The first `keep` columns of each `width`-wide row of `values`.
fn columns(values: &[f32], width: usize, keep: usize) -> Vec<f32> {
    values
        .chunks_exact(width)
        .flat_map(|row| &row[..keep])
        .copied()
        .collect()
}

fn check_model(dir: &Path, outputs: &str, dims: ModelDims) {
    let mut networks = OnnxNetworks::load(dir, &config()).unwrap();
    assert_eq!(networks.provider(), ActiveProvider::Cpu);
    // Every parity check runs with the sessions on the shared arena.
    assert!(networks.shares_memory_arena());
    assert_eq!(networks.dims(), dims);
    assert_eq!(networks.info().dims, dims);

    let (shape, frames) = bytes_u8("encoder_frame_rgb.npy");
    let (height, width) = (shape[1], shape[2]);
    let (_, fmap) = f32s(&format!("{outputs}/encoder_fmap.npy"));
    let (_, imap) = f32s(&format!("{outputs}/encoder_imap.npy"));
    let mut maps = FeatureMaps::default();
    let frame_bytes = height * width * 3;
    for n in 0..shape[0] {
        let frame = FrameRgb {
            width,
            height,
            data: &frames[n * frame_bytes..(n + 1) * frame_bytes],
        };
        networks.encode(&frame, &mut maps).unwrap();
        assert_eq!((maps.height, maps.width), (height / 4, width / 4));
        let (f, i) = (maps.fmap.len(), maps.imap.len());
        let plane = maps.height * maps.width;
        assert_eq!((f, i), (dims.fmap * plane, dims.imap * plane));
        assert!(
            relative_error(&maps.fmap, &fmap[n * f..(n + 1) * f]) <= TOLERANCE,
            "{outputs} fmap {n}"
        );
        assert!(
            relative_error(&maps.imap, &imap[n * i..(n + 1) * i]) <= TOLERANCE,
            "{outputs} imap {n}"
        );
    }

    let mut out = UpdateOutput::default();
    for case in CASES {
        let column = |name: &str| i64s(&format!("{case}_{name}.npy"));
        let edges = Edge::from_columns(&column("ii"), &column("jj"), &column("kk")).unwrap();
        let graph = EdgeGraph::from_edges(&edges).unwrap();
        let (_, net) = f32s(&format!("{case}_net.npy"));
        let (_, inp) = f32s(&format!("{case}_inp.npy"));
        let (net, inp) = (
            columns(&net, HIDDEN_DIM, dims.hidden),
            columns(&inp, HIDDEN_DIM, dims.imap),
        );
        let (_, corr) = f32s(&format!("{case}_corr.npy"));
        let input = UpdateInput {
            net: &net,
            inp: &inp,
            corr: &corr,
            graph: &graph,
        };
        networks.update(&input, &mut out).unwrap();
        let edges = graph.edges();
        assert_eq!(
            (out.net.len(), out.delta.len(), out.weight.len()),
            (edges * dims.hidden, 2 * edges, 2 * edges)
        );
        for (name, ours) in [
            ("net_out", &out.net),
            ("delta", &out.delta),
            ("weight", &out.weight),
        ] {
            let (_, reference) = f32s(&format!("{outputs}/{case}_{name}.npy"));
            let error = relative_error(ours, &reference);
            assert!(
                error <= TOLERANCE,
                "{outputs} {case} {name}: relative error {error}"
            );
        }
    }
}

#[test]
fn classic_model_matches_python_onnxruntime() {
    check_model(&root().join("models/classic"), "classic", ModelDims::REFERENCE);
}

/// `python -m export --random-init 0 ARGS --out TMP/name`.
fn export_random_init(name: &str, args: &[&str]) -> PathBuf {
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let python = root().join(".venv/bin/python");
    let status = Command::new(&python)
        .args(["-m", "export", "--random-init", "0"])
        .args(args)
        .arg("--out")
        .arg(&out)
        .current_dir(root())
        .output()
        .unwrap_or_else(|e| panic!("{} -m export: {e} (run `make setup`)", python.display()));
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    out
}

#[test]
fn random_init_model_matches_python_onnxruntime() {
    let dir = export_random_init("random_init_0", &[]);
    check_model(&dir, "random_init_0", ModelDims::REFERENCE);
}

/// Widths of the fixtures' narrow model.
const NARROW: ModelDims = ModelDims {
    fmap: 32,
    imap: 64,
    hidden: 64,
};

/// The narrow model, exported once for the tests that share it.
fn export_narrow() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| export_random_init("random_init_0_d64_f32", &["--dim", "64", "--fmap-dim", "32"]))
}

#[test]
fn model_of_other_widths_matches_python_onnxruntime() {
    check_model(export_narrow(), "random_init_0_d64_f32", NARROW);
}

#[test]
fn model_of_other_widths_runs_the_tracker() {
    let networks = OnnxNetworks::load(export_narrow(), &config()).unwrap();
    let mut config = TrackConfig::preset("fast").unwrap();
    // Random weights predict arbitrary flow: accept every frame so that the loop initialises.
    config.motion_probe_threshold = 0.0;
    let mut tracker = Tracker::new(config, networks).unwrap();
    assert_eq!(tracker.dims(), NARROW);
    let (width, height) = (128, 64);
    let renderer = Renderer::new(RenderSettings {
        width,
        height,
        ..RenderSettings::default()
    })
    .unwrap();
    let scene = Scene::new(SceneKind::Room, 5);
    let motion = ProceduralMotion::new(&scene, MotionKind::Easy, 5);
    let frames = 12;
    for i in 0..frames {
        let frame = renderer.render_frame(&scene, &motion, i);
        let image = FrameRgb {
            width,
            height,
            data: &frame.rgb,
        };
        tracker.push(image, frame.time).unwrap();
    }
    let result = tracker.finish().unwrap();
    assert_eq!(result.trajectory.len(), frames);
    assert!(
        result.stats.initialized && result.stats.updates > 0,
        "{:?}",
        result.stats
    );
}

#[test]
fn encoder_follows_frame_size_changes() {
    let mut networks = OnnxNetworks::load(&root().join("models/classic"), &config()).unwrap();
    let mut maps = FeatureMaps::default();
    for (height, width) in [(32, 64), (48, 96), (32, 64)] {
        let data = vec![128_u8; height * width * 3];
        let frame = FrameRgb {
            width,
            height,
            data: &data,
        };
        networks.encode(&frame, &mut maps).unwrap();
        assert_eq!((maps.height, maps.width), (height / 4, width / 4));
        assert_eq!(maps.fmap.len(), 128 * height * width / 16);
        assert_eq!(maps.imap.len(), 384 * height * width / 16);
    }
    let data = vec![0_u8; 40 * 64 * 3];
    let err = networks
        .encode(
            &FrameRgb {
                width: 64,
                height: 40,
                data: &data,
            },
            &mut maps,
        )
        .unwrap_err();
    assert!(err.to_string().contains("64x40"), "{err}");
}
