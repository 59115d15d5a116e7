use std::f64::consts::PI;

use nalgebra::{Matrix2x3, Matrix3, Vector3};

/// Ratio between image pixels and feature-grid pixels: all geometry (reprojection, BA, flow) runs on the
/// 1/4-resolution feature grid, with intrinsics `K/4`.
pub const FEATURE_STRIDE: usize = 4;

/// Intrinsics `(f_x, f_y, c_x, c_y)` of the equirectangular model, in pixels of whatever grid they describe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Pixels per radian of longitude, `W / 2π`.
    pub fx: f64,
    /// Pixels per radian of latitude, **negative**: `−H / π`.
    pub fy: f64,
    /// Column of longitude 0, `W / 2`.
    pub cx: f64,
    /// Row of the equator, `H / 2`.
    pub cy: f64,
}

/// How the inverse range used by a projection is guarded against points at (nearly) the camera centre.
///
/// The reference uses a different guard at each site; both are kept so each caller can be faithful.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RangeGuard {
    /// `d̃ = 1 / max(ρ, min_range)`, the Python `proj` used for correlation targets and flow magnitudes
    /// (reference value 0.1). Every point is reported valid.
    Clamp {
        /// Smallest range used in the division.
        min_range: f64,
    },
    /// `d̃ = 1/ρ` if `ρ ≥ min_range`, else `fallback_inverse_range`; valid iff `ρ > min_range`. This is the
    /// bundle-adjustment kernel's guard (reference values 0.2 and 5.0).
    Threshold {
        /// Range below which the point is invalid.
        min_range: f64,
        /// Inverse range substituted below `min_range`.
        fallback_inverse_range: f64,
    },
}

impl RangeGuard {
    /// The guard of the reference's Python reprojection (`1/max(ρ, 0.1)`).
    pub const REPROJECTION: Self = Self::Clamp { min_range: 0.1 };
    /// The guard of the reference's bundle-adjustment kernel (`ρ > 0.2`, else inverse range 5).
    pub const BUNDLE_ADJUSTMENT: Self = Self::Threshold {
        min_range: 0.2,
        fallback_inverse_range: 5.0,
    };

    /// Returns the guarded inverse range and the validity flag for a point at range `range`.
    #[must_use]
    #[inline(always)]
    pub fn apply(self, range: f64) -> (f64, bool) {
        match self {
            Self::Clamp { min_range } => (1.0 / range.max(min_range), true),
            Self::Threshold {
                min_range,
                fallback_inverse_range,
            } => {
                let inverse = if range >= min_range {
                    1.0 / range
                } else {
                    fallback_inverse_range
                };
                (inverse, range > min_range)
            }
        }
    }
}

/// A projected point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// `(x, y)` in pixels of the intrinsics' grid. `x ∈ (c_x − π f_x, c_x + π f_x]`: no wrap is applied.
    pub pixel: [f64; 2],
    /// Euclidean range `ρ = ‖X‖` of the point in the camera frame.
    pub range: f64,
    /// The guard's validity flag.
    pub valid: bool,
}

impl Intrinsics {
    /// The reference's `compute_intrinsics(H, W)`: `f_x = W/2π`, `f_y = −H/π`, `c_x = W/2`, `c_y = H/2`.
    #[must_use]
    pub fn equirect(height: usize, width: usize) -> Self {
        let (h, w) = (height as f64, width as f64);
        Self {
            fx: w / (2.0 * PI),
            fy: -h / PI,
            cx: w / 2.0,
            cy: h / 2.0,
        }
    }

    /// Intrinsics of the 1/4 feature grid of an `height × width` image: `K / 4`, as stored by the reference.
    #[must_use]
    pub fn feature_level(height: usize, width: usize) -> Self {
        Self::equirect(height, width).scaled(1.0 / FEATURE_STRIDE as f64)
    }

    /// All four values multiplied by `factor`.
    #[must_use]
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            fx: self.fx * factor,
            fy: self.fy * factor,
            cx: self.cx * factor,
            cy: self.cy * factor,
        }
    }

    /// Width in pixels of a full turn of longitude, `2π f_x`.
    #[must_use]
    pub fn width(&self) -> f64 {
        2.0 * PI * self.fx
    }

    /// `(longitude, latitude)` in radians of pixel `(x, y)`.
    #[must_use]
    pub fn pixel_to_angles(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.cx) / self.fx, (y - self.cy) / self.fy)
    }

    /// Pixel `(x, y)` of `(longitude, latitude)` in radians.
    #[must_use]
    pub fn angles_to_pixel(&self, longitude: f64, latitude: f64) -> (f64, f64) {
        (self.fx * longitude + self.cx, self.fy * latitude + self.cy)
    }

    /// Unit bearing of pixel `(x, y)` in the camera frame.
    #[must_use]
    pub fn pixel_to_bearing(&self, x: f64, y: f64) -> Vector3<f64> {
        let (longitude, latitude) = self.pixel_to_angles(x, y);
        bearing(longitude, latitude)
    }

    /// Back-projects pixel `(x, y)` with inverse range `inverse_range` to `b / d` in the camera frame (the
    /// homogeneous coordinate of the reference's point is 1).
    #[must_use]
    pub fn backproject(&self, x: f64, y: f64, inverse_range: f64) -> Vector3<f64> {
        self.pixel_to_bearing(x, y) / inverse_range
    }

    /// Jacobian of [`Self::backproject`]: columns are the derivatives by `x`, `y` and the inverse range.
    #[must_use]
    pub fn backproject_jacobian(&self, x: f64, y: f64, inverse_range: f64) -> Matrix3<f64> {
        let (longitude, latitude) = self.pixel_to_angles(x, y);
        let (sl, cl) = longitude.sin_cos();
        let (sp, cp) = latitude.sin_cos();
        let range = 1.0 / inverse_range;
        // ∂b/∂λ and ∂b/∂φ, then the chain rule through λ = (x − c_x)/f_x and φ = (y − c_y)/f_y.
        let db_dlon = Vector3::new(cp * cl, 0.0, -cp * sl);
        let db_dlat = Vector3::new(-sp * sl, -cp, -sp * cl);
        let b = Vector3::new(cp * sl, -sp, cp * cl);
        Matrix3::from_columns(&[
            db_dlon * (range / self.fx),
            db_dlat * (range / self.fy),
            b * (-range * range),
        ])
    }

    /// Projects a camera-frame point with the given range guard.
    #[must_use]
    #[inline(always)]
    pub fn project(&self, point: &Vector3<f64>, guard: RangeGuard) -> Projection {
        let range = point.norm();
        let (inverse_range, valid) = guard.apply(range);
        // The guards keep |Y·d̃| ≤ 1 mathematically; the clamp only absorbs rounding at the poles.
        let sin_lat = (point.y * inverse_range).clamp(-1.0, 1.0);
        let x = self.fx * point.x.atan2(point.z) + self.cx;
        let y = -self.fy * sin_lat.asin() + self.cy;
        Projection {
            pixel: [x, y],
            range,
            valid,
        }
    }

    /// `J_p`, the 2×3 derivative of the (unguarded) projection by the camera-frame point.
    ///
    /// With `s = X² + Z²` and `ρ² = s + Y²`: the x row is `f_x (Z/s, 0, −X/s)` and the y row is
    /// `f_y (XY/(ρ²√s), −√s/ρ², YZ/(ρ²√s))`. It is finite but unbounded near the poles (`s → 0`).
    #[must_use]
    #[inline(always)]
    pub fn project_jacobian(&self, point: &Vector3<f64>) -> Matrix2x3<f64> {
        let (x, y, z) = (point.x, point.y, point.z);
        let s = x * x + z * z;
        let rho2 = s + y * y;
        let sqrt_s = s.sqrt();
        let fy_k = self.fy / (rho2 * sqrt_s);
        Matrix2x3::new(
            self.fx * z / s,
            0.0,
            -self.fx * x / s,
            fy_k * x * y,
            -self.fy * sqrt_s / rho2,
            fy_k * y * z,
        )
    }

    /// Wraps a longitude difference in pixels of this grid into `(−W/2, W/2]` with `W = 2π f_x`.
    #[must_use]
    #[inline(always)]
    pub fn wrap_dx(&self, dx: f64) -> f64 {
        wrap_longitude_px(dx, self.width())
    }
}

/// Unit bearing `(cos φ sin λ, −sin φ, cos φ cos λ)` of longitude `λ` and latitude `φ` (radians).
#[must_use]
pub fn bearing(longitude: f64, latitude: f64) -> Vector3<f64> {
    let (sl, cl) = longitude.sin_cos();
    let (sp, cp) = latitude.sin_cos();
    Vector3::new(cp * sl, -sp, cp * cl)
}

/// `(longitude, latitude)` of a (not necessarily unit) direction; longitude in `(−π, π]`.
#[must_use]
pub fn bearing_to_angles(direction: &Vector3<f64>) -> (f64, f64) {
    let range = direction.norm();
    (
        direction.x.atan2(direction.z),
        (-direction.y / range).clamp(-1.0, 1.0).asin(),
    )
}

/// Wraps a longitude difference `dx` (pixels) into `(−width/2, width/2]`.
#[must_use]
#[inline(always)]
pub fn wrap_longitude_px(dx: f64, width: f64) -> f64 {
    dx + width * ((0.5 * width - dx) / width).floor()
}

#[cfg(test)]
mod tests {
    //! Unit tests of the equirectangular model.
    //!
    //! Jacobians are checked against central differences `(f(p + h e) − f(p − h e)) / 2h`. The truncation error
    //! is `O(h²·f‴)` and the rounding error `O(ε·|f| / h)`; the steps and tolerances are:
    //!
    //! - `J_p` ([`Intrinsics::project_jacobian`]) against the unguarded projection
    //!   (`RangeGuard::Clamp { min_range: 0.0 }`), step `h = 1e-6·ρ`. Each row is compared on its own,
    //!   `‖Δrow‖ ≤ 1e-6·‖row‖` (relative), because the two rows have very different sizes near the poles.
    //!   Generic points see errors of about 1e-9 relative.
    //! - Near the poles (`c = cos φ ∈ [1e-4, 1e-3]`, so `√s = c ρ` and the x row is 1e3–1e4× larger) the
    //!   relative truncation error grows like `(h / √s)² / 6` and the rounding error of `asin` (condition
    //!   number `1/c`) like `ε ρ / (c h)`. The step `h = ρ·(ε c)^{1/3}` balances them, leaving a few 1e-6 at
    //!   `c = 1e-4`; the tolerance is `1e-4` relative per row. (At `c = 1e-5` no step gets below ~1e-4: that
    //!   is the ill-conditioning of the difference quotient, not an error of `J_p`.)
    //! - Near the seam the x difference is wrapped with [`wrap_longitude_px`] / [`Intrinsics::wrap_dx`], so a
    //!   step that crosses ±π does not see the jump of `W`; same step and tolerance as generic points.
    //! - `∂backproject` ([`Intrinsics::backproject_jacobian`]): steps `1e-4` px in `x`, `y` and `1e-6·d` in
    //!   the inverse range; each column is compared relative to its own norm, `‖Δcol‖ ≤ 1e-7·‖col‖ + 1e-14·ρ`
    //!   (the absolute floor covers the longitude column, which vanishes at the poles).
    //! - Exact identities (intrinsics values, angle maps, bearings) use absolute tolerances of a few ulps
    //!   (`1e-12` for pixel values, `1e-15` for unit vectors and radians); round trips use `1e-9` px.

    use std::f64::consts::{FRAC_PI_2, PI};

    use nalgebra::{Matrix2x3, Matrix3, Vector3};
    use rand::RngExt;

    use super::*;
    use crate::synthetic::rng;

    const UNGUARDED: RangeGuard = RangeGuard::Clamp { min_range: 0.0 };

    /// Feature-grid intrinsics of a 960 × 1920 image: a 240 × 480 grid.
    fn grid() -> Intrinsics {
        Intrinsics::feature_level(960, 1920)
    }

    /// Central difference of the unguarded projection at `point`, step `h`, x differences wrapped.
    fn numeric_project_jacobian(k: &Intrinsics, point: &Vector3<f64>, h: f64) -> Matrix2x3<f64> {
        let mut j = Matrix2x3::zeros();
        for c in 0..3 {
            let mut plus = *point;
            let mut minus = *point;
            plus[c] += h;
            minus[c] -= h;
            let p = k.project(&plus, UNGUARDED).pixel;
            let m = k.project(&minus, UNGUARDED).pixel;
            j[(0, c)] = k.wrap_dx(p[0] - m[0]) / (2.0 * h);
            j[(1, c)] = (p[1] - m[1]) / (2.0 * h);
        }
        j
    }

    /// Asserts that each row of `numeric` matches `analytic` within `tol` relative to the row's norm.
    fn assert_rows_close(numeric: &Matrix2x3<f64>, analytic: &Matrix2x3<f64>, tol: f64, what: &str) {
        for r in 0..2 {
            let err = (numeric.row(r) - analytic.row(r)).norm();
            let scale = analytic.row(r).norm();
            assert!(
                err <= tol * scale,
                "{what}: row {r}: analytic {} numeric {} (error {err:e}, relative {:e})",
                analytic.row(r),
                numeric.row(r),
                err / scale
            );
        }
    }

    fn check_project_jacobian(k: &Intrinsics, point: &Vector3<f64>, step: f64, tol: f64, what: &str) {
        let h = step * point.norm();
        let analytic = k.project_jacobian(point);
        assert!(
            analytic.iter().all(|v| v.is_finite()),
            "{what}: non-finite J_p {analytic} at {point:?}"
        );
        let numeric = numeric_project_jacobian(k, point, h);
        assert_rows_close(&numeric, &analytic, tol, &format!("{what} at {point:?}"));
    }

    /// A camera-frame point at range `range` with the given longitude and latitude.
    fn point_at(longitude: f64, latitude: f64, range: f64) -> Vector3<f64> {
        bearing(longitude, latitude) * range
    }

    #[test]
    fn project_jacobian_matches_central_differences_at_random_points() {
        let k = grid();
        let mut rng = rng(100);
        let mut checked = 0;
        while checked < 500 {
            let p: Vector3<f64> = Vector3::new(
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..5.0),
            );
            let rho = p.norm();
            // Poles and tiny ranges have their own tests.
            if rho < 0.2 || (p.x * p.x + p.z * p.z).sqrt() < 0.05 * rho {
                continue;
            }
            check_project_jacobian(&k, &p, 1e-6, 1e-6, "random point");
            checked += 1;
        }
    }

    #[test]
    fn project_jacobian_near_the_seam() {
        let k = grid();
        let mut rng = rng(101);
        // Exactly on the seam (X = +0, Z < 0 gives atan2 = π), a hair away on either side, then random
        // longitudes within 1e-3 of ±π. The ±h steps cross the seam for the first few.
        let mut longitudes = vec![PI, PI - 1e-12, -PI + 1e-12, PI - 1e-9, -PI + 1e-9];
        for _ in 0..200 {
            let offset = rng.random_range(0.0..1e-3);
            longitudes.push(if rng.random_bool(0.5) {
                PI - offset
            } else {
                -PI + offset
            });
        }
        for lon in longitudes {
            let lat = rng.random_range(-1.2..1.2);
            let rho = rng.random_range(0.5..10.0);
            let mut p = point_at(lon, lat, rho);
            if lon == PI {
                p.x = 0.0;
            }
            assert!(p.z < 0.0);
            check_project_jacobian(&k, &p, 1e-6, 1e-6, &format!("seam, longitude {lon}"));
        }
        // The wrap is needed: on the seam the raw x difference is about W.
        let p = Vector3::new(0.0, 0.3, -2.0);
        let h = 1e-6;
        let plus = k.project(&(p + Vector3::new(h, 0.0, 0.0)), UNGUARDED).pixel[0];
        let minus = k.project(&(p - Vector3::new(h, 0.0, 0.0)), UNGUARDED).pixel[0];
        assert!((plus - minus).abs() > 0.99 * k.width());
        assert!(wrap_longitude_px(plus - minus, k.width()).abs() < 1e-3);
    }

    #[test]
    fn project_jacobian_near_the_poles_is_large_but_finite() {
        let k = grid();
        let mut rng = rng(102);
        let mut offsets = vec![1e-3, 1e-4];
        offsets.extend((0..200).map(|_| rng.random_range(1e-4..1e-3)));
        for (i, offset) in offsets.into_iter().enumerate() {
            let lat = if i % 2 == 0 {
                FRAC_PI_2 - offset
            } else {
                -FRAC_PI_2 + offset
            };
            let lon = rng.random_range(-PI..PI);
            let rho = rng.random_range(0.5..10.0);
            let p = point_at(lon, lat, rho);
            let j = k.project_jacobian(&p);
            // |∂x/∂(X, Z)| = f_x / √s with √s = ρ cos φ: at least ~1000 f_x / ρ here.
            assert!(j.row(0).norm() > 0.9 * k.fx / (rho * offset), "{j}");
            // Step balancing truncation (h / √s)² against the rounding ε / (cos φ · h / ρ) of asin.
            let step = (f64::EPSILON * offset).cbrt();
            check_project_jacobian(&k, &p, step, 1e-4, &format!("pole, latitude {lat}"));
        }
    }

    #[test]
    fn project_jacobian_behind_the_camera() {
        let k = grid();
        let mut rng = rng(103);
        let mut checked = 0;
        while checked < 200 {
            let p: Vector3<f64> = Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-6.0..-0.3),
            );
            // Keep away from the seam (|X| small with Z < 0) and the poles: covered above.
            if p.x.abs() < 0.05 || (p.x * p.x + p.z * p.z).sqrt() < 0.05 * p.norm() {
                continue;
            }
            check_project_jacobian(&k, &p, 1e-6, 1e-6, "behind the camera");
            checked += 1;
        }
    }

    #[test]
    fn project_jacobian_at_small_range() {
        // The unguarded projection is scale invariant, so J_p scales like 1/ρ and must still match below the
        // guards' 0.2 and 0.1.
        let k = grid();
        let mut rng = rng(104);
        for rho in [0.05, 0.01, 1e-3] {
            for _ in 0..100 {
                let lon = rng.random_range(-3.0..3.0);
                let lat = rng.random_range(-1.4..1.4);
                let p = point_at(lon, lat, rho);
                check_project_jacobian(&k, &p, 1e-6, 1e-6, &format!("range {rho}"));
                // Scale invariance: J_p(c X) = J_p(X) / c.
                let far = k.project_jacobian(&(p * (1.0 / rho)));
                assert!((k.project_jacobian(&p) * rho - far).norm() <= 1e-12 * far.norm());
            }
        }
    }

    fn numeric_backproject_jacobian(k: &Intrinsics, x: f64, y: f64, d: f64) -> Matrix3<f64> {
        let (hx, hd) = (1e-4, 1e-6 * d);
        Matrix3::from_columns(&[
            (k.backproject(x + hx, y, d) - k.backproject(x - hx, y, d)) / (2.0 * hx),
            (k.backproject(x, y + hx, d) - k.backproject(x, y - hx, d)) / (2.0 * hx),
            (k.backproject(x, y, d + hd) - k.backproject(x, y, d - hd)) / (2.0 * hd),
        ])
    }

    fn check_backproject_jacobian(k: &Intrinsics, x: f64, y: f64, d: f64, what: &str) {
        let analytic = k.backproject_jacobian(x, y, d);
        let numeric = numeric_backproject_jacobian(k, x, y, d);
        for c in 0..3 {
            let err = (numeric.column(c) - analytic.column(c)).norm();
            let bound = 1e-7 * analytic.column(c).norm() + 1e-14 / d;
            assert!(
                err <= bound,
                "{what}: (x, y, d) = ({x}, {y}, {d}), column {c}: analytic {} numeric {} (error {err:e})",
                analytic.column(c),
                numeric.column(c)
            );
        }
    }

    #[test]
    fn backproject_jacobian_matches_central_differences() {
        let mut rng = rng(105);
        for k in [grid(), Intrinsics::equirect(960, 1920)] {
            let (w, h) = (2.0 * k.cx, 2.0 * k.cy);
            for _ in 0..300 {
                let x = rng.random_range(0.0..w);
                let y = rng.random_range(0.0..h);
                let d = rng.random_range(0.05..10.0);
                check_backproject_jacobian(&k, x, y, d, "random pixel");
            }
            // Seam, poles (latitude within 1e-3 of ±π/2, and exactly on them), behind the camera, small range.
            let eps_y = 1e-3 * k.fy.abs();
            let cases = [
                (0.0, 0.5 * h, 1.0),
                (w, 0.5 * h, 1.0),
                (1e-3 * k.fx, 0.3 * h, 2.0),
                (w - 1e-3 * k.fx, 0.7 * h, 0.5),
                (0.3 * w, eps_y, 1.0),
                (0.8 * w, h - eps_y, 1.0),
                (0.1 * w, 0.0, 3.0),
                (0.6 * w, h, 0.3),
                (0.1 * w, 0.4 * h, 1.0),
                (0.9 * w, 0.6 * h, 1.0),
                (0.4 * w, 0.5 * h, 20.0),
            ];
            for (x, y, d) in cases {
                check_backproject_jacobian(&k, x, y, d, "edge case");
            }
        }
    }

    #[test]
    fn equirect_intrinsics_match_the_reference_calibration() {
        let k = Intrinsics::equirect(960, 1920);
        assert!((k.fx - 305.577_490_736_439_1).abs() < 1e-9, "{k:?}");
        assert!((k.fy + 305.577_490_736_439_1).abs() < 1e-9, "{k:?}");
        assert!((k.fx - 1920.0 / (2.0 * PI)).abs() < 1e-12);
        assert!((k.fy + 960.0 / PI).abs() < 1e-12);
        assert_eq!(k.cx, 960.0);
        assert_eq!(k.cy, 480.0);
        assert!((k.width() - 1920.0).abs() < 1e-9);

        let f = Intrinsics::feature_level(960, 1920);
        assert_eq!(f.fx, k.fx / 4.0);
        assert_eq!(f.fy, k.fy / 4.0);
        assert_eq!(f.cx, k.cx / 4.0);
        assert_eq!(f.cy, k.cy / 4.0);
        assert_eq!(f, k.scaled(0.25));
        assert_eq!(FEATURE_STRIDE, 4);
        assert_eq!(f.cx, 240.0);
        assert_eq!(f.cy, 120.0);
    }

    #[test]
    fn pixel_to_angles_conventions() {
        for k in [
            Intrinsics::equirect(960, 1920),
            grid(),
            Intrinsics::equirect(64, 128),
        ] {
            let (w, h) = (2.0 * k.cx, 2.0 * k.cy);
            let y_mid = 0.5 * h;
            // Pixel index 0 is longitude −π; x = W/2 is 0; x = W is +π.
            assert!((k.pixel_to_angles(0.0, y_mid).0 + PI).abs() < 1e-15);
            assert_eq!(k.pixel_to_angles(0.5 * w, y_mid), (0.0, 0.0));
            assert!((k.pixel_to_angles(w, y_mid).0 - PI).abs() < 1e-15);
            // The top row is latitude +π/2 (up), the bottom row −π/2.
            assert!((k.pixel_to_angles(0.5 * w, 0.0).1 - FRAC_PI_2).abs() < 1e-15);
            assert!((k.pixel_to_angles(0.5 * w, h).1 + FRAC_PI_2).abs() < 1e-15);
            // angles_to_pixel is the inverse.
            let (x, y) = k.angles_to_pixel(-PI, FRAC_PI_2);
            assert!(x.abs() < 1e-12 && y.abs() < 1e-12);
            let (lon, lat) = k.pixel_to_angles(0.3 * w, 0.8 * h);
            let (x, y) = k.angles_to_pixel(lon, lat);
            assert!((x - 0.3 * w).abs() < 1e-12 && (y - 0.8 * h).abs() < 1e-12);
        }
    }

    #[test]
    fn bearing_conventions() {
        let close = |a: Vector3<f64>, b: Vector3<f64>| (a - b).norm() < 1e-15;
        // Optical axis +Z; longitude +π/2 is +X (right); latitude +π/2 is −Y (y points down).
        assert!(close(bearing(0.0, 0.0), Vector3::z()));
        assert!(close(bearing(FRAC_PI_2, 0.0), Vector3::x()));
        assert!(close(bearing(-FRAC_PI_2, 0.0), -Vector3::x()));
        assert!(close(bearing(0.0, FRAC_PI_2), -Vector3::y()));
        assert!(close(bearing(0.0, -FRAC_PI_2), Vector3::y()));
        assert!(close(bearing(PI, 0.0), -Vector3::z()));

        // The same through pixels.
        let k = grid();
        assert!(close(k.pixel_to_bearing(k.cx, k.cy), Vector3::z()));
        assert!(close(k.pixel_to_bearing(1.5 * k.cx, k.cy), Vector3::x()));
        assert!(close(k.pixel_to_bearing(k.cx, 0.0), -Vector3::y()));
        assert!(close(k.pixel_to_bearing(0.0, k.cy), -Vector3::z()));

        // bearing_to_angles inverts bearing for any scale, longitude in (−π, π].
        let mut rng = rng(106);
        for _ in 0..100 {
            let lon = rng.random_range(-3.1..PI);
            let lat = rng.random_range(-1.5..1.5);
            let (l, p) = bearing_to_angles(&(bearing(lon, lat) * rng.random_range(0.1..10.0)));
            assert!(
                (l - lon).abs() < 1e-12 && (p - lat).abs() < 1e-12,
                "{lon} {lat} -> {l} {p}"
            );
            assert!((bearing(lon, lat).norm() - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn project_backproject_round_trip() {
        let mut rng = rng(107);
        for k in [
            grid(),
            Intrinsics::equirect(960, 1920),
            Intrinsics::equirect(64, 128),
        ] {
            let (w, h) = (2.0 * k.cx, 2.0 * k.cy);
            for _ in 0..500 {
                // x in (0, W]: the projection's atan2 returns longitudes in (−π, π].
                let x = w - rng.random_range(0.0..w - 1e-6);
                let y = rng.random_range(1e-3..h - 1e-3);
                let d = rng.random_range(0.05..10.0);
                let point = k.backproject(x, y, d);
                assert!((point.norm() - 1.0 / d).abs() <= 1e-12 / d);
                for guard in [UNGUARDED, RangeGuard::REPROJECTION] {
                    if guard == RangeGuard::REPROJECTION && 1.0 / d < 0.1 {
                        continue;
                    }
                    let proj = k.project(&point, guard);
                    assert!(proj.valid);
                    assert!((proj.range - 1.0 / d).abs() <= 1e-12 / d);
                    let [px, py] = proj.pixel;
                    assert!(
                        (px - x).abs() < 1e-9 && (py - y).abs() < 1e-9,
                        "({x}, {y}, {d}) -> ({px}, {py})"
                    );
                    assert!(px > 0.0 && px <= w);
                }
            }
            // On the seam itself: X = +0 behind the camera is longitude +π, x = W (no wrap is applied). Pixel
            // index 0 back-projects to X = cos φ sin(−π) ≈ −1e-16 and so comes back at x ≈ 0, the same
            // longitude modulo 2π: the half-open interval (0, W] holds only up to rounding of the seam.
            let px = k.project(&Vector3::new(0.0, 0.1, -1.0), UNGUARDED).pixel[0];
            assert!((px - w).abs() < 1e-9, "{px}");
            let px = k.project(&k.backproject(0.0, 0.5 * h, 1.0), UNGUARDED).pixel[0];
            assert!(k.wrap_dx(px).abs() < 1e-9, "{px}");
        }
    }

    #[test]
    fn wrap_longitude_px_maps_into_the_half_open_interval() {
        let w = 480.0;
        assert_eq!(wrap_longitude_px(0.0, w), 0.0);
        assert_eq!(wrap_longitude_px(3.0, w), 3.0);
        assert_eq!(wrap_longitude_px(-3.0, w), -3.0);
        assert_eq!(wrap_longitude_px(240.0, w), 240.0);
        assert_eq!(wrap_longitude_px(-240.0, w), 240.0);
        assert_eq!(wrap_longitude_px(241.0, w), -239.0);
        assert_eq!(wrap_longitude_px(-239.0, w), -239.0);
        assert_eq!(wrap_longitude_px(-241.0, w), 239.0);
        assert_eq!(wrap_longitude_px(479.0, w), -1.0);
        assert_eq!(wrap_longitude_px(-479.0, w), 1.0);
        // Beyond ±W.
        assert_eq!(wrap_longitude_px(480.0, w), 0.0);
        assert_eq!(wrap_longitude_px(-480.0, w), 0.0);
        assert_eq!(wrap_longitude_px(483.0, w), 3.0);
        assert_eq!(wrap_longitude_px(-483.0, w), -3.0);
        assert_eq!(wrap_longitude_px(720.0, w), 240.0);
        assert_eq!(wrap_longitude_px(-720.0, w), 240.0);
        assert_eq!(wrap_longitude_px(1450.0, w), 10.0);
        assert_eq!(wrap_longitude_px(-1450.0, w), -10.0);

        let mut rng = rng(108);
        for _ in 0..1000 {
            let dx = rng.random_range(-5.0 * w..5.0 * w);
            let r = wrap_longitude_px(dx, w);
            assert!(r > -0.5 * w && r <= 0.5 * w, "{dx} -> {r}");
            let turns = (dx - r) / w;
            assert!((turns - turns.round()).abs() < 1e-9, "{dx} -> {r}");
        }

        // Intrinsics::wrap_dx wraps with the grid's width 2π f_x.
        let k = grid();
        assert!((k.wrap_dx(479.5) + 0.5).abs() < 1e-9);
        assert!((k.wrap_dx(-479.5) - 0.5).abs() < 1e-9);
        assert!((k.wrap_dx(10.0) - 10.0).abs() < 1e-12);
    }

    #[test]
    fn bundle_adjustment_guard() {
        let g = RangeGuard::BUNDLE_ADJUSTMENT;
        assert_eq!(
            g,
            RangeGuard::Threshold {
                min_range: 0.2,
                fallback_inverse_range: 5.0
            }
        );
        assert_eq!(g.apply(0.1), (5.0, false));
        assert_eq!(g.apply(0.0), (5.0, false));
        assert_eq!(g.apply(0.5), (1.0 / 0.5, true));
        assert_eq!(g.apply(3.0), (1.0 / 3.0, true));
        // At exactly 0.2 the division is used (ρ ≥ 0.2) but the point is invalid (ρ > 0.2 fails).
        assert_eq!(g.apply(0.2), (1.0 / 0.2, false));
        assert_eq!(g.apply(0.200_000_1), (1.0 / 0.200_000_1, true));
        assert_eq!(g.apply(0.199_999_9), (5.0, false));

        // Through project: y uses the fallback inverse range below 0.2, valid follows ρ > 0.2.
        let k = grid();
        let near = Vector3::new(0.0, -0.05, 0.05);
        let proj = k.project(&near, g);
        assert!(!proj.valid);
        assert!((proj.range - near.norm()).abs() < 1e-15);
        let expected_y = -k.fy * (-0.05_f64 * 5.0).asin() + k.cy;
        assert!((proj.pixel[1] - expected_y).abs() < 1e-12);
        assert!(k.project(&Vector3::new(0.1, 0.2, 0.4), g).valid);
    }

    #[test]
    fn reprojection_guard() {
        let g = RangeGuard::REPROJECTION;
        assert_eq!(g, RangeGuard::Clamp { min_range: 0.1 });
        assert_eq!(g.apply(0.05), (1.0 / 0.1, true));
        assert_eq!(g.apply(0.0), (1.0 / 0.1, true));
        assert_eq!(g.apply(0.1), (1.0 / 0.1, true));
        assert_eq!(g.apply(0.5), (1.0 / 0.5, true));
        assert_eq!(g.apply(7.0), (1.0 / 7.0, true));
        let mut rng = rng(109);
        for _ in 0..100 {
            let rho = rng.random_range(0.0..2.0);
            assert_eq!(g.apply(rho), (1.0 / rho.max(0.1), true));
        }
        // Every projection is valid, even at the camera centre.
        let k = grid();
        assert!(k.project(&Vector3::new(0.01, 0.02, 0.03), g).valid);
        assert!(k.project(&Vector3::zeros(), g).valid);
    }
}
