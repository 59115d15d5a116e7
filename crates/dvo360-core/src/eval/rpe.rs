//! Relative pose error over a fixed number of frames.

use crate::lie::Se3;
use crate::{Error, Result};

/// The relative pose errors of each pair of poses `delta` frames apart.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RpeErrors {
    /// Norm of the translation of each error pose, in the trajectory's unit.
    pub translation: Vec<f64>,
    /// Rotation angle of each error pose, in degrees.
    pub rotation_deg: Vec<f64>,
}

/// The relative pose errors `E = (Q_i⁻¹ Q_{i+Δ})⁻¹ (P_i⁻¹ P_{i+Δ})` of reference poses `Q` and estimated poses
/// `P` (`world_from_cam`, paired by index), for `i = 0, Δ, 2Δ, …` while `i + Δ` is a pose: consecutive,
/// non-overlapping pairs, as `evo_rpe --delta Δ --delta_unit f` without `--all_pairs`.
pub fn rpe(reference: &[Se3], estimate: &[Se3], delta: usize) -> Result<RpeErrors> {
    if reference.len() != estimate.len() {
        return Err(Error::LengthMismatch {
            what: "estimate poses",
            expected: reference.len(),
            found: estimate.len(),
        });
    }
    if delta == 0 {
        return Err(Error::InvalidOption {
            option: "delta",
            value: 0.0,
            expected: "at least 1 frame",
        });
    }
    if reference.len() <= delta {
        return Err(Error::TooFewPoses {
            delta,
            needed: delta + 1,
            found: reference.len(),
        });
    }
    let mut errors = RpeErrors::default();
    for i in (0..reference.len() - delta).step_by(delta) {
        let j = i + delta;
        let q_rel = reference[i].inverse() * reference[j];
        let p_rel = estimate[i].inverse() * estimate[j];
        let e = q_rel.inverse() * p_rel;
        errors.translation.push(e.translation.norm());
        errors.rotation_deg.push(angle(&e).to_degrees());
    }
    Ok(errors)
}

/// The rotation angle in `[0, π]`. `2 atan2(‖v‖, |w|)` keeps full precision for small angles, where
/// `2 acos(|w|)` does not.
fn angle(pose: &Se3) -> f64 {
    let q = pose.rotation.quaternion();
    2.0 * q.imag().norm().atan2(q.w.abs())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn screw(angle: f64, advance: f64) -> Se3 {
        Se3::new(
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
            Vector3::new(0.0, 0.0, advance),
        )
    }

    fn powers(step: Se3, n: usize) -> Vec<Se3> {
        let mut poses = vec![Se3::identity()];
        for _ in 1..n {
            let last = poses[poses.len() - 1];
            poses.push(last * step);
        }
        poses
    }

    #[test]
    fn constant_drift_per_frame_gives_delta_times_the_drift() {
        // Reference Q_i = Tⁱ, estimate P_i = (T D)ⁱ with D along the same screw axis, so E over Δ frames is Dᴰ.
        let motion = Se3::new(
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1),
            Vector3::new(0.0, 0.0, 0.5),
        );
        let drift = screw(0.2_f64.to_radians(), 0.01);
        let reference = powers(motion, 101);
        let estimate = powers(motion * drift, 101);
        for delta in [1, 2, 5, 10, 100] {
            let e = rpe(&reference, &estimate, delta).unwrap();
            assert_eq!(e.translation.len(), 100 / delta);
            for (t, r) in e.translation.iter().zip(&e.rotation_deg) {
                assert!((t - 0.01 * delta as f64).abs() < 1e-9, "{delta}: {t}");
                assert!((r - 0.2 * delta as f64).abs() < 1e-9, "{delta}: {r}");
            }
        }
    }

    #[test]
    fn a_general_drift_shows_in_every_pair() {
        let motion = Se3::new(
            UnitQuaternion::from_euler_angles(0.05, -0.02, 0.1),
            Vector3::new(0.3, 0.1, 0.2),
        );
        let drift = Se3::new(
            UnitQuaternion::from_euler_angles(0.001, 0.002, -0.003),
            Vector3::new(0.003, -0.004, 0.0),
        );
        let e = rpe(&powers(motion, 20), &powers(motion * drift, 20), 1).unwrap();
        for (t, r) in e.translation.iter().zip(&e.rotation_deg) {
            assert!((t - 0.005).abs() < 1e-12);
            assert!((r - drift.rotation.angle().to_degrees()).abs() < 1e-9);
        }
    }

    #[test]
    fn pairs_do_not_overlap_and_need_delta_plus_one_poses() {
        let poses = powers(screw(0.1, 1.0), 10);
        assert_eq!(rpe(&poses, &poses, 3).unwrap().translation, vec![0.0; 3]);
        assert_eq!(rpe(&poses, &poses, 9).unwrap().rotation_deg, vec![0.0]);
        assert!(matches!(
            rpe(&poses, &poses, 10),
            Err(Error::TooFewPoses {
                delta: 10,
                needed: 11,
                found: 10
            })
        ));
        assert_eq!(
            rpe(&poses, &poses, 0).unwrap_err().to_string(),
            "delta = 0: expected at least 1 frame"
        );
    }
}
