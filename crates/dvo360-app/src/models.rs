//! Where the networks come from: the model folder (given or the default one) and the onnxruntime library,
//! searched from the same roots.

use std::path::{Path, PathBuf};

use dvo360_core::track::{GraphPrecision, TrackConfig};
use dvo360_onnx::{ExecutionProvider, OnnxConfig, OnnxNetworks, locate};

/// `dir` if given, else the default model found from `roots` (see [`locate::default_model`]). A `dir` that is
/// no model folder but the bare name of a shipped one (`--model lite64`) is that model, found from `roots` as
/// the default is ([`locate::shipped_model`]); a folder of that name in the working directory comes first. A
/// bare name that is neither, and names nothing on disk, is an error that lists the shipped models; any other
/// path is returned as it is (loading it says what is missing).
pub fn model_dir(dir: Option<&Path>, roots: &[PathBuf]) -> dvo360_onnx::Result<PathBuf> {
    let Some(dir) = dir else {
        return locate::default_model(roots);
    };
    if dir.join("model.json").is_file() {
        return Ok(dir.to_path_buf());
    }
    let Some(name) = dir.to_str() else {
        return Ok(dir.to_path_buf());
    };
    if let Some(found) = locate::shipped_model(name, roots) {
        return Ok(found);
    }
    if dir.components().count() == 1 && !dir.exists() {
        return Err(dvo360_onnx::OnnxError::UnknownModel {
            name: name.to_string(),
            shipped: locate::shipped_models(roots),
        });
    }
    Ok(dir.to_path_buf())
}

/// Loads the networks in `dir` on `provider` (which falls back from CUDA to the CPU as
/// [`OnnxNetworks::load`] describes) with `threads` intra-op threads (0: one per core) and the graphs `config`'s
/// `encoder_precision` and `update_precision` pick, with the onnxruntime library found from `roots` if any.
pub fn load_networks(
    dir: &Path,
    provider: ExecutionProvider,
    threads: usize,
    config: &TrackConfig,
    roots: &[PathBuf],
) -> dvo360_onnx::Result<OnnxNetworks> {
    load(
        dir,
        provider,
        threads,
        config.encoder_precision,
        config.update_precision,
        roots,
    )
}

fn load(
    dir: &Path,
    provider: ExecutionProvider,
    threads: usize,
    encoder: GraphPrecision,
    update: GraphPrecision,
    roots: &[PathBuf],
) -> dvo360_onnx::Result<OnnxNetworks> {
    let config = OnnxConfig {
        intra_op_threads: threads,
        execution_provider: provider,
        library: locate::locate_library(roots).ok().map(|l| l.path),
        encoder_precision: encoder,
        update_precision: update,
    };
    OnnxNetworks::load(dir, &config)
}

/// The model of `networks` (loaded from `dir`) loaded a second time for encoding frames ahead on a thread of
/// their own ([`crate::outputs::track_source`]): on the provider `networks` settled on, so that a fallback is
/// not reported twice, with the graphs `networks` runs and half of `threads` (0: the cores).
pub fn load_encoder_ahead(
    networks: &OnnxNetworks,
    dir: &Path,
    threads: usize,
    roots: &[PathBuf],
) -> dvo360_onnx::Result<OnnxNetworks> {
    let threads = match threads {
        0 => std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get),
        n => n,
    };
    load(
        dir,
        networks.provider().into(),
        threads.div_ceil(2),
        networks.encoder_precision(),
        networks.update_precision(),
        roots,
    )
}
