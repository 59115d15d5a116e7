//! Loading refuses missing, corrupt and mismatched models with an error naming the file and what was expected.

use std::path::{Path, PathBuf};

use dvo360_core::net::{ModelDims, Networks};
use dvo360_onnx::{ExecutionProvider, OnnxError, OnnxNetworks};

use crate::common::{config, root};

/// A copy of `models/classic` in a fresh temporary folder.
fn classic_copy(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("loading_{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for file in ["model.json", "encoder.onnx", "update.onnx"] {
        std::fs::copy(root().join("models/classic").join(file), dir.join(file)).unwrap();
    }
    dir
}

fn load_error(dir: &Path) -> OnnxError {
    OnnxNetworks::load(dir, &config()).unwrap_err()
}

#[test]
fn classic_model_loads() {
    let networks = OnnxNetworks::load(&root().join("models/classic"), &config()).unwrap();
    assert_eq!(networks.info().name, "classic");
    assert_eq!(networks.info().kind, "classic");
    assert_eq!(networks.info().dims, ModelDims::REFERENCE);
    assert_eq!(networks.dims(), ModelDims::REFERENCE);
}

#[test]
fn missing_model_json_is_named() {
    let dir = classic_copy("no_json");
    std::fs::remove_file(dir.join("model.json")).unwrap();
    let err = load_error(&dir);
    assert!(
        matches!(&err, OnnxError::Read { path, .. } if path == &dir.join("model.json")),
        "{err}"
    );
    assert!(err.to_string().contains("model.json"), "{err}");
}

#[test]
fn a_bad_model_file_keeps_its_cause() {
    use std::error::Error as _;
    let dir = classic_with_json("bad_json", &[("{", "{{")]);
    let err = load_error(&dir);
    assert!(
        matches!(&err, OnnxError::Json { path, .. } if path == &dir.join("model.json")),
        "{err}"
    );
    let cause = err.source().unwrap();
    assert!(cause.downcast_ref::<serde_json::Error>().is_some(), "{cause:?}");

    std::fs::remove_file(dir.join("model.json")).unwrap();
    let err = load_error(&dir);
    let cause = err.source().and_then(|e| e.downcast_ref::<std::io::Error>());
    assert_eq!(
        cause.map(std::io::Error::kind),
        Some(std::io::ErrorKind::NotFound),
        "{err:?}"
    );
}

/// `models/classic` with the first `from` replaced by `to` in its `model.json`, for each `(from, to)`.
fn classic_with_json(name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let dir = classic_copy(name);
    let mut text = std::fs::read_to_string(dir.join("model.json")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{from}");
        text = text.replacen(from, to, 1);
    }
    std::fs::write(dir.join("model.json"), text).unwrap();
    dir
}

#[test]
fn dims_in_model_json_that_the_graphs_contradict_are_reported() {
    // model.json's widths are the model's own, so the graphs' declared shapes are checked against them.
    let dir = classic_with_json("dims", &[("\"fmap\": 128", "\"fmap\": 64")]);
    let message = load_error(&dir).to_string();
    assert!(
        message.contains(
            "encoder.onnx: output fmap: expected shape [?, 64, ?, ?] (dims.fmap = 64 in model.json), \
             found shape [?, 128, ?, ?]"
        ),
        "{message}"
    );
    let wider = [
        ("\"imap\": 384", "\"imap\": 512"),
        ("\"hidden\": 384", "\"hidden\": 512"),
    ];
    let dir = classic_with_json("dims_wide", &wider);
    let message = load_error(&dir).to_string();
    assert!(
        message.contains(
            "encoder.onnx: output imap: expected shape [?, 512, ?, ?] (dims.imap = 512 in model.json), \
             found shape [?, 384, ?, ?]"
        ),
        "{message}"
    );
}

#[test]
fn dims_that_cannot_run_are_reported() {
    let dir = classic_with_json("imap_hidden", &[("\"imap\": 384", "\"imap\": 256")]);
    let err = load_error(&dir);
    assert!(
        matches!(&err, OnnxError::Mismatch { path, field, .. } if path == &dir.join("model.json") && field == "dims.imap"),
        "{err}"
    );
    assert!(
        err.to_string().contains(
            "model.json: dims.imap: expected dims.hidden = 384 (the update adds inp to net, so they must be \
             equal), found 256"
        ),
        "{err}"
    );
    for (from, to, field) in [
        ("\"hidden\": 384", "\"hidden\": 0", "dims.hidden"),
        ("\"fmap\": 128", "\"fmap\": \"128\"", "dims.fmap"),
        ("\"fmap\": 128,", "", "dims.fmap"),
    ] {
        let dir = classic_with_json("dims_type", &[(from, to)]);
        let message = load_error(&dir).to_string();
        assert!(
            message.contains(&format!("model.json: {field}: expected a positive integer")),
            "{message}"
        );
    }
    let dir = classic_with_json("corr", &[("\"corr\": 882", "\"corr\": 900")]);
    let message = load_error(&dir).to_string();
    assert!(
        message.contains("model.json: dims.corr: expected 882, found 900"),
        "{message}"
    );
}

#[test]
fn corrupt_and_missing_onnx_files_are_named() {
    let dir = classic_copy("corrupt");
    std::fs::write(dir.join("update.onnx"), b"\x08\x08\xff").unwrap();
    let err = load_error(&dir);
    assert!(
        matches!(&err, OnnxError::Corrupt { path, .. } if path == &dir.join("update.onnx")),
        "{err}"
    );
    std::fs::remove_file(dir.join("encoder.onnx")).unwrap();
    let err = load_error(&dir);
    assert!(
        matches!(&err, OnnxError::Read { path, .. } if path == &dir.join("encoder.onnx")),
        "{err}"
    );
}

#[test]
fn wrong_opset_is_reported() {
    let dir = classic_copy("opset");
    // ir_version 8, an empty graph, opset_import { version: 17 }.
    std::fs::write(
        dir.join("update.onnx"),
        [0x08, 0x08, 0x3a, 0x00, 0x42, 0x02, 0x10, 0x11],
    )
    .unwrap();
    let message = load_error(&dir).to_string();
    assert!(
        message.contains("update.onnx: opset (ai.onnx): expected 18, found 17"),
        "{message}"
    );
}

#[test]
fn wrong_input_shape_is_reported() {
    let dir = classic_copy("shape");
    let path = dir.join("encoder.onnx");
    let mut bytes = std::fs::read(&path).unwrap();
    // The first dimension of `stem_index` (dim_value 49, bytes 08 31) becomes 48.
    let name = bytes.windows(10).rposition(|w| w == b"stem_index").unwrap(); // the graph input, after the nodes
    let at = (name..name + 24)
        .find(|&i| bytes[i..i + 4] == [0x0a, 0x02, 0x08, 0x31])
        .unwrap();
    bytes[at + 3] = 0x30;
    std::fs::write(&path, bytes).unwrap();
    let message = load_error(&dir).to_string();
    assert!(
        message.contains("encoder.onnx: input stem_index: expected shape [49, ?, ?], found shape [48, ?, ?]"),
        "{message}"
    );
}

#[test]
fn execution_provider_names_parse() {
    assert_eq!(
        "cpu".parse::<ExecutionProvider>().unwrap(),
        ExecutionProvider::Cpu
    );
    assert_eq!(
        "auto".parse::<ExecutionProvider>().unwrap(),
        ExecutionProvider::Auto
    );
    assert_eq!(
        "cuda".parse::<ExecutionProvider>().unwrap(),
        ExecutionProvider::Cuda
    );
    assert!("gpu".parse::<ExecutionProvider>().is_err());
}

#[test]
fn auto_provider_falls_back_to_the_cpu_without_cuda() {
    let mut cfg = config();
    cfg.execution_provider = ExecutionProvider::Auto;
    let networks = OnnxNetworks::load(&root().join("models/classic"), &cfg).unwrap();
    cfg.execution_provider = ExecutionProvider::Cuda;
    match OnnxNetworks::load(&root().join("models/classic"), &cfg) {
        // The pip onnxruntime wheel has no CUDA provider: auto falls back, cuda is refused.
        Err(err) => {
            assert_eq!(networks.provider(), dvo360_onnx::ActiveProvider::Cpu);
            assert!(err.to_string().contains("CUDAExecutionProvider"), "{err}");
        }
        Ok(cuda) => assert_eq!(cuda.provider(), dvo360_onnx::ActiveProvider::Cuda),
    }
}
