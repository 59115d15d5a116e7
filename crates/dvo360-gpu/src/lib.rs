//! # dvo360-gpu
//!
//! GPU backends for dvo360, run through wgpu:
//!
//! - [`GpuContext`]: the adapter, device and queue, created once and passed to every kernel. Hardware adapters
//!   are preferred; a CPU adapter (Mesa's lavapipe) is used only when asked for ([`AdapterChoice::Any`]),
//!   which is how the tests run on machines without a GPU.
//! - [`GpuAssembly`]: ODBA as WGSL compute shaders (in `shaders/` at the repository root), implementing
//!   [`dvo360_core::ba::HessianAssembly`], so that it plugs into [`dvo360_core::ba::BundleAdjuster`] and is
//!   cross-tested against the CPU path. In a bundle-adjustment call the GPU linearises and assembles
//!   (`ba_assembly.wgsl`), forms the Schur complement on the inverse ranges and its right-hand side
//!   (`ba_schur.wgsl`), and, once the host has damped and solved the small reduced pose system by Cholesky
//!   (faer), back-substitutes the inverse-range step and retracts poses and inverse ranges
//!   (`ba_retract.wgsl`). Only the reduced system and the retracted state are read back.
//! - [`gpu_data`]: the host-side mirrors of the WGSL structs, with compile-time size checks.
//!
//! The shaders compute in f32 (WGSL has no f64); the CPU path computes in f64. The build script copies them
//! from `shaders/` into the build's output directory, from which they are embedded ([`BA_ASSEMBLY_WGSL`] and
//! the others), so that a packaged crate carries them too.
//!
//! ## Modules
//!
//! The private modules form layers; each uses only the layers below it, so there is no cycle:
//!
//! ```text
//! assembly                     GpuAssembly, the upload, the assembly kernels, the HessianAssembly impl
//!    │
//!    ├──> reduce, retract      the Schur and the retraction kernels (neither uses the other)
//!    │       │
//!    └───────┴──> state        the graph's edge orderings, the assembly's buffers, the last upload's sizes
//!                   │
//!                   └──> pipeline, buffers, gpu_data, context
//!                              layouts, binds, pipelines, dispatch sizes, readback; grow-only buffers
//! ```
//!
//! `assembly`, `reduce` and `retract` use the bottom layer directly too.

#![deny(missing_docs)]

mod assembly;
mod buffers;
mod context;
pub mod gpu_data;
mod pipeline;
mod reduce;
mod retract;
mod state;

pub use assembly::GpuAssembly;
pub use context::{AdapterChoice, GpuContext};

/// WGSL source of the ODBA assembly kernels.
pub const BA_ASSEMBLY_WGSL: &str = include_str!(concat!(env!("OUT_DIR"), "/ba_assembly.wgsl"));
/// WGSL source of the Schur-complement kernels.
pub const BA_SCHUR_WGSL: &str = include_str!(concat!(env!("OUT_DIR"), "/ba_schur.wgsl"));
/// WGSL source of the back-substitution and retraction kernels.
pub const BA_RETRACT_WGSL: &str = include_str!(concat!(env!("OUT_DIR"), "/ba_retract.wgsl"));

/// Errors of the GPU backends. wgpu's own error, where there is one, is the [`std::error::Error::source`].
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
    #[error("creating a device on {adapter}")]
    RequestDevice {
        /// Adapter name.
        adapter: String,
        /// The error from wgpu.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// Waiting for the GPU failed.
    #[error("waiting for the GPU")]
    Poll(#[from] wgpu::PollError),
    /// Reading a result buffer back failed.
    #[error("reading {what} back from the GPU")]
    Readback {
        /// Which buffer.
        what: &'static str,
        /// The error from wgpu.
        #[source]
        source: wgpu::BufferAsyncError,
    },
    /// A mapped result buffer could not be viewed.
    #[error("viewing {what} on the host")]
    MapRange {
        /// Which buffer.
        what: &'static str,
        /// The error from wgpu.
        #[source]
        source: wgpu::MapRangeError,
    },
    /// A back-substitution was asked for without a reduction of the same problem on the GPU just before it.
    #[error(
        "back-substitution without a matching reduction on the GPU (expected reduce with the same window and columns first)"
    )]
    NoReduction,
    /// An input of a back-substitution has the wrong length.
    #[error("{what}: {found} entries where {needed} are needed")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// Entries needed (exactly, for the pose step; at least, for the poses and patches).
        needed: usize,
        /// Entries given.
        found: usize,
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
