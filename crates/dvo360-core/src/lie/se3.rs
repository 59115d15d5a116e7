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

    /// The camera pose a fraction `s` of the way from `self` to `other`, both `cam_from_world`: the camera
    /// centre on the straight line between the two centres, the orientation along the shortest arc between the
    /// two rotations. Unlike the geodesic `exp(s · log(other · self⁻¹)) · self`, whose centre follows a screw
    /// about the relative rotation's axis, the centre does not swing out when the camera turned far between the
    /// two (half a turn puts the geodesic's midpoint off the line by half the distance travelled).
    #[must_use]
    pub fn interpolate(&self, other: &Self, s: f64) -> Self {
        let (a, b) = (self.inverse(), other.inverse());
        let rotation = (b.rotation * a.rotation.inverse()).powf(s) * a.rotation;
        let centre = a.translation + (b.translation - a.translation) * s;
        Self {
            rotation,
            translation: centre,
        }
        .inverse()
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
    fn interpolation_moves_the_centre_on_the_line_and_turns_on_the_short_arc() {
        let mut rng = rng(12);
        for _ in 0..50 {
            let (a, b) = (random_se3(&mut rng, 3.0, 5.0), random_se3(&mut rng, 3.0, 5.0));
            assert!(close(&a.interpolate(&b, 0.0), &a, 1e-11));
            assert!(close(&a.interpolate(&b, 1.0), &b, 1e-10));
            let (ca, cb) = (a.inverse().translation, b.inverse().translation);
            for s in [0.25, 0.5, 0.8] {
                let p = a.interpolate(&b, s);
                let centre = p.inverse().translation;
                assert!((centre - (ca * (1.0 - s) + cb * s)).norm() < 1e-11);
                // The orientation is the fraction s of the relative rotation's angle from a, the rest from b.
                let (from_a, to_b) = (p.rotation.angle_to(&a.rotation), p.rotation.angle_to(&b.rotation));
                let whole = a.rotation.angle_to(&b.rotation);
                assert!((from_a - s * whole).abs() < 1e-9 && (to_b - (1.0 - s) * whole).abs() < 1e-9);
            }
        }
        // Half a turn about the vertical axis while moving 1 m along x: the midpoint is on the line, where the
        // geodesic puts it half a metre off it.
        let a = Se3::identity();
        let b = Se3::new(
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
            Vector3::zeros(),
        );
        let b = Se3::new(b.rotation, -(b.rotation * Vector3::new(1.0, 0.0, 0.0)));
        let mid = a.interpolate(&b, 0.5).inverse().translation;
        assert!((mid - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-12, "{mid:?}");
        let geodesic = (Se3::exp(&((b * a.inverse()).log() * 0.5)) * a)
            .inverse()
            .translation;
        assert!(
            (geodesic - Vector3::new(0.5, 0.0, 0.0)).norm() > 0.4,
            "{geodesic:?}"
        );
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
