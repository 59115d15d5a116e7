//! Evaluation of an estimated trajectory against ground truth, computed as evo computes it.
//!
//! [`evaluate`] associates the estimate to the reference by timestamp ([`associate`]), aligns the
//! associated positions ([`align`], Sim(3) by default, as the 360DVO paper does), then measures the absolute
//! trajectory error on translation ([`ate`], like `evo_ape -r trans_part`) and the relative pose error over
//! `delta` frames ([`rpe`], like `evo_rpe --delta N --delta_unit f` with `-r trans_part` and
//! `-r angle_deg`), both on the aligned estimate.

mod associate;
mod ate;
mod json;
mod rpe;
mod stats;
mod umeyama;

pub use associate::associate;
pub use ate::ate;
pub use rpe::{RpeErrors, rpe};
pub use stats::Statistics;
pub use umeyama::{Alignment, RANK_TOLERANCE, align, umeyama};

use crate::lie::{Se3, Sim3};
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// The default association tolerance, seconds (evo's `--t_max_diff`).
pub const DEFAULT_MAX_DT: f64 = 0.01;

/// How to evaluate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalOptions {
    /// The alignment applied to the estimate before measuring.
    pub alignment: Alignment,
    /// Frame distance of the relative pose error, counted in associated poses (at least 1).
    pub delta: usize,
    /// The largest timestamp difference of an associated pair, seconds.
    pub max_dt: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            alignment: Alignment::default(),
            delta: 1,
            max_dt: DEFAULT_MAX_DT,
        }
    }
}

/// The result of [`evaluate`]. Lengths are in the reference's unit, angles in degrees.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// The options used.
    pub options: EvalOptions,
    /// Poses of the reference.
    pub reference_poses: usize,
    /// Poses of the estimate.
    pub estimate_poses: usize,
    /// Associated pose pairs.
    pub matched: usize,
    /// The fraction of reference poses that have an associated estimate.
    pub coverage: f64,
    /// The alignment found, mapping the estimate into the reference frame.
    pub transform: Sim3,
    /// Absolute trajectory error on translation.
    pub ate: Statistics,
    /// Relative pose error, translation part.
    pub rpe_translation: Statistics,
    /// Relative pose error, rotation angle in degrees.
    pub rpe_rotation_deg: Statistics,
}

/// Evaluates `estimate` against `reference`; see the [module documentation](self).
pub fn evaluate(reference: &Trajectory, estimate: &Trajectory, options: &EvalOptions) -> Result<Evaluation> {
    if !(options.max_dt.is_finite() && options.max_dt >= 0.0) {
        return Err(Error::InvalidOption {
            option: "max_dt",
            value: options.max_dt,
            expected: "a finite number of seconds, at least 0",
        });
    }
    reference.validate("reference")?;
    estimate.validate("estimate")?;
    let pairs = associate(&reference.timestamps, &estimate.timestamps, options.max_dt);
    let no_association = || Error::NoAssociation {
        reference: reference.len(),
        estimate: estimate.len(),
        max_dt: options.max_dt,
    };
    if pairs.is_empty() {
        return Err(no_association());
    }
    let reference_poses: Vec<Se3> = pairs.iter().map(|&(r, _)| reference.poses[r]).collect();
    let estimate_poses: Vec<Se3> = pairs.iter().map(|&(_, e)| estimate.poses[e]).collect();
    let positions = |poses: &[Se3]| poses.iter().map(|p| p.translation).collect::<Vec<_>>();
    let transform = align(
        &positions(&reference_poses),
        &positions(&estimate_poses),
        options.alignment,
    )?;
    let aligned: Vec<Se3> = estimate_poses.iter().map(|p| transform.act_pose(p)).collect();
    let ate = Statistics::of(&ate(&reference_poses, &aligned)?).ok_or_else(no_association)?;
    let relative = rpe(&reference_poses, &aligned, options.delta)?;
    let too_few = || Error::TooFewPoses {
        delta: options.delta,
        needed: options.delta + 1,
        found: pairs.len(),
    };
    Ok(Evaluation {
        options: *options,
        reference_poses: reference.len(),
        estimate_poses: estimate.len(),
        matched: pairs.len(),
        coverage: pairs.len() as f64 / reference.len() as f64,
        transform,
        ate,
        rpe_translation: Statistics::of(&relative.translation).ok_or_else(too_few)?,
        rpe_rotation_deg: Statistics::of(&relative.rotation_deg).ok_or_else(too_few)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{random_se3, rng};
    use nalgebra::{UnitQuaternion, Vector3};
    use rand::RngExt;

    /// A smooth helix-like path with turning orientation, 20 Hz.
    fn ground_truth(n: usize) -> Trajectory {
        let timestamps = (0..n).map(|i| 50.0 + 0.05 * i as f64).collect();
        let poses = (0..n)
            .map(|i| {
                let s = i as f64 * 0.05;
                let position = Vector3::new(3.0 * s.cos(), 2.0 * (0.7 * s).sin(), 0.3 * s);
                let rotation = UnitQuaternion::from_euler_angles(0.1 * s.sin(), 0.2 * s, 0.05 * s);
                Se3::new(rotation, position)
            })
            .collect();
        Trajectory { timestamps, poses }
    }

    fn transformed(t: &Trajectory, s: &Sim3) -> Trajectory {
        Trajectory {
            timestamps: t.timestamps.clone(),
            poses: t.poses.iter().map(|p| s.act_pose(p)).collect(),
        }
    }

    #[test]
    fn identical_trajectories_have_zero_error() {
        let gt = ground_truth(200);
        for alignment in [Alignment::None, Alignment::Se3, Alignment::Sim3] {
            let options = EvalOptions {
                alignment,
                ..EvalOptions::default()
            };
            let e = evaluate(&gt, &gt, &options).unwrap();
            assert_eq!((e.matched, e.coverage), (200, 1.0));
            assert!(e.ate.max < 1e-12, "{alignment:?}: {:?}", e.ate);
            assert!(e.rpe_translation.max < 1e-12);
            assert!(e.rpe_rotation_deg.max < 1e-9);
            if alignment == Alignment::None {
                assert_eq!(e.ate.max, 0.0);
                assert_eq!(e.transform, Sim3::identity());
            }
        }
    }

    #[test]
    fn a_similarity_transformed_copy_is_undone_by_sim3_alignment() {
        let gt = ground_truth(300);
        let mut rng = rng(70);
        let t = random_se3(&mut rng, 2.0, 10.0);
        let to_estimate = Sim3::new(0.4, t.rotation, t.translation);
        let est = transformed(&gt, &to_estimate);
        let e = evaluate(&gt, &est, &EvalOptions::default()).unwrap();
        assert!(e.ate.rmse < 1e-9, "{:?}", e.ate);
        assert!(e.rpe_translation.max < 1e-9 && e.rpe_rotation_deg.max < 1e-7);
        assert!(
            (e.transform * to_estimate)
                .matrix()
                .relative_eq(&nalgebra::Matrix4::identity(), 1e-9, 1e-9)
        );
        // SE(3) cannot undo the scale: errors remain, and the rotation error is unaffected by alignment.
        let rigid = EvalOptions {
            alignment: Alignment::Se3,
            ..EvalOptions::default()
        };
        let e = evaluate(&gt, &est, &rigid).unwrap();
        assert_eq!(e.transform.scale, 1.0);
        assert!(e.ate.rmse > 0.1);
        assert!(e.rpe_rotation_deg.max < 1e-7);
    }

    #[test]
    fn dropped_frames_and_jitter_reduce_coverage_only() {
        let gt = ground_truth(400);
        let mut rng = rng(71);
        let mut est = Trajectory::default();
        for (&t, p) in gt.timestamps.iter().zip(&gt.poses) {
            if rng.random_range(0.0..1.0) < 0.25 {
                continue;
            }
            est.timestamps.push(t + rng.random_range(-0.008..0.008));
            est.poses.push(*p);
        }
        let options = EvalOptions {
            alignment: Alignment::None,
            delta: 3,
            ..EvalOptions::default()
        };
        let e = evaluate(&gt, &est, &options).unwrap();
        assert_eq!(e.matched, est.len());
        assert!((e.coverage - est.len() as f64 / 400.0).abs() < 1e-15);
        assert_eq!(e.ate.max, 0.0);
        assert_eq!(e.rpe_translation.count, (est.len() - 1) / 3);
        assert!(e.rpe_translation.max < 1e-12);
    }

    #[test]
    fn errors_are_reported() {
        let gt = ground_truth(50);
        let mut late = gt.clone();
        for t in &mut late.timestamps {
            *t += 1000.0;
        }
        let err = evaluate(&gt, &late, &EvalOptions::default()).unwrap_err();
        assert_eq!(
            err.to_string(),
            "no estimated pose lies within 0.01 s of a reference pose (50 reference poses, 50 estimated poses)"
        );
        let options = EvalOptions {
            delta: 50,
            ..EvalOptions::default()
        };
        assert!(matches!(
            evaluate(&gt, &gt, &options),
            Err(Error::TooFewPoses {
                delta: 50,
                needed: 51,
                found: 50
            })
        ));
        let options = EvalOptions {
            max_dt: -1.0,
            ..EvalOptions::default()
        };
        assert!(matches!(
            evaluate(&gt, &gt, &options),
            Err(Error::InvalidOption { option: "max_dt", .. })
        ));
        let mut unsorted = gt.clone();
        unsorted.timestamps.swap(3, 4);
        assert!(matches!(
            evaluate(&gt, &unsorted, &EvalOptions::default()),
            Err(Error::TimestampsNotIncreasing {
                what: "estimate",
                index: 4,
                ..
            })
        ));
        let straight = Trajectory {
            timestamps: gt.timestamps.clone(),
            poses: (0..50)
                .map(|i| Se3::new(UnitQuaternion::identity(), Vector3::x() * f64::from(i)))
                .collect(),
        };
        assert!(matches!(
            evaluate(&straight, &straight, &EvalOptions::default()),
            Err(Error::DegenerateAlignment { points: 50, .. })
        ));
    }
}
