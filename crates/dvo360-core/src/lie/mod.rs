//! Lie groups with the reference's (lietorch's) conventions.
//!
//! - SE(3) tangent vectors are ordered `(τ, ω)`: translation first, then rotation.
//! - Sim(3) tangent vectors are ordered `(τ, ω, σ)` with `σ = ln s`.
//! - Quaternions are Hamilton, stored scalar-last (`x y z w`), as in the 7-vector `(t, q)` pose layout.
//! - Updates are left retractions, `T ← exp(ξ) · T`.
//! - Odometry poses are stored as `cam_from_world`; trajectories are written as `world_from_cam`.

mod se3;
mod sim3;
pub mod so3;

pub use se3::Se3;
pub use sim3::Sim3;

use nalgebra::{Matrix3, Vector3};

/// The skew-symmetric matrix `[v]×` with `[v]× u = v × u`.
#[must_use]
#[inline(always)]
pub fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The vector `v` of a skew-symmetric matrix `[v]×` (its antisymmetric part, for a general matrix).
#[must_use]
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5
}
