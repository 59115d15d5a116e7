//! The equirectangular (spherical) camera model of 360DVO.
//!
//! Conventions, kept exactly as the reference codes them:
//! - camera axes: x right, **y down**, z forward (the optical axis, longitude 0);
//! - pixel *index* 0 (not the pixel centre 0.5) maps to longitude −π, `x = W/2` to longitude 0;
//! - `f_y < 0`, so the top row `y = 0` has latitude +π/2 (up);
//! - a patch stores the **inverse range** `d = 1/‖X‖`, not an inverse z-depth.
//!
//! With `λ = (x − c_x)/f_x` and `φ = (y − c_y)/f_y` the unit bearing is
//! `b(λ, φ) = (cos φ sin λ, −sin φ, cos φ cos λ)`, and a point `X = (X, Y, Z)` projects to
//! `x = f_x atan2(X, Z) + c_x`, `y = −f_y asin(Y·d̃) + c_y` where `d̃` is a guarded inverse range
//! ([`RangeGuard`]).

mod equirect;

pub use equirect::{
    FEATURE_STRIDE, Intrinsics, Projection, RangeGuard, bearing, bearing_to_angles, wrap_longitude_px,
};
