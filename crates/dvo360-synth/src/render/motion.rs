//! Camera motions: continuous-time `world_from_cam` poses, procedural along a scene's walk loop or
//! interpolated from given samples.

use std::f64::consts::{PI, TAU};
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

/// The procedural motions: two reference walks (easy, hard) and the regimes of real capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MotionKind {
    /// A smooth walk: steady pace, head bob, mild yaw, barely any pitch or roll.
    Easy,
    /// Violent rotations about every axis (several rad/s), stop-and-go speed, sway and bounce.
    Hard,
    /// A camera held in the hand or on a pole while walking: the walk with hand tremor (2–5 Hz) on every axis.
    Handheld,
    /// A camera on a helmet: a walk with head turns (about ±60°) and nods.
    Helmet,
    /// A drone: 2–6 m/s, between the scene's camera height and its headroom, nose-down tilt, slow yaw.
    Drone,
    /// A camera on a car roof: 5–15 m/s (at most the scene's [`Scene::max_speed`]), heading along the road,
    /// engine vibration.
    Car,
    /// Fast rotation in place: a slow creep with spins of 90–270° at up to 9.5 rad/s (18° per frame at 30
    /// frames/s).
    Spin,
    /// Stops and starts: standing still at the start and for 0.5–2.5 s between walks of 2–6 s.
    StopGo,
    /// A steady walk around the scene's loop (about 1 m/s, no stops) while the camera turns slowly about the
    /// vertical, 90–270° per lap: every place is passed again once a lap, at another heading. The motion of
    /// the loop-closure sequences.
    Loop,
}

impl MotionKind {
    /// Every motion, in the order of [`MotionKind::NAMES`].
    pub const ALL: [Self; 9] = [
        Self::Easy,
        Self::Hard,
        Self::Handheld,
        Self::Helmet,
        Self::Drone,
        Self::Car,
        Self::Spin,
        Self::StopGo,
        Self::Loop,
    ];
    /// The accepted names.
    pub const NAMES: &'static str = "easy, hard, handheld, helmet, drone, car, spin, stopgo, loop";

    /// The motion's name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Easy => "easy",
            Self::Hard => "hard",
            Self::Handheld => "handheld",
            Self::Helmet => "helmet",
            Self::Drone => "drone",
            Self::Car => "car",
            Self::Spin => "spin",
            Self::StopGo => "stopgo",
            Self::Loop => "loop",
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

/// Waves of the given amplitudes and angular-frequency ranges, drawn in order.
fn waves(rng: &mut impl RngExt, spec: &[(f64, (f64, f64))]) -> Vec<Wave> {
    spec.iter()
        .map(|&(amplitude, omega)| Wave::random(rng, amplitude, omega))
        .collect()
}

fn sum(waves: &[Wave], t: f64) -> f64 {
    waves.iter().map(|w| w.at(t)).sum()
}

/// Motions are drawn up to this time, seconds: speed gates and spins hold their last state after it.
const HORIZON: f64 = 600.0;

/// `3x² − 2x³` on `[0, 1]`, clamped outside.
fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// A factor `g(t) ∈ [0, 1]` on the progress along the loop: knots `(time, value)` joined by smoothsteps,
/// the first value before the first knot, the last after the last. Progress is `∫₀ᵗ g`.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Gate {
    knots: Vec<(f64, f64)>,
    /// `∫₀^{tₖ} g` at every knot.
    cumulative: Vec<f64>,
}

impl Gate {
    /// From knots at increasing times starting at 0.
    fn new(knots: Vec<(f64, f64)>) -> Self {
        let mut cumulative = Vec::with_capacity(knots.len());
        let mut total = 0.0;
        for (k, &(t, g)) in knots.iter().enumerate() {
            if let Some(&(t_prev, g_prev)) = k.checked_sub(1).and_then(|i| knots.get(i)) {
                total += (t - t_prev) * 0.5 * (g_prev + g);
            }
            cumulative.push(total);
        }
        Self { knots, cumulative }
    }

    /// `g` held at 0 for `seconds`, then rising to 1 over one second.
    fn static_start(seconds: f64) -> Self {
        Self::new(vec![(0.0, 0.0), (seconds, 0.0), (seconds + 1.0, 1.0)])
    }

    /// The same gate delayed by a stop of `seconds` at the start.
    fn delayed(&self, seconds: f64) -> Self {
        let mut knots = vec![(0.0, 0.0)];
        knots.extend(self.knots.iter().map(|&(t, g)| (t + seconds, g)));
        Self::new(knots)
    }

    fn segment(&self, t: f64) -> Option<usize> {
        self.knots.partition_point(|&(tk, _)| tk <= t).checked_sub(1)
    }

    pub(super) fn value(&self, t: f64) -> f64 {
        let Some(k) = self.segment(t) else {
            return self.knots.first().map_or(1.0, |k| k.1);
        };
        let (t0, g0) = self.knots[k];
        match self.knots.get(k + 1) {
            Some(&(t1, g1)) => g0 + (g1 - g0) * smoothstep((t - t0) / (t1 - t0)),
            None => g0,
        }
    }

    pub(super) fn integral(&self, t: f64) -> f64 {
        let Some(k) = self.segment(t) else {
            return self.knots.first().map_or(t, |k| k.1 * t);
        };
        let (t0, g0) = self.knots[k];
        let base = self.cumulative[k];
        match self.knots.get(k + 1) {
            Some(&(t1, g1)) => {
                let d = t1 - t0;
                let x = (t - t0) / d;
                // ∫₀ˣ smoothstep = x³ − x⁴/2.
                base + d * (g0 * x + (g1 - g0) * (x * x * x - 0.5 * x * x * x * x))
            }
            None => base + g0 * (t - t0),
        }
    }
}

/// Quick turns about the vertical: each a smoothstep of `angle` radians over `duration` seconds from `start`.
#[derive(Clone, Debug, PartialEq, Default)]
struct Spins {
    /// `(start, duration, angle)`, in time order, not overlapping.
    turns: Vec<[f64; 3]>,
    /// Sum of the angles of the turns before each.
    before: Vec<f64>,
}

impl Spins {
    fn random(rng: &mut impl RngExt, max_rate: f64) -> Self {
        let (mut turns, mut before) = (Vec::new(), Vec::new());
        let (mut t, mut total) = (rng.random_range(0.3..1.0), 0.0);
        while t < HORIZON {
            let angle = rng.random_range(0.5 * PI..1.5 * PI) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            // A smoothstep turn peaks at 1.5 angle / duration.
            let rate = rng.random_range(0.3 * max_rate..max_rate);
            let duration = 1.5 * angle.abs() / rate;
            turns.push([t, duration, angle]);
            before.push(total);
            total += angle;
            t += duration + rng.random_range(0.3..1.5);
        }
        Self { turns, before }
    }

    fn at(&self, t: f64) -> f64 {
        let Some(k) = self.turns.partition_point(|turn| turn[0] <= t).checked_sub(1) else {
            return 0.0;
        };
        let [start, duration, angle] = self.turns[k];
        self.before[k] + angle * smoothstep((t - start) / duration)
    }
}

/// A procedural motion along a scene's walk loop: arc length `s(t)` with speed `v (1 + Σ aₖ cos(ωₖ τ + φₖ))`
/// (`Σ |aₖ| < 1`, so it never reverses) at the progress time `τ(t) = ∫₀ᵗ g` of an optional stop-and-go gate
/// (`τ = t` without one), a sideways offset from the loop and a height over the ground (both frozen while
/// the gate is shut), and yaw–pitch–roll angles, each a sum of seeded sine waves, plus the heading of the
/// loop for a vehicle and quick turns for spins. The rotation is `R_y(yaw) R_x(pitch) R_z(roll)` about the
/// world axes (`y` down).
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
    pitch0: f64,
    pitch: Vec<Wave>,
    roll: Vec<Wave>,
    pub(super) gate: Option<Gate>,
    spins: Spins,
    follow_heading: bool,
    /// A steady turn about the vertical, rad/s (the loop motion's).
    yaw_rate: f64,
}

impl ProceduralMotion {
    /// The motion `kind` through `scene`, drawn from `seed`.
    #[must_use]
    pub fn new(scene: &Scene, kind: MotionKind, seed: u64) -> Self {
        let mut rng = rng(seed ^ 0x0077_0710 ^ (kind as u64) << 36);
        let walk = scene.walk();
        let start = rng.random_range(0.0..walk.length());
        let yaw0 = rng.random_range(-PI..PI);
        let r = &mut rng;
        // Walking cadence, about two steps a second.
        let step = (10.0, 12.5);
        let mut height = scene.camera_height();
        let (mut pitch0, mut gate, mut spins, mut follow_heading) = (0.0, None, Spins::default(), false);
        let mut yaw_rate = 0.0;
        let (speed, speed_waves, lateral, vertical, yaw, pitch, roll): (f64, _, _, _, _, _, _) = match kind {
            MotionKind::Easy => (
                r.random_range(1.0..1.3),
                waves(r, &[(0.1, (0.3, 0.8)), (0.05, (0.8, 1.5))]),
                waves(r, &[(0.1, (0.2, 0.6)), (0.04, (0.6, 1.2))]),
                waves(r, &[(0.02, step), (0.01, (0.3, 0.7))]),
                waves(r, &[(0.5, (0.15, 0.35)), (0.2, (0.3, 0.5))]),
                waves(r, &[(0.03, (0.5, 1.5)), (0.005, step)]),
                waves(r, &[(0.03, (0.5, 1.5)), (0.005, step)]),
            ),
            MotionKind::Hard => (
                r.random_range(1.5..2.0),
                waves(r, &[(0.55, (0.5, 1.5)), (0.3, (1.5, 3.0))]),
                waves(r, &[(0.2, (1.0, 2.0)), (0.1, (2.0, 4.0))]),
                waves(r, &[(0.08, (2.0, 4.0)), (0.04, (4.0, 7.0))]),
                waves(r, &[(2.0, (0.8, 1.6)), (0.8, (2.5, 4.0)), (0.3, (6.0, 9.0))]),
                waves(r, &[(0.35, (1.0, 2.0)), (0.15, (3.0, 5.0))]),
                waves(r, &[(0.4, (1.0, 2.0)), (0.15, (3.0, 5.0))]),
            ),
            MotionKind::Handheld => (
                r.random_range(0.9..1.4),
                waves(r, &[(0.15, (0.3, 0.8)), (0.05, (0.8, 1.5))]),
                waves(r, &[(0.12, (0.2, 0.6)), (0.05, (0.6, 1.2))]),
                waves(r, &[(0.025, step), (0.01, (0.3, 0.7))]),
                waves(
                    r,
                    &[(0.6, (0.15, 0.35)), (0.25, (0.3, 0.6)), (0.02, (15.0, 30.0))],
                ),
                waves(r, &[(0.06, (0.5, 1.5)), (0.02, (15.0, 30.0))]),
                waves(r, &[(0.06, (0.5, 1.5)), (0.02, (15.0, 30.0))]),
            ),
            MotionKind::Helmet => (
                r.random_range(1.0..1.5),
                waves(r, &[(0.1, (0.3, 0.8)), (0.05, (0.8, 1.5))]),
                waves(r, &[(0.1, (0.2, 0.6)), (0.04, (0.6, 1.2))]),
                waves(r, &[(0.03, step), (0.01, (0.3, 0.7))]),
                waves(r, &[(0.8, (0.8, 2.0)), (0.3, (2.5, 4.0))]),
                waves(r, &[(0.25, (0.8, 2.0)), (0.08, (2.5, 4.0))]),
                waves(r, &[(0.06, (0.5, 1.5)), (0.01, step)]),
            ),
            MotionKind::Drone => {
                // Between the camera height and half a metre under the headroom (at most 15 m).
                let (lo, hi) = (height, (scene.headroom() - 0.5).min(15.0).max(height));
                height = 0.5 * (lo + hi);
                let climb = 0.4 * (hi - lo);
                pitch0 = r.random_range(0.05..0.15);
                (
                    r.random_range(2.0..6.0),
                    waves(r, &[(0.3, (0.1, 0.4))]),
                    waves(r, &[(0.3, (0.1, 0.3)), (0.08, (0.3, 0.8))]),
                    waves(r, &[(0.75 * climb, (0.1, 0.3)), (0.25 * climb, (0.3, 0.8))]),
                    waves(r, &[(0.8, (0.1, 0.3)), (0.3, (0.3, 0.8))]),
                    waves(r, &[(0.06, (0.3, 1.0))]),
                    waves(r, &[(0.08, (0.3, 1.0))]),
                )
            }
            MotionKind::Car => {
                follow_heading = true;
                (
                    r.random_range(5.0..15.0),
                    waves(r, &[(0.25, (0.05, 0.2)), (0.1, (0.2, 0.5))]),
                    waves(r, &[(0.12, (0.05, 0.15)), (0.03, (0.3, 0.8))]),
                    waves(r, &[(0.01, (8.0, 15.0)), (0.005, (15.0, 30.0))]),
                    waves(r, &[(0.02, (0.3, 1.0))]),
                    waves(r, &[(0.01, (6.0, 12.0)), (0.01, (0.3, 1.0))]),
                    waves(r, &[(0.01, (6.0, 12.0)), (0.015, (0.3, 1.0))]),
                )
            }
            MotionKind::Spin => {
                let waves = (
                    r.random_range(0.2..0.5),
                    waves(r, &[(0.1, (0.3, 0.8))]),
                    waves(r, &[(0.05, (0.2, 0.6))]),
                    waves(r, &[(0.01, step)]),
                    waves(r, &[(0.1, (0.2, 0.5))]),
                    waves(r, &[(0.1, (0.5, 1.0))]),
                    waves(r, &[(0.1, (0.5, 1.0))]),
                );
                spins = Spins::random(r, 9.5);
                waves
            }
            MotionKind::StopGo => {
                let mut knots = vec![(0.0, 0.0)];
                let mut t = r.random_range(0.5..2.0);
                while t < HORIZON {
                    knots.push((t, 0.0));
                    t += r.random_range(0.5..1.5);
                    knots.push((t, 1.0));
                    t += r.random_range(2.0..6.0);
                    knots.push((t, 1.0));
                    t += r.random_range(0.5..1.2);
                    knots.push((t, 0.0));
                    t += r.random_range(0.5..2.5);
                }
                gate = Some(Gate::new(knots));
                (
                    r.random_range(1.0..1.5),
                    Vec::new(),
                    waves(r, &[(0.1, (0.2, 0.6)), (0.04, (0.6, 1.2))]),
                    waves(r, &[(0.02, step), (0.01, (0.3, 0.7))]),
                    waves(r, &[(0.5, (0.15, 0.35)), (0.2, (0.3, 0.5))]),
                    waves(r, &[(0.03, (0.5, 1.5)), (0.005, step)]),
                    waves(r, &[(0.03, (0.5, 1.5)), (0.005, step)]),
                )
            }
            MotionKind::Loop => {
                let speed = r.random_range(0.9..1.2f64).min(scene.max_speed());
                let per_lap =
                    r.random_range(0.5 * PI..1.5 * PI) * if r.random_bool(0.5) { 1.0 } else { -1.0 };
                yaw_rate = per_lap * speed / walk.length();
                (
                    speed,
                    waves(r, &[(0.05, (0.3, 0.8))]),
                    waves(r, &[(0.08, (0.2, 0.6))]),
                    waves(r, &[(0.02, step), (0.01, (0.3, 0.7))]),
                    waves(r, &[(0.15, (0.15, 0.35))]),
                    waves(r, &[(0.03, (0.5, 1.5)), (0.005, step)]),
                    waves(r, &[(0.03, (0.5, 1.5)), (0.005, step)]),
                )
            }
        };
        Self {
            kind,
            walk,
            height,
            start,
            speed: speed.min(scene.max_speed()),
            speed_waves,
            lateral,
            vertical,
            yaw0,
            yaw,
            pitch0,
            pitch,
            roll,
            gate,
            spins,
            follow_heading,
            yaw_rate,
        }
    }

    /// The same motion standing still (no progress, no sway; rotations go on) for its first `seconds`, then
    /// starting within a second: the start a monocular tracker cannot initialise from.
    #[must_use]
    pub fn with_static_start(mut self, seconds: f64) -> Self {
        if seconds > 0.0 {
            self.gate = Some(match &self.gate {
                Some(gate) => gate.delayed(seconds),
                None => Gate::static_start(seconds),
            });
        }
        self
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
        let (progress, moving) = match &self.gate {
            Some(gate) => (gate.integral(time), gate.value(time)),
            None => (time, 1.0),
        };
        let s = self.start
            + self.speed
                * (progress
                    + self
                        .speed_waves
                        .iter()
                        .map(|w| w.cos_integral(progress))
                        .sum::<f64>());
        let (ground, normal) = self.walk.at(s);
        let side = moving * sum(&self.lateral, time);
        let height = self.height + moving * sum(&self.vertical, time);
        let translation = Vector3::new(ground.x + side * normal.x, -height, ground.y + side * normal.y);
        // The direction of travel, `normal` turned by a quarter, as a yaw about `y` (down).
        let heading = if self.follow_heading {
            (-normal.y).atan2(normal.x)
        } else {
            0.0
        };
        let yaw = self.yaw0 + heading + self.yaw_rate * progress + sum(&self.yaw, time) + self.spins.at(time);
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.pitch0 + sum(&self.pitch, time))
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
