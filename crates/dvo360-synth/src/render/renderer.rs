//! The renderer: settings checked once, bearing tables, and per frame the poses it is traced at.

use dvo360_core::camera::Intrinsics;
use dvo360_core::lie::Se3;
use dvo360_core::synthetic::rng;
use dvo360_core::{Error, Result};
use rand::RngExt;

use super::cull::{TILE, TileLists};
use super::geometry::to_f32;
use super::motion::Motion;
use super::raycast::{Bearings, Pass, resolved, sampled};
use super::scene::Scene;
use super::{Exposure, RenderSettings};

/// A rendered frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Time of the frame, seconds.
    pub time: f64,
    /// The ground-truth pose `world_from_cam` at `time` (the centre of the shutter under motion blur).
    pub world_from_cam: Se3,
    /// Exposure gain applied to the frame.
    pub gain: f64,
    /// 8-bit RGB, row-major from the top row, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// `1/range` (1/m) of the first hit along each pixel-centre bearing at `world_from_cam`; 0 for sky.
    pub inverse_range: Vec<f32>,
}

/// Renders frames of any scene and motion with fixed settings.
#[derive(Clone, Debug)]
pub struct Renderer {
    settings: RenderSettings,
    intrinsics: Intrinsics,
    /// Bearings at the pixel centre (offset 0) and at each supersampling offset (1, 2, …).
    bearings: Bearings,
    /// `(amplitude, angular frequency, phase)` of the log-gain waves.
    exposure: Vec<[f64; 3]>,
}

impl Renderer {
    /// A renderer for `settings`: the size must be 2:1 with both sides multiples of 16.
    pub fn new(settings: RenderSettings) -> Result<Self> {
        let (w, h) = (settings.width, settings.height);
        if w == 0 || h == 0 || w != 2 * h || w % TILE != 0 || h % TILE != 0 {
            return Err(Error::InvalidImageSize {
                width: w,
                height: h,
                expected: "width = 2 × height, both non-zero multiples of 16",
            });
        }
        if !(settings.fps.is_finite() && settings.fps > 0.0) {
            return Err(Error::InvalidSetting {
                what: "fps",
                value: settings.fps,
                expected: "a positive frame rate",
            });
        }
        if let Some(blur) = settings.motion_blur {
            if blur.samples == 0 {
                return Err(Error::InvalidSetting {
                    what: "motion blur samples",
                    value: 0.0,
                    expected: "at least 1",
                });
            }
            if !(0.0..=1.0).contains(&blur.shutter) {
                return Err(Error::InvalidSetting {
                    what: "motion blur shutter",
                    value: blur.shutter,
                    expected: "a fraction of the frame interval in [0, 1]",
                });
            }
        }
        settings.effects.check()?;
        let exposure = match settings.exposure {
            Some(e) => exposure_waves(&e, settings.seed)?,
            None => Vec::new(),
        };
        let intrinsics = Intrinsics::equirect(h, w);
        let mut offsets = vec![[0.0, 0.0]];
        offsets.extend_from_slice(settings.supersampling.offsets());
        let mut bearings = Bearings {
            width: w,
            height: h,
            longitude: Vec::with_capacity(offsets.len() * w),
            latitude: Vec::with_capacity(offsets.len() * h),
        };
        for &[ox, oy] in &offsets {
            // Longitude depends on x only and latitude on y only, so `Intrinsics::pixel_to_bearing` of the
            // sample point, `(cos φ sin λ, −sin φ, cos φ cos λ)`, factors into a column and a row table.
            for x in 0..w {
                let (lon, _) = intrinsics.pixel_to_angles(x as f64 + 0.5 + ox, 0.0);
                let (s, c) = lon.sin_cos();
                bearings.longitude.push([s as f32, c as f32]);
            }
            for y in 0..h {
                let (_, lat) = intrinsics.pixel_to_angles(0.0, y as f64 + 0.5 + oy);
                let (s, c) = lat.sin_cos();
                bearings.latitude.push([s as f32, c as f32]);
            }
        }
        Ok(Self {
            settings,
            intrinsics,
            bearings,
            exposure,
        })
    }

    /// The settings.
    #[must_use]
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }

    /// Image-level intrinsics, `Intrinsics::equirect(height, width)`.
    #[must_use]
    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// Time of frame `index`, seconds.
    #[must_use]
    pub fn time(&self, index: usize) -> f64 {
        index as f64 / self.settings.fps
    }

    /// Exposure gain at `time` (1 without exposure drift).
    #[must_use]
    pub fn gain(&self, time: f64) -> f64 {
        self.exposure
            .iter()
            .map(|[a, omega, phase]| a * (omega * time + phase).sin())
            .sum::<f64>()
            .exp()
    }

    /// Frame `index` of `motion` through `scene`, with the settings' exposure drift, motion blur and camera
    /// effects.
    #[must_use]
    pub fn render_frame(&self, scene: &Scene, motion: &dyn Motion, index: usize) -> Frame {
        let time = self.time(index);
        let pose = motion.world_from_cam(time);
        let gain = self.gain(time);
        let Some(blur) = self.settings.motion_blur else {
            let mut frame = self.render_at(scene, &pose, time, gain);
            self.finish(&mut frame, index);
            return frame;
        };
        let offsets = self.colour_offsets();
        let n = blur.samples;
        let span = blur.shutter / self.settings.fps;
        let mut passes: Vec<Pass> = (0..n)
            .map(|j| {
                // The middle sub-frame of an odd count is the frame's own pose, which gives the range.
                let middle = n % 2 == 1 && 2 * j + 1 == n;
                let at = if middle {
                    pose
                } else {
                    motion.world_from_cam(time + ((j as f64 + 0.5) / n as f64 - 0.5) * span)
                };
                self.pass(scene, &at, vec![offsets[j % offsets.len()]], middle)
            })
            .collect();
        if n % 2 == 0 {
            passes.push(self.pass(scene, &pose, Vec::new(), true));
        }
        let (rgb, inverse_range) = sampled(&self.bearings, scene, &passes, gain as f32);
        let mut frame = self.frame(time, pose, gain, rgb, inverse_range);
        self.finish(&mut frame, index);
        frame
    }

    /// The camera effects of the settings over frame `index`.
    fn finish(&self, frame: &mut Frame, index: usize) {
        let size = (frame.width, frame.height);
        self.settings.effects.apply(
            &mut frame.rgb,
            &mut frame.inverse_range,
            size,
            self.settings.seed,
            index,
        );
    }

    /// One frame at `world_from_cam`, without exposure drift, motion blur or camera effects (gain 1, time 0).
    #[must_use]
    pub fn render_pose(&self, scene: &Scene, world_from_cam: &Se3) -> Frame {
        self.render_at(scene, world_from_cam, 0.0, 1.0)
    }

    fn render_at(&self, scene: &Scene, pose: &Se3, time: f64, gain: f64) -> Frame {
        let pass = self.pass(scene, pose, self.colour_offsets(), true);
        let adaptive = self.settings.adaptive;
        let (rgb, inverse_range) = resolved(&self.bearings, scene, &pass, adaptive, gain as f32);
        self.frame(time, *pose, gain, rgb, inverse_range)
    }

    fn frame(&self, time: f64, pose: Se3, gain: f64, rgb: Vec<u8>, inverse_range: Vec<f32>) -> Frame {
        Frame {
            width: self.settings.width,
            height: self.settings.height,
            time,
            world_from_cam: pose,
            gain,
            rgb,
            inverse_range,
        }
    }

    /// Bearing-table indices of the supersampling offsets.
    fn colour_offsets(&self) -> Vec<usize> {
        (1..=self.settings.supersampling.offsets().len()).collect()
    }

    fn pass(&self, scene: &Scene, world_from_cam: &Se3, colour_offsets: Vec<usize>, depth: bool) -> Pass {
        let rotation = world_from_cam.rotation_matrix();
        let origin = world_from_cam.translation;
        let size = (self.settings.width, self.settings.height);
        Pass {
            origin: origin.map(|v| v as f32),
            rotation: to_f32(&rotation),
            colour_offsets,
            depth,
            tiles: TileLists::build(scene, &self.intrinsics, size, &origin, &rotation.transpose()),
        }
    }
}

/// Three waves with periods spread over `[min_period, max_period]` and amplitudes summing to `max_log_gain`.
fn exposure_waves(e: &Exposure, seed: u64) -> Result<Vec<[f64; 3]>> {
    let valid = e.max_log_gain.is_finite()
        && e.max_log_gain >= 0.0
        && e.min_period.is_finite()
        && e.min_period > 0.0
        && e.max_period.is_finite()
        && e.max_period >= e.min_period;
    if !valid {
        return Err(Error::InvalidSetting {
            what: "exposure",
            value: e.max_log_gain,
            expected: "max_log_gain ≥ 0 and 0 < min_period ≤ max_period, all finite",
        });
    }
    let mut rng = rng(seed ^ 0xe000_5e00);
    let weights = [0.5, 0.3, 0.2];
    Ok(weights
        .iter()
        .map(|w| {
            let period = rng.random_range(e.min_period..=e.max_period);
            [
                w * e.max_log_gain,
                std::f64::consts::TAU / period,
                rng.random_range(0.0..std::f64::consts::TAU),
            ]
        })
        .collect())
}
