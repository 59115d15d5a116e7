//! The KITTI odometry pose format: per line, the first three rows of the 4×4 `world_from_cam` matrix,
//! row-major, `r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz`. It has no timestamps.

use std::io::Write;

use super::Trajectory;

/// Writes the poses of `trajectory` as KITTI lines, each number in the shortest form that parses back to the
/// same `f64`.
pub fn write<W: Write>(trajectory: &Trajectory, mut out: W) -> std::io::Result<()> {
    for pose in &trajectory.poses {
        let m = pose.matrix();
        let row = |r: usize| format!("{} {} {} {}", m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]);
        writeln!(out, "{} {} {}", row(0), row(1), row(2))?;
    }
    Ok(())
}

/// The KITTI text of `trajectory`; see [`write()`].
#[must_use]
pub fn format(trajectory: &Trajectory) -> String {
    super::format_with(trajectory, |t, out| write(t, out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lie::Se3;
    use crate::testing::{random_se3, rng};

    #[test]
    fn lines_are_the_row_major_world_from_cam_matrix() {
        let mut rng = rng(31);
        let poses: Vec<Se3> = (0..20).map(|_| random_se3(&mut rng, 3.0, 10.0)).collect();
        let trajectory = Trajectory::new((0..20).map(f64::from).collect(), poses.clone()).unwrap();
        let text = format(&trajectory);
        assert_eq!(text.lines().count(), 20);
        for (line, pose) in text.lines().zip(&poses) {
            let v: Vec<f64> = line.split(' ').map(|s| s.parse().unwrap()).collect();
            assert_eq!(v.len(), 12);
            let m = pose.matrix();
            for r in 0..3 {
                for c in 0..4 {
                    assert_eq!(v[4 * r + c], m[(r, c)]);
                }
            }
            assert_eq!(
                [v[3], v[7], v[11]],
                [pose.translation.x, pose.translation.y, pose.translation.z]
            );
        }
    }

    #[test]
    fn a_quarter_turn_about_z() {
        let q = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::z_axis(),
            std::f64::consts::FRAC_PI_2,
        );
        let pose = Se3::new(q, nalgebra::Vector3::new(1.0, 2.0, 3.0));
        let text = format(&Trajectory::new(vec![0.0], vec![pose]).unwrap());
        let v: Vec<f64> = text.split_whitespace().map(|s| s.parse().unwrap()).collect();
        let expected = [0.0, -1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0];
        for (a, b) in v.iter().zip(expected) {
            assert!((a - b).abs() < 1e-15, "{text}");
        }
    }
}
