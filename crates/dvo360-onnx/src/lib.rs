//! # dvo360-onnx
//!
//! The learned networks of dvo360 — the DAS-Feat encoder and the update operator — run through onnxruntime:
//! [`OnnxNetworks`] implements [`dvo360_core::net::Networks`] for a model folder written by
//! `python -m export` (or the training-free `models/classic`), following the ONNX contract of
//! `export/README.md`.
//!
//! - [`model`]: `model.json` and the checks that a folder's files fit the contract (opset, IR version, every
//!   input and output's name, type and shape) before any session runs. The channel widths are the model's
//!   own: `model.json`'s `dims` states them ([`model::ModelInfo::dims`], reported by
//!   [`dvo360_core::net::Networks::dims`]) and the graphs must declare the same.
//! - [`OnnxNetworks`]: both sessions built once, intra-op threads configurable, execution provider
//!   `auto | cpu | cuda`, the stem sampling index computed once per frame size, buffers reused, and one
//!   CPU memory arena shared by both sessions (they run one after the other, so it holds the larger working
//!   set, not the sum: 1.58 → 1.36 GB peak at 1920×960 with das128), and the choice of the float32 or the
//!   8-bit encoder graph ([`GraphPrecision`], `python -m export.quantize`).
//!
//! - [`locate`]: the default model in `models/` and the onnxruntime library linked by the set-up.
//!
//! The onnxruntime library is loaded at run time from [`OnnxConfig::library`] or `ORT_DYLIB_PATH`.

#![deny(missing_docs)]

mod arena;
mod error;
pub mod locate;
pub mod model;
mod networks;

pub use dvo360_core::track::GraphPrecision;
pub use error::{LibraryError, OnnxError, Result};
pub use networks::{ActiveProvider, ExecutionProvider, ORT_DYLIB_ENV, OnnxConfig, OnnxNetworks};
