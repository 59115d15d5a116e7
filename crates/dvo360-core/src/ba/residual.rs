//! The per-edge residual of ODBA and its Jacobians (docs/pipeline.md §2.4, §8.2).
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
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
    #[inline(always)]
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
#[inline(always)]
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

/// `√squared < bound`, as the square root would decide it, with the root taken only where `squared` is
/// within a relative `1e-12` of `bound²` (the root's latency was a fifth of an edge's residual).
#[inline(always)]
fn norm_below(squared: f64, bound: f64) -> bool {
    let square = bound * bound;
    if squared < square * (1.0 - 1e-12) {
        bound > 0.0
    } else if squared > square * (1.0 + 1e-12) {
        false
    } else {
        squared.sqrt() < bound
    }
}

/// Residual, range and mask of a target-frame point, without Jacobians.
#[must_use]
#[inline(always)]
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
    let valid = norm_below(rx * rx + ry * ry, params.max_residual)
        && projection.valid
        && x > -margin
        && y > -margin
        && x < 2.0 * intrinsics.cx + margin
        && y < 2.0 * intrinsics.cy + margin;
    ([rx, ry], projection.range, valid)
}

#[cfg(test)]
mod tests {
    //! Unit tests of the edge residual, its mask and its Jacobians.
    //!
    //! The three Jacobians of [`linearize_edge`] (of the projection `π(X_j)`, not of the residual) are
    //! checked against central differences of the unguarded projection
    //! (`RangeGuard::Clamp { min_range: 0.0 }`, equal to the bundle-adjustment guard for `ρ ≥ 0.2`):
    //! `T_j ← exp(±h e_c) T_j`, `T_i ← exp(±h e_c) T_i` (left updates, tangent `(τ, ω)`) and `d ← d ± h d`,
    //! with the x difference always wrapped by [`Intrinsics::wrap_dx`] so steps across the seam see no jump.
    //!
    //! - Generic edges, the seam and behind the target camera: `h = 1e-6`, each row compared on its own,
    //!   `‖Δrow‖ ≤ 1e-6·‖row‖`. The truncation error is `O((h ρ_i / ρ_j)²)` and the rounding error
    //!   `O(ε |x| / h)`, both ≲ 1e-8 relative for the ranges used (0.3–10).
    //! - Near the target frame's poles (`c = cos φ_j ∈ [2e-4, 1e-3]`): `J_p` grows like `1/c`, the truncation
    //!   error like `(h/c)²` and the rounding of `asin` like `ε/(c h)`; `h = (ε c)^{1/3} / max(1, ρ_i/ρ_j)` keeps
    //!   both at a few 1e-6 and the tolerance is `1e-4` relative per row.
    //! - The inverse-range Jacobian: `‖ΔJ_d‖ ≤ tol·‖J_d‖ + 1e-9·‖J_p‖/d²` (`‖J_p‖/d²` bounds `‖J_d‖`; the
    //!   floor covers edges where `J_d` nearly vanishes, e.g. small baselines).
    //! - Self-edge (`T_i = T_j`): `J_i + J_j` and `J_d` vanish up to rounding, `‖J_i + J_j‖ ≤ 1e-12·‖J_j‖` and
    //!   `‖J_d‖ ≤ 1e-12·‖J_p‖/d²`.
    //! - Algebraic identities (closed form of §2.4, `J_i = −J_j Adj(G_ij)`): `1e-10` relative.

    use std::f64::consts::{FRAC_PI_2, PI};

    use nalgebra::{Matrix2x3, Matrix3, Vector3, Vector6};
    use rand::RngExt;
    use rand::rngs::StdRng;

    use super::*;
    use crate::camera::bearing;
    use crate::lie::Se3;
    use crate::synthetic::{random_se3, rng};

    const UNGUARDED: RangeGuard = RangeGuard::Clamp { min_range: 0.0 };

    /// The feature grid of a 960 × 1920 image (240 × 480): wider than twice the residual threshold.
    fn grid() -> Intrinsics {
        Intrinsics::feature_level(960, 1920)
    }

    fn pair(pose: &Se3) -> (Matrix3<f64>, Vector3<f64>) {
        (pose.rotation_matrix(), pose.translation)
    }

    fn relative(source: &Se3, target: &Se3) -> RelativePose {
        RelativePose::between(&pair(source), &pair(target))
    }

    /// A test edge: poses (`cam_from_world`), source bearing and inverse range.
    #[derive(Clone, Copy, Debug)]
    struct Case {
        source: Se3,
        target: Se3,
        bearing: Vector3<f64>,
        inverse_range: f64,
    }

    impl Case {
        /// The edge whose point lies at `point_target` in the target frame.
        fn through(source: Se3, target: Se3, point_target: &Vector3<f64>) -> Self {
            let rel = relative(&source, &target);
            let point_source = rel.rotation.transpose() * (point_target - rel.translation);
            let range = point_source.norm();
            Self {
                source,
                target,
                bearing: point_source / range,
                inverse_range: 1.0 / range,
            }
        }

        fn point_target(&self) -> Vector3<f64> {
            let rel = relative(&self.source, &self.target);
            rel.rotation * (self.bearing / self.inverse_range) + rel.translation
        }

        /// The unguarded projection into the target frame.
        fn project(&self, k: &Intrinsics) -> [f64; 2] {
            k.project(&self.point_target(), UNGUARDED).pixel
        }

        fn linearize(&self, k: &Intrinsics) -> EdgeLinearization {
            let target = self.project(k);
            let rel = relative(&self.source, &self.target);
            linearize_edge(
                k,
                &rel,
                &self.bearing,
                self.inverse_range,
                target,
                &ResidualParams::default(),
            )
        }
    }

    struct Numeric {
        source: PoseJacobian,
        target: PoseJacobian,
        inverse_range: [f64; 2],
    }

    /// Wrapped central difference of two pixels.
    fn difference(k: &Intrinsics, plus: [f64; 2], minus: [f64; 2], h: f64) -> [f64; 2] {
        [
            k.wrap_dx(plus[0] - minus[0]) / (2.0 * h),
            (plus[1] - minus[1]) / (2.0 * h),
        ]
    }

    fn numeric(k: &Intrinsics, case: &Case, h: f64) -> Numeric {
        let mut source = PoseJacobian::zeros();
        let mut target = PoseJacobian::zeros();
        for c in 0..6 {
            let step = Vector6::ith(c, h);
            let (up, down) = (Se3::exp(&step), Se3::exp(&-step));
            let plus = Case {
                target: up * case.target,
                ..*case
            }
            .project(k);
            let minus = Case {
                target: down * case.target,
                ..*case
            }
            .project(k);
            let [dx, dy] = difference(k, plus, minus, h);
            target[(0, c)] = dx;
            target[(1, c)] = dy;
            let plus = Case {
                source: up * case.source,
                ..*case
            }
            .project(k);
            let minus = Case {
                source: down * case.source,
                ..*case
            }
            .project(k);
            let [dx, dy] = difference(k, plus, minus, h);
            source[(0, c)] = dx;
            source[(1, c)] = dy;
        }
        let hd = h * case.inverse_range;
        let plus = Case {
            inverse_range: case.inverse_range + hd,
            ..*case
        }
        .project(k);
        let minus = Case {
            inverse_range: case.inverse_range - hd,
            ..*case
        }
        .project(k);
        Numeric {
            source,
            target,
            inverse_range: difference(k, plus, minus, hd),
        }
    }

    fn assert_rows_close(numeric: &PoseJacobian, analytic: &PoseJacobian, tol: f64, what: &str) {
        for r in 0..2 {
            let err = (numeric.row(r) - analytic.row(r)).norm();
            let scale = analytic.row(r).norm();
            assert!(
                err <= tol * scale,
                "{what}: row {r}: analytic {} numeric {} (relative error {:e})",
                analytic.row(r),
                numeric.row(r),
                err / scale
            );
        }
    }

    /// Checks the three Jacobians of `case` against central differences with step `h` and tolerance `tol`.
    fn check(k: &Intrinsics, case: &Case, h: f64, tol: f64, what: &str) {
        let lin = case.linearize(k);
        let num = numeric(k, case, h);
        let what = format!("{what} ({case:?}, X_j = {:?})", case.point_target());
        assert!(
            lin.target.iter().chain(lin.source.iter()).all(|v| v.is_finite()),
            "{what}"
        );
        assert_rows_close(&num.target, &lin.target, tol, &format!("{what}: target"));
        assert_rows_close(&num.source, &lin.source, tol, &format!("{what}: source"));
        let jp = k.project_jacobian(&case.point_target());
        let d = case.inverse_range;
        let [ax, ay] = lin.inverse_range;
        let [nx, ny] = num.inverse_range;
        let err = ((ax - nx).powi(2) + (ay - ny).powi(2)).sqrt();
        let bound = tol * (ax * ax + ay * ay).sqrt() + 1e-9 * jp.norm() / (d * d);
        assert!(
            err <= bound,
            "{what}: inverse range: analytic [{ax}, {ay}] numeric [{nx}, {ny}] ({err:e})"
        );
    }

    /// A random point in the target frame at the given longitude and latitude.
    fn point_at(longitude: f64, latitude: f64, range: f64) -> Vector3<f64> {
        bearing(longitude, latitude) * range
    }

    fn random_poses(rng: &mut StdRng) -> (Se3, Se3) {
        (random_se3(rng, 1.0, 1.0), random_se3(rng, 1.0, 1.0))
    }

    /// cos φ of a camera-frame point: `√s / ρ`.
    fn cos_latitude(p: &Vector3<f64>) -> f64 {
        (p.x * p.x + p.z * p.z).sqrt() / p.norm()
    }

    #[test]
    fn jacobians_match_central_differences_for_random_edges() {
        let k = grid();
        let mut rng = rng(200);
        let (w, h) = (2.0 * k.cx, 2.0 * k.cy);
        let mut checked = 0;
        while checked < 300 {
            let (source, target) = random_poses(&mut rng);
            let x = rng.random_range(1.0..w);
            let y = rng.random_range(1.0..h - 1.0);
            let case = Case {
                source,
                target,
                bearing: k.pixel_to_bearing(x, y),
                inverse_range: 1.0 / rng.random_range(1.0..8.0),
            };
            let p = case.point_target();
            // Small ranges and the poles have their own tests.
            if p.norm() < 0.3 || cos_latitude(&p) < 0.05 {
                continue;
            }
            check(&k, &case, 1e-6, 1e-6, "random edge");
            checked += 1;
        }
    }

    #[test]
    fn jacobians_have_the_closed_form_and_adjoint_structure() {
        let k = grid();
        let mut rng = rng(201);
        for _ in 0..100 {
            let (source, target) = random_poses(&mut rng);
            let lon = rng.random_range(-3.0..3.0);
            let lat = rng.random_range(-1.4..1.4);
            let case = Case::through(source, target, &point_at(lon, lat, rng.random_range(0.5..8.0)));
            let lin = case.linearize(&k);
            let (fx, fy) = (k.fx, k.fy);
            let q = case.point_target();
            let (x, y, z) = (q.x, q.y, q.z);
            let s = x * x + z * z;
            let rho2 = s + y * y;
            let rs = s.sqrt();
            // §2.4 closed form of J_j.
            #[rustfmt::skip]
            let expected = PoseJacobian::from_row_slice(&[
                fx * z / s, 0.0, -fx * x / s, -fx * x * y / s, fx, -fx * y * z / s,
                fy * x * y / (rho2 * rs), -fy * rs / rho2, fy * y * z / (rho2 * rs), fy * z / rs, 0.0, -fy * x / rs,
            ]);
            assert!(
                (lin.target - expected).norm() <= 1e-10 * expected.norm(),
                "{} vs {expected}",
                lin.target
            );
            // J_i = −J_j Adj(G_ij).
            let g = target * source.inverse();
            let adjoint_form = -lin.target * g.adjoint();
            assert!((lin.source - adjoint_form).norm() <= 1e-10 * adjoint_form.norm());
            // J_d = J_p R_ij (−b / d²).
            let rel = relative(&source, &target);
            let jp: Matrix2x3<f64> = k.project_jacobian(&q);
            let jd = jp * rel.rotation * (-case.bearing / case.inverse_range.powi(2));
            let [ax, ay] = lin.inverse_range;
            assert!(
                (ax - jd.x).abs() + (ay - jd.y).abs() <= 1e-10 * (jp.norm() / case.inverse_range.powi(2))
            );
            // The residual is target − π(X_j): zero for a target equal to the projection.
            assert!(lin.residual[0].abs() < 1e-9 && lin.residual[1].abs() < 1e-9);
            assert!(lin.valid);
            assert!((lin.range - q.norm()).abs() < 1e-12);
        }
    }

    #[test]
    fn jacobians_near_the_seam_of_the_target_frame() {
        let k = grid();
        let mut rng = rng(202);
        // A hair from ±π the ±h steps cross the seam; the wrapped x difference must still match.
        let mut longitudes = vec![
            PI,
            PI - 1e-12,
            -PI + 1e-12,
            PI - 1e-9,
            -PI + 1e-9,
            PI - 1e-7,
            -PI + 1e-7,
        ];
        for _ in 0..100 {
            let offset = rng.random_range(0.0..1e-3);
            longitudes.push(if rng.random_bool(0.5) {
                PI - offset
            } else {
                -PI + offset
            });
        }
        for lon in longitudes {
            let (source, target) = random_poses(&mut rng);
            let lat = rng.random_range(-1.2..1.2);
            let case = Case::through(source, target, &point_at(lon, lat, rng.random_range(0.5..8.0)));
            assert!(case.point_target().z < 0.0);
            check(&k, &case, 1e-6, 1e-6, &format!("seam, longitude {lon}"));
        }
    }

    #[test]
    fn jacobians_near_the_poles_of_the_target_frame() {
        let k = grid();
        let mut rng = rng(203);
        let mut offsets = vec![1e-3, 2e-4];
        offsets.extend((0..100).map(|_| rng.random_range(2e-4..1e-3)));
        for (i, offset) in offsets.into_iter().enumerate() {
            let (source, target) = random_poses(&mut rng);
            let lat = if i % 2 == 0 {
                FRAC_PI_2 - offset
            } else {
                -FRAC_PI_2 + offset
            };
            let lon = rng.random_range(-PI..PI);
            let case = Case::through(source, target, &point_at(lon, lat, rng.random_range(1.0..8.0)));
            let lin = case.linearize(&k);
            // Large but finite: the x row of J_j carries f_x Z / s ~ f_x / (ρ c).
            assert!(lin.target.row(0).norm() > 0.5 * k.fx / (case.point_target().norm() * offset));
            let ratio = (1.0 / case.inverse_range / case.point_target().norm()).max(1.0);
            let h = (f64::EPSILON * offset).cbrt() / ratio;
            check(&k, &case, h, 1e-4, &format!("pole, latitude {lat}"));
        }
    }

    #[test]
    fn jacobians_behind_the_target_camera() {
        let k = grid();
        let mut rng = rng(204);
        let mut checked = 0;
        while checked < 100 {
            let (source, target) = random_poses(&mut rng);
            let p: Vector3<f64> = Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-6.0..-0.3),
            );
            if p.x.abs() < 0.05 || cos_latitude(&p) < 0.05 {
                continue;
            }
            let case = Case::through(source, target, &p);
            check(&k, &case, 1e-6, 1e-6, "behind the target camera");
            checked += 1;
        }
    }

    #[test]
    fn self_edge_jacobians_cancel() {
        let k = grid();
        let mut rng = rng(205);
        for _ in 0..100 {
            let pose = random_se3(&mut rng, 2.0, 3.0);
            let x = rng.random_range(1.0..2.0 * k.cx);
            let y = rng.random_range(1.0..2.0 * k.cy - 1.0);
            let case = Case {
                source: pose,
                target: pose,
                bearing: k.pixel_to_bearing(x, y),
                inverse_range: 1.0 / rng.random_range(0.5..8.0),
            };
            let lin = case.linearize(&k);
            let d = case.inverse_range;
            let jp = k.project_jacobian(&case.point_target());
            assert!(
                (lin.source + lin.target).norm() <= 1e-12 * lin.target.norm(),
                "J_i {} J_j {}",
                lin.source,
                lin.target
            );
            let [ax, ay] = lin.inverse_range;
            assert!(
                (ax * ax + ay * ay).sqrt() <= 1e-12 * jp.norm() / (d * d),
                "J_d [{ax}, {ay}]"
            );
            // The point is where it was observed: zero residual.
            assert!(lin.residual[0].abs() < 1e-9 && lin.residual[1].abs() < 1e-9);
            if cos_latitude(&case.point_target()) > 0.05 {
                check(&k, &case, 1e-6, 1e-6, "self-edge");
            }
        }
    }

    /// An edge with `G_ij = I` exactly and `X_j = X_i = bearing / d`.
    fn identity_edge(
        k: &Intrinsics,
        bearing: Vector3<f64>,
        inverse_range: f64,
        target: [f64; 2],
        mode: ResidualMode,
    ) -> EdgeLinearization {
        let rel = RelativePose {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        };
        let params = ResidualParams {
            mode,
            ..ResidualParams::default()
        };
        linearize_edge(k, &rel, &bearing, inverse_range, target, &params)
    }

    #[test]
    fn default_params_are_the_reference_thresholds() {
        let p = ResidualParams::default();
        assert_eq!(p.mode, ResidualMode::SeamAware);
        assert_eq!(p.max_residual, 128.0);
        assert_eq!(p.guard, RangeGuard::BUNDLE_ADJUSTMENT);
        assert_eq!(p.bounds_margin, 64.0);
    }

    #[test]
    fn a_residual_of_norm_128_or_more_is_invalid() {
        let k = grid();
        // X_j = (0, 0, 1) projects exactly to (c_x, c_y).
        let z = Vector3::z();
        for mode in [ResidualMode::Reference, ResidualMode::SeamAware] {
            let cases = [
                ([k.cx, k.cy], [0.0, 0.0], true),
                ([k.cx, k.cy + 127.5], [0.0, 127.5], true),
                ([k.cx, k.cy + 128.0], [0.0, 128.0], false),
                ([k.cx, k.cy - 128.0], [0.0, -128.0], false),
                ([k.cx - 128.0, k.cy], [-128.0, 0.0], false),
                ([k.cx + 127.75, k.cy], [127.75, 0.0], true),
                ([k.cx + 90.0, k.cy + 90.0], [90.0, 90.0], true),
                ([k.cx + 100.0, k.cy + 80.0], [100.0, 80.0], false),
                ([k.cx + 200.0, k.cy], [200.0, 0.0], false),
            ];
            for (target, residual, valid) in cases {
                let lin = identity_edge(&k, z, 1.0, target, mode);
                assert_eq!(lin.residual, residual, "{mode:?} {target:?}");
                assert_eq!(lin.valid, valid, "{mode:?} {target:?}");
                let (r, range, v) = residual_of(
                    &k,
                    &z,
                    target,
                    &ResidualParams {
                        mode,
                        ..Default::default()
                    },
                );
                assert_eq!((r, range, v), (residual, 1.0, valid));
            }
        }
    }

    #[test]
    fn the_residual_norm_test_decides_as_the_square_root_does() {
        // `norm_below` skips the root away from the bound; at and around it (a few ulps either side, where
        // rounding of the root and of the square could disagree) it must give the root's answer.
        let mut rng = rng(41);
        for bound in [128.0, 0.1, 3.0_f64.sqrt(), 1e-3, 77.7] {
            let square = bound * bound;
            let mut cases: Vec<f64> = (0..2000).map(|_| rng.random_range(0.0..4.0 * square)).collect();
            let mut near = square;
            for _ in 0..64 {
                near = near.next_down();
                cases.push(near);
            }
            near = square;
            for _ in 0..64 {
                near = near.next_up();
                cases.push(near);
            }
            cases.extend([
                0.0,
                square,
                (bound.next_down()).powi(2),
                (bound.next_up()).powi(2),
                f64::NAN,
            ]);
            for squared in cases {
                assert_eq!(
                    norm_below(squared, bound),
                    squared.sqrt() < bound,
                    "{squared} against {bound}"
                );
            }
        }
        for bound in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            for squared in [0.0, 1.0, f64::NAN, f64::INFINITY] {
                assert_eq!(
                    norm_below(squared, bound),
                    squared.sqrt() < bound,
                    "{squared} against {bound}"
                );
            }
        }
    }

    #[test]
    fn a_range_below_0_2_is_invalid() {
        let k = grid();
        let b = k.pixel_to_bearing(0.3 * 2.0 * k.cx, 0.4 * 2.0 * k.cy);
        for (range, valid) in [
            (0.05, false),
            (0.15, false),
            (0.199, false),
            (0.201, true),
            (0.25, true),
            (3.0, true),
        ] {
            // A target equal to the guarded projection, so only the range test can fail.
            let target = k.project(&(b * range), RangeGuard::BUNDLE_ADJUSTMENT).pixel;
            let lin = identity_edge(&k, b, 1.0 / range, target, ResidualMode::SeamAware);
            assert!(
                lin.residual[0].abs() < 1e-9 && lin.residual[1].abs() < 1e-9,
                "{range}: {:?}",
                lin.residual
            );
            assert!((lin.range - range).abs() < 1e-12);
            assert_eq!(lin.valid, valid, "range {range}");
        }
        // Through a translation: the point is 0.1 from the target camera but 2 from the source camera.
        let source = Se3::identity();
        let target = Se3::new(Default::default(), Vector3::new(0.0, 0.0, -1.9));
        let case = Case::through(source, target, &Vector3::new(0.0, 0.0, 0.1));
        assert!((1.0 / case.inverse_range - 2.0).abs() < 1e-12);
        let rel = relative(&source, &target);
        let target_px = k
            .project(&case.point_target(), RangeGuard::BUNDLE_ADJUSTMENT)
            .pixel;
        let params = ResidualParams::default();
        let lin = linearize_edge(&k, &rel, &case.bearing, case.inverse_range, target_px, &params);
        assert!(!lin.valid);
        assert!((lin.range - 0.1).abs() < 1e-12);
    }

    #[test]
    fn reference_mode_does_not_wrap_the_seam() {
        let k = grid();
        let w = k.width();
        let mut rng = rng(206);
        for _ in 0..50 {
            let (source, target) = random_poses(&mut rng);
            // The point reprojects just left of +π (x ≈ W − 0.08); it is observed just right of −π (x = 0.5).
            let lat = rng.random_range(-1.0..1.0);
            let case = Case::through(
                source,
                target,
                &point_at(PI - 1e-3, lat, rng.random_range(1.0..8.0)),
            );
            let projected = case.project(&k);
            assert!(projected[0] > w - 0.1 && projected[0] < w);
            let observed = [0.5, projected[1] + 1.0];
            let rel = relative(&source, &target);
            let run = |mode| {
                let params = ResidualParams {
                    mode,
                    ..ResidualParams::default()
                };
                linearize_edge(&k, &rel, &case.bearing, case.inverse_range, observed, &params)
            };
            let reference = run(ResidualMode::Reference);
            assert!(
                (reference.residual[0] + w).abs() < 1.0,
                "{:?}",
                reference.residual
            );
            assert!((reference.residual[0] - (0.5 - projected[0])).abs() < 1e-9);
            assert!(!reference.valid);
            let seam_aware = run(ResidualMode::SeamAware);
            let expected = 0.5 + (w - projected[0]);
            assert!(
                (seam_aware.residual[0] - expected).abs() < 1e-9,
                "{:?}",
                seam_aware.residual
            );
            assert!(seam_aware.residual[0] > 0.5 && seam_aware.residual[0] < 0.7);
            assert!(seam_aware.valid);
            for lin in [&reference, &seam_aware] {
                assert!((lin.residual[1] - 1.0).abs() < 1e-9);
            }
            // The Jacobians do not depend on the mode.
            assert_eq!(reference.target, seam_aware.target);
            assert_eq!(reference.source, seam_aware.source);
            assert_eq!(reference.inverse_range, seam_aware.inverse_range);
        }
    }
}
