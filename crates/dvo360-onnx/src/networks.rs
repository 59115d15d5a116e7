//! [`OnnxNetworks`]: the [`Networks`] implementation on onnxruntime sessions.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::{Arc, OnceLock};

use dvo360_core::ErrorChain;
use dvo360_core::net::{
    self, CORR_DIM, EdgeGraph, FEATURE_STRIDE, FeatureMaps, FrameRgb, ModelDims, Networks, STEM_TAPS,
    UpdateInput, UpdateOutput,
};
use dvo360_core::track::GraphPrecision;
use ort::environment::Environment;
use ort::ep::{CUDA, ExecutionProvider as _, ExecutionProviderDispatch};
use ort::session::{Session, SessionOutputs};
use ort::value::TensorRef;

use crate::arena;
use crate::error::{LibraryError, OnnxError, Result};
use crate::model::{self, ModelInfo};

/// Environment variable naming the onnxruntime shared library (set by `.cargo/config.toml` and `make`).
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";

/// Where the graphs run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ExecutionProvider {
    /// CUDA when the loaded onnxruntime has it and it starts, otherwise the CPU (with one line on stderr).
    #[default]
    Auto,
    /// The CPU.
    Cpu,
    /// CUDA, or an error.
    Cuda,
}

impl FromStr for ExecutionProvider {
    type Err = OnnxError;

    fn from_str(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "cuda" => Ok(Self::Cuda),
            _ => Err(OnnxError::UnknownProvider {
                name: name.to_string(),
            }),
        }
    }
}

impl fmt::Display for ExecutionProvider {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Auto => "auto",
            Self::Cpu => "cpu",
            Self::Cuda => "cuda",
        })
    }
}

/// How to load a model.
#[derive(Debug, Clone, Default)]
pub struct OnnxConfig {
    /// Threads onnxruntime uses inside one operator; 0 lets onnxruntime choose (one per core).
    pub intra_op_threads: usize,
    /// Where the graphs run.
    pub execution_provider: ExecutionProvider,
    /// The onnxruntime library; `None` reads [`ORT_DYLIB_ENV`]. Only the first load in a process loads it.
    pub library: Option<PathBuf>,
    /// Which encoder graph runs: with [`GraphPrecision::Auto`] the model's 8-bit encoder on the CPU where it
    /// has one, the float32 encoder otherwise.
    pub encoder_precision: GraphPrecision,
    /// Which update graph runs, likewise.
    pub update_precision: GraphPrecision,
}

/// One graph of a model read from its folder: the float32 file and, where `precision` may pick it, the 8-bit
/// one.
struct GraphChoice<'a> {
    f32: (&'a Path, Vec<u8>),
    int8: Option<(&'a Path, Vec<u8>)>,
    precision: GraphPrecision,
}

impl<'a> GraphChoice<'a> {
    /// Reads the files of the graph `name` (`encoder` or `update`) of the model in `dir` that `precision` may
    /// run: `f32` always, `int8` (the model's 8-bit graph, if any) unless `precision` is `f32`; `int8` for a
    /// model without one is an error.
    fn read(
        name: &'static str,
        dir: &Path,
        f32: &'a Path,
        int8: Option<&'a Path>,
        precision: GraphPrecision,
    ) -> Result<Self> {
        let int8 = match (precision, int8) {
            (GraphPrecision::Int8, None) => {
                return Err(OnnxError::NoInt8Graph {
                    graph: name,
                    path: dir.join("model.json"),
                    dir: dir.to_path_buf(),
                });
            }
            (GraphPrecision::F32, _) | (GraphPrecision::Auto, None) => None,
            (GraphPrecision::Auto | GraphPrecision::Int8, Some(path)) => {
                Some((path, model::read_onnx(path)?))
            }
        };
        Ok(Self {
            f32: (f32, model::read_onnx(f32)?),
            int8,
            precision,
        })
    }

    /// The file to run, its bytes and its precision. On CUDA `auto` keeps the float32 graph: onnxruntime's CUDA
    /// provider lacks kernels for some of the quantized operators and would run them on the CPU.
    fn pick(&self, cuda: bool) -> (&'a Path, &[u8], GraphPrecision) {
        match &self.int8 {
            Some((path, bytes)) if !(cuda && self.precision == GraphPrecision::Auto) => {
                (path, bytes, GraphPrecision::Int8)
            }
            _ => (self.f32.0, &self.f32.1, GraphPrecision::F32),
        }
    }
}

/// Why the onnxruntime environment could not be made: the library path, what went wrong and onnxruntime's
/// own error, if it gave one.
type EnvironmentFailure = (PathBuf, &'static str, Option<LibraryError>);

/// The process-wide onnxruntime environment (onnxruntime allows one per process).
static ENVIRONMENT: OnceLock<std::result::Result<Environment, EnvironmentFailure>> = OnceLock::new();

/// Whether the environment has the CPU arena every session shares ([`arena::register_shared_arena`]).
static SHARED_ARENA: OnceLock<bool> = OnceLock::new();

/// Registers the shared arena on `env` once; `false` (after one line on stderr) if onnxruntime refused, when
/// each session keeps an arena of its own.
fn shared_arena(env: &Environment) -> bool {
    *SHARED_ARENA.get_or_init(|| match arena::register_shared_arena(env) {
        Ok(()) => true,
        Err(message) => {
            eprintln!("dvo360-onnx: no shared memory arena ({message}); each session keeps its own");
            false
        }
    })
}

fn environment(library: Option<&Path>) -> Result<&'static Environment> {
    let made = ENVIRONMENT.get_or_init(|| {
        let path = match library {
            Some(path) => path.to_path_buf(),
            None => match std::env::var_os(ORT_DYLIB_ENV).filter(|v| !v.is_empty()) {
                Some(value) => PathBuf::from(value),
                None => {
                    return Err((
                        PathBuf::from(format!("${ORT_DYLIB_ENV}")),
                        "not set: point it at a libonnxruntime.so",
                        None,
                    ));
                }
            },
        };
        if !path.is_file() {
            return Err((path, "no such file", None));
        }
        let failed = |e: LibraryError| (path.clone(), "cannot load it", Some(e));
        ort::init_from(&path)
            .map_err(|e| failed(Arc::new(e)))?
            .with_name("dvo360")
            .build()
            .map_err(|e| failed(Arc::new(e)))
    });
    made.as_ref()
        .map_err(|(path, message, source)| OnnxError::Library {
            path: path.clone(),
            message: (*message).to_owned(),
            source: source.clone(),
        })
}

/// The error of a failed onnxruntime call while running `graph`.
fn run_error(graph: &'static str) -> impl Fn(ort::Error) -> OnnxError + Copy {
    move |source| OnnxError::Run { graph, source }
}

/// The execution provider a loaded model actually runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActiveProvider {
    /// onnxruntime's CPU provider.
    Cpu,
    /// onnxruntime's CUDA provider.
    Cuda,
}

impl From<ActiveProvider> for ExecutionProvider {
    /// The provider that loads a model where `active` runs one, without falling back again.
    fn from(active: ActiveProvider) -> Self {
        match active {
            ActiveProvider::Cpu => Self::Cpu,
            ActiveProvider::Cuda => Self::Cuda,
        }
    }
}

/// The stem index of the last frame size seen.
#[derive(Debug)]
struct StemCache {
    height: usize,
    width: usize,
    h1: usize,
    w1: usize,
    index: Vec<i32>,
}

/// The DAS-Feat encoder and the update operator of one model folder, on onnxruntime.
///
/// Both sessions are built once by [`OnnxNetworks::load`]. The normalised image, the stem index (recomputed
/// only when the frame size changes) and the output vectors of the caller are reused from call to call.
pub struct OnnxNetworks {
    info: ModelInfo,
    provider: ActiveProvider,
    encoder: Session,
    /// The encoder graph `encoder` runs: [`GraphPrecision::F32`] or [`GraphPrecision::Int8`].
    encoder_precision: GraphPrecision,
    update: Session,
    /// The update graph `update` runs.
    update_precision: GraphPrecision,
    shared_arena: bool,
    stem: Option<StemCache>,
    image: Vec<f32>,
}

impl fmt::Debug for OnnxNetworks {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OnnxNetworks")
            .field("model", &self.info.dir)
            .field("provider", &self.provider)
            .finish_non_exhaustive()
    }
}

impl OnnxNetworks {
    /// Loads the model in `dir` (`model.json`; `encoder.onnx` and `update.onnx`, or the 8-bit graphs that
    /// `config.encoder_precision` and `config.update_precision` pick), checking `model.json`, each file's ONNX
    /// header and each graph's declared inputs and outputs against the contract, with the widths
    /// `model.json`'s `dims` states.
    pub fn load(dir: &Path, config: &OnnxConfig) -> Result<Self> {
        let info = ModelInfo::read(dir)?;
        let encoder_graph = GraphChoice::read(
            "encoder",
            dir,
            &info.encoder,
            info.encoder_int8.as_deref(),
            config.encoder_precision,
        )?;
        let update_graph = GraphChoice::read(
            "update",
            dir,
            &info.update,
            info.update_int8.as_deref(),
            config.update_precision,
        )?;
        let env = environment(config.library.as_deref())?;
        let shared = shared_arena(env);
        let providers = choose_provider(config.execution_provider)?;
        // `memory_pattern`: onnxruntime plans one arena block for all of a graph's intermediate tensors and
        // keeps it. For the encoder that block is the size of every activation at once (about half a GB at
        // 1920×960); without the plan each tensor is allocated as it is needed, with no measured slowdown. The
        // update operator keeps its plan: its tensors are small. With `shared`, both take their tensors from the
        // process's one arena (`arena`), which then holds the larger of the two working sets instead of both.
        let build = |path: &Path, bytes: &[u8], cuda: bool, memory_pattern: bool| -> Result<Session> {
            let session_error = |error: ort::Error| OnnxError::Session {
                path: path.to_path_buf(),
                source: error,
            };
            let mut builder = Session::builder(env).map_err(session_error)?;
            if config.intra_op_threads > 0 {
                builder = builder
                    .with_intra_threads(config.intra_op_threads)
                    .map_err(|e| session_error(e.into()))?;
            }
            // Each session has a pool of its own, and by default its threads spin for a while after every
            // run, waiting for more work: on a few cores that spinning takes the cores from the other session's
            // threads and from the tracker's own pool, which work in between (at 512×256 on 2 cores, `fast`:
            // das128 4.12 → 4.72 frames/s, classic 5.35 → 7.51, the same trajectory; benches/README.md).
            builder = builder
                .with_intra_op_spinning(false)
                .map_err(|e| session_error(e.into()))?;
            if !memory_pattern {
                builder = builder
                    .with_memory_pattern(false)
                    .map_err(|e| session_error(e.into()))?;
            }
            if shared {
                builder = builder
                    .with_config_entry(arena::USE_ENV_ALLOCATORS, "1")
                    .map_err(|e| session_error(e.into()))?;
            }
            if cuda {
                builder = builder
                    .with_execution_providers([cuda_dispatch()])
                    .map_err(|e| session_error(e.into()))?;
            }
            builder.commit_from_memory(bytes).map_err(session_error)
        };
        let both = |cuda: bool| -> Result<(Session, Session)> {
            let (encoder, update) = (encoder_graph.pick(cuda), update_graph.pick(cuda));
            Ok((
                build(encoder.0, encoder.1, cuda, false)?,
                build(update.0, update.1, cuda, true)?,
            ))
        };
        let (provider, (encoder, update)) = match providers {
            Choice::Cpu => (ActiveProvider::Cpu, both(false)?),
            Choice::Cuda => (ActiveProvider::Cuda, both(true)?),
            Choice::CudaOrCpu => match both(true) {
                Ok(sessions) => (ActiveProvider::Cuda, sessions),
                Err(err) => {
                    eprintln!(
                        "dvo360-onnx: the CUDA execution provider did not start ({}); using the CPU",
                        ErrorChain(&err)
                    );
                    (ActiveProvider::Cpu, both(false)?)
                }
            },
        };
        let dims = info.dims;
        let cuda = provider == ActiveProvider::Cuda;
        let (encoder_path, _, encoder_precision) = encoder_graph.pick(cuda);
        let (update_path, _, update_precision) = update_graph.pick(cuda);
        model::check_tensors(encoder_path, "input", encoder.inputs(), &model::encoder_inputs())?;
        model::check_tensors(
            encoder_path,
            "output",
            encoder.outputs(),
            &model::encoder_outputs(dims),
        )?;
        model::check_tensors(update_path, "input", update.inputs(), &model::update_inputs(dims))?;
        model::check_tensors(
            update_path,
            "output",
            update.outputs(),
            &model::update_outputs(dims),
        )?;
        Ok(Self {
            info,
            provider,
            encoder,
            encoder_precision,
            update,
            update_precision,
            shared_arena: shared,
            stem: None,
            image: Vec::new(),
        })
    }

    /// What `model.json` says about the loaded model.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The execution provider the sessions run on.
    pub fn provider(&self) -> ActiveProvider {
        self.provider
    }

    /// The encoder graph that runs: [`GraphPrecision::F32`] or [`GraphPrecision::Int8`] (never `Auto`).
    pub fn encoder_precision(&self) -> GraphPrecision {
        self.encoder_precision
    }

    /// The update graph that runs: [`GraphPrecision::F32`] or [`GraphPrecision::Int8`] (never `Auto`).
    pub fn update_precision(&self) -> GraphPrecision {
        self.update_precision
    }

    /// Whether both sessions allocate their CPU tensors from the one arena of the process (the larger of the
    /// two working sets held instead of their sum), as they do unless onnxruntime refused to register it.
    pub fn shares_memory_arena(&self) -> bool {
        self.shared_arena
    }

    /// Runs the encoder on an already normalised frame: `image` is `[3, height, width]`, BGR planes,
    /// `2 * I / 255 - 0.5` ([`net::normalise_bgr`]).
    pub fn encode_normalised(
        &mut self,
        image: &[f32],
        height: usize,
        width: usize,
        out: &mut FeatureMaps,
    ) -> Result<()> {
        if image.len() != 3 * height * width {
            return Err(dvo360_core::Error::LengthMismatch {
                what: "normalised image (3 * height * width)",
                expected: 3 * height * width,
                found: image.len(),
            }
            .into());
        }
        if height == 0
            || width == 0
            || !height.is_multiple_of(net::SIZE_MULTIPLE)
            || !width.is_multiple_of(net::SIZE_MULTIPLE)
        {
            return Err(dvo360_core::Error::InvalidImageSize {
                width,
                height,
                expected: "non-zero multiples of 16 on both sides",
            }
            .into());
        }
        if self
            .stem
            .as_ref()
            .is_none_or(|s| (s.height, s.width) != (height, width))
        {
            let (h1, w1) = net::stem_size(height, width);
            self.stem = Some(StemCache {
                height,
                width,
                h1,
                w1,
                index: net::stem_index(height, width)?,
            });
        }
        let Some(stem) = self.stem.as_ref() else {
            return Ok(());
        };
        let run_error = run_error("encoder");
        let image = TensorRef::from_array_view(([1, 3, height, width], image)).map_err(run_error)?;
        let index = TensorRef::from_array_view(([STEM_TAPS, stem.h1, stem.w1], stem.index.as_slice()))
            .map_err(run_error)?;
        let outputs = self.encoder.run(ort::inputs![image, index]).map_err(run_error)?;
        let (h, w) = (height / FEATURE_STRIDE, width / FEATURE_STRIDE);
        let dims = self.info.dims;
        out.height = h;
        out.width = w;
        copy_output(&outputs, "encoder", "fmap", &[1, dims.fmap, h, w], &mut out.fmap)?;
        copy_output(&outputs, "encoder", "imap", &[1, dims.imap, h, w], &mut out.imap)?;
        Ok(())
    }
}

impl Networks for OnnxNetworks {
    type Error = OnnxError;

    fn dims(&self) -> ModelDims {
        self.info.dims
    }

    fn encode(&mut self, frame: &FrameRgb<'_>, out: &mut FeatureMaps) -> Result<()> {
        let mut image = std::mem::take(&mut self.image);
        let result = net::normalise_bgr(frame, &mut image)
            .map_err(OnnxError::from)
            .and_then(|()| self.encode_normalised(&image, frame.height, frame.width, out));
        self.image = image;
        result
    }

    fn update(&mut self, input: &UpdateInput<'_>, out: &mut UpdateOutput) -> Result<()> {
        let dims = self.info.dims;
        let edges = input.validate(dims)?;
        let graph: &EdgeGraph = input.graph;
        let run_error = run_error("update");
        let (kk, ij) = (graph.kk(), graph.ij());
        let (gk, lk, gij, lij) = (kk.groups(), kk.max_size(), ij.groups(), ij.max_size());
        let outputs = self
            .update
            .run(ort::inputs![
                f32s(vec![edges, dims.hidden], input.net).map_err(run_error)?,
                f32s(vec![edges, dims.imap], input.inp).map_err(run_error)?,
                f32s(vec![edges, CORR_DIM], input.corr).map_err(run_error)?,
                i64s(vec![edges], graph.ix()).map_err(run_error)?,
                i64s(vec![edges], graph.jx()).map_err(run_error)?,
                f32s(vec![edges, 1], graph.ix_mask()).map_err(run_error)?,
                f32s(vec![edges, 1], graph.jx_mask()).map_err(run_error)?,
                i64s(vec![edges], kk.group()).map_err(run_error)?,
                i64s(vec![gk, lk], kk.members()).map_err(run_error)?,
                f32s(vec![gk, lk, 1], kk.member_mask()).map_err(run_error)?,
                i64s(vec![edges], ij.group()).map_err(run_error)?,
                i64s(vec![gij, lij], ij.members()).map_err(run_error)?,
                f32s(vec![gij, lij, 1], ij.member_mask()).map_err(run_error)?,
            ])
            .map_err(run_error)?;
        copy_output(&outputs, "update", "net_out", &[edges, dims.hidden], &mut out.net)?;
        copy_output(&outputs, "update", "delta", &[edges, 2], &mut out.delta)?;
        copy_output(&outputs, "update", "weight", &[edges, 2], &mut out.weight)?;
        Ok(())
    }
}

enum Choice {
    Cpu,
    Cuda,
    CudaOrCpu,
}

fn cuda_dispatch() -> ExecutionProviderDispatch {
    CUDA::default().build().error_on_failure()
}

fn choose_provider(requested: ExecutionProvider) -> Result<Choice> {
    let available = CUDA::is_available().unwrap_or(false);
    match (requested, available) {
        (ExecutionProvider::Cpu, _) => Ok(Choice::Cpu),
        (ExecutionProvider::Cuda, true) => Ok(Choice::Cuda),
        (ExecutionProvider::Cuda, false) => Err(OnnxError::ProviderUnavailable {
            provider: "CUDAExecutionProvider",
            available: available_providers(),
        }),
        (ExecutionProvider::Auto, true) => Ok(Choice::CudaOrCpu),
        (ExecutionProvider::Auto, false) => {
            eprintln!(
                "dvo360-onnx: the loaded onnxruntime has no CUDA execution provider (it has: {}); using the CPU",
                available_providers()
            );
            Ok(Choice::Cpu)
        }
    }
}

/// The providers of the loaded library that this crate can use, for messages.
fn available_providers() -> String {
    if CUDA::is_available().unwrap_or(false) {
        "CPUExecutionProvider, CUDAExecutionProvider".to_string()
    } else {
        "CPUExecutionProvider".to_string()
    }
}

fn f32s(shape: Vec<usize>, data: &[f32]) -> ort::Result<TensorRef<'_, f32>> {
    TensorRef::from_array_view((shape, data))
}

fn i64s(shape: Vec<usize>, data: &[i64]) -> ort::Result<TensorRef<'_, i64>> {
    TensorRef::from_array_view((shape, data))
}

/// Copies output `name` into `out` after checking its shape.
fn copy_output(
    outputs: &SessionOutputs<'_>,
    graph: &'static str,
    name: &'static str,
    expected: &[usize],
    out: &mut Vec<f32>,
) -> Result<()> {
    let value = outputs.get(name).ok_or_else(|| OnnxError::MissingOutput {
        graph,
        output: name.to_owned(),
    })?;
    let (shape, data) = value.try_extract_tensor::<f32>().map_err(run_error(graph))?;
    let expected: Vec<i64> = expected.iter().map(|&d| d as i64).collect();
    if shape.to_vec() != expected {
        return Err(OnnxError::OutputShape {
            graph,
            output: name,
            expected,
            found: shape.to_vec(),
        });
    }
    out.clear();
    out.extend_from_slice(data);
    Ok(())
}
