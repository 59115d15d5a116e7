//! Procedural textures: multi-scale value noise, bricks, stripes, dots, tiles and blobs, mixed per surface.
//!
//! Every pattern is band-limited by the footprint of a sample on the surface (metres per sample): octaves and
//! edges finer than the footprint fade to their mean instead of aliasing, so supersampling only has to smooth
//! silhouettes and what is left of the patterns.

use rand::RngExt;

use super::geometry::V3;

/// Octaves of value noise at most: the grain (see [`GRAIN_FREQUENCY`]) carries the finer detail.
const MAX_OCTAVES: usize = 3;

/// Amplitude ratio of successive octaves: above the 1/2 of smooth "natural" noise, so that the fine octaves,
/// which give trackers their corners, carry weight.
const PERSISTENCE: f32 = 0.6;

/// Sum of the octave amplitudes, `½ (1 + p + p² + …)` over [`MAX_OCTAVES`] terms, which keeps [`fbm`] within
/// `[0, 1]`.
const AMPLITUDES: f32 = {
    let (mut sum, mut amplitude, mut octave) = (0.0, 0.5, 0);
    while octave < MAX_OCTAVES {
        sum += amplitude;
        amplitude *= PERSISTENCE;
        octave += 1;
    }
    sum
};

/// Range of the grain's frequency (1/m): periods of 3–8 cm, a few pixels at the distances of a room at
/// 512×256, so that surfaces show gradients between the features of their pattern.
const GRAIN_FREQUENCY: (f32, f32) = (12.0, 30.0);

/// Strength of the grain: the brightness factor is `1 + GRAIN · (grain − ½)`, grain (one octave of value
/// noise) in `[0, 1)`.
const GRAIN: f32 = 1.2;

/// An integer lattice hash (multiply–xorshift rounds on a mix of the cell and the seed): uniform bits.
#[inline]
fn hash(x: i32, y: i32, seed: u32) -> u32 {
    finish((x as u32).wrapping_mul(0x27d4_eb2d) ^ (y as u32).wrapping_mul(0x1656_67b1) ^ seed)
}

/// One multiply–xorshift round: textures read only the top 24 bits, which it mixes well enough.
#[inline]
fn finish(h: u32) -> u32 {
    let h = (h ^ (h >> 16)).wrapping_mul(0x7feb_352d);
    h ^ (h >> 15)
}

/// The hash as a number in `[0, 1)`.
#[inline]
fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// `floor` without the library call that `f32::floor` becomes on baseline x86-64 (no SSE4.1), exact for
/// `|x| < 2³¹`; beyond that texture coordinates are meaningless anyway.
#[inline]
pub(crate) fn floor(x: f32) -> f32 {
    let i = x as i32 as f32;
    if i > x { i - 1.0 } else { i }
}

#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

#[inline]
fn smoothstep(lo: f32, hi: f32, x: f32) -> f32 {
    let t = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Smooth value noise in `[0, 1)` on the unit lattice.
#[inline]
pub(crate) fn value_noise(u: f32, v: f32, seed: u32) -> f32 {
    let (fu, fv) = (floor(u), floor(v));
    let (iu, iv) = (fu as i32, fv as i32);
    let (tu, tv) = (u - fu, v - fv);
    let (su, sv) = (tu * tu * (3.0 - 2.0 * tu), tv * tv * (3.0 - 2.0 * tv));
    // The four corners share the products of `hash`: (i + 1)·k = i·k + k.
    let (kx, ky) = (0x27d4_eb2d_u32, 0x1656_67b1_u32);
    let x0 = (iu as u32).wrapping_mul(kx);
    let y0 = (iv as u32).wrapping_mul(ky);
    let (x1, y1) = (x0.wrapping_add(kx), y0.wrapping_add(ky) ^ seed);
    let y0 = y0 ^ seed;
    let a = unit(finish(x0 ^ y0));
    let b = unit(finish(x1 ^ y0));
    let c = unit(finish(x0 ^ y1));
    let d = unit(finish(x1 ^ y1));
    lerp(lerp(a, b, su), lerp(c, d, su), sv)
}

/// Fractal value noise in `[0, 1]` at base frequency 1, with octaves finer than `footprint` (in lattice
/// units) faded to the mean.
#[inline]
pub(crate) fn fbm(mut u: f32, mut v: f32, seed: u32, footprint: f32) -> f32 {
    let mut sum = 0.0;
    let mut amplitude = 0.5;
    let mut scale = footprint;
    for octave in 0..MAX_OCTAVES {
        // An octave fades out as its lattice period (1 after rescaling) approaches two footprints.
        let keep = (1.0 - 2.0 * (scale - 0.25)).clamp(0.0, 1.0);
        if keep == 0.0 {
            break;
        }
        sum += amplitude * keep * (value_noise(u, v, seed.wrapping_add(octave as u32)) - 0.5);
        // Rotating between octaves hides the lattice's axes.
        (u, v) = (1.6 * u - 1.2 * v + 17.3, 1.2 * u + 1.6 * v - 5.1);
        amplitude *= PERSISTENCE;
        scale *= 2.0;
    }
    0.5 + sum / AMPLITUDES
}

/// A pattern laid over a surface's noisy base colour. Lengths are metres on the surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Pattern {
    /// Noise only.
    Plain,
    /// Running-bond bricks with mortar joints and a shade per brick.
    Bricks { width: f32, height: f32, mortar: f32 },
    /// Parallel bands of period `period`, a fraction `duty` of it in the accent colour, each band shaded.
    Stripes {
        period: f32,
        duty: f32,
        cos: f32,
        sin: f32,
    },
    /// At most one disc per `cell × cell` cell, of random size and place.
    Dots { cell: f32, radius: f32 },
    /// Square tiles with grout, each its own shade.
    Tiles { size: f32, grout: f32 },
    /// Accent-coloured blobs where low-frequency noise crosses a threshold.
    Blobs { frequency: f32, threshold: f32 },
}

/// A surface's look: three colours, a pattern and noise, deterministic from its seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Material {
    /// Base, alternate (mixed by noise) and accent (pattern) colours, linear `[0, 1]`.
    colours: [V3; 3],
    pattern: Pattern,
    /// Frequency (1/m) of the base colour noise.
    noise_frequency: f32,
    /// Stretch of the noise about its mean (sums of value noise crowd around it).
    contrast: f32,
    /// Frequency (1/m) of the fine grain that modulates the brightness of every lit surface.
    grain_frequency: f32,
    seed: u32,
    /// Lit surfaces are shaded by the scene's light; emissive ones show their base colour as is.
    pub emissive: bool,
}

/// The patterns, to draw from per role.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Plain,
    Bricks,
    Stripes,
    Dots,
    Tiles,
    Blobs,
}

/// What a surface is, which picks its colour range and patterns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Role {
    Wall,
    Floor,
    Furniture,
    Facade,
    Road,
    Vehicle,
    Bark,
    Foliage,
    Soil,
    Rock,
    Metal,
    /// Lawn and meadow: fine green dots and blobs.
    Grass,
    /// Gravel and sand: fine grey-brown dots.
    Gravel,
    /// Paving stones and slabs: tiles and bricks on the ground, coarser than floors.
    Paving,
    /// Road markings and painted lines: white or yellow.
    Marking,
    /// Sign boards: saturated colours, stripes and plain.
    Sign,
}

impl Material {
    /// A uniformly coloured, unlit material.
    pub fn emissive(colour: V3) -> Self {
        Self {
            colours: [colour; 3],
            pattern: Pattern::Plain,
            noise_frequency: 1.0,
            contrast: 1.0,
            grain_frequency: 1.0,
            seed: 0,
            emissive: true,
        }
    }

    /// A random material for a surface of the given role.
    pub fn random(rng: &mut impl RngExt, role: Role) -> Self {
        // (hue range in turns, saturation range, value range).
        let (hue, sat, val): ((f32, f32), (f32, f32), (f32, f32)) = match role {
            Role::Wall => ((0.0, 1.0), (0.1, 0.5), (0.45, 0.9)),
            Role::Floor => ((0.05, 0.12), (0.3, 0.7), (0.25, 0.6)),
            Role::Furniture => ((0.0, 1.0), (0.3, 0.8), (0.3, 0.85)),
            Role::Facade => ((0.0, 0.15), (0.15, 0.6), (0.35, 0.85)),
            Role::Road => ((0.55, 0.65), (0.0, 0.1), (0.35, 0.6)),
            Role::Vehicle => ((0.0, 1.0), (0.5, 0.95), (0.3, 0.9)),
            Role::Bark => ((0.05, 0.1), (0.3, 0.6), (0.15, 0.45)),
            Role::Foliage => ((0.22, 0.38), (0.4, 0.8), (0.2, 0.55)),
            Role::Soil => ((0.06, 0.2), (0.3, 0.6), (0.35, 0.65)),
            Role::Rock => ((0.05, 0.15), (0.0, 0.2), (0.35, 0.7)),
            Role::Metal => ((0.5, 0.7), (0.0, 0.2), (0.3, 0.8)),
            Role::Grass => ((0.2, 0.33), (0.35, 0.75), (0.25, 0.6)),
            Role::Gravel => ((0.05, 0.15), (0.05, 0.3), (0.35, 0.7)),
            Role::Paving => ((0.0, 0.12), (0.05, 0.35), (0.35, 0.75)),
            Role::Marking => ((0.1, 0.16), (0.0, 0.7), (0.8, 0.95)),
            Role::Sign => ((0.0, 1.0), (0.6, 0.95), (0.5, 0.95)),
        };
        let mut colour = |dv: f32| {
            let h = rng.random_range(hue.0..=hue.1);
            let s = rng.random_range(sat.0..=sat.1);
            let v = (rng.random_range(val.0..=val.1) + dv).clamp(0.05, 1.0);
            hsv(h, s, v)
        };
        let colours = [colour(0.0), colour(-0.15), colour(0.2)];
        use Kind::{Blobs, Bricks, Dots, Plain, Stripes, Tiles};
        let kinds: &[Kind] = match role {
            Role::Wall => &[Bricks, Tiles, Blobs, Stripes, Dots],
            Role::Floor => &[Tiles, Stripes, Dots, Blobs],
            Role::Furniture | Role::Vehicle => &[Plain, Stripes, Dots, Blobs, Tiles],
            Role::Facade => &[Bricks, Tiles, Blobs, Stripes],
            // Ground fills a third of every outdoor frame, so it is never left plain.
            Role::Road => &[Dots, Tiles, Blobs],
            Role::Bark => &[Stripes],
            Role::Foliage | Role::Soil | Role::Rock => &[Dots, Blobs],
            Role::Metal => &[Blobs, Stripes, Plain],
            Role::Grass => &[Dots, Blobs],
            Role::Gravel => &[Dots],
            Role::Paving => &[Tiles, Bricks],
            Role::Marking => &[Plain],
            Role::Sign => &[Stripes, Plain, Dots],
        };
        let kind = kinds[rng.random_range(0..kinds.len())];
        let mut size = |lo: f32, hi: f32| rng.random_range(lo..=hi);
        let pattern = match kind {
            Plain => Pattern::Plain,
            Bricks => Pattern::Bricks {
                width: size(0.2, 0.5),
                height: size(0.07, 0.16),
                mortar: 0.015,
            },
            Tiles => Pattern::Tiles {
                size: size(0.2, 0.9),
                grout: 0.02,
            },
            Stripes => {
                // Bark runs along the trunk: bands across the circumference, finer than elsewhere.
                let (sin, cos, period) = if role == Role::Bark {
                    (0.0, 1.0, size(0.03, 0.1))
                } else {
                    let (sin, cos) = size(0.0, std::f32::consts::TAU).sin_cos();
                    (sin, cos, size(0.05, 0.3))
                };
                Pattern::Stripes {
                    period,
                    duty: size(0.2, 0.6),
                    cos,
                    sin,
                }
            }
            Dots => Pattern::Dots {
                cell: size(0.08, 0.4),
                radius: size(0.2, 0.45),
            },
            Blobs => Pattern::Blobs {
                frequency: size(1.0, 5.0),
                threshold: size(0.45, 0.6),
            },
        };
        // Ground of open scenes spans metres to hundreds of metres: its pattern takes a scale of its own, from
        // fine grain (a tenth) to coarse slabs (three times), so that scale alone does not tell distance.
        let pattern = match role {
            Role::Grass | Role::Gravel => pattern.scaled(size(0.1, 0.6)),
            Role::Paving => pattern.scaled(size(0.6, 3.0)),
            _ => pattern,
        };
        // The base noise is the main texture of plain surfaces: give them more of it.
        let noise_frequency = match pattern {
            Pattern::Plain => size(3.0, 8.0),
            _ => size(1.0, 4.0),
        };
        // Without a pattern the noise is all there is to track: give it more contrast.
        let contrast = if pattern == Pattern::Plain { 3.0 } else { 2.2 };
        let grain_frequency = size(GRAIN_FREQUENCY.0, GRAIN_FREQUENCY.1);
        let seed = rng.random::<u32>();
        Self {
            colours,
            pattern,
            noise_frequency,
            contrast,
            grain_frequency,
            seed,
            emissive: false,
        }
    }

    /// The unlit colour at surface coordinates `uv` for a sample footprint `footprint` (metres).
    #[inline]
    pub fn albedo(&self, uv: [f32; 2], footprint: f32) -> V3 {
        let [base, alt, accent] = self.colours;
        if self.emissive {
            return base;
        }
        let f = self.noise_frequency;
        let n = (0.5 + self.contrast * (fbm(uv[0] * f, uv[1] * f, self.seed, footprint * f) - 0.5))
            .clamp(0.0, 1.0);
        let (mask, shade) = self.pattern.eval(uv, footprint, self.seed);
        let g = self.grain_frequency;
        // One octave, faded like those of `fbm` as its period nears two footprints.
        let keep = (1.0 - 2.0 * (footprint * g - 0.25)).clamp(0.0, 1.0);
        let grain = if keep > 0.0 {
            0.5 + keep * (value_noise(uv[0] * g, uv[1] * g, self.seed ^ 0x62a1) - 0.5)
        } else {
            0.5
        };
        let colour = base.lerp(&alt, n).lerp(&accent, mask);
        colour * (shade * (0.6 + 0.8 * n) * (1.0 + GRAIN * (grain - 0.5)).max(0.0))
    }
}

impl Pattern {
    /// The pattern with every length multiplied by `k` (frequencies divided by it).
    fn scaled(self, k: f32) -> Self {
        match self {
            Self::Plain => Self::Plain,
            Self::Bricks {
                width,
                height,
                mortar,
            } => Self::Bricks {
                width: width * k,
                height: height * k,
                mortar: mortar * k,
            },
            Self::Stripes {
                period,
                duty,
                cos,
                sin,
            } => Self::Stripes {
                period: period * k,
                duty,
                cos,
                sin,
            },
            Self::Dots { cell, radius } => Self::Dots {
                cell: cell * k,
                radius,
            },
            Self::Tiles { size, grout } => Self::Tiles {
                size: size * k,
                grout: grout * k,
            },
            Self::Blobs { frequency, threshold } => Self::Blobs {
                frequency: frequency / k,
                threshold,
            },
        }
    }

    /// `(accent mask, shade factor)` at `uv`, band-limited by `fp` (metres).
    #[inline]
    fn eval(&self, [u, v]: [f32; 2], fp: f32, seed: u32) -> (f32, f32) {
        match *self {
            Self::Plain => (0.0, 1.0),
            Self::Bricks {
                width,
                height,
                mortar,
            } => {
                let row = floor(v / height);
                let shifted = u / width + 0.5 * ((row as i32 & 1) as f32);
                let col = floor(shifted);
                let (fu, fv) = (shifted - col, v / height - row);
                let edge = ((fu.min(1.0 - fu)) * width).min(fv.min(1.0 - fv) * height);
                let cell = unit(hash(col as i32, row as i32, seed ^ 0xb51c));
                band_limit(
                    1.0 - step(0.5 * mortar, edge, fp),
                    0.7 + 0.6 * cell,
                    fp / height,
                    2.0 * mortar / height,
                )
            }
            Self::Stripes {
                period,
                duty,
                cos,
                sin,
            } => {
                let s = (u * cos + v * sin) / period;
                let index = floor(s);
                let f = s - index;
                let inside = if f < duty {
                    f.min(duty - f)
                } else {
                    -(f - duty).min(1.0 - f)
                };
                let band = unit(hash(index as i32, 7, seed ^ 0x5a17));
                band_limit(
                    step(0.0, inside * period, fp),
                    0.75 + 0.5 * band,
                    fp / period,
                    duty,
                )
            }
            Self::Dots { cell, radius } => {
                let (cu, cv) = (floor(u / cell), floor(v / cell));
                let h = hash(cu as i32, cv as i32, seed ^ 0xd07);
                if h & 3 == 0 {
                    return (0.0, 1.0);
                }
                let r = radius * (0.4 + 0.6 * unit(h));
                let place = |bits: u32| r + (1.0 - 2.0 * r) * unit(bits);
                let (du, dv) = (
                    u / cell - cu - place(hash(h as i32, 1, seed)),
                    v / cell - cv - place(hash(h as i32, 2, seed)),
                );
                let gap = (r - (du * du + dv * dv).sqrt()) * cell;
                band_limit(
                    step(0.0, gap, fp),
                    0.8 + 0.4 * unit(h >> 3),
                    fp / (r * cell),
                    1.5 * radius * radius,
                )
            }
            Self::Tiles { size, grout } => {
                let (cu, cv) = (floor(u / size), floor(v / size));
                let (fu, fv) = (u / size - cu, v / size - cv);
                let edge = (fu.min(1.0 - fu)).min(fv.min(1.0 - fv)) * size;
                let tile = unit(hash(cu as i32, cv as i32, seed ^ 0x711e));
                band_limit(
                    1.0 - step(0.5 * grout, edge, fp),
                    0.6 + 0.8 * tile,
                    fp / size,
                    2.0 * grout / size,
                )
            }
            Self::Blobs { frequency, threshold } => {
                let n = value_noise(u * frequency, v * frequency, seed ^ 0xb10b);
                let width = 0.03 + fp * frequency;
                (smoothstep(threshold - width, threshold + width, n), 1.0)
            }
        }
    }
}

/// A step from 0 to 1 where `x` crosses `edge`, blurred over the footprint.
#[inline]
fn step(edge: f32, x: f32, fp: f32) -> f32 {
    (0.5 + (x - edge) / fp.max(1e-6)).clamp(0.0, 1.0)
}

/// Fades a pattern's mask to its mean `mean_mask` and its shade to 1 as the relative footprint `relative`
/// (footprint over the pattern's period) grows past a quarter period.
#[inline]
fn band_limit(mask: f32, shade: f32, relative: f32, mean_mask: f32) -> (f32, f32) {
    let keep = (1.0 - 2.0 * (relative - 0.25)).clamp(0.0, 1.0);
    (lerp(mean_mask, mask, keep), lerp(1.0, shade, keep))
}

/// HSV (all in `[0, 1]`, hue in turns) to linear RGB.
fn hsv(h: f32, s: f32, v: f32) -> V3 {
    let h6 = h.rem_euclid(1.0) * 6.0;
    let k = |n: f32| {
        let k = (n + h6) % 6.0;
        v - v * s * k.min(4.0 - k).clamp(0.0, 1.0)
    };
    V3::new(k(5.0), k(3.0), k(1.0))
}

/// The sky: a horizon-to-zenith gradient with clouds on a plane far above.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Sky {
    horizon: V3,
    zenith: V3,
    cloud: V3,
    /// Cloud features per unit of `(x, z) / height` on the cloud plane.
    cloud_frequency: f32,
    coverage: f32,
    seed: u32,
}

impl Sky {
    /// A random daytime sky.
    pub fn random(rng: &mut impl RngExt) -> Self {
        Self {
            horizon: hsv(rng.random_range(0.55..0.62), 0.15, 0.95),
            zenith: hsv(rng.random_range(0.58..0.64), rng.random_range(0.45..0.7), 0.8),
            cloud: V3::new(0.97, 0.97, 0.98),
            cloud_frequency: rng.random_range(1.5..4.0),
            coverage: rng.random_range(0.45..0.6),
            seed: rng.random::<u32>(),
        }
    }

    /// Colour seen along the unit world direction `dir`; `angle` is the angular size of a sample (radians).
    #[inline]
    pub fn colour(&self, dir: V3, angle: f32) -> V3 {
        let up = -dir.y;
        let base = self.horizon.lerp(&self.zenith, up.max(0.0).sqrt());
        if up < 0.02 {
            return base;
        }
        let inv = 1.0 / up;
        let f = self.cloud_frequency;
        let footprint = angle * inv * inv * f;
        let n = fbm(dir.x * inv * f, dir.z * inv * f, self.seed, footprint);
        let cover = smoothstep(self.coverage, self.coverage + 0.2, n);
        // Clouds thin out towards the horizon, where they would crowd into a few rows of pixels.
        base.lerp(&self.cloud, cover * smoothstep(0.02, 0.2, up))
    }
}
