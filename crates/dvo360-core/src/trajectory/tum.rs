//! The TUM RGB-D trajectory format: one pose `world_from_cam` per line as
//! `timestamp tx ty tz qx qy qz qw`, separated by whitespace; `#` starts a comment line.

use std::io::{BufRead, Write};

use nalgebra::Quaternion;

use super::Trajectory;
use super::parse::{check_count, number, pose, read_records};
use crate::Result;

const LAYOUT: &str = "timestamp tx ty tz qx qy qz qw";
const FIELDS: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];

/// Reads a TUM trajectory; `input` names it in errors (for instance its path).
///
/// Quaternions are normalised; timestamps must strictly increase.
pub fn read<R: BufRead>(reader: R, input: &str) -> Result<Trajectory> {
    read_records(reader, input, |line| {
        let fields: Vec<&str> = line.split_whitespace().collect();
        check_count(&fields, FIELDS.len(), false, LAYOUT)?;
        let mut v = [0.0; 8];
        for ((value, name), text) in v.iter_mut().zip(FIELDS).zip(&fields) {
            *value = number(name, text)?;
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        Ok((v[0], pose([v[1], v[2], v[3]], q)?))
    })
}

/// Parses a TUM trajectory held in memory; see [`read`].
pub fn parse(text: &str, input: &str) -> Result<Trajectory> {
    read(text.as_bytes(), input)
}

/// Writes `trajectory` in TUM format, one line per pose. Every number is written in the shortest form that
/// parses back to the same `f64`, so timestamps and positions round-trip exactly.
pub fn write<W: Write>(trajectory: &Trajectory, mut out: W) -> std::io::Result<()> {
    for (t, p) in trajectory.timestamps.iter().zip(&trajectory.poses) {
        let [x, y, z, qx, qy, qz, qw] = p.to_array();
        writeln!(out, "{t} {x} {y} {z} {qx} {qy} {qz} {qw}")?;
    }
    Ok(())
}

/// The TUM text of `trajectory`; see [`write()`].
#[must_use]
pub fn format(trajectory: &Trajectory) -> String {
    super::format_with(trajectory, |t, out| write(t, out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Error;
    use crate::testing::{random_se3, rng};
    use crate::trajectory::ParseProblem;

    fn random_trajectory(seed: u64, n: usize) -> Trajectory {
        let mut rng = rng(seed);
        let timestamps = (0..n).map(|i| 1_305_031_102.175_304 + 0.033 * i as f64);
        let poses = (0..n).map(|_| random_se3(&mut rng, 3.0, 50.0));
        Trajectory::new(timestamps.collect(), poses.collect()).unwrap()
    }

    fn message(text: &str) -> String {
        parse(text, "gt.txt").unwrap_err().to_string()
    }

    #[test]
    fn round_trip_is_exact_for_timestamps_and_positions() {
        let original = random_trajectory(30, 200);
        let text = format(&original);
        let back = parse(&text, "mem").unwrap();
        assert!(back.timestamps == original.timestamps);
        // Unit quaternions (to rounding) are kept as written, so the poses come back bit for bit.
        assert!(back.poses == original.poses);
        assert!(format(&back) == text, "a second round trip changes nothing");
    }

    #[test]
    fn timestamps_are_kept_as_written() {
        let t = parse("1305031102.175304 1 2 3 0 0 0 1\n", "mem").unwrap();
        assert!(format(&t).starts_with("1305031102.175304 1 2 3 0 0 0 1"));
    }

    #[test]
    fn comments_blank_lines_and_crlf_are_skipped() {
        let text = "\u{feff}# timestamp tx ty tz qx qy qz qw\r\n\r\n  \n0.5 1 2 3 0 0 0 2\r\n# end\n\t1.0\t4 5 6 0 0 1 0\n";
        let t = parse(text, "mem").unwrap();
        assert_eq!(t.timestamps, vec![0.5, 1.0]);
        assert_eq!(t.poses[0].translation.z, 3.0);
        assert_eq!(t.poses[0].rotation.w, 1.0, "the quaternion is normalised");
        assert_eq!(t.poses[1].rotation.k, 1.0);
        assert!(parse("# nothing\n", "mem").unwrap().is_empty());
    }

    #[test]
    fn wrong_field_count_names_input_line_and_layout() {
        let text = "# header\n0 0 0 0 0 0 0 1\n\n1 2 3 4 5\n";
        assert_eq!(
            message(text),
            "gt.txt:4: expected 8 numbers (timestamp tx ty tz qx qy qz qw), found 5"
        );
        assert_eq!(
            message("0 0 0 0 0 0 0 1 9\n"),
            "gt.txt:1: expected 8 numbers (timestamp tx ty tz qx qy qz qw), found 9"
        );
    }

    #[test]
    fn bad_numbers_are_named() {
        assert_eq!(
            message("0 0 zero 0 0 0 0 1\n"),
            "gt.txt:1: ty: expected a number, found \"zero\""
        );
        assert_eq!(
            message("0 0 0 0 0 0 0 1\n1 0 0 nan 0 0 0 1\n"),
            "gt.txt:2: tz is not finite (NaN)"
        );
        assert_eq!(
            message("inf 0 0 0 0 0 0 1\n"),
            "gt.txt:1: timestamp is not finite (inf)"
        );
    }

    #[test]
    fn zero_quaternion_is_an_error() {
        assert!(matches!(
            parse("0 1 2 3 0 0 0 1\n1 1 2 3 0 0 0 0\n", "gt.txt"),
            Err(Error::TrajectoryParse {
                input,
                line: 2,
                problem: ParseProblem::ZeroQuaternion
            }) if input == "gt.txt"
        ));
        assert_eq!(
            message("0 1 2 3 0 -0 0 0\n"),
            "gt.txt:1: the orientation quaternion has zero norm"
        );
    }

    #[test]
    fn timestamps_must_increase() {
        assert_eq!(
            message("# a\n1.5 0 0 0 0 0 0 1\n# b\n1.25 0 0 0 0 0 0 1\n"),
            "gt.txt:4: timestamp 1.25 does not come after 1.5 (line 2); timestamps must increase"
        );
        assert!(matches!(
            parse("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "gt.txt"),
            Err(Error::TrajectoryParse {
                line: 2,
                problem: ParseProblem::NotIncreasing { .. },
                ..
            })
        ));
    }

    #[test]
    fn unreadable_bytes_are_a_read_error_with_the_line() {
        let bytes: &[u8] = b"0 0 0 0 0 0 0 1\n\xff\xfe\n";
        let err = read(bytes, "gt.txt").unwrap_err();
        assert!(matches!(err, Error::TrajectoryRead { line: 2, .. }), "{err}");
        assert!(err.to_string().starts_with("gt.txt:2: cannot read: "));
    }
}
