//! # dvo360-core
//!
//! The geometry and optimisation core of dvo360, a runtime for monocular 360° deep visual odometry that
//! re-implements 360DVO (DAS-Feat features + omnidirectional differentiable bundle adjustment).
//!
//! - [`camera`]: the equirectangular camera model exactly as the reference codes it — intrinsics `K` and
//!   their 1/4 feature-grid form, pixel ↔ (longitude, latitude) ↔ unit bearing, inverse-range points,
//!   projection with the reference's range guards, and the projection/back-projection Jacobians.
//! - [`lie`]: SE(3) and Sim(3) with lietorch's conventions (`(τ, ω)` tangents, left retraction, `x y z w`
//!   quaternions).
//! - [`ba`]: ODBA on the CPU — masks, block assembly behind the [`ba::HessianAssembly`] trait, Schur
//!   complement on inverse range, the reference damping, dense Cholesky, retractions — in a faithful
//!   [`ba::ResidualMode::Reference`] and a seam-aware [`ba::ResidualMode::SeamAware`] mode.
//! - [`net`]: the [`net::Networks`] trait (frame encoder and update operator) and the graph inputs of the update.
//! - [`track`]: the odometry loop: patches, correlation, patch graph, keyframes, a pose for every frame.
//! - [`synthetic`]: the seeded generator and random Lie group elements for tests and benchmarks.
//! - [`trajectory`]: timestamped `world_from_cam` trajectories; TUM and EuRoC CSV parsing, TUM and KITTI
//!   formatting, on streams and strings (the caller opens files).
//! - [`eval`]: ATE and RPE against ground truth as evo computes them — timestamp association, Umeyama
//!   alignment (Sim(3), SE(3) or none), statistics and a JSON report.
//!
//! Rendered 360° sequences and synthetic bundle-adjustment problems with exact ground truth are in the
//! `dvo360-synth` crate. This crate does no I/O and depends on no GPU, Python or CLI crate.

#![deny(missing_docs)]

pub mod ba;
pub mod camera;
mod error;
pub mod eval;
pub mod lie;
pub mod net;
/// Sim(3) pose-graph optimisation of keyframe poses with loop closures (Levenberg–Marquardt, profile Cholesky).
pub mod pose_graph;
pub mod synthetic;
pub mod track;
pub mod trajectory;

pub use error::{Error, ErrorChain, Result};

#[cfg(test)]
mod testing {
    pub use crate::synthetic::{random_se3, random_vector6, rng};
}
