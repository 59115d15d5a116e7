//! Seeded random draws: the pinned generator and random Lie group elements.
//!
//! Deterministic for a seed (the generator is a pinned `StdRng`). Core's own tests use them; the synthetic
//! bundle-adjustment problems and rendered sequences built on them are in the `dvo360-synth` crate.

use nalgebra::{Vector3, Vector6};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::lie::Se3;

/// The seeded generator used throughout.
#[must_use]
pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// A 6-vector with entries uniform in `(−scale, scale)`.
pub fn random_vector6(rng: &mut impl RngExt, scale: f64) -> Vector6<f64> {
    Vector6::from_fn(|_, _| rng.random_range(-scale..scale))
}

/// A random unit vector.
pub fn random_unit(rng: &mut impl RngExt) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 1e-3 && n <= 1.0 {
            return v / n;
        }
    }
}

/// A random rigid transform: rotation angle up to `max_angle`, translation entries up to `max_translation`.
pub fn random_se3(rng: &mut impl RngExt, max_angle: f64, max_translation: f64) -> Se3 {
    let omega = random_unit(rng) * rng.random_range(0.0..max_angle);
    let tau = Vector3::from_fn(|_, _| rng.random_range(-max_translation..max_translation));
    Se3::new(crate::lie::so3::exp(&omega), tau)
}
