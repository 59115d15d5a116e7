//! What the line-oriented readers share: the line loop, comments, numbers and quaternions.

use std::fmt;
use std::io::BufRead;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::Trajectory;
use crate::lie::Se3;
use crate::{Error, Result};

/// What was wrong with one line of a trajectory text; carried by [`Error::TrajectoryParse`].
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum ParseProblem {
    /// The line has the wrong number of fields.
    FieldCount {
        /// Fields required.
        expected: usize,
        /// Whether more than `expected` are allowed.
        at_least: bool,
        /// The fields the format asks for, in order.
        layout: &'static str,
        /// Fields found.
        found: usize,
    },
    /// A field is not a number.
    NotANumber {
        /// Which field.
        field: &'static str,
        /// Its text.
        text: String,
    },
    /// A field is a number but not a finite one.
    NonFinite {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The orientation quaternion is zero, so it names no rotation.
    ZeroQuaternion,
    /// The timestamp does not come after the one on the previous pose line.
    NotIncreasing {
        /// This line's timestamp (seconds).
        timestamp: f64,
        /// The previous pose line's timestamp (seconds).
        previous: f64,
        /// The previous pose line's number.
        previous_line: usize,
    },
}

impl fmt::Display for ParseProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::FieldCount {
                expected,
                at_least,
                layout,
                found,
            } => {
                let bound = if *at_least { "at least " } else { "" };
                write!(f, "expected {bound}{expected} numbers ({layout}), found {found}")
            }
            Self::NotANumber { field, text } => {
                write!(f, "{field}: expected a number, found \"{text}\"")
            }
            Self::NonFinite { field, value } => write!(f, "{field} is not finite ({value})"),
            Self::ZeroQuaternion => write!(f, "the orientation quaternion has zero norm"),
            Self::NotIncreasing {
                timestamp,
                previous,
                previous_line,
            } => write!(
                f,
                "timestamp {timestamp} does not come after {previous} (line {previous_line}); \
                 timestamps must increase"
            ),
        }
    }
}

/// Reads `reader` line by line, skipping blank lines and `#` comments, turning each other line into a
/// timestamped pose with `record` and checking that the timestamps increase.
pub(super) fn read_records<R: BufRead>(
    reader: R,
    input: &str,
    mut record: impl FnMut(&str) -> Result<(f64, Se3), ParseProblem>,
) -> Result<Trajectory> {
    let mut trajectory = Trajectory::default();
    let mut previous: Option<(f64, usize)> = None;
    for (index, line) in reader.lines().enumerate() {
        let number = index + 1;
        let line = line.map_err(|e| Error::TrajectoryRead {
            input: input.to_owned(),
            line: number,
            message: e.to_string(),
        })?;
        let fail = |problem| Error::TrajectoryParse {
            input: input.to_owned(),
            line: number,
            problem,
        };
        // Files written on Windows often start with a byte-order mark.
        let text = line.trim_start_matches('\u{feff}').trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let (timestamp, pose) = record(text).map_err(fail)?;
        if let Some((before, previous_line)) = previous
            && timestamp <= before
        {
            return Err(fail(ParseProblem::NotIncreasing {
                timestamp,
                previous: before,
                previous_line,
            }));
        }
        previous = Some((timestamp, number));
        trajectory.timestamps.push(timestamp);
        trajectory.poses.push(pose);
    }
    Ok(trajectory)
}

/// Checks the field count of a line split into `fields`.
pub(super) fn check_count(
    fields: &[&str],
    expected: usize,
    at_least: bool,
    layout: &'static str,
) -> Result<(), ParseProblem> {
    let found = fields.len();
    if found == expected || (at_least && found > expected) {
        Ok(())
    } else {
        Err(ParseProblem::FieldCount {
            expected,
            at_least,
            layout,
            found,
        })
    }
}

/// A finite number from a field's text.
pub(super) fn number(field: &'static str, text: &str) -> Result<f64, ParseProblem> {
    let value: f64 = text.parse().map_err(|_| ParseProblem::NotANumber {
        field,
        text: text.to_owned(),
    })?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParseProblem::NonFinite { field, value })
    }
}

/// A quaternion whose norm is this close to 1 is kept as written: normalising it again would only move its
/// last bits, and written trajectories would not read back identically.
const UNIT_NORM_TOLERANCE: f64 = 4.0 * f64::EPSILON;

/// A pose from its position and a quaternion of any non-zero norm, which is normalised.
pub(super) fn pose(position: [f64; 3], quaternion: Quaternion<f64>) -> Result<Se3, ParseProblem> {
    // Finite components can still overflow the norm; scaling by the largest keeps it representable.
    let largest = quaternion.coords.amax();
    if largest == 0.0 {
        return Err(ParseProblem::ZeroQuaternion);
    }
    let rotation = if (quaternion.norm() - 1.0).abs() <= UNIT_NORM_TOLERANCE {
        UnitQuaternion::new_unchecked(quaternion)
    } else {
        UnitQuaternion::new_normalize(quaternion / largest)
    };
    Ok(Se3::new(rotation, Vector3::from(position)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_must_be_finite() {
        assert_eq!(number("tx", " 1.5".trim()), Ok(1.5));
        assert_eq!(
            number("tx", "abc"),
            Err(ParseProblem::NotANumber {
                field: "tx",
                text: "abc".to_owned()
            })
        );
        assert!(matches!(
            number("ty", "inf"),
            Err(ParseProblem::NonFinite { field: "ty", .. })
        ));
        assert!(matches!(
            number("ty", "1e400"),
            Err(ParseProblem::NonFinite { .. })
        ));
        assert!(matches!(number("tz", "NaN"), Err(ParseProblem::NonFinite { .. })));
    }

    #[test]
    fn quaternions_are_normalised_even_when_huge_or_tiny() {
        for s in [1e-200, 1.0, 1e200] {
            let p = pose([0.0; 3], Quaternion::new(s, s, 0.0, 0.0)).unwrap();
            let q = p.rotation.quaternion();
            assert!((q.w - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
            assert!((q.i - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
        }
        assert_eq!(
            pose([0.0; 3], Quaternion::new(0.0, 0.0, 0.0, 0.0)),
            Err(ParseProblem::ZeroQuaternion)
        );
    }
}
