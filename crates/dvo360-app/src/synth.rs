//! Rendered sequences as both front ends make them (`dvo360 synth`, `dvo360_rs.synth.render`): the scene,
//! the motion, the renderer's settings and camera effects from one set of options, and the compression a
//! frame goes through before it is handed on.

use std::io::Cursor;

use dvo360_core::Result as CoreResult;
use dvo360_synth::render::{
    Effects, Exposure, Frame, MotionBlur, MotionKind, Nadir, Noise, ProceduralMotion, RenderSettings,
    Renderer, Scene, SceneKind, Seam,
};
use image::ImageEncoder;
use image::codecs::jpeg::JpegEncoder;

/// How the exposure gain changes from frame to frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ExposureMode {
    /// Gain 1 throughout.
    #[default]
    Fixed,
    /// A slow drift ([`Exposure::default`]).
    Drift,
    /// Auto-exposure swings ([`Exposure::swings`]).
    Swings,
}

/// Everything that decides a procedural sequence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthOptions {
    /// The scene.
    pub scene: SceneKind,
    /// The motion through it.
    pub motion: MotionKind,
    /// Image width and height, pixels.
    pub size: (usize, usize),
    /// Frames per second.
    pub fps: f64,
    /// Seed of the scene, the motion, the exposure and the effects.
    pub seed: u64,
    /// Exposure changes.
    pub exposure: ExposureMode,
    /// Motion blur over half the frame interval.
    pub blur: bool,
    /// Camera effects over each frame.
    pub effects: Effects,
    /// JPEG quality (1–100) every frame is compressed at and decoded from; `None` keeps the frames exact.
    pub jpeg: Option<u8>,
    /// Seconds the camera stands still at the start.
    pub static_start: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            scene: SceneKind::Room,
            motion: MotionKind::Easy,
            size: (512, 256),
            fps: 30.0,
            seed: 0,
            exposure: ExposureMode::Fixed,
            blur: false,
            effects: Effects::default(),
            jpeg: None,
            static_start: 0.0,
        }
    }
}

/// The effects of a consumer 360° camera on a holder: sensor noise, vignetting, a visible seam and the
/// holder at the nadir (what `--camera-effects` turns on, with auto-exposure swings and JPEG at 85).
#[must_use]
pub fn camera_effects() -> Effects {
    Effects {
        noise: Some(Noise::default()),
        vignetting: Some(0.3),
        seam: Some(Seam::default()),
        nadir: Some(Nadir::default()),
    }
}

/// JPEG quality of `--camera-effects`.
pub const CAMERA_JPEG_QUALITY: u8 = 85;

/// The camera-effect switches both front ends take (`dvo360 synth --noise …`, `render(noise=…)`);
/// `camera_effects` turns on the [`camera_effects`] bundle, auto-exposure swings and JPEG at
/// [`CAMERA_JPEG_QUALITY`], and any switch given on its own overrides its part of the bundle.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EffectSwitches {
    /// A slow exposure drift.
    pub exposure: bool,
    /// Auto-exposure swings.
    pub auto_exposure: bool,
    /// Read noise, 8-bit levels.
    pub noise: Option<f64>,
    /// Vignetting strength, 0–1.
    pub vignetting: Option<f64>,
    /// The stitching seam.
    pub seam: bool,
    /// Angular radius of the holder at the nadir, degrees.
    pub nadir: Option<f64>,
    /// JPEG quality, 1–100.
    pub jpeg: Option<u8>,
    /// The whole consumer-camera bundle.
    pub camera_effects: bool,
}

impl EffectSwitches {
    /// The exposure mode: the drift if asked for, else swings with `auto_exposure` or the bundle.
    #[must_use]
    pub fn exposure(&self) -> ExposureMode {
        if self.exposure {
            ExposureMode::Drift
        } else if self.auto_exposure || self.camera_effects {
            ExposureMode::Swings
        } else {
            ExposureMode::Fixed
        }
    }

    /// The renderer's effects.
    #[must_use]
    pub fn effects(&self) -> Effects {
        let bundle = if self.camera_effects {
            camera_effects()
        } else {
            Effects::default()
        };
        Effects {
            noise: self
                .noise
                .map(|read| Noise {
                    read,
                    ..Noise::default()
                })
                .or(bundle.noise),
            vignetting: self.vignetting.or(bundle.vignetting),
            seam: self.seam.then(Seam::default).or(bundle.seam),
            nadir: self
                .nadir
                .map(|radius_deg| Nadir {
                    radius_deg,
                    ..Nadir::default()
                })
                .or(bundle.nadir),
        }
    }

    /// The JPEG quality frames go through, if any.
    #[must_use]
    pub fn jpeg(&self) -> Option<u8> {
        self.jpeg.or(self.camera_effects.then_some(CAMERA_JPEG_QUALITY))
    }
}

impl SynthOptions {
    /// The renderer for these options (checks the size, the frame rate and the effects).
    pub fn renderer(&self) -> CoreResult<Renderer> {
        let exposure = match self.exposure {
            ExposureMode::Fixed => None,
            ExposureMode::Drift => Some(Exposure::default()),
            ExposureMode::Swings => Some(Exposure::swings()),
        };
        Renderer::new(RenderSettings {
            width: self.size.0,
            height: self.size.1,
            fps: self.fps,
            exposure,
            motion_blur: self.blur.then(MotionBlur::default),
            effects: self.effects,
            seed: self.seed,
            ..RenderSettings::default()
        })
    }

    /// The scene.
    #[must_use]
    pub fn build_scene(&self) -> Scene {
        Scene::new(self.scene, self.seed)
    }

    /// The motion through `scene`.
    #[must_use]
    pub fn build_motion(&self, scene: &Scene) -> ProceduralMotion {
        ProceduralMotion::new(scene, self.motion, self.seed).with_static_start(self.static_start)
    }

    /// Compresses and decodes `frame`'s pixels at the options' JPEG quality (nothing without one).
    pub fn compress(&self, frame: &mut Frame) -> Result<(), String> {
        let Some(quality) = self.jpeg else {
            return Ok(());
        };
        frame.rgb = jpeg_round_trip(&frame.rgb, frame.width, frame.height, quality)?;
        Ok(())
    }
}

/// RGB pixels after a JPEG encode at `quality` (1–100, clamped) and a decode: the blocking, ringing and
/// chroma subsampling of a compressed camera stream.
pub fn jpeg_round_trip(rgb: &[u8], width: usize, height: usize, quality: u8) -> Result<Vec<u8>, String> {
    let mut encoded = Vec::new();
    let (w, h) = (width as u32, height as u32);
    JpegEncoder::new_with_quality(&mut encoded, quality.clamp(1, 100))
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| format!("cannot encode a {width}x{height} frame as JPEG: {e}"))?;
    let decoded = image::load(Cursor::new(encoded), image::ImageFormat::Jpeg)
        .map_err(|e| format!("cannot decode the JPEG of a {width}x{height} frame: {e}"))?;
    Ok(decoded.into_rgb8().into_raw())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dvo360_synth::render::Motion;

    #[test]
    fn jpeg_changes_pixels_a_little_and_keeps_the_size() {
        let options = SynthOptions {
            size: (128, 64),
            jpeg: Some(60),
            ..SynthOptions::default()
        };
        let renderer = options.renderer().unwrap();
        let scene = options.build_scene();
        let motion = options.build_motion(&scene);
        let clean = renderer.render_frame(&scene, &motion, 2);
        let mut compressed = clean.clone();
        options.compress(&mut compressed).unwrap();
        assert_eq!(compressed.rgb.len(), clean.rgb.len());
        let diff: f64 = clean
            .rgb
            .iter()
            .zip(&compressed.rgb)
            .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
            .sum::<f64>()
            / clean.rgb.len() as f64;
        // Quality 60 on a textured frame: visible but small errors (mean absolute 1–20 levels).
        assert!((1.0..20.0).contains(&diff), "mean absolute change {diff}");
        assert_eq!(compressed.inverse_range, clean.inverse_range);
    }

    #[test]
    fn switches_fill_in_the_bundle_and_override_it() {
        let none = EffectSwitches::default();
        assert_eq!(
            (none.exposure(), none.effects(), none.jpeg()),
            (ExposureMode::Fixed, Effects::default(), None)
        );
        let all = EffectSwitches {
            camera_effects: true,
            noise: Some(5.0),
            jpeg: Some(40),
            ..EffectSwitches::default()
        };
        assert_eq!(all.exposure(), ExposureMode::Swings);
        assert_eq!(all.jpeg(), Some(40));
        let effects = all.effects();
        assert_eq!(effects.noise.map(|n| n.read), Some(5.0));
        assert_eq!(
            (effects.seam, effects.nadir, effects.vignetting),
            (camera_effects().seam, camera_effects().nadir, Some(0.3))
        );
        let drift = EffectSwitches {
            exposure: true,
            camera_effects: true,
            ..EffectSwitches::default()
        };
        assert_eq!(drift.exposure(), ExposureMode::Drift);
    }

    #[test]
    fn options_build_what_they_name() {
        let options = SynthOptions {
            scene: SceneKind::Driving,
            motion: MotionKind::Car,
            static_start: 1.5,
            exposure: ExposureMode::Swings,
            effects: camera_effects(),
            seed: 4,
            ..SynthOptions::default()
        };
        let scene = options.build_scene();
        assert_eq!(scene.kind(), Some(SceneKind::Driving));
        let motion = options.build_motion(&scene);
        assert_eq!(motion.kind(), MotionKind::Car);
        assert_eq!(
            motion.world_from_cam(0.0).translation,
            motion.world_from_cam(1.4).translation
        );
        let renderer = options.renderer().unwrap();
        assert_eq!(renderer.settings().exposure, Some(Exposure::swings()));
        assert_eq!(renderer.settings().effects, camera_effects());
        let bad = SynthOptions {
            size: (100, 50),
            ..SynthOptions::default()
        };
        assert!(bad.renderer().is_err());
    }
}
