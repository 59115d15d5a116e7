//! # dvo360-gpu
//!
//! The home of dvo360's GPU backends: the ODBA Hessian assembly as WGSL compute shaders (in the repository's
//! `shaders/` folder) run through wgpu, implementing `dvo360_core::ba::HessianAssembly` so that it can be
//! cross-tested against the CPU assembly.
//!
//! No GPU backend exists yet; every caller uses `dvo360_core::ba::CpuAssembly`.

#![deny(missing_docs)]
