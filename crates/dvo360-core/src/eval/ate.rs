//! Absolute trajectory error on translation.

use crate::lie::Se3;
use crate::{Error, Result};

/// The distance between each aligned estimated position and its reference position (evo's APE with
/// `-r trans_part`).
pub fn ate(reference: &[Se3], aligned_estimate: &[Se3]) -> Result<Vec<f64>> {
    if reference.len() != aligned_estimate.len() {
        return Err(Error::LengthMismatch {
            what: "aligned estimate poses",
            expected: reference.len(),
            found: aligned_estimate.len(),
        });
    }
    Ok(reference
        .iter()
        .zip(aligned_estimate)
        .map(|(q, p)| (p.translation - q.translation).norm())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{random_se3, rng};
    use nalgebra::Vector3;

    #[test]
    fn identical_poses_have_zero_error_and_offsets_their_length() {
        let mut rng = rng(60);
        let poses: Vec<Se3> = (0..30).map(|_| random_se3(&mut rng, 3.0, 5.0)).collect();
        assert!(ate(&poses, &poses).unwrap().iter().all(|&e| e == 0.0));
        let shifted: Vec<Se3> = poses
            .iter()
            .map(|p| Se3::new(p.rotation, p.translation + Vector3::new(0.0, 3.0, 4.0)))
            .collect();
        for e in ate(&poses, &shifted).unwrap() {
            assert!((e - 5.0).abs() < 1e-12);
        }
        assert!(ate(&poses, &poses[1..]).is_err());
    }
}
