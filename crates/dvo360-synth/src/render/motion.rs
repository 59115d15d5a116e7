//! Camera motions: continuous-time `world_from_cam` poses, procedural along a scene's walk loop or
//! interpolated from given samples.

use std::f64::consts::TAU;
use std::fmt;
use std::str::FromStr;

use dvo360_core::lie::Se3;
use dvo360_core::synthetic::rng;
use dvo360_core::{Error, Result};
use nalgebra::{UnitQuaternion, Vector3};
use rand::RngExt;

use super::scene::{Scene, WalkLoop};

/// A camera pose for every instant.
pub trait Motion: Sync {
    /// The pose `world_from_cam` at `time` seconds.
    fn world_from_cam(&self, time: f64) -> Se3;
}

/// The procedural motions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MotionKind {
    /// A smooth walk: steady pace, head bob, mild yaw, barely any pitch or roll.
    Easy,
    /// Violent rotations about every axis (several rad/s), stop-and-go speed, sway and bounce.
    Hard,
}

impl MotionKind {
    /// Every motion, in the order of [`MotionKind::NAMES`].
    pub const ALL: [Self; 2] = [Self::Easy, Self::Hard];
    /// The accepted names.
    pub const NAMES: &'static str = "easy, hard";

    /// The motion's name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Easy => "easy",
            Self::Hard => "hard",
        }
    }
}

impl fmt::Display for MotionKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MotionKind {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| Error::UnknownName {
                what: "motion",
                name: s.to_owned(),
                expected: Self::NAMES,
            })
    }
}

/// `amplitude · sin(omega · t + phase)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Wave {
    amplitude: f64,
    omega: f64,
    phase: f64,
}

impl Wave {
    /// A wave of the given amplitude with a random angular frequency in `omega` and a random phase.
    fn random(rng: &mut impl RngExt, amplitude: f64, omega: (f64, f64)) -> Self {
        Self {
            amplitude,
            omega: rng.random_range(omega.0..=omega.1),
            phase: rng.random_range(0.0..TAU),
        }
    }

    fn at(&self, t: f64) -> f64 {
        self.amplitude * (self.omega * t + self.phase).sin()
    }

    /// `∫₀ᵗ amplitude · cos(omega τ + phase) dτ`.
    fn cos_integral(&self, t: f64) -> f64 {
        self.amplitude / self.omega * ((self.omega * t + self.phase).sin() - self.phase.sin())
    }
}

fn sum(waves: &[Wave], t: f64) -> f64 {
    waves.iter().map(|w| w.at(t)).sum()
}

/// A procedural motion along a scene's walk loop: arc length `s(t)` with speed `v (1 + Σ aₖ cos(ωₖ t + φₖ))`
/// (`Σ |aₖ| < 1`, so it never stops or reverses), a sideways offset from the loop, a height over the ground,
/// and yaw–pitch–roll angles, each a sum of seeded sine waves. The rotation is `R_y(yaw) R_x(pitch)
/// R_z(roll)` about the world axes (`y` down).
#[derive(Clone, Debug, PartialEq)]
pub struct ProceduralMotion {
    kind: MotionKind,
    walk: WalkLoop,
    height: f64,
    start: f64,
    speed: f64,
    speed_waves: Vec<Wave>,
    lateral: Vec<Wave>,
    vertical: Vec<Wave>,
    yaw0: f64,
    yaw: Vec<Wave>,
    pitch: Vec<Wave>,
    roll: Vec<Wave>,
}

impl ProceduralMotion {
    /// The motion `kind` through `scene`, drawn from `seed`.
    #[must_use]
    pub fn new(scene: &Scene, kind: MotionKind, seed: u64) -> Self {
        let mut rng = rng(seed ^ 0x0077_0710 ^ (kind as u64) << 36);
        let walk = scene.walk();
        let start = rng.random_range(0.0..walk.length());
        let yaw0 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let r = &mut rng;
        // Walking cadence, about two steps a second.
        let step = (10.0, 12.5);
        let (speed, speed_waves, lateral, vertical, yaw, pitch, roll) = match kind {
            MotionKind::Easy => (
                r.random_range(1.0..1.3),
                vec![
                    Wave::random(r, 0.1, (0.3, 0.8)),
                    Wave::random(r, 0.05, (0.8, 1.5)),
                ],
                vec![
                    Wave::random(r, 0.1, (0.2, 0.6)),
                    Wave::random(r, 0.04, (0.6, 1.2)),
                ],
                vec![Wave::random(r, 0.02, step), Wave::random(r, 0.01, (0.3, 0.7))],
                vec![
                    Wave::random(r, 0.5, (0.15, 0.35)),
                    Wave::random(r, 0.2, (0.3, 0.5)),
                ],
                vec![Wave::random(r, 0.03, (0.5, 1.5)), Wave::random(r, 0.005, step)],
                vec![Wave::random(r, 0.03, (0.5, 1.5)), Wave::random(r, 0.005, step)],
            ),
            MotionKind::Hard => (
                r.random_range(1.5..2.0),
                vec![
                    Wave::random(r, 0.55, (0.5, 1.5)),
                    Wave::random(r, 0.3, (1.5, 3.0)),
                ],
                vec![Wave::random(r, 0.2, (1.0, 2.0)), Wave::random(r, 0.1, (2.0, 4.0))],
                vec![
                    Wave::random(r, 0.08, (2.0, 4.0)),
                    Wave::random(r, 0.04, (4.0, 7.0)),
                ],
                vec![
                    Wave::random(r, 2.0, (0.8, 1.6)),
                    Wave::random(r, 0.8, (2.5, 4.0)),
                    Wave::random(r, 0.3, (6.0, 9.0)),
                ],
                vec![
                    Wave::random(r, 0.35, (1.0, 2.0)),
                    Wave::random(r, 0.15, (3.0, 5.0)),
                ],
                vec![
                    Wave::random(r, 0.4, (1.0, 2.0)),
                    Wave::random(r, 0.15, (3.0, 5.0)),
                ],
            ),
        };
        Self {
            kind,
            walk,
            height: scene.camera_height(),
            start,
            speed,
            speed_waves,
            lateral,
            vertical,
            yaw0,
            yaw,
            pitch,
            roll,
        }
    }

    /// Which motion this is.
    #[must_use]
    pub fn kind(&self) -> MotionKind {
        self.kind
    }

    /// Largest sideways offset from the walk loop the motion can reach, metres.
    #[must_use]
    pub fn max_sway(&self) -> f64 {
        self.lateral.iter().map(|w| w.amplitude.abs()).sum()
    }
}

impl Motion for ProceduralMotion {
    fn world_from_cam(&self, time: f64) -> Se3 {
        let s = self.start
            + self.speed * (time + self.speed_waves.iter().map(|w| w.cos_integral(time)).sum::<f64>());
        let (ground, normal) = self.walk.at(s);
        let side = sum(&self.lateral, time);
        let height = self.height + sum(&self.vertical, time);
        let translation = Vector3::new(ground.x + side * normal.x, -height, ground.y + side * normal.y);
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), self.yaw0 + sum(&self.yaw, time))
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), sum(&self.pitch, time))
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), sum(&self.roll, time));
        Se3::new(rotation, translation)
    }
}

/// A motion given by poses at increasing times, interpolated (linearly in translation, by slerp in rotation)
/// and held constant before the first and after the last.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledMotion {
    times: Vec<f64>,
    poses: Vec<Se3>,
}

impl SampledMotion {
    /// From `world_from_cam` poses at `times` (seconds, finite, strictly increasing; at least one).
    pub fn new(times: Vec<f64>, poses: Vec<Se3>) -> Result<Self> {
        if times.len() != poses.len() {
            return Err(Error::LengthMismatch {
                what: "motion timestamps",
                expected: poses.len(),
                found: times.len(),
            });
        }
        if poses.is_empty() {
            return Err(Error::InvalidSetting {
                what: "motion poses",
                value: 0.0,
                expected: "at least one pose",
            });
        }
        for (index, (t, p)) in times.iter().zip(&poses).enumerate() {
            if !t.is_finite() || !p.to_array().iter().all(|v| v.is_finite()) {
                return Err(Error::NonFinite {
                    what: "motion pose",
                    index,
                });
            }
        }
        if let Some(pair) = times.windows(2).find(|pair| pair[1] <= pair[0]) {
            return Err(Error::InvalidSetting {
                what: "motion timestamp",
                value: pair[1],
                expected: "timestamps that strictly increase",
            });
        }
        Ok(Self { times, poses })
    }

    /// Time of the first pose.
    #[must_use]
    pub fn start_time(&self) -> f64 {
        self.times.first().copied().unwrap_or(0.0)
    }

    /// Time of the last pose.
    #[must_use]
    pub fn end_time(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// Number of poses.
    #[must_use]
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no poses (never, for a constructed motion).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }
}

impl Motion for SampledMotion {
    fn world_from_cam(&self, time: f64) -> Se3 {
        let after = self.times.partition_point(|&t| t <= time);
        match (after.checked_sub(1), self.poses.get(after)) {
            (None, _) => self.poses.first().copied().unwrap_or_default(),
            (Some(i), None) => self.poses[i],
            (Some(i), Some(next)) => {
                let (a, t0, t1) = (&self.poses[i], self.times[i], self.times[after]);
                let w = (time - t0) / (t1 - t0);
                let rotation = a
                    .rotation
                    .try_slerp(&next.rotation, w, 1e-12)
                    .unwrap_or(a.rotation);
                Se3::new(rotation, a.translation.lerp(&next.translation, w))
            }
        }
    }
}
