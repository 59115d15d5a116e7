//! The JSON form of an [`Evaluation`].

use std::fmt::Write;

use super::{Evaluation, Statistics};

impl Evaluation {
    /// The evaluation as a JSON object: options, pose counts, coverage, the alignment transform
    /// (`rotation_xyzw`), `ate` statistics and `rpe` statistics of `translation` and `rotation_deg`.
    #[must_use]
    pub fn to_json(&self) -> String {
        let t = &self.transform;
        let q = t.rotation.quaternion();
        let mut out = String::new();
        // Writing to a String cannot fail.
        let _ = write!(
            out,
            "{{\n  \"alignment\": \"{}\",\n  \"max_dt\": {},\n  \"delta\": {},\n  \
             \"reference_poses\": {},\n  \"estimate_poses\": {},\n  \"matched\": {},\n  \"coverage\": {},\n  \
             \"transform\": {{\"scale\": {}, \"rotation_xyzw\": [{}, {}, {}, {}], \"translation\": [{}, {}, {}]}},\n  \
             \"ate\": {},\n  \"rpe\": {{\n    \"delta\": {},\n    \"translation\": {},\n    \"rotation_deg\": {}\n  }}\n}}\n",
            self.options.alignment.name(),
            number(self.options.max_dt),
            self.options.delta,
            self.reference_poses,
            self.estimate_poses,
            self.matched,
            number(self.coverage),
            number(t.scale),
            number(q.i),
            number(q.j),
            number(q.k),
            number(q.w),
            number(t.translation.x),
            number(t.translation.y),
            number(t.translation.z),
            statistics(&self.ate),
            self.options.delta,
            statistics(&self.rpe_translation),
            statistics(&self.rpe_rotation_deg),
        );
        out
    }
}

fn statistics(s: &Statistics) -> String {
    format!(
        "{{\"count\": {}, \"rmse\": {}, \"mean\": {}, \"median\": {}, \"std\": {}, \"min\": {}, \"max\": {}}}",
        s.count,
        number(s.rmse),
        number(s.mean),
        number(s.median),
        number(s.std),
        number(s.min),
        number(s.max)
    )
}

/// Shortest round-trip form (`1e-7`, `0.25`, `3.0`), all valid JSON; JSON has no NaN or infinity.
fn number(x: f64) -> String {
    if x.is_finite() {
        format!("{x:?}")
    } else {
        "null".to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{EvalOptions, evaluate};
    use crate::lie::Se3;
    use crate::trajectory::Trajectory;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn numbers_are_valid_json() {
        assert_eq!(number(3.0), "3.0");
        assert_eq!(number(1e-7), "1e-7");
        assert_eq!(number(0.25), "0.25");
        assert_eq!(number(f64::NAN), "null");
        assert_eq!(number(f64::INFINITY), "null");
    }

    #[test]
    fn the_document_has_every_field() {
        let poses: Vec<Se3> = (0..10)
            .map(|i| {
                let s = f64::from(i);
                Se3::new(
                    UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1 * s),
                    Vector3::new(s.cos(), s.sin(), 0.1 * s),
                )
            })
            .collect();
        let gt = Trajectory::new((0..10).map(f64::from).collect(), poses).unwrap();
        let json = evaluate(&gt, &gt, &EvalOptions::default()).unwrap().to_json();
        for key in [
            "\"alignment\": \"sim3\"",
            "\"max_dt\": 0.01",
            "\"delta\": 1",
            "\"reference_poses\": 10",
            "\"estimate_poses\": 10",
            "\"matched\": 10",
            "\"coverage\": 1.0",
            "\"transform\": {\"scale\": ",
            "\"rotation_xyzw\": [",
            "\"ate\": {\"count\": 10, \"rmse\": ",
            "\"translation\": {\"count\": 9, ",
            "\"rotation_deg\": {\"count\": 9, ",
        ] {
            assert!(json.contains(key), "{key} missing from\n{json}");
        }
        assert_eq!(json.matches('{').count(), json.matches('}').count());
    }
}
