//! Integration tests of dvo360-onnx, one binary: `parity` (Rust onnxruntime vs the Python onnxruntime outputs
//! committed in `tests/data/onnx_parity`) and `loading` (refusals of missing, corrupt and mismatched models).

#![allow(clippy::unwrap_used)]

mod common;
mod loading;
mod parity;
