//! The 8-bit graphs (`graphs.encoder_int8` and `graphs.update_int8`, written by `python -m export.quantize`):
//! which graphs `encoder_precision` and `update_precision` load, how far their outputs are from the float32
//! graphs' (the encoder on rendered frames, the update on the parity fixtures' edge graphs), and the refusal of
//! `int8` for a model without one.

use std::path::PathBuf;

use dvo360_core::ba::Edge;
use dvo360_core::net::{EdgeGraph, FeatureMaps, FrameRgb, HIDDEN_DIM, Networks, UpdateInput, UpdateOutput};
use dvo360_onnx::{GraphPrecision, OnnxConfig, OnnxError, OnnxNetworks};
use dvo360_synth::render::{MotionKind, ProceduralMotion, RenderSettings, Renderer, Scene, SceneKind};
use serde_json::Value;

use crate::common::{config, f32s, i64s, root};

/// The largest relative rms difference from the float32 maps accepted for a quantized encoder: about twice
/// what `python -m export.quantize` measures for das128 (fmap 0.07, imap 0.014) on its held-out frames.
const FMAP_BOUND: f64 = 0.15;
const IMAP_BOUND: f64 = 0.04;
/// The same for the 8-bit update, output by output: about twice what the quantizer measures on random inputs
/// (net_out 0.009, delta 0.021, weight 0.031).
const UPDATE_BOUNDS: [(&str, f64); 3] = [("net_out", 0.03), ("delta", 0.06), ("weight", 0.08)];

/// Both graphs at `precision`.
fn with_precision(precision: GraphPrecision) -> OnnxConfig {
    OnnxConfig {
        encoder_precision: precision,
        update_precision: precision,
        ..config()
    }
}

/// rms of `a - b` over rms of `b`.
fn rms_relative(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let num: f64 = a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| f64::from(*y).powi(2)).sum();
    (num / den).sqrt()
}

/// The shipped learned model, which has an 8-bit encoder.
fn das128() -> PathBuf {
    root().join("models/das128")
}

#[test]
fn the_precision_settings_pick_the_graphs() {
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(das128().join("model.json")).unwrap()).unwrap();
    assert!(
        meta["graphs"]["encoder_int8"]["file"].is_string(),
        "models/das128 ships an 8-bit encoder"
    );
    for (asked, runs) in [
        (GraphPrecision::Auto, GraphPrecision::Int8),
        (GraphPrecision::Int8, GraphPrecision::Int8),
        (GraphPrecision::F32, GraphPrecision::F32),
    ] {
        let networks = OnnxNetworks::load(&das128(), &with_precision(asked)).unwrap();
        assert_eq!(networks.encoder_precision(), runs, "asked {asked:?}");
    }
    // A model without one runs its float32 encoder under `auto`.
    let classic = OnnxNetworks::load(
        &root().join("models/classic"),
        &with_precision(GraphPrecision::Auto),
    );
    assert_eq!(classic.unwrap().encoder_precision(), GraphPrecision::F32);
}

#[test]
fn int8_without_an_8bit_graph_is_refused_with_the_way_to_make_one() {
    let dir = root().join("models/classic");
    for (graph, config) in [
        ("encoder", with_precision(GraphPrecision::Int8)),
        (
            "update",
            OnnxConfig {
                update_precision: GraphPrecision::Int8,
                ..config()
            },
        ),
    ] {
        let err = OnnxNetworks::load(&dir, &config).unwrap_err();
        assert!(
            matches!(&err, OnnxError::NoInt8Graph { graph: g, path, .. } if *g == graph && path == &dir.join("model.json")),
            "{err}"
        );
        let text = err.to_string();
        assert!(
            text.contains(&format!("{graph}_precision = int8")) && text.contains("python -m export.quantize"),
            "{text}"
        );
    }
}

#[test]
fn a_missing_8bit_encoder_file_is_named() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("int8_missing_file");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for file in ["model.json", "encoder.onnx", "update.onnx", "update.int8.onnx"] {
        std::fs::copy(das128().join(file), dir.join(file)).unwrap();
    }
    let err = OnnxNetworks::load(&dir, &with_precision(GraphPrecision::Auto)).unwrap_err();
    assert!(
        matches!(&err, OnnxError::Read { path, .. } if path == &dir.join("encoder.int8.onnx")),
        "{err}"
    );
    // The float32 encoder does not need it.
    let encoder_f32 = OnnxConfig {
        encoder_precision: GraphPrecision::F32,
        ..with_precision(GraphPrecision::Auto)
    };
    let networks = OnnxNetworks::load(&dir, &encoder_f32).unwrap();
    assert_eq!(networks.encoder_precision(), GraphPrecision::F32);
    assert_eq!(networks.update_precision(), GraphPrecision::Int8);
}

#[test]
fn int8_maps_stay_close_to_the_float32_maps() {
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(das128().join("model.json")).unwrap()).unwrap();
    let quantized: Vec<&str> = meta["graphs"]["encoder_int8"]["quantized"]["nets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let mut exact = OnnxNetworks::load(&das128(), &with_precision(GraphPrecision::F32)).unwrap();
    let mut int8 = OnnxNetworks::load(&das128(), &with_precision(GraphPrecision::Int8)).unwrap();
    let (width, height) = (512, 256);
    let renderer = Renderer::new(RenderSettings {
        width,
        height,
        ..RenderSettings::default()
    })
    .unwrap();
    // Scenes and seeds of neither the calibration (broad world, seeds from 9 100 000) nor validation.
    for (kind, seed) in [
        (SceneKind::Room, 41),
        (SceneKind::Street, 42),
        (SceneKind::Field, 43),
    ] {
        let scene = Scene::new(kind, seed);
        let motion = ProceduralMotion::new(&scene, MotionKind::Easy, seed);
        let frame = renderer.render_frame(&scene, &motion, 3);
        let image = FrameRgb {
            width,
            height,
            data: &frame.rgb,
        };
        let (mut a, mut b) = (FeatureMaps::default(), FeatureMaps::default());
        exact.encode(&image, &mut a).unwrap();
        int8.encode(&image, &mut b).unwrap();
        for (net, ours, reference, bound) in [
            ("fnet", &b.fmap, &a.fmap, FMAP_BOUND),
            ("inet", &b.imap, &a.imap, IMAP_BOUND),
        ] {
            let error = rms_relative(ours, reference);
            if quantized.contains(&net) {
                assert!(error > 0.0 && error <= bound, "{kind:?} {net}: {error}");
            } else {
                assert_eq!(ours, reference, "{kind:?} {net} is not quantized");
            }
        }
    }
}

#[test]
fn int8_update_stays_close_to_the_float32_update() {
    let mut exact = OnnxNetworks::load(&das128(), &with_precision(GraphPrecision::F32)).unwrap();
    let mut int8 = OnnxNetworks::load(&das128(), &with_precision(GraphPrecision::Int8)).unwrap();
    let hidden = exact.dims().hidden;
    // The parity fixtures' three edge graphs, their 384-wide net and inp cut to the model's width.
    let narrow = |values: Vec<f32>| -> Vec<f32> {
        values
            .chunks_exact(HIDDEN_DIM)
            .flat_map(|row| &row[..hidden])
            .copied()
            .collect()
    };
    for case in ["update0", "update1", "update2"] {
        let column = |name: &str| i64s(&format!("{case}_{name}.npy"));
        let edges = Edge::from_columns(&column("ii"), &column("jj"), &column("kk")).unwrap();
        let graph = EdgeGraph::from_edges(&edges).unwrap();
        let net = narrow(f32s(&format!("{case}_net.npy")).1);
        let inp = narrow(f32s(&format!("{case}_inp.npy")).1);
        let corr = f32s(&format!("{case}_corr.npy")).1;
        let input = UpdateInput {
            net: &net,
            inp: &inp,
            corr: &corr,
            graph: &graph,
        };
        let (mut a, mut b) = (UpdateOutput::default(), UpdateOutput::default());
        exact.update(&input, &mut a).unwrap();
        int8.update(&input, &mut b).unwrap();
        for ((name, bound), ours, reference) in [
            (UPDATE_BOUNDS[0], &b.net, &a.net),
            (UPDATE_BOUNDS[1], &b.delta, &a.delta),
            (UPDATE_BOUNDS[2], &b.weight, &a.weight),
        ] {
            let error = rms_relative(ours, reference);
            assert!(error > 0.0 && error <= bound, "{case} {name}: {error}");
        }
    }
}
