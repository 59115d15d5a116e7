//! # dvo360-gpu
//!
//! GPU backends for dvo360, run through wgpu:
//!
//! - [`GpuContext`]: the adapter, device and queue, created once and passed to every kernel. Hardware adapters
//!   are preferred; a CPU adapter (Mesa's lavapipe) is used only when asked for ([`AdapterChoice::Any`]),
//!   which is how the tests run on machines without a GPU.
//! - [`GpuAssembly`]: the ODBA Hessian assembly as WGSL compute shaders (`shaders/ba_assembly.wgsl` at the
//!   repository root), implementing [`dvo360_core::ba::HessianAssembly`], so that it plugs into
//!   [`dvo360_core::ba::BundleAdjuster`] and is cross-tested against the CPU assembly. The small reduced
//!   system (Schur complement and Cholesky) is solved on the CPU.
//! - [`gpu_data`]: the host-side mirrors of the WGSL structs, with compile-time size checks.
//!
//! The shaders compute in f32 (WGSL has no f64); the CPU path computes in f64.

#![deny(missing_docs)]

mod assembly;
mod buffers;
mod context;
pub mod gpu_data;

pub use assembly::GpuAssembly;
pub use context::{AdapterChoice, GpuContext};

/// WGSL source of the ODBA assembly kernels.
pub const BA_ASSEMBLY_WGSL: &str = include_str!("../../../shaders/ba_assembly.wgsl");

/// Errors of the GPU backends.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    /// No adapter of the requested kind exists.
    #[error("no {wanted} GPU adapter found (adapters present: {present})")]
    NoAdapter {
        /// What was asked for.
        wanted: &'static str,
        /// The adapters that were found, by name and type.
        present: String,
    },
    /// The adapter refused to create a device.
    #[error("creating a device on {adapter}: {source}")]
    RequestDevice {
        /// Adapter name.
        adapter: String,
        /// The error from wgpu.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// Waiting for the GPU failed.
    #[error("waiting for the GPU: {0}")]
    Poll(#[from] wgpu::PollError),
    /// Reading a result buffer back failed.
    #[error("reading {what} back from the GPU: {source}")]
    Readback {
        /// Which buffer.
        what: &'static str,
        /// The error from wgpu.
        #[source]
        source: wgpu::BufferAsyncError,
    },
    /// A mapped result buffer could not be viewed.
    #[error("viewing {what} on the host: {source}")]
    MapRange {
        /// Which buffer.
        what: &'static str,
        /// The error from wgpu.
        #[source]
        source: wgpu::MapRangeError,
    },
    /// A problem exceeds what the kernels support.
    #[error("{what}: {requested} exceeds the supported maximum {max}")]
    TooLarge {
        /// What is too large.
        what: &'static str,
        /// Requested size.
        requested: usize,
        /// Largest supported size.
        max: usize,
    },
}
