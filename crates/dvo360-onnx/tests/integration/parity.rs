//! Rust onnxruntime against the Python onnxruntime outputs in `tests/data/onnx_parity` (written by
//! `python -m export.gen_fixtures`, one CPU thread): `models/classic` and the random-init model
//! (`python -m export --random-init 0`, re-exported here into a temporary folder; the export is deterministic).
//! Tolerance: 1e-5 of each tensor's largest magnitude.

use std::path::{Path, PathBuf};
use std::process::Command;

use dvo360_core::net::{EdgeGraph, FeatureMaps, FrameRgb, Networks, UpdateInput, UpdateOutput};
use dvo360_onnx::{ActiveProvider, OnnxNetworks};

use crate::common::{bytes_u8, config, f32s, relative_error, root, usizes};

const TOLERANCE: f32 = 1e-5;
const CASES: [&str; 3] = ["update0", "update1", "update2"];

fn check_model(dir: &Path, outputs: &str) {
    let mut networks = OnnxNetworks::load(dir, &config()).unwrap();
    assert_eq!(networks.provider(), ActiveProvider::Cpu);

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
        let edges = |name: &str| usizes(&format!("{case}_{name}.npy"));
        let graph = EdgeGraph::from_edges(&edges("ii"), &edges("jj"), &edges("kk")).unwrap();
        let (_, net) = f32s(&format!("{case}_net.npy"));
        let (_, inp) = f32s(&format!("{case}_inp.npy"));
        let (_, corr) = f32s(&format!("{case}_corr.npy"));
        let input = UpdateInput {
            net: &net,
            inp: &inp,
            corr: &corr,
            graph: &graph,
        };
        networks.update(&input, &mut out).unwrap();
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
    check_model(&root().join("models/classic"), "classic");
}

fn export_random_init() -> PathBuf {
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("random_init_0");
    let python = root().join(".venv/bin/python");
    let status = Command::new(&python)
        .args(["-m", "export", "--random-init", "0", "--out"])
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
    check_model(&export_random_init(), "random_init_0");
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
