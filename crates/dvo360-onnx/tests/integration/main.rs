//! Integration tests of dvo360-onnx, one binary: `parity` (Rust onnxruntime vs the Python onnxruntime outputs
//! committed in `tests/data/onnx_parity`), `loading` (refusals of missing, corrupt and mismatched models) and
//! `int8` (the 8-bit encoder against the float32 one).

#![allow(clippy::unwrap_used)]

mod common;
mod int8;
mod loading;
mod parity;
