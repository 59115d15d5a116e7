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
pub fn wrap_longitude_px(dx: f64, width: f64) -> f64 {
    dx + width * ((0.5 * width - dx) / width).floor()
}
