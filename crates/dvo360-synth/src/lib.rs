//! # dvo360-synth
//!
//! Synthetic data with exact ground truth for dvo360, built on the camera model and Lie groups of
//! [`dvo360_core`]:
//!
//! - [`render`]: synthetic 360° sequences — ray-cast equirectangular frames of procedural scenes with
//!   inverse-range maps and ground-truth motions.
//! - [`faults`]: faults injected into rendered sequences (black, saturated, dropped, spun, noise, frozen and covered
//!   frames) with the ground truth kept consistent.
//! - [`synthetic`]: seeded bundle-adjustment problems with exact ground truth for tests and benchmarks.
//!
//! Like the core, this crate does no I/O and depends on no GPU, Python or CLI crate.

#![deny(missing_docs)]

pub mod faults;
pub mod render;
pub mod synthetic;
