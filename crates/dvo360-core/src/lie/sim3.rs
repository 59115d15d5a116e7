//! Sim(3), the similarity transforms `x ↦ s R x + t` used to align monocular trajectories (which have no
//! scale) to ground truth. Tangent order `(τ, ω, σ)` with `s = e^σ`, as in lietorch.

use std::ops::Mul;

use nalgebra::{Matrix3, Matrix4, Matrix6, SMatrix, SVector, UnitQuaternion, Vector3};

use super::{Se3, hat, so3};

/// A Sim(3) tangent vector `(τ, ω, σ)`.
pub type Sim3Tangent = SVector<f64, 7>;

/// A similarity transform `x ↦ s R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3 {
    /// Scale `s > 0`.
    pub scale: f64,
    /// Rotation `R`.
    pub rotation: UnitQuaternion<f64>,
    /// Translation `t`.
    pub translation: Vector3<f64>,
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

/// `W(ω, σ) = ∫₀¹ exp(u (σ I + [ω]×)) du`, read off the matrix exponential of `[[σI + [ω]×, I], [0, 0]]`.
///
/// The closed forms of `W` lose precision where `θ`, `σ` or both are small; the padé exponential does not.
fn sim3_w(omega: &Vector3<f64>, sigma: f64) -> Matrix3<f64> {
    let mut generator = Matrix6::zeros();
    generator
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(hat(omega) + Matrix3::identity() * sigma));
    generator
        .fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&Matrix3::identity());
    generator.exp().fixed_view::<3, 3>(0, 3).into_owned()
}

impl Sim3 {
    /// The identity.
    #[must_use]
    pub fn identity() -> Self {
        Self {
            scale: 1.0,
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// A similarity from its parts.
    #[must_use]
    pub fn new(scale: f64, rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Self {
        Self {
            scale,
            rotation,
            translation,
        }
    }

    /// A rigid transform as a similarity of scale 1.
    #[must_use]
    pub fn from_se3(t: &Se3) -> Self {
        Self {
            scale: 1.0,
            rotation: t.rotation,
            translation: t.translation,
        }
    }

    /// `exp(τ, ω, σ)`: scale `e^σ`, rotation `exp(ω)`, translation `W(ω, σ) τ`.
    #[must_use]
    pub fn exp(xi: &Sim3Tangent) -> Self {
        let tau = xi.fixed_rows::<3>(0).into_owned();
        let omega = xi.fixed_rows::<3>(3).into_owned();
        let sigma = xi[6];
        Self {
            scale: sigma.exp(),
            rotation: so3::exp(&omega),
            translation: sim3_w(&omega, sigma) * tau,
        }
    }

    /// `log(S) = (W⁻¹ t, log R, ln s)`.
    #[must_use]
    pub fn log(&self) -> Sim3Tangent {
        let omega = so3::log(&self.rotation);
        let sigma = self.scale.ln();
        // W is invertible for every rotation angle in [0, π] and every σ.
        let w = sim3_w(&omega, sigma);
        let tau = w.lu().solve(&self.translation).unwrap_or_else(Vector3::zeros);
        Sim3Tangent::from_column_slice(&[tau.x, tau.y, tau.z, omega.x, omega.y, omega.z, sigma])
    }

    /// The inverse `(1/s, Rᵀ, −Rᵀ t / s)`.
    #[must_use]
    pub fn inverse(&self) -> Self {
        let rotation = self.rotation.inverse();
        let scale = 1.0 / self.scale;
        Self {
            scale,
            rotation,
            translation: -(rotation * self.translation) * scale,
        }
    }

    /// Applies the transform to a point: `s R x + t`.
    #[must_use]
    pub fn act(&self, point: &Vector3<f64>) -> Vector3<f64> {
        (self.rotation * point) * self.scale + self.translation
    }

    /// Applies the transform to a rigid pose `world_from_cam`, giving the aligned pose: the rotation is composed
    /// and the position mapped; the scale only moves the position.
    #[must_use]
    pub fn act_pose(&self, pose: &Se3) -> Se3 {
        Se3 {
            rotation: self.rotation * pose.rotation,
            translation: self.act(&pose.translation),
        }
    }

    /// The homogeneous 4×4 matrix.
    #[must_use]
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(self.rotation.to_rotation_matrix().into_inner() * self.scale));
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The adjoint for `(τ, ω, σ)` tangents, `[[sR, [t]× R, −t], [0, R, 0], [0, 0, 1]]`, so that
    /// `S exp(ξ) S⁻¹ = exp(Adj(S) ξ)`.
    #[must_use]
    pub fn adjoint(&self) -> SMatrix<f64, 7, 7> {
        let r = self.rotation.to_rotation_matrix().into_inner();
        let mut adj = SMatrix::<f64, 7, 7>::zeros();
        adj.fixed_view_mut::<3, 3>(0, 0).copy_from(&(r * self.scale));
        adj.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(hat(&self.translation) * r));
        adj.fixed_view_mut::<3, 1>(0, 6).copy_from(&(-self.translation));
        adj.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        adj[(6, 6)] = 1.0;
        adj
    }

    /// The adjoint of the Lie algebra for `(τ, ω, σ)` tangents, `ad(ξ) η = [ξ, η]`:
    /// `[[σI + [ω]×, [τ]×, −τ], [0, [ω]×, 0], [0, 0, 0]]`, the derivative of [`Sim3::adjoint`] at the
    /// identity, so that `Adj(exp(ξ)) = exp(ad(ξ))`.
    #[must_use]
    pub fn ad(xi: &Sim3Tangent) -> SMatrix<f64, 7, 7> {
        let tau = xi.fixed_rows::<3>(0).into_owned();
        let omega_hat = hat(&xi.fixed_rows::<3>(3).into_owned());
        let mut ad = SMatrix::<f64, 7, 7>::zeros();
        ad.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(omega_hat + Matrix3::identity() * xi[6]));
        ad.fixed_view_mut::<3, 3>(0, 3).copy_from(&hat(&tau));
        ad.fixed_view_mut::<3, 1>(0, 6).copy_from(&(-tau));
        ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&omega_hat);
        ad
    }
}

impl Mul for Sim3 {
    type Output = Sim3;

    /// Composition `a · b`: first `b`, then `a`.
    fn mul(self, rhs: Sim3) -> Sim3 {
        Sim3 {
            scale: self.scale * rhs.scale,
            rotation: self.rotation * rhs.rotation,
            translation: (self.rotation * rhs.translation) * self.scale + self.translation,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{random_se3, rng};
    use rand::RngExt;

    fn random_tangent(rng: &mut impl RngExt, scale: f64) -> Sim3Tangent {
        Sim3Tangent::from_fn(|_, _| rng.random_range(-scale..scale))
    }

    fn random_sim3(rng: &mut impl RngExt) -> Sim3 {
        let t = random_se3(rng, 3.0, 4.0);
        Sim3::new(rng.random_range(0.2..5.0), t.rotation, t.translation)
    }

    fn generator(xi: &Sim3Tangent) -> Matrix4<f64> {
        let mut g = Matrix4::zeros();
        let omega = Vector3::new(xi[3], xi[4], xi[5]);
        g.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(hat(&omega) + Matrix3::identity() * xi[6]));
        g.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&Vector3::new(xi[0], xi[1], xi[2]));
        g
    }

    #[test]
    fn exp_matches_the_matrix_exponential() {
        let mut rng = rng(20);
        for scale in [1e-8, 1e-3, 0.3, 1.0] {
            for _ in 0..20 {
                let xi = random_tangent(&mut rng, scale);
                assert!((Sim3::exp(&xi).matrix() - generator(&xi).exp()).norm() < 1e-10);
            }
        }
    }

    #[test]
    fn exp_log_round_trips() {
        let mut rng = rng(21);
        for scale in [1e-9, 1e-4, 0.2, 1.0] {
            for _ in 0..30 {
                let xi = random_tangent(&mut rng, scale);
                assert!((Sim3::exp(&xi).log() - xi).norm() < 1e-10 * (1.0 + xi.norm()));
            }
        }
        for _ in 0..30 {
            let s = random_sim3(&mut rng);
            assert!((Sim3::exp(&s.log()).matrix() - s.matrix()).norm() < 1e-9);
        }
    }

    #[test]
    fn compose_inverse_act() {
        let mut rng = rng(22);
        for _ in 0..30 {
            let a = random_sim3(&mut rng);
            let b = random_sim3(&mut rng);
            assert!(((a * a.inverse()).matrix() - Matrix4::identity()).norm() < 1e-11);
            assert!(((a * b).matrix() - a.matrix() * b.matrix()).norm() < 1e-9);
            let p = Vector3::new(-0.4, 1.1, 0.7);
            assert!(((a * b).act(&p) - a.act(&b.act(&p))).norm() < 1e-10);
        }
    }

    #[test]
    fn adjoint_identity() {
        let mut rng = rng(23);
        for _ in 0..30 {
            let s = random_sim3(&mut rng);
            let xi = random_tangent(&mut rng, 0.5);
            let lhs = s * Sim3::exp(&xi) * s.inverse();
            let rhs = Sim3::exp(&(s.adjoint() * xi));
            assert!((lhs.matrix() - rhs.matrix()).norm() < 1e-9);
        }
    }

    #[test]
    fn ad_is_the_bracket_and_exponentiates_to_the_adjoint() {
        let mut rng = rng(25);
        for _ in 0..30 {
            let x = random_tangent(&mut rng, 1.0);
            let y = random_tangent(&mut rng, 1.0);
            let bracket = generator(&x) * generator(&y) - generator(&y) * generator(&x);
            assert!((generator(&(Sim3::ad(&x) * y)) - bracket).norm() < 1e-12);
            let adj = Sim3::exp(&x).adjoint();
            assert!((Sim3::ad(&x).exp() - adj).norm() < 1e-10 * (1.0 + adj.norm()));
        }
    }

    #[test]
    fn rigid_transforms_embed_with_unit_scale() {
        let mut rng = rng(24);
        let t = random_se3(&mut rng, 2.0, 3.0);
        let s = Sim3::from_se3(&t);
        assert!((s.matrix() - t.matrix()).norm() < 1e-15);
        let p = Vector3::new(1.0, 2.0, 3.0);
        assert!((s.act(&p) - t.act(&p)).norm() < 1e-14);
    }
}
