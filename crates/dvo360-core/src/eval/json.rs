//! The JSON form of an [`Evaluation`] (serde): options, pose counts, coverage, the alignment transform
//! (`rotation_xyzw`), `ate` statistics and `rpe` statistics of `translation` and `rotation_deg`. Non-finite
//! numbers, which JSON lacks, are written as `null` by serde_json.

use serde::{Serialize, Serializer};

use super::{Evaluation, Statistics};

/// The document's layout, borrowing from the evaluation.
#[derive(Serialize)]
struct Document<'a> {
    alignment: &'static str,
    max_dt: f64,
    delta: usize,
    reference_poses: usize,
    estimate_poses: usize,
    matched: usize,
    coverage: f64,
    transform: Transform,
    ate: &'a Statistics,
    rpe: Rpe<'a>,
}

#[derive(Serialize)]
struct Transform {
    scale: f64,
    rotation_xyzw: [f64; 4],
    translation: [f64; 3],
}

#[derive(Serialize)]
struct Rpe<'a> {
    delta: usize,
    translation: &'a Statistics,
    rotation_deg: &'a Statistics,
}

impl Serialize for Evaluation {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let t = &self.transform;
        let q = t.rotation.quaternion();
        Document {
            alignment: self.options.alignment.name(),
            max_dt: self.options.max_dt,
            delta: self.options.delta,
            reference_poses: self.reference_poses,
            estimate_poses: self.estimate_poses,
            matched: self.matched,
            coverage: self.coverage,
            transform: Transform {
                scale: t.scale,
                rotation_xyzw: [q.i, q.j, q.k, q.w],
                translation: [t.translation.x, t.translation.y, t.translation.z],
            },
            ate: &self.ate,
            rpe: Rpe {
                delta: self.options.delta,
                translation: &self.rpe_translation,
                rotation_deg: &self.rpe_rotation_deg,
            },
        }
        .serialize(serializer)
    }
}

#[cfg(test)]
mod tests {
    use crate::eval::{EvalOptions, evaluate};
    use crate::lie::Se3;
    use crate::trajectory::Trajectory;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn numbers_are_valid_json() {
        let text = |x: f64| serde_json::to_string(&x).unwrap();
        assert_eq!(text(3.0), "3.0");
        assert_eq!(text(1e-7), "1e-7");
        assert_eq!(text(0.25), "0.25");
        assert_eq!(text(f64::NAN), "null");
        assert_eq!(text(f64::INFINITY), "null");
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
        let evaluation = evaluate(&gt, &gt, &EvalOptions::default()).unwrap();
        let json = serde_json::to_value(&evaluation).unwrap();
        assert_eq!(json["alignment"], "sim3");
        assert_eq!(json["max_dt"], 0.01);
        assert_eq!(json["delta"], 1);
        assert_eq!(json["reference_poses"], 10);
        assert_eq!(json["estimate_poses"], 10);
        assert_eq!(json["matched"], 10);
        assert_eq!(json["coverage"], 1.0);
        assert!(json["transform"]["scale"].is_f64());
        assert_eq!(json["transform"]["rotation_xyzw"].as_array().unwrap().len(), 4);
        assert_eq!(json["transform"]["translation"].as_array().unwrap().len(), 3);
        assert_eq!(json["ate"]["count"], 10);
        assert_eq!(json["rpe"]["delta"], 1);
        for key in ["translation", "rotation_deg"] {
            let statistics = json["rpe"][key].as_object().unwrap();
            let keys: Vec<&str> = statistics.keys().map(String::as_str).collect();
            assert_eq!(keys.len(), 7, "{keys:?}");
            assert_eq!(statistics["count"], 9);
        }
    }
}
