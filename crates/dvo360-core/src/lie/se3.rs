//! SE(3) with the reference's conventions: tangent `(τ, ω)`, left retraction, `x y z w` quaternions.

use std::ops::Mul;

use nalgebra::{Matrix3, Matrix4, Matrix6, Quaternion, UnitQuaternion, Vector3, Vector6};

use super::{hat, so3};

/// A rigid transform `x ↦ R x + t`. Which frames it maps between is carried by the variable's name
/// (`cam_from_world`, `world_from_cam`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Rotation `R`.
    pub rotation: UnitQuaternion<f64>,
    /// Translation `t`.
    pub translation: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    /// The identity transform.
    #[must_use]
    pub fn identity() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// A transform from its rotation and translation.
    #[must_use]
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// From the 7-vector layout `(t_x, t_y, t_z, q_x, q_y, q_z, q_w)`; the quaternion is normalised.
    #[must_use]
    pub fn from_array(v: [f64; 7]) -> Self {
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        Self {
            rotation: UnitQuaternion::new_normalize(q),
            translation: Vector3::new(v[0], v[1], v[2]),
        }
    }

    /// To the 7-vector layout `(t_x, t_y, t_z, q_x, q_y, q_z, q_w)`.
    #[must_use]
    pub fn to_array(&self) -> [f64; 7] {
        let t = &self.translation;
        let q = self.rotation.quaternion();
        [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
    }

    /// `exp(τ, ω)`: rotation `exp(ω)`, translation `V(ω) τ`.
    #[must_use]
    pub fn exp(xi: &Vector6<f64>) -> Self {
        let tau = xi.fixed_rows::<3>(0).into_owned();
        let omega = xi.fixed_rows::<3>(3).into_owned();
        Self {
            rotation: so3::exp(&omega),
            translation: so3::left_jacobian(&omega) * tau,
        }
    }

    /// `log(T) = (V(ω)⁻¹ t, ω)` with `ω = log(R)`.
    #[must_use]
    pub fn log(&self) -> Vector6<f64> {
        let omega = so3::log(&self.rotation);
        let tau = so3::left_jacobian_inverse(&omega) * self.translation;
        Vector6::new(tau.x, tau.y, tau.z, omega.x, omega.y, omega.z)
    }

    /// The inverse transform `(Rᵀ, −Rᵀ t)`.
    #[must_use]
    pub fn inverse(&self) -> Self {
        let rotation = self.rotation.inverse();
        Self {
            rotation,
            translation: -(rotation * self.translation),
        }
    }

    /// Applies the transform to a point: `R x + t`.
    #[must_use]
    pub fn act(&self, point: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * point + self.translation
    }

    /// The left update `exp(ξ) · self`, the retraction used by the bundle adjustment.
    #[must_use]
    pub fn retract(&self, xi: &Vector6<f64>) -> Self {
        Self::exp(xi) * *self
    }

    /// The rotation as a matrix.
    #[must_use]
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// The homogeneous 4×4 matrix.
    #[must_use]
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation_matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The adjoint `Adj(T) = [[R, [t]× R], [0, R]]` for `(τ, ω)` tangents: `T exp(ξ) T⁻¹ = exp(Adj(T) ξ)`.
    #[must_use]
    pub fn adjoint(&self) -> Matrix6<f64> {
        let r = self.rotation_matrix();
        let mut adj = Matrix6::zeros();
        adj.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        adj.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(hat(&self.translation) * r));
        adj.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        adj
    }
}

impl Mul for Se3 {
    type Output = Se3;

    /// Composition `a · b`: first `b`, then `a`.
    fn mul(self, rhs: Se3) -> Se3 {
        Se3 {
            rotation: self.rotation * rhs.rotation,
            translation: self.rotation * rhs.translation + self.translation,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{random_se3, random_vector6, rng};

    fn close(a: &Se3, b: &Se3, tol: f64) -> bool {
        (a.matrix() - b.matrix()).norm() <= tol
    }

    #[test]
    fn exp_log_round_trip() {
        let mut rng = rng(10);
        for scale in [1e-9, 1e-5, 1e-2, 0.5, 2.0] {
            for _ in 0..50 {
                let xi = random_vector6(&mut rng, scale);
                let back = Se3::exp(&xi).log();
                assert!(
                    (back - xi).norm() <= 1e-11 * (1.0 + xi.norm()),
                    "{xi:?} -> {back:?}"
                );
            }
        }
    }

    #[test]
    fn log_exp_round_trip() {
        let mut rng = rng(11);
        for _ in 0..100 {
            let t = random_se3(&mut rng, 3.0, 5.0);
            assert!(close(&Se3::exp(&t.log()), &t, 1e-11));
        }
    }

    #[test]
    fn exp_matches_the_matrix_exponential() {
        let mut rng = rng(12);
        for _ in 0..20 {
            let xi = random_vector6(&mut rng, 1.5);
            let mut generator = Matrix4::zeros();
            generator
                .fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&hat(&xi.fixed_rows::<3>(3).into_owned()));
            generator
                .fixed_view_mut::<3, 1>(0, 3)
                .copy_from(&xi.fixed_rows::<3>(0));
            assert!((Se3::exp(&xi).matrix() - generator.exp()).norm() < 1e-10);
        }
    }

    #[test]
    fn compose_and_inverse() {
        let mut rng = rng(13);
        for _ in 0..50 {
            let a = random_se3(&mut rng, 3.0, 5.0);
            let b = random_se3(&mut rng, 3.0, 5.0);
            let c = random_se3(&mut rng, 3.0, 5.0);
            assert!(close(&(a * a.inverse()), &Se3::identity(), 1e-12));
            assert!(close(&((a * b) * c), &(a * (b * c)), 1e-11));
            assert!(((a * b).matrix() - a.matrix() * b.matrix()).norm() < 1e-11);
            let p = Vector3::new(0.3, -1.2, 2.0);
            assert!(((a * b).act(&p) - a.act(&b.act(&p))).norm() < 1e-11);
            assert!((a.inverse().act(&a.act(&p)) - p).norm() < 1e-11);
        }
    }

    #[test]
    fn adjoint_identity() {
        let mut rng = rng(14);
        for _ in 0..50 {
            let t = random_se3(&mut rng, 3.0, 5.0);
            let xi = random_vector6(&mut rng, 0.7);
            let lhs = t * Se3::exp(&xi) * t.inverse();
            let rhs = Se3::exp(&(t.adjoint() * xi));
            assert!(close(&lhs, &rhs, 1e-10));
        }
    }

    #[test]
    fn array_layout_is_translation_then_xyzw() {
        let t = Se3::from_array([1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(t.translation, Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(t.rotation, UnitQuaternion::identity());
        let r = Se3::exp(&Vector6::new(
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            std::f64::consts::FRAC_PI_2,
        ));
        let a = r.to_array();
        // A quarter turn about z: q = (0, 0, sin π/4, cos π/4) in x y z w order.
        assert!((a[5] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
        assert!((a[6] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
        assert!(close(&Se3::from_array(a), &r, 1e-15));
    }

    #[test]
    fn retraction_is_a_left_update() {
        let mut rng = rng(15);
        let t = random_se3(&mut rng, 1.0, 1.0);
        let xi = random_vector6(&mut rng, 0.1);
        assert!(close(&t.retract(&xi), &(Se3::exp(&xi) * t), 0.0));
    }
}
