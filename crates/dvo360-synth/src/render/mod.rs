//! Synthetic 360° sequences with exact ground truth: equirectangular RGB frames ray-cast from procedurally
//! textured scenes, with a per-pixel inverse-range map and the camera poses.
//!
//! - Scenes ([`Scene`], [`SceneKind`]): a furnished room, a street of façades with cars, a forest of trunks;
//!   analytic primitives (planes, axis-aligned boxes, vertical cylinders, spheres), procedural textures (value
//!   noise at several scales, bricks, stripes, dots, tiles, blobs, mixed per surface), all drawn from a seed.
//! - Motions ([`Motion`]): [`ProceduralMotion`] walks a scene's loop ([`MotionKind::Easy`] or
//!   [`MotionKind::Hard`]); [`SampledMotion`] interpolates given poses.
//! - [`Renderer`]: frames at `time = index / fps`, supersampled, optionally with a drifting exposure gain and
//!   motion blur, rows in parallel and bit-identical for any number of threads; then camera effects
//!   ([`Effects`]: vignetting, the stitching seam, the holder at the nadir, sensor noise).
//!
//! **Pixel convention.** Pixel `(x, y)` (column, row; `0 ≤ x < W`, `0 ≤ y < H`) shows what lies along the
//! bearing of its *centre* `(x + ½, y + ½)` under [`Intrinsics::equirect`]`(H, W)`, i.e.
//! [`Intrinsics::pixel_to_bearing`]`(x + ½, y + ½)` in the camera frame; supersamples are offsets from that
//! centre within the pixel. Hence a camera-frame point `X` with `p = `[`Intrinsics::project`]`(X)` appears in
//! pixel `(⌊p_x⌋ mod W, ⌊p_y⌋)`: in pixel *indices* its image is centred at `p − (½, ½)`.
//! The inverse-range map holds `1/‖X‖` of the first surface hit along each pixel-centre bearing (camera frame,
//! `f32`), and 0 where the ray meets only sky.
//!
//! **World frame.** Axes as the camera's at identity: `x` right, `y` down, `z` forward; the ground is
//! `y = 0`, so heights above it are negative `y`. Poses are `world_from_cam`.
//!
//! [`Intrinsics::equirect`]: dvo360_core::camera::Intrinsics::equirect
//! [`Intrinsics::pixel_to_bearing`]: dvo360_core::camera::Intrinsics::pixel_to_bearing
//! [`Intrinsics::project`]: dvo360_core::camera::Intrinsics::project

mod cull;
mod effects;
mod geometry;
mod layouts;
mod motion;
mod raycast;
mod renderer;
mod scene;
mod texture;

#[cfg(test)]
mod tests;

pub use effects::{Effects, Nadir, Noise, Seam};
pub use motion::{Motion, MotionKind, ProceduralMotion, SampledMotion};
pub use renderer::{Frame, Renderer};
pub use scene::{Scene, SceneKind, WalkLoop};

/// Where each pixel is sampled for its colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Supersampling {
    /// One sample at the pixel centre.
    Off,
    /// Four samples on a regular 2×2 grid.
    Grid2x2,
    /// Four samples on a rotated grid (offsets `(±⅛, ±⅜)`), which resolves near-horizontal and
    /// near-vertical edges into more levels than the regular grid.
    #[default]
    RotatedGrid4,
}

impl Supersampling {
    /// Sample offsets from the pixel centre, in pixels.
    #[must_use]
    pub fn offsets(self) -> &'static [[f64; 2]] {
        match self {
            Self::Off => &[[0.0, 0.0]],
            Self::Grid2x2 => &[[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]],
            Self::RotatedGrid4 => &[[0.125, -0.375], [0.375, 0.125], [-0.125, 0.375], [-0.375, -0.125]],
        }
    }
}

/// A smooth drift of the exposure gain: `ln gain(t)` is a sum of three seeded sine waves, scaled so that
/// `|ln gain| ≤ max_log_gain`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exposure {
    /// Largest `|ln gain|` (0.4 lets the gain range over about 0.67–1.5).
    pub max_log_gain: f64,
    /// Shortest period of the drift, seconds.
    pub min_period: f64,
    /// Longest period of the drift, seconds.
    pub max_period: f64,
}

impl Exposure {
    /// Auto-exposure swings: the gain ranges over about 0.4–2.5 with periods of 0.4–2 s, as a camera's
    /// exposure control hunts between bright and dark views.
    #[must_use]
    pub fn swings() -> Self {
        Self {
            max_log_gain: 0.9,
            min_period: 0.4,
            max_period: 2.0,
        }
    }
}

impl Default for Exposure {
    fn default() -> Self {
        Self {
            max_log_gain: 0.4,
            min_period: 1.5,
            max_period: 6.0,
        }
    }
}

/// Motion blur: the average of images at poses spread over the open shutter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionBlur {
    /// Sub-frame poses averaged per frame; each contributes one supersample per pixel, cycling through the
    /// supersampling offsets.
    pub samples: usize,
    /// Open shutter as a fraction of the frame interval, centred on the frame's time.
    pub shutter: f64,
}

impl Default for MotionBlur {
    fn default() -> Self {
        Self {
            samples: 8,
            shutter: 0.5,
        }
    }
}

/// How frames are rendered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// Image width in pixels: twice the height, a multiple of 16.
    pub width: usize,
    /// Image height in pixels, a multiple of 16.
    pub height: usize,
    /// Anti-aliasing pattern.
    pub supersampling: Supersampling,
    /// Supersample only pixels on edges (where the 3×3 neighbourhood of pixel-centre rays meets more than one
    /// surface); `false` supersamples every pixel. Either way each surface a pixel sees is shaded once.
    pub adaptive: bool,
    /// Frames per second: frame `i` is rendered at time `i / fps`.
    pub fps: f64,
    /// Exposure drift; `None` keeps the gain at 1.
    pub exposure: Option<Exposure>,
    /// Motion blur; `None` renders each frame at its instant.
    pub motion_blur: Option<MotionBlur>,
    /// Camera effects over each frame (none by default).
    pub effects: Effects,
    /// Seed of the exposure drift and the camera effects (scenes and motions have their own).
    pub seed: u64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            width: 512,
            height: 256,
            supersampling: Supersampling::default(),
            adaptive: true,
            fps: 30.0,
            exposure: None,
            motion_blur: None,
            effects: Effects::default(),
            seed: 0,
        }
    }
}
