//! The per-edge residual of ODBA and its Jacobians (spec §2.4, §8.2).
//!
//! An edge reprojects the centre of patch `k` (pixel `p`, inverse range `d`, living in source frame `i`) into
//! target frame `j`: `X_j = G_ij X_i` with `G_ij = T_j T_i⁻¹` and `X_i = b(p)/d`. The residual is
//! `r = target − π(X_j)`, projected with the bundle-adjustment range guard.
//!
//! Jacobians of the projection `π(X_j)` (the residual's are their negatives), for left updates
//! `T ← exp(ξ) T` with `ξ = (τ, ω)`:
//! - target pose: `J_j = J_p [I | −[X_j]×]`;
//! - source pose: `J_i = −J_j Adj(G_ij) = [−J_p R_ij | J_p R_ij [X_i]×]`;
//! - inverse range: `J_d = J_p R_ij (−b / d²)`.

use nalgebra::{Matrix2x3, Matrix3, SMatrix, Vector3};

use crate::camera::{Intrinsics, RangeGuard};
use crate::lie::hat;

/// 2×6 Jacobian of a pixel by a pose tangent.
pub type PoseJacobian = SMatrix<f64, 2, 6>;

/// How the longitude component of a residual treats the ±π seam.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum ResidualMode {
    /// The reference behaviour: `r_x = target_x − x`, no wrap. A reprojection across the seam gets a
    /// residual of about the image width and is usually masked out by the residual-norm test.
    Reference,
    /// `r_x` is wrapped into `(−W/2, W/2]`, so observations across the seam constrain the solution.
    #[default]
    SeamAware,
}

/// Residual, validity and Jacobians of one edge at the current linearisation point.
#[derive(Clone, Copy, Debug)]
pub struct EdgeLinearization {
    /// `target − π(X_j)` in feature pixels (longitude wrapped in [`ResidualMode::SeamAware`]).
    pub residual: [f64; 2],
    /// The reference's mask: residual norm, range and image-bounds tests.
    pub valid: bool,
    /// Range `ρ = ‖X_j‖` of the point in the target frame.
    pub range: f64,
    /// `∂π/∂ξ_i`, by the source pose.
    pub source: PoseJacobian,
    /// `∂π/∂ξ_j`, by the target pose.
    pub target: PoseJacobian,
    /// `∂π/∂d`, by the patch's inverse range.
    pub inverse_range: [f64; 2],
}

/// Thresholds of the mask of §8.2, with the reference's values as defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResidualParams {
    /// Longitude seam handling.
    pub mode: ResidualMode,
    /// An edge is valid only if `‖r‖ <` this (feature pixels; reference 128).
    pub max_residual: f64,
    /// Range guard of the projection (reference: valid iff `ρ > 0.2`, else inverse range 5).
    pub guard: RangeGuard,
    /// The reprojection must lie within the image grown by this margin on every side (reference 64).
    pub bounds_margin: f64,
}

impl Default for ResidualParams {
    fn default() -> Self {
        Self {
            mode: ResidualMode::default(),
            max_residual: 128.0,
            guard: RangeGuard::BUNDLE_ADJUSTMENT,
            bounds_margin: 64.0,
        }
    }
}

/// Relative pose `G_ij = T_j T_i⁻¹` as a rotation matrix and translation, for the edge hot loop.
#[derive(Clone, Copy, Debug)]
pub struct RelativePose {
    /// `R_ij`.
    pub rotation: Matrix3<f64>,
    /// `t_ij`.
    pub translation: Vector3<f64>,
}

impl RelativePose {
    /// `T_j T_i⁻¹` from the rotation matrices and translations of `T_i` and `T_j` (both `cam_from_world`).
    #[must_use]
    pub fn between(source: &(Matrix3<f64>, Vector3<f64>), target: &(Matrix3<f64>, Vector3<f64>)) -> Self {
        let rotation = target.0 * source.0.transpose();
        Self {
            rotation,
            translation: target.1 - rotation * source.1,
        }
    }
}

/// Reprojects one edge and returns its residual, mask and Jacobians.
///
/// `bearing` is the unit bearing of the patch centre in the source frame and `inverse_range` its `d`.
#[must_use]
pub fn linearize_edge(
    intrinsics: &Intrinsics,
    relative: &RelativePose,
    bearing: &Vector3<f64>,
    inverse_range: f64,
    target: [f64; 2],
    params: &ResidualParams,
) -> EdgeLinearization {
    let point_source = bearing / inverse_range;
    let point_target = relative.rotation * point_source + relative.translation;
    let (residual, range, valid) = residual_of(intrinsics, &point_target, target, params);

    let jp = intrinsics.project_jacobian(&point_target);
    let a: Matrix2x3<f64> = jp * relative.rotation;
    let mut target_jac = PoseJacobian::zeros();
    target_jac.fixed_view_mut::<2, 3>(0, 0).copy_from(&jp);
    target_jac
        .fixed_view_mut::<2, 3>(0, 3)
        .copy_from(&(-jp * hat(&point_target)));
    let mut source_jac = PoseJacobian::zeros();
    source_jac.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-a));
    source_jac
        .fixed_view_mut::<2, 3>(0, 3)
        .copy_from(&(a * hat(&point_source)));
    let jd = a * (bearing * (-1.0 / (inverse_range * inverse_range)));

    EdgeLinearization {
        residual,
        valid,
        range,
        source: source_jac,
        target: target_jac,
        inverse_range: [jd.x, jd.y],
    }
}

/// Residual, range and mask of a target-frame point, without Jacobians.
#[must_use]
pub fn residual_of(
    intrinsics: &Intrinsics,
    point_target: &Vector3<f64>,
    target: [f64; 2],
    params: &ResidualParams,
) -> ([f64; 2], f64, bool) {
    let projection = intrinsics.project(point_target, params.guard);
    let [x, y] = projection.pixel;
    let mut rx = target[0] - x;
    if params.mode == ResidualMode::SeamAware {
        rx = intrinsics.wrap_dx(rx);
    }
    let ry = target[1] - y;
    let margin = params.bounds_margin;
    let valid = (rx * rx + ry * ry).sqrt() < params.max_residual
        && projection.valid
        && x > -margin
        && y > -margin
        && x < 2.0 * intrinsics.cx + margin
        && y < 2.0 * intrinsics.cy + margin;
    ([rx, ry], projection.range, valid)
}
