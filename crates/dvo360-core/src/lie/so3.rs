//! SO(3) as unit quaternions: exponential, logarithm and the left Jacobian `V(ω)` of SE(3).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::hat;

/// Below this `θ²` the exponential uses its Taylor form (the reference's threshold).
const EXP_TAYLOR_THETA2: f64 = 1e-8;
/// Below this `θ` the series forms of the `V` coefficients are used; their truncation error is `O(θ⁶)`.
const SERIES_THETA: f64 = 1e-3;
/// Below this vector-part norm the logarithm uses its Taylor form.
const LOG_TAYLOR_NORM: f64 = 1e-8;

/// `exp(ω)`: the rotation by `‖ω‖` radians about `ω`, as `(sin(θ/2)/θ · ω, cos(θ/2))`.
#[must_use]
pub fn exp(omega: &Vector3<f64>) -> UnitQuaternion<f64> {
    let theta2 = omega.norm_squared();
    let (imag, real) = if theta2 < EXP_TAYLOR_THETA2 {
        let theta4 = theta2 * theta2;
        (
            0.5 - theta2 / 48.0 + theta4 / 3840.0,
            1.0 - theta2 / 8.0 + theta4 / 384.0,
        )
    } else {
        let theta = theta2.sqrt();
        let (s, c) = (0.5 * theta).sin_cos();
        (s / theta, c)
    };
    let v = omega * imag;
    UnitQuaternion::new_normalize(Quaternion::new(real, v.x, v.y, v.z))
}

/// `log(q)`: the rotation vector of `q`, with angle in `[−π, π]` (the shorter of `q` and `−q`).
#[must_use]
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let v = q.imag();
    let w = q.w;
    let n = v.norm();
    let two_atan_nbyw_by_n = if n < LOG_TAYLOR_NORM {
        // 2·atan(n/w)/n → 2/w − (2/3)·n²/w³; w ≈ ±1 here because the quaternion is unit.
        2.0 / w - (2.0 / 3.0) * n * n / (w * w * w)
    } else if w.abs() < LOG_TAYLOR_NORM {
        std::f64::consts::PI.copysign(w) / n
    } else {
        2.0 * (n / w).atan() / n
    };
    v * two_atan_nbyw_by_n
}

/// Coefficients `(A, B)` of `V(ω) = I + A [ω]× + B [ω]×²`: `A = (1 − cos θ)/θ²`, `B = (θ − sin θ)/θ³`.
#[must_use]
pub fn left_jacobian_coefficients(theta: f64) -> (f64, f64) {
    if theta < SERIES_THETA {
        let t2 = theta * theta;
        (
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
            1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
        )
    } else {
        let t2 = theta * theta;
        ((1.0 - theta.cos()) / t2, (theta - theta.sin()) / (t2 * theta))
    }
}

/// The left Jacobian `V(ω)` that maps an SE(3) tangent's `τ` to the translation of `exp(τ, ω)`.
#[must_use]
pub fn left_jacobian(omega: &Vector3<f64>) -> Matrix3<f64> {
    let (a, b) = left_jacobian_coefficients(omega.norm());
    let w = hat(omega);
    Matrix3::identity() + w * a + w * w * b
}

/// `V(ω)⁻¹ = I − ½ [ω]× + c [ω]×²` with `c = (1 − θ sin θ / (2(1 − cos θ)))/θ²`.
#[must_use]
pub fn left_jacobian_inverse(omega: &Vector3<f64>) -> Matrix3<f64> {
    let theta = omega.norm();
    let c = if theta < SERIES_THETA {
        let t2 = theta * theta;
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    } else {
        (1.0 - theta * theta.sin() / (2.0 * (1.0 - theta.cos()))) / (theta * theta)
    };
    let w = hat(omega);
    Matrix3::identity() - w * 0.5 + w * w * c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::rng;
    use rand::RngExt;

    fn random_omega(rng: &mut impl RngExt, max_angle: f64) -> Vector3<f64> {
        let axis = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize();
        axis * rng.random_range(0.0..max_angle)
    }

    #[test]
    fn exp_log_round_trip_at_all_scales() {
        let mut rng = rng(1);
        for max_angle in [1e-10, 1e-6, 1e-3, 0.1, 1.0, 3.0] {
            for _ in 0..50 {
                let omega = random_omega(&mut rng, max_angle);
                let back = log(&exp(&omega));
                assert!(
                    (back - omega).norm() <= 1e-12 * (1.0 + omega.norm()),
                    "{omega:?} -> {back:?}"
                );
            }
        }
    }

    #[test]
    fn exp_matches_nalgebra_rotation() {
        let mut rng = rng(2);
        for _ in 0..50 {
            let omega = random_omega(&mut rng, 3.0);
            let ours = exp(&omega);
            let theirs = UnitQuaternion::from_scaled_axis(omega);
            assert!(ours.angle_to(&theirs) < 1e-12);
        }
    }

    #[test]
    fn log_takes_the_short_way_round() {
        // q and −q are the same rotation; the log must return the angle in [−π, π] for both.
        let omega = Vector3::new(0.0, 0.0, 2.5);
        let q = exp(&omega);
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!((log(&neg) - omega).norm() < 1e-12);
    }

    #[test]
    fn left_jacobian_inverse_is_inverse() {
        let mut rng = rng(3);
        for max_angle in [1e-6, 1e-3, 0.5, 3.0] {
            let omega = random_omega(&mut rng, max_angle);
            let product = left_jacobian(&omega) * left_jacobian_inverse(&omega);
            assert!((product - Matrix3::identity()).norm() < 1e-12);
        }
    }

    #[test]
    fn left_jacobian_coefficients_are_continuous_at_the_series_switch() {
        let below = left_jacobian_coefficients(SERIES_THETA * (1.0 - 1e-9));
        let above = left_jacobian_coefficients(SERIES_THETA * (1.0 + 1e-9));
        assert!((below.0 - above.0).abs() < 1e-9 && (below.1 - above.1).abs() < 1e-8);
    }
}
