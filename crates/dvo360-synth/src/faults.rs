//! Faults injected into a rendered sequence, to test how tracking copes with frames it cannot use: black and
//! saturated frames, a jump (frames dropped), a fast spin, noise frames, a frozen (repeated) frame and a
//! textured cover over the lens.
//!
//! A [`Fault`] is written `KIND:START:FRAMES` (`black:30:15`: frames 30 to 44 black). An [`Injector`] applies
//! faults to frames as they are rendered, in order, and keeps the ground truth consistent with what the
//! pictures show: a spun frame's pose turns with it; a dropped frame leaves no pose.

use std::fmt;
use std::str::FromStr;

use nalgebra::{UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::render::Frame;
use dvo360_core::lie::Se3;

/// What a fault does to its frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FaultKind {
    /// Every pixel black.
    Black,
    /// Every pixel white.
    Saturated,
    /// The frames are left out of the sequence: the camera jumps.
    Drop,
    /// The camera turns 180° about its vertical axis over the fault's frames and stays turned.
    Spin,
    /// Uniform random pixels.
    Noise,
    /// The frame before the fault repeated: the picture freezes while the camera moves on.
    Frozen,
    /// A textured card held over the lens: the same picture of coloured blocks in every frame of the fault,
    /// unlike the scene but with texture, and like itself from frame to frame.
    Cover,
}

impl FaultKind {
    /// Every kind's name, as [`Fault`]'s text form takes it.
    pub const NAMES: &'static str = "black, saturated, drop, spin, noise, frozen, cover";

    /// The kind's name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Black => "black",
            Self::Saturated => "saturated",
            Self::Drop => "drop",
            Self::Spin => "spin",
            Self::Noise => "noise",
            Self::Frozen => "frozen",
            Self::Cover => "cover",
        }
    }
}

impl FromStr for FaultKind {
    type Err = FaultError;

    fn from_str(text: &str) -> Result<Self, FaultError> {
        [
            Self::Black,
            Self::Saturated,
            Self::Drop,
            Self::Spin,
            Self::Noise,
            Self::Frozen,
            Self::Cover,
        ]
        .into_iter()
        .find(|k| k.name() == text.trim().to_ascii_lowercase())
        .ok_or_else(|| FaultError(format!("fault kind {text:?}: expected one of {}", Self::NAMES)))
    }
}

/// A fault over the rendered frames `start .. start + frames`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Fault {
    /// What it does.
    pub kind: FaultKind,
    /// The first rendered frame it touches.
    pub start: usize,
    /// How many rendered frames it touches (for a spin: over how many frames the camera turns).
    pub frames: usize,
}

/// A fault that could not be read from its text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FaultError(String);

impl fmt::Display for FaultError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for FaultError {}

impl FromStr for Fault {
    type Err = FaultError;

    /// `KIND:START:FRAMES`, e.g. `black:30:15`; `FRAMES` at least 1.
    fn from_str(text: &str) -> Result<Self, FaultError> {
        let bad = |what: &str| {
            FaultError(format!(
                "fault {text:?}: {what}; expected KIND:START:FRAMES, e.g. black:30:15, with KIND one of {}",
                FaultKind::NAMES
            ))
        };
        let mut parts = text.split(':');
        let (Some(kind), Some(start), Some(frames), None) =
            (parts.next(), parts.next(), parts.next(), parts.next())
        else {
            return Err(bad("not three fields"));
        };
        let kind: FaultKind = kind.parse().map_err(|_| bad("unknown kind"))?;
        let start = start
            .trim()
            .parse()
            .map_err(|_| bad("START is not a frame number"))?;
        let frames = match frames.trim().parse() {
            Ok(n) if n > 0 => n,
            _ => return Err(bad("FRAMES is not a positive count")),
        };
        Ok(Self { kind, start, frames })
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.kind.name(), self.start, self.frames)
    }
}

impl Fault {
    /// Whether rendered frame `index` is one of the fault's frames.
    #[must_use]
    pub fn touches(&self, index: usize) -> bool {
        (self.start..self.start + self.frames).contains(&index)
    }
}

/// Applies faults to frames rendered in order.
#[derive(Clone, Debug)]
pub struct Injector {
    faults: Vec<Fault>,
    seed: u64,
    /// The last frame handed out unchanged by a freeze, for the next frozen frames.
    previous: Option<Frame>,
}

impl Injector {
    /// An injector of `faults`; `seed` seeds the noise frames.
    #[must_use]
    pub fn new(faults: Vec<Fault>, seed: u64) -> Self {
        Self {
            faults,
            seed,
            previous: None,
        }
    }

    /// The faults.
    #[must_use]
    pub fn faults(&self) -> &[Fault] {
        &self.faults
    }

    /// Applies the faults to rendered frame `index` (frames must come in order): returns `None` if the frame
    /// is dropped, else the frame as faulted, its ground-truth pose turned with a spin.
    pub fn apply(&mut self, index: usize, mut frame: Frame) -> Option<Frame> {
        let clean = frame.clone();
        // The spin of every spin fault that has started, the last one winning where they overlap.
        let mut turn = 0.0;
        for fault in self.faults.iter().filter(|f| f.kind == FaultKind::Spin) {
            if index >= fault.start {
                let done = (index + 1 - fault.start).min(fault.frames);
                turn = std::f64::consts::PI * done as f64 / fault.frames as f64;
            }
        }
        if turn != 0.0 {
            spin(&mut frame, turn);
        }
        let mut frozen = false;
        for fault in self.faults.iter().filter(|f| f.touches(index)) {
            match fault.kind {
                FaultKind::Drop => return None,
                FaultKind::Black => frame.rgb.fill(0),
                FaultKind::Saturated => frame.rgb.fill(255),
                FaultKind::Noise => {
                    let mut rng = StdRng::seed_from_u64(self.seed ^ (index as u64).wrapping_mul(0x9e37_79b9));
                    frame.rgb.iter_mut().for_each(|v| *v = rng.random());
                }
                FaultKind::Frozen => frozen = true,
                FaultKind::Cover => cover(
                    &mut frame,
                    self.seed ^ (fault.start as u64).wrapping_mul(0x85eb_ca6b),
                    self.seed ^ (index as u64).wrapping_mul(0xc2b2_ae35),
                ),
                FaultKind::Spin => {}
            }
        }
        if frozen {
            if let Some(previous) = &self.previous {
                frame.rgb.clone_from(&previous.rgb);
                frame.inverse_range.clone_from(&previous.inverse_range);
            }
        } else {
            self.previous = Some(if turn == 0.0 { clean } else { frame.clone() });
        }
        Some(frame)
    }
}

/// Paints `frame` with a card of coloured blocks, each an eighth of the image height across, the same for
/// every frame of one `seed`, under the sensor noise of a real camera (±`COVER_NOISE` levels, drawn from
/// `noise_seed`): a card held over the lens is one picture, but never the same frame twice.
fn cover(frame: &mut Frame, seed: u64, noise_seed: u64) {
    let (w, h) = (frame.width, frame.height);
    let block = (h / 8).max(1);
    let (columns, rows) = (w.div_ceil(block), h.div_ceil(block));
    let mut rng = StdRng::seed_from_u64(seed);
    let colours: Vec<[u8; 3]> = (0..columns * rows).map(|_| rng.random()).collect();
    if frame.rgb.len() != 3 * w * h {
        return;
    }
    let mut noise = StdRng::seed_from_u64(noise_seed);
    for (y, row) in frame.rgb.chunks_exact_mut(3 * w).enumerate() {
        for (x, pixel) in row.chunks_exact_mut(3).enumerate() {
            let colour = colours[(y / block) * columns + x / block];
            for (v, c) in pixel.iter_mut().zip(colour) {
                let n: i16 = noise.random_range(-COVER_NOISE..=COVER_NOISE);
                *v = (i16::from(c) + n).clamp(0, 255) as u8;
            }
        }
    }
}

/// Amplitude of the sensor noise on a cover, 8-bit levels.
const COVER_NOISE: i16 = 2;

/// Turns `frame` by `angle` radians about the camera's vertical axis: its columns shift by the nearest whole
/// number of pixels, and its pose by the angle those columns span exactly.
fn spin(frame: &mut Frame, angle: f64) {
    let (w, h) = (frame.width, frame.height);
    if w == 0 || h == 0 {
        return;
    }
    let shift = ((angle / std::f64::consts::TAU) * w as f64).round() as usize % w;
    if shift == 0 {
        return;
    }
    // Column u of the turned camera sees what column u + shift of the original saw: its longitude is smaller
    // by 2π·shift/W, which the rotation cam_from_cam' = R_y(2π·shift/W) gives (x = f_x·atan2(X, Z) + c_x).
    if frame.rgb.len() == 3 * w * h {
        for row in frame.rgb.chunks_exact_mut(3 * w) {
            row.rotate_left(3 * shift);
        }
    }
    if frame.inverse_range.len() == w * h {
        for row in frame.inverse_range.chunks_exact_mut(w) {
            row.rotate_left(shift);
        }
    }
    let exact = std::f64::consts::TAU * shift as f64 / w as f64;
    let turn = Se3::new(
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), exact),
        Vector3::zeros(),
    );
    frame.world_from_cam = frame.world_from_cam * turn;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Motion, MotionKind, ProceduralMotion, RenderSettings, Renderer, Scene, SceneKind};

    fn parse(text: &str) -> Result<Fault, FaultError> {
        text.parse()
    }

    #[test]
    fn faults_read_back_and_bad_ones_are_named() {
        for text in [
            "black:30:15",
            "saturated:0:1",
            "drop:5:3",
            "spin:10:3",
            "noise:2:4",
            "frozen:7:6",
            "cover:9:12",
        ] {
            assert_eq!(parse(text).unwrap().to_string(), text);
        }
        assert_eq!(
            parse(" Black: 3 :2").unwrap(),
            Fault {
                kind: FaultKind::Black,
                start: 3,
                frames: 2
            }
        );
        for (text, needle) in [
            ("black:30", "not three fields"),
            ("black:1:2:3", "not three fields"),
            ("purple:1:2", "unknown kind"),
            ("black:-1:2", "START"),
            ("black:1:0", "FRAMES"),
            ("black:1:many", "FRAMES"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(
                e.contains(needle) && e.contains(text) && e.contains("KIND:START:FRAMES"),
                "{e}"
            );
        }
    }

    fn renderer() -> (Renderer, Scene, ProceduralMotion) {
        let renderer = Renderer::new(RenderSettings {
            width: 128,
            height: 64,
            ..RenderSettings::default()
        })
        .unwrap();
        let scene = Scene::new(SceneKind::Room, 4);
        let motion = ProceduralMotion::new(&scene, MotionKind::Easy, 4);
        (renderer, scene, motion)
    }

    #[test]
    fn each_kind_changes_only_its_frames() {
        let (renderer, scene, motion) = renderer();
        let clean: Vec<Frame> = (0..8)
            .map(|i| renderer.render_frame(&scene, &motion, i))
            .collect();
        let faults = vec![
            parse("black:1:1").unwrap(),
            parse("saturated:2:1").unwrap(),
            parse("drop:3:1").unwrap(),
            parse("noise:4:1").unwrap(),
            parse("frozen:5:2").unwrap(),
        ];
        let mut injector = Injector::new(faults, 9);
        let out: Vec<Option<Frame>> = clean
            .iter()
            .enumerate()
            .map(|(i, f)| injector.apply(i, f.clone()))
            .collect();
        assert_eq!(out[0].as_ref(), Some(&clean[0]));
        assert!(out[1].as_ref().unwrap().rgb.iter().all(|&v| v == 0));
        assert!(out[2].as_ref().unwrap().rgb.iter().all(|&v| v == 255));
        assert!(out[3].is_none());
        let noise = &out[4].as_ref().unwrap().rgb;
        let mean = noise.iter().map(|&v| f64::from(v)).sum::<f64>() / noise.len() as f64;
        assert!((mean - 127.5).abs() < 3.0, "noise mean {mean}");
        // Frames 5 and 6 repeat frame 4's picture as rendered (the last unfrozen frame), with their own poses.
        for i in [5, 6] {
            let f = out[i].as_ref().unwrap();
            assert_eq!(f.rgb, clean[4].rgb, "frame {i}");
            assert_eq!(f.world_from_cam, clean[i].world_from_cam);
            assert_ne!(f.rgb, clean[i].rgb);
        }
        assert_eq!(out[7].as_ref(), Some(&clean[7]));
        // A cover is the same textured card in each of its frames, under sensor noise of at most 2 levels
        // that differs from frame to frame, with the frames' own poses.
        let mut injector_cover = Injector::new(vec![parse("cover:2:2").unwrap()], 9);
        let covered: Vec<Frame> = (0..4)
            .map(|i| injector_cover.apply(i, clean[i].clone()).unwrap())
            .collect();
        assert_ne!(covered[2].rgb, covered[3].rgb);
        let most = covered[2]
            .rgb
            .iter()
            .zip(&covered[3].rgb)
            .map(|(a, b)| a.abs_diff(*b))
            .max();
        assert!(most.is_some_and(|d| d <= 2 * COVER_NOISE as u8), "{most:?}");
        assert_ne!(covered[2].rgb, clean[2].rgb);
        assert_eq!(covered[3].world_from_cam, clean[3].world_from_cam);
        assert_eq!((&covered[1], &covered[0]), (&clean[1], &clean[0]));
        let card = &covered[2].rgb;
        let distinct: std::collections::HashSet<&[u8]> = card.chunks_exact(3).collect();
        assert!(distinct.len() > 50, "{} colours", distinct.len());
        // The same seed gives the same noise.
        let again = Injector::new(injector.faults().to_vec(), 9)
            .apply(4, clean[4].clone())
            .unwrap();
        assert_eq!(&again.rgb, noise);
    }

    /// A motion that holds one pose.
    struct Still(Se3);

    impl Motion for Still {
        fn world_from_cam(&self, _time: f64) -> Se3 {
            self.0
        }
    }

    #[test]
    fn a_spun_frame_is_what_the_turned_camera_sees() {
        let (renderer, scene, motion) = renderer();
        let mut injector = Injector::new(vec![parse("spin:2:3").unwrap()], 0);
        for i in 0..7 {
            let clean = renderer.render_frame(&scene, &motion, i);
            let spun = injector.apply(i, clean.clone()).unwrap();
            let turned = (clean.world_from_cam.inverse() * spun.world_from_cam).log();
            // Frames 2, 3, 4 turn by 60°, 120°, 180° (whole columns of 128: 21, 43, 64), then stay at 180°.
            let columns = [0, 0, 21, 43, 64, 64, 64][i];
            let expected = std::f64::consts::TAU * f64::from(columns) / 128.0;
            assert!(turned.fixed_rows::<3>(0).norm() < 1e-12);
            // The angle about y, modulo a full turn (180° may come back as −180°).
            let off = (turned[4] - expected).rem_euclid(std::f64::consts::TAU);
            assert!(
                off.min(std::f64::consts::TAU - off) < 1e-9,
                "frame {i}: {turned:?}"
            );
            if columns == 0 {
                assert_eq!(spun, clean);
                continue;
            }
            // Rendering at the turned pose gives the shifted picture, up to the renderer's own supersampling.
            let direct = renderer.render_frame(&scene, &Still(spun.world_from_cam), 0);
            let diff = direct
                .rgb
                .iter()
                .zip(&spun.rgb)
                .map(|(&a, &b)| f64::from(a.abs_diff(b)))
                .sum::<f64>()
                / direct.rgb.len() as f64;
            let unshifted = direct
                .rgb
                .iter()
                .zip(&clean.rgb)
                .map(|(&a, &b)| f64::from(a.abs_diff(b)))
                .sum::<f64>()
                / direct.rgb.len() as f64;
            assert!(
                diff < 0.1 * unshifted && diff < 2.0,
                "frame {i}: {diff} against {unshifted} unshifted"
            );
        }
    }
}
