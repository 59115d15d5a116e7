//! Camera effects laid over a rendered frame, as a dual-lens 360° camera and its mount add them: vignetting
//! towards the edge of each lens, the stitching seam between the two lenses, the camera's holder (a pole, a
//! helmet, a car roof) at the nadir, and sensor noise. Compression (JPEG, H.264) is applied where frames are
//! encoded, outside the renderer.
//!
//! The lenses look along the camera's `±z` axis, so the seams lie at longitudes ±90°. The effects are
//! applied in that order, after the exposure gain; each draws from the sequence's seed and, for the noise,
//! the frame's index, so frames stay deterministic.

use std::f64::consts::FRAC_PI_2;

use dvo360_core::synthetic::rng;
use rand::RngExt;

use super::texture::value_noise;

/// Sensor noise in 8-bit levels: `σ² = read² + shot · level`, Gaussian, independent per channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    /// Standard deviation of the read noise, levels.
    pub read: f64,
    /// Variance of the shot noise per level of signal.
    pub shot: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Self {
            read: 2.0,
            shot: 0.05,
        }
    }
}

/// The stitching seam between the two lenses: the rear lens's gain differs, and within a band around the
/// seam the two lenses' images are blended with a misregistration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Seam {
    /// Gain of the rear lens relative to the front one, minus 1 (0.08: 8 % brighter).
    pub mismatch: f64,
    /// Half-width of the blending band, degrees on the sphere.
    pub band_deg: f64,
    /// Misregistration across the band, pixels along the row.
    pub shift_px: usize,
}

impl Default for Seam {
    fn default() -> Self {
        Self {
            mismatch: 0.08,
            band_deg: 3.0,
            shift_px: 2,
        }
    }
}

/// The camera's holder at the nadir: a dark textured blob, fixed in the image, that moves with the camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nadir {
    /// Angular radius of the blob around the nadir, degrees (its edge varies by ±15 %).
    pub radius_deg: f64,
    /// Distance from the camera to the holder, metres: its inverse range in the frame's map.
    pub range: f64,
}

impl Default for Nadir {
    fn default() -> Self {
        Self {
            radius_deg: 25.0,
            range: 0.4,
        }
    }
}

/// Which camera effects a renderer applies; the default applies none.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Effects {
    /// Sensor noise.
    pub noise: Option<Noise>,
    /// Brightness falls by this fraction from each lens's centre to its edge (90° off its axis).
    pub vignetting: Option<f64>,
    /// The stitching seam.
    pub seam: Option<Seam>,
    /// The holder at the nadir.
    pub nadir: Option<Nadir>,
}

impl Effects {
    /// Whether no effect is on.
    #[must_use]
    pub fn is_none(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every value, naming the first bad one.
    pub(crate) fn check(&self) -> dvo360_core::Result<()> {
        let bad = |what: &'static str, value: f64, expected: &'static str| {
            Err(dvo360_core::Error::InvalidSetting {
                what,
                value,
                expected,
            })
        };
        if let Some(n) = self.noise
            && !(n.read.is_finite() && n.read >= 0.0 && n.shot.is_finite() && n.shot >= 0.0)
        {
            return bad("noise", n.read, "read ≥ 0 and shot ≥ 0, finite");
        }
        if let Some(v) = self.vignetting
            && !(0.0..=1.0).contains(&v)
        {
            return bad("vignetting", v, "a fraction in [0, 1]");
        }
        if let Some(s) = self.seam
            && !(s.mismatch.is_finite() && s.mismatch > -1.0 && s.band_deg.is_finite() && s.band_deg > 0.0)
        {
            return bad("seam", s.mismatch, "mismatch > -1 and a positive band");
        }
        if let Some(n) = self.nadir
            && !(n.radius_deg > 0.0 && n.radius_deg < 90.0 && n.range.is_finite() && n.range > 0.0)
        {
            return bad(
                "nadir",
                n.radius_deg,
                "a radius in (0°, 90°) and a positive range",
            );
        }
        Ok(())
    }

    /// Applies the effects to an RGB frame and its inverse-range map (`width × height`, row-major), frame
    /// `index` of a sequence drawn from `seed`.
    pub(crate) fn apply(
        &self,
        rgb: &mut [u8],
        inverse_range: &mut [f32],
        size: (usize, usize),
        seed: u64,
        index: usize,
    ) {
        if self.is_none() {
            return;
        }
        let (w, h) = size;
        let mut image: Vec<f64> = rgb.iter().map(|&v| f64::from(v)).collect();
        // Longitude λ ∈ [−π, π) of column x and latitude φ of row y, at the pixel centre.
        let lon = |x: usize| (x as f64 + 0.5) / w as f64 * std::f64::consts::TAU - std::f64::consts::PI;
        let lat = |y: usize| FRAC_PI_2 - (y as f64 + 0.5) / h as f64 * std::f64::consts::PI;
        if self.vignetting.is_some() || self.seam.is_some() {
            let source = image.clone();
            for y in 0..h {
                let cos_lat = lat(y).cos();
                for x in 0..w {
                    // The bearing's z component: cos of the angle from the front lens's axis.
                    let bz = cos_lat * lon(x).cos();
                    let mut gain = 1.0;
                    if let Some(v) = self.vignetting {
                        let off_axis = bz.abs().clamp(0.0, 1.0).acos() / FRAC_PI_2;
                        gain *= 1.0 - v * off_axis.powi(3);
                    }
                    let pixel = 3 * (y * w + x);
                    if let Some(s) = self.seam {
                        // Signed angular distance from the seam's great circle (z = 0), front lens positive.
                        let band = s.band_deg.to_radians();
                        let d = (bz.clamp(-1.0, 1.0).asin() / band).clamp(-1.0, 1.0);
                        gain *= 1.0 + s.mismatch * 0.5 * (1.0 - d);
                        let ghost = 0.5 * (1.0 - d.abs());
                        if ghost > 0.0 && s.shift_px > 0 {
                            let other = 3 * (y * w + (x + s.shift_px) % w);
                            for c in 0..3 {
                                image[pixel + c] =
                                    (1.0 - ghost) * source[pixel + c] + ghost * source[other + c];
                            }
                        }
                    }
                    for c in 0..3 {
                        image[pixel + c] *= gain;
                    }
                }
            }
        }
        if let Some(n) = self.nadir {
            // The holder's look is fixed for the sequence: value noise over the sphere near the nadir.
            let texture_seed = (seed ^ 0x0a0d_1e00) as u32;
            let radius = n.radius_deg.to_radians();
            for y in 0..h {
                let from_nadir = lat(y) + FRAC_PI_2;
                if from_nadir > 1.15 * radius {
                    continue;
                }
                for x in 0..w {
                    let (sl, cl) = lon(x).sin_cos();
                    let edge = radius
                        * (1.0
                            + 0.3
                                * (f64::from(value_noise(
                                    (3.0 * sl + 5.0) as f32,
                                    (3.0 * cl + 5.0) as f32,
                                    texture_seed,
                                )) - 0.5));
                    if from_nadir > edge {
                        continue;
                    }
                    // Texture coordinates on the holder, as the disc around the nadir seen from above.
                    let (u, v) = (from_nadir * sl * 20.0, from_nadir * cl * 20.0);
                    let shade = 25.0 + 50.0 * f64::from(value_noise(u as f32, v as f32, texture_seed ^ 0x55));
                    let pixel = 3 * (y * w + x);
                    for c in 0..3 {
                        image[pixel + c] = shade * (1.0 + 0.05 * c as f64);
                    }
                    inverse_range[y * w + x] = (1.0 / n.range) as f32;
                }
            }
        }
        if let Some(n) = self.noise {
            let mut rng = rng(seed ^ 0x0015_e000 ^ (index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
            for v in &mut image {
                let sigma = (n.read * n.read + n.shot * v.max(0.0)).sqrt();
                *v += sigma * gaussian(&mut rng);
            }
        }
        for (out, v) in rgb.iter_mut().zip(image) {
            *out = v.round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// A standard normal draw (Box–Muller).
fn gaussian(rng: &mut impl RngExt) -> f64 {
    let u: f64 = rng.random_range(f64::EPSILON..1.0);
    let v: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    (-2.0 * u.ln()).sqrt() * v.cos()
}
