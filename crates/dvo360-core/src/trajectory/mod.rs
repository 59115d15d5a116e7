//! Timestamped camera trajectories and their text formats.
//!
//! - [`tum`]: `timestamp tx ty tz qx qy qz qw` per line, read and written.
//! - [`euroc`]: the EuRoC ground-truth CSV (`timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z, …`), read.
//! - [`kitti`]: the 3×4 `[R|t]` matrices of the KITTI odometry benchmark, written.
//!
//! Readers take a [`std::io::BufRead`] (or a `&str`) and the name of the input, which every parse error
//! repeats with the 1-based line number; opening files is left to the caller.

pub mod euroc;
pub mod kitti;
mod parse;
pub mod tum;

pub use parse::ParseProblem;

use nalgebra::Vector3;

use crate::lie::Se3;
use crate::{Error, Result};

/// Poses `world_from_cam` at strictly increasing timestamps (seconds).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// Timestamps in seconds, one per pose.
    pub timestamps: Vec<f64>,
    /// Poses `world_from_cam`.
    pub poses: Vec<Se3>,
}

impl Trajectory {
    /// A trajectory from its parts; they must have the same length and the timestamps must be finite and
    /// strictly increasing.
    pub fn new(timestamps: Vec<f64>, poses: Vec<Se3>) -> Result<Self> {
        let trajectory = Self { timestamps, poses };
        trajectory.validate("trajectory")?;
        Ok(trajectory)
    }

    /// Number of poses.
    #[must_use]
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no poses.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The camera positions, the translations of `world_from_cam`.
    #[must_use]
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(|p| p.translation).collect()
    }

    /// Checks what [`Trajectory::new`] requires, naming the trajectory `what` in the error; the fields are
    /// public, so the evaluation checks again.
    pub fn validate(&self, what: &'static str) -> Result<()> {
        if self.timestamps.len() != self.poses.len() {
            return Err(Error::LengthMismatch {
                what,
                expected: self.poses.len(),
                found: self.timestamps.len(),
            });
        }
        for (index, &timestamp) in self.timestamps.iter().enumerate() {
            // A NaN fails the comparison, so it is caught here too.
            let after_previous = index == 0 || timestamp > self.timestamps[index - 1];
            if !timestamp.is_finite() || !after_previous {
                return Err(Error::TimestampsNotIncreasing {
                    what,
                    index,
                    timestamp,
                });
            }
        }
        Ok(())
    }
}

/// The text a writer such as [`tum::write`] produces, as a `String`.
pub(crate) fn format_with(
    trajectory: &Trajectory,
    write: fn(&Trajectory, &mut Vec<u8>) -> std::io::Result<()>,
) -> String {
    let mut out = Vec::new();
    // Writing to a Vec cannot fail, and the formatted numbers are ASCII.
    let _ = write(trajectory, &mut out);
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_checks_lengths_and_order() {
        let p = Se3::identity();
        assert!(Trajectory::new(vec![0.0, 1.0], vec![p, p]).is_ok());
        assert!(matches!(
            Trajectory::new(vec![0.0], vec![p, p]),
            Err(Error::LengthMismatch {
                what: "trajectory",
                expected: 2,
                found: 1
            })
        ));
        let err = Trajectory::new(vec![0.0, 2.0, 2.0], vec![p, p, p]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "trajectory: timestamp 2 (2) does not come after the previous one"
        );
        assert!(Trajectory::new(vec![f64::NAN], vec![p]).is_err());
    }
}
