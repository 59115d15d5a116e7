//! Least-squares alignment of point sets (Umeyama, PAMI 1991), used to bring an estimated trajectory into the
//! reference frame before measuring its error.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::lie::Sim3;
use crate::{Error, Result};

/// Singular values of the cross-covariance below this fraction of the largest count as zero.
pub const RANK_TOLERANCE: f64 = 1e-12;

/// Which transform aligns the estimate to the reference before the errors are measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Alignment {
    /// A similarity (rotation, translation and scale), for monocular estimates whose scale is arbitrary; what
    /// the 360DVO paper reports.
    #[default]
    Sim3,
    /// A rigid transform (scale fixed to 1).
    Se3,
    /// No alignment: the identity.
    None,
}

impl Alignment {
    /// The lower-case name used on the command line and in reports: `sim3`, `se3` or `none`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Sim3 => "sim3",
            Self::Se3 => "se3",
            Self::None => "none",
        }
    }
}

/// The transform of kind `alignment` that maps the `estimate` positions closest to the `reference` positions
/// they are paired with, in the least-squares sense; the identity for [`Alignment::None`].
pub fn align(reference: &[Vector3<f64>], estimate: &[Vector3<f64>], alignment: Alignment) -> Result<Sim3> {
    match alignment {
        Alignment::Sim3 => umeyama(estimate, reference, true),
        Alignment::Se3 => umeyama(estimate, reference, false),
        Alignment::None => Ok(Sim3::identity()),
    }
}

/// The similarity `S` minimising `Σ ‖target_i − S source_i‖²` (with scale 1 unless `with_scale`).
///
/// Fails when the cross-covariance has fewer than two singular values above [`RANK_TOLERANCE`] times the
/// largest: the points then lie on a line (or coincide) and the rotation about it is undefined. evo's
/// `umeyama_alignment` compares with machine epsilon absolutely instead, which lets the rounding noise of
/// exactly collinear points through.
pub fn umeyama(source: &[Vector3<f64>], target: &[Vector3<f64>], with_scale: bool) -> Result<Sim3> {
    if source.len() != target.len() {
        return Err(Error::LengthMismatch {
            what: "alignment target positions",
            expected: source.len(),
            found: target.len(),
        });
    }
    let n = source.len();
    let degenerate = |rank| Error::DegenerateAlignment { points: n, rank };
    if n == 0 {
        return Err(degenerate(0));
    }
    let inv_n = 1.0 / n as f64;
    let mean_x = source.iter().sum::<Vector3<f64>>() * inv_n;
    let mean_y = target.iter().sum::<Vector3<f64>>() * inv_n;
    let mut variance_x = 0.0;
    let mut covariance = Matrix3::zeros();
    for (x, y) in source.iter().zip(target) {
        let dx = x - mean_x;
        variance_x += dx.norm_squared();
        covariance += (y - mean_y) * dx.transpose();
    }
    variance_x *= inv_n;
    covariance *= inv_n;

    let svd = covariance.svd(true, true);
    let d = svd.singular_values;
    let threshold = d.max() * RANK_TOLERANCE;
    let rank = d.iter().filter(|&&s| s > threshold).count();
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(degenerate(rank));
    };
    if rank < 2 {
        return Err(degenerate(rank));
    }
    // A reflection is turned into the nearest rotation by flipping the axis of the smallest singular value.
    let mut signs = Vector3::repeat(1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        signs[d.imin()] = -1.0;
    }
    let r = u * Matrix3::from_diagonal(&signs) * v_t;
    let scale = if with_scale {
        d.dot(&signs) / variance_x
    } else {
        1.0
    };
    let translation = mean_y - r * mean_x * scale;
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Sim3::new(scale, rotation, translation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{random_se3, rng};
    use rand::RngExt;

    fn cloud(seed: u64, n: usize) -> Vec<Vector3<f64>> {
        let mut rng = rng(seed);
        (0..n)
            .map(|_| Vector3::from_fn(|_, _| rng.random_range(-5.0..5.0)))
            .collect()
    }

    fn close(a: &Sim3, b: &Sim3, tol: f64) -> bool {
        (a.matrix() - b.matrix()).norm() <= tol
    }

    #[test]
    fn recovers_a_known_similarity_from_noiseless_points() {
        let mut rng = rng(50);
        for seed in 0..10 {
            let t = random_se3(&mut rng, 3.1, 20.0);
            let truth = Sim3::new(rng.random_range(0.05..20.0), t.rotation, t.translation);
            let x = cloud(seed, 100);
            let y: Vec<_> = x.iter().map(|p| truth.act(p)).collect();
            let found = umeyama(&x, &y, true).unwrap();
            assert!(
                close(&found, &truth, 1e-9 * truth.scale.max(1.0)),
                "{found:?} vs {truth:?}"
            );
            assert!((found.scale - truth.scale).abs() <= 1e-12 * truth.scale);
        }
    }

    #[test]
    fn rigid_alignment_keeps_scale_one() {
        let mut rng = rng(51);
        let t = random_se3(&mut rng, 3.0, 10.0);
        let x = cloud(52, 50);
        let rigid: Vec<_> = x.iter().map(|p| t.act(p)).collect();
        let found = umeyama(&x, &rigid, false).unwrap();
        assert_eq!(found.scale, 1.0);
        assert!(close(&found, &Sim3::from_se3(&t), 1e-10));
        // With the target scaled, the rigid fit still has scale 1 while the similarity finds the scale.
        let scaled: Vec<_> = x.iter().map(|p| t.act(&(p * 3.0))).collect();
        assert_eq!(align(&scaled, &x, Alignment::Se3).unwrap().scale, 1.0);
        let sim = align(&scaled, &x, Alignment::Sim3).unwrap();
        assert!((sim.scale - 3.0).abs() < 1e-12);
    }

    #[test]
    fn planar_points_are_enough_and_reflections_are_avoided() {
        let mut rng = rng(53);
        let t = random_se3(&mut rng, 3.0, 1.0);
        let truth = Sim3::new(2.0, t.rotation, t.translation);
        let x: Vec<_> = cloud(54, 30)
            .iter()
            .map(|p| Vector3::new(p.x, p.y, 0.0))
            .collect();
        let y: Vec<_> = x.iter().map(|p| truth.act(p)).collect();
        let found = umeyama(&x, &y, true).unwrap();
        assert!(close(&found, &truth, 1e-9));
        // The mirror image of a cloud is not reachable by a rotation; the result is still a rotation.
        let x = cloud(55, 40);
        let mirrored: Vec<_> = x.iter().map(|p| Vector3::new(-p.x, p.y, p.z)).collect();
        let r = umeyama(&x, &mirrored, true)
            .unwrap()
            .rotation
            .to_rotation_matrix();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn collinear_or_too_few_points_are_degenerate() {
        let line: Vec<_> = (0..10)
            .map(|i| Vector3::new(1.0, 2.0, 3.0) * f64::from(i))
            .collect();
        assert!(matches!(
            umeyama(&line, &line, true),
            Err(Error::DegenerateAlignment { points: 10, rank: 1 })
        ));
        assert!(matches!(
            umeyama(&[], &[], false),
            Err(Error::DegenerateAlignment { points: 0, .. })
        ));
        let one = [Vector3::new(1.0, 2.0, 3.0)];
        assert!(umeyama(&one, &one, false).is_err());
        assert_eq!(align(&line, &line, Alignment::None).unwrap(), Sim3::identity());
        assert!(matches!(
            umeyama(&line, &line[1..], true),
            Err(Error::LengthMismatch { .. })
        ));
    }
}
