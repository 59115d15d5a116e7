//! One CPU memory arena for every session of the process.
//!
//! By default each onnxruntime session has an arena of its own, which keeps the largest working set its graph
//! ever needed. The encoder and the update operator run one after the other, so two arenas hold the sum of the
//! two working sets where one would hold the larger: at 1920×960 with das128 about 0.45 GB for the encoder and
//! 0.2 GB for the update at 33 000 edges. An arena registered on the environment and used by both sessions
//! (`session.use_env_allocators`) holds the larger alone.
//!
//! It grows by regions that double in size. The update operator's edge count changes from frame to frame and
//! its session plans one block per run for all its intermediate tensors; an arena that grew by exactly what
//! each run asked for would add a region for every run larger than the ones before and never merge the freed
//! smaller ones, so it would hold the sum of the working sets seen instead of the largest (on a 300-frame walk
//! of `models/classic` at 256×128: 565 MB resident against 264 MB, and growing with the walk; test
//! `tests/memory.rs`).
//!
//! The C API calls need raw pointers, hence `unsafe` here (and only here in this crate).

#![allow(unsafe_code)]

use std::ffi::CStr;
use std::ptr;

use ort::AsPointer;
use ort::environment::Environment;
use ort::memory::{AllocationDevice, AllocatorType, MemoryInfo, MemoryType};
use ort::sys::{OrtArenaCfg, OrtStatusPtr};

/// The session option that makes a session allocate from the environment's arena.
pub(crate) const USE_ENV_ALLOCATORS: &str = "session.use_env_allocators";

/// onnxruntime's `kNextPowerOfTwo` arena extension strategy: each new region at least twice the last.
const EXTEND_BY_DOUBLING: i32 = 0;

/// Registers one CPU arena on `env` for the sessions that ask for it ([`USE_ENV_ALLOCATORS`]), growing by
/// doubling regions. Returns onnxruntime's message if it refused.
pub(crate) fn register_shared_arena(env: &Environment) -> std::result::Result<(), String> {
    let info = MemoryInfo::new(
        AllocationDevice::CPU,
        0,
        AllocatorType::Arena,
        MemoryType::Default,
    )
    .map_err(|e| e.to_string())?;
    let api = ort::api();
    let mut config: *mut OrtArenaCfg = ptr::null_mut();
    // SAFETY: plain integers in; on success `config` points to a configuration this function releases below.
    // 0 and -1 are onnxruntime's defaults for the size limit, the first chunk and the dead bytes per chunk.
    check(unsafe { (api.CreateArenaCfg)(0, EXTEND_BY_DOUBLING, -1, -1, &mut config) })?;
    // SAFETY: `env` and `info` are live for the call and `config` was created above; onnxruntime copies what it
    // keeps of the configuration, and registering an allocator is thread-safe on the environment.
    let registered =
        check(unsafe { (api.CreateAndRegisterAllocator)(env.ptr().cast_mut(), info.ptr(), config) });
    // SAFETY: created above and not used after this.
    unsafe { (api.ReleaseArenaCfg)(config) };
    registered
}

/// `Ok` for a null status; otherwise the status's message, the status released.
fn check(status: OrtStatusPtr) -> std::result::Result<(), String> {
    if status.0.is_null() {
        return Ok(());
    }
    let api = ort::api();
    // SAFETY: a non-null status from onnxruntime; its message lives until the status is released, and is
    // copied before that.
    let message = unsafe { CStr::from_ptr((api.GetErrorMessage)(status.0)) }
        .to_string_lossy()
        .into_owned();
    // SAFETY: the status is ours to release, once.
    unsafe { (api.ReleaseStatus)(status.0) };
    Err(message)
}
