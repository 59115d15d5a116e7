//! The EuRoC MAV ground-truth CSV: a `#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],
//! q_RS_x [],q_RS_y [],q_RS_z [],…` header, then per line the timestamp in nanoseconds, the position and the
//! orientation quaternion **scalar first**; further columns (velocities, biases) are ignored.

use std::io::BufRead;

use nalgebra::Quaternion;

use super::Trajectory;
use super::parse::{ParseProblem, check_count, number, pose, read_records};
use crate::Result;

const LAYOUT: &str = "comma-separated timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z";
const FIELDS: [&str; 8] = ["timestamp [ns]", "p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z"];
const NANOS_PER_SECOND: i64 = 1_000_000_000;

/// Reads a EuRoC CSV trajectory; `input` names it in errors (for instance its path). Timestamps become
/// seconds; quaternions are normalised; timestamps must strictly increase.
pub fn read<R: BufRead>(reader: R, input: &str) -> Result<Trajectory> {
    read_records(reader, input, |line| {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        check_count(&fields, FIELDS.len(), true, LAYOUT)?;
        let timestamp = seconds(fields[0])?;
        let mut v = [0.0; 7];
        for ((value, name), text) in v.iter_mut().zip(&FIELDS[1..]).zip(&fields[1..]) {
            *value = number(name, text)?;
        }
        let q = Quaternion::new(v[3], v[4], v[5], v[6]);
        Ok((timestamp, pose([v[0], v[1], v[2]], q)?))
    })
}

/// Parses a EuRoC CSV trajectory held in memory; see [`read`].
pub fn parse(text: &str, input: &str) -> Result<Trajectory> {
    read(text.as_bytes(), input)
}

/// Nanoseconds to seconds. Integers are split into whole seconds and the rest first, because nanosecond
/// counts since the epoch exceed the integers an `f64` holds exactly.
fn seconds(text: &str) -> Result<f64, ParseProblem> {
    match text.parse::<i64>() {
        Ok(ns) => {
            let whole = ns.div_euclid(NANOS_PER_SECOND);
            let rest = ns.rem_euclid(NANOS_PER_SECOND);
            Ok(whole as f64 + rest as f64 * 1e-9)
        }
        Err(_) => Ok(number(FIELDS[0], text)? * 1e-9),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Error;

    const HEADER: &str = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z [],v_RS_R_x [m s^-1]\n";

    #[test]
    fn reads_nanoseconds_and_scalar_first_quaternions() {
        let text = format!(
            "{HEADER}1403636579758555392,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,0.1\n\
             1403636579763555584, 4.688177, -1.786770, 0.787350, 0.0, 0.0, 0.0, 2.0\n"
        );
        let t = parse(&text, "data.csv").unwrap();
        assert_eq!(t.len(), 2);
        assert!((t.timestamps[0] - 1_403_636_579.758_555_4).abs() < 1e-6);
        // Seconds since the epoch as f64 resolve about 0.24 µs.
        assert!((t.timestamps[1] - t.timestamps[0] - 0.005_000_192).abs() < 5e-7);
        assert_eq!(t.poses[0].translation.x, 4.688319);
        let q = t.poses[0].rotation.quaternion();
        let n =
            (0.534108f64.powi(2) + 0.153029f64.powi(2) + 0.827383f64.powi(2) + 0.082152f64.powi(2)).sqrt();
        assert!((q.w - 0.534108 / n).abs() < 1e-15);
        assert!((q.i + 0.153029 / n).abs() < 1e-15);
        assert!((q.j + 0.827383 / n).abs() < 1e-15);
        assert!((q.k + 0.082152 / n).abs() < 1e-15);
        assert_eq!(t.poses[1].rotation.quaternion().k, 1.0);
    }

    #[test]
    fn fractional_nanoseconds_are_accepted() {
        let t = parse("1.5e9,0,0,0,1,0,0,0\n", "data.csv").unwrap();
        assert_eq!(t.timestamps, vec![1.5]);
    }

    #[test]
    fn errors_name_the_input_and_line() {
        let err = parse(&format!("{HEADER}1,2,3,4,5\n"), "data.csv").unwrap_err();
        assert_eq!(
            err.to_string(),
            "data.csv:2: expected at least 8 numbers (comma-separated timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z), found 5"
        );
        let err = parse("1,0,0,0,1,0,0,\n", "data.csv").unwrap_err();
        assert_eq!(err.to_string(), "data.csv:1: q_z: expected a number, found \"\"");
        let err = parse("1,0,0,0,0,0,0,0\n", "data.csv").unwrap_err();
        assert_eq!(
            err.to_string(),
            "data.csv:1: the orientation quaternion has zero norm"
        );
        let err = parse("x,0,0,0,1,0,0,0\n", "data.csv").unwrap_err();
        assert_eq!(
            err.to_string(),
            "data.csv:1: timestamp [ns]: expected a number, found \"x\""
        );
        let err = parse("2000000000,0,0,0,1,0,0,0\n1000000000,0,0,0,1,0,0,0\n", "data.csv").unwrap_err();
        assert!(matches!(err, Error::TrajectoryParse { line: 2, .. }), "{err}");
        assert_eq!(
            err.to_string(),
            "data.csv:2: timestamp 1 does not come after 2 (line 1); timestamps must increase"
        );
    }
}
