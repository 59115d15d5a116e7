//! The per-pixel work of a frame: tracing, shading, and resolving supersamples into 8-bit colour.

use nalgebra::Matrix3;
use rayon::prelude::*;

use super::cull::TileLists;
use super::geometry::{Ray, V3};
use super::scene::{Object, Scene};

/// Share of light that reaches every surface; the rest comes from the scene's light by Lambert's law.
const AMBIENT: f32 = 0.45;

/// Light bounced back onto surfaces that face away from the light, as a share of the direct light: without
/// it a ceiling sees only the ambient share, and its texture's contrast with it.
const FILL: f32 = 0.5;

/// Most supersamples a pixel resolves (the largest pattern has four).
pub(crate) const MAX_SAMPLES: usize = 4;

/// Code of "no surface": the ray reaches the sky.
const SKY: u32 = u32::MAX;

/// Ray directions of every pixel at every sample offset, in the camera frame, as separable tables.
#[derive(Clone, Debug)]
pub(crate) struct Bearings {
    pub width: usize,
    pub height: usize,
    /// `(sin, cos)` of the longitude of column `x` at offset `k`: entry `k · width + x`.
    pub longitude: Vec<[f32; 2]>,
    /// `(sin, cos)` of the latitude of row `y` at offset `k`: entry `k · height + y`.
    pub latitude: Vec<[f32; 2]>,
}

impl Bearings {
    /// The ray of pixel `(x, y)` at offset `k` from a pose.
    #[inline]
    fn ray(&self, pass: &Pass, x: usize, y: usize, k: usize) -> Ray {
        let [sl, cl] = self.longitude[k * self.width + x];
        let [sp, cp] = self.latitude[k * self.height + y];
        Ray::new(pass.origin, pass.rotation * V3::new(cp * sl, -sp, cp * cl))
    }
}

/// The rays of one pose: the offsets it shades, whether it measures the range, and its culling.
pub(crate) struct Pass {
    pub origin: V3,
    pub rotation: Matrix3<f32>,
    /// Offsets (indices into [`Bearings`]; 0 is the pixel centre) shaded for colour.
    pub colour_offsets: Vec<usize>,
    /// Whether this pose's centre rays give the inverse-range map.
    pub depth: bool,
    pub tiles: TileLists,
}

/// A first hit: distance and object code (see [`code_of`]), or [`SKY`].
type Hit = (f32, u32);

/// Global shapes are numbered first, then culled objects.
#[inline]
fn object(scene: &Scene, code: u32) -> Option<&Object> {
    let i = code as usize;
    let globals = scene.globals.len();
    if i < globals {
        scene.globals.get(i)
    } else {
        scene.objects.get(i - globals)
    }
}

/// The nearest hit of `ray` among the scene's global shapes and the tile's culled objects.
#[inline]
fn first_hit(scene: &Scene, ray: &Ray, tiles: &[(f32, u32)]) -> Hit {
    let mut best = (f32::INFINITY, SKY);
    for (i, object) in scene.globals.iter().enumerate() {
        if let Some(t) = object.shape.intersect(ray, best.0) {
            best = (t, i as u32);
        }
    }
    let first = scene.globals.len() as u32;
    for &(near, index) in tiles {
        if near >= best.0 {
            break;
        }
        if let Some(object) = scene.objects.get(index as usize)
            && let Some(t) = object.shape.intersect(ray, best.0)
        {
            best = (t, first + index);
        }
    }
    best
}

/// Which surface a hit shows: its object and, for boxes and cylinders, the face.
#[inline]
fn surface_id(scene: &Scene, ray: &Ray, (t, code): Hit) -> u32 {
    match object(scene, code) {
        Some(o) => code << 3 ^ o.shape.face(ray.at(t)),
        None => SKY,
    }
}

/// Colour along `ray` with its first hit; `angle`, the angular size of a pixel, sets the texture footprint.
#[inline]
fn shade(scene: &Scene, ray: &Ray, (t, code): Hit, angle: f32) -> V3 {
    let Some(object) = object(scene, code) else {
        return scene.sky.map_or_else(V3::zeros, |sky| sky.colour(ray.dir, angle));
    };
    let p = ray.at(t);
    let surface = object.shape.surface(p);
    let facing = surface.normal.dot(&ray.dir).abs().max(0.2);
    let albedo = object.material.albedo(surface.uv, t * angle / facing);
    if object.material.emissive {
        return albedo;
    }
    let facing_light = surface.normal.dot(&scene.light);
    let light = AMBIENT + (1.0 - AMBIENT) * facing_light.max(-FILL * facing_light);
    let colour = albedo * light;
    match scene.haze {
        Some((distance, haze)) => haze.lerp(&colour, (-t / distance).exp()),
        None => colour,
    }
}

#[inline]
fn inverse(hit: Hit) -> f32 {
    if hit.1 == SKY { 0.0 } else { 1.0 / hit.0 }
}

#[inline]
fn quantise(out: &mut [u8], colour: V3, scale: f32) {
    for (o, v) in out.iter_mut().zip(colour.iter()) {
        *o = ((v * scale).clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    }
}

/// RGB and inverse range of a frame at a single pose, supersampled where the image has edges.
///
/// First every pixel-centre ray is traced (which is also the inverse-range map). A pixel whose 3×3
/// neighbourhood of centre rays all meet the same surface (object and face) is shaded once at its centre;
/// any other pixel — on a silhouette or a crease — traces the supersampling offsets and shades each distinct
/// surface they meet once, weighted by how many samples meet it. Textures are filtered to the pixel footprint,
/// so shading every sample would only smooth edges, which the coverage already does. With `adaptive` off
/// every pixel is treated as an edge pixel.
pub(crate) fn resolved(
    b: &Bearings,
    scene: &Scene,
    pass: &Pass,
    adaptive: bool,
    gain: f32,
) -> (Vec<u8>, Vec<f32>) {
    let (w, h) = (b.width, b.height);
    let angle = std::f32::consts::TAU / w as f32;
    let mut centres = vec![(0.0_f32, 0_u32, 0_u32); w * h];
    centres.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let ray = b.ray(pass, x, y, 0);
            let hit = first_hit(scene, &ray, pass.tiles.at(x, y));
            *out = (hit.0, hit.1, surface_id(scene, &ray, hit));
        }
    });
    let offsets = &pass.colour_offsets[..pass.colour_offsets.len().min(MAX_SAMPLES)];
    let mut rgb = vec![0_u8; 3 * w * h];
    let mut inverse_range = vec![0.0_f32; w * h];
    rgb.par_chunks_mut(3 * w)
        .zip(inverse_range.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (rgb_row, range_row))| {
            let rows = [y.saturating_sub(1), y, (y + 1).min(h - 1)];
            for x in 0..w {
                let (t, code, id) = centres[y * w + x];
                range_row[x] = inverse((t, code));
                let centre_ray = b.ray(pass, x, y, 0);
                // The seam joins the first and last columns.
                let columns = [(x + w - 1) % w, x, (x + 1) % w];
                let interior = adaptive
                    && rows
                        .iter()
                        .all(|&r| columns.iter().all(|&c| centres[r * w + c].2 == id));
                let colour = if interior || offsets.len() <= 1 {
                    shade(scene, &centre_ray, (t, code), angle)
                } else {
                    resolve(
                        b,
                        scene,
                        pass,
                        (x, y),
                        offsets,
                        (centre_ray, (t, code), id),
                        angle,
                    )
                };
                quantise(&mut rgb_row[3 * x..3 * x + 3], colour, gain);
            }
        });
    (rgb, inverse_range)
}

/// The mean colour of the samples of pixel `(x, y)`, shading each distinct surface once (at the centre ray
/// when it shows that surface).
#[inline]
fn resolve(
    b: &Bearings,
    scene: &Scene,
    pass: &Pass,
    (x, y): (usize, usize),
    offsets: &[usize],
    centre: (Ray, Hit, u32),
    angle: f32,
) -> V3 {
    let tiles = pass.tiles.at(x, y);
    // (surface id, representative ray, its hit, samples covered).
    let mut groups = [(SKY, centre.0, centre.1, 0_usize); MAX_SAMPLES];
    let mut count = 0;
    for &k in offsets {
        let ray = b.ray(pass, x, y, k);
        let hit = first_hit(scene, &ray, tiles);
        let id = surface_id(scene, &ray, hit);
        if let Some(group) = groups[..count].iter_mut().find(|g| g.0 == id) {
            group.3 += 1;
        } else if let Some(slot) = groups.get_mut(count) {
            *slot = if id == centre.2 {
                (id, centre.0, centre.1, 1)
            } else {
                (id, ray, hit, 1)
            };
            count += 1;
        }
    }
    let mut colour = V3::zeros();
    for (_, ray, hit, covered) in &groups[..count] {
        colour += shade(scene, ray, *hit, angle) * (*covered as f32);
    }
    colour / offsets.len() as f32
}

/// RGB and inverse range of a frame averaged over several poses (motion blur): each pose shades its own
/// offsets at every pixel; the inverse range comes from the pose marked `depth`.
pub(crate) fn sampled(b: &Bearings, scene: &Scene, passes: &[Pass], gain: f32) -> (Vec<u8>, Vec<f32>) {
    let (w, h) = (b.width, b.height);
    let angle = std::f32::consts::TAU / w as f32;
    let samples: usize = passes.iter().map(|p| p.colour_offsets.len()).sum();
    let scale = gain / samples.max(1) as f32;
    let mut rgb = vec![0_u8; 3 * w * h];
    let mut inverse_range = vec![0.0_f32; w * h];
    rgb.par_chunks_mut(3 * w)
        .zip(inverse_range.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (rgb_row, range_row))| {
            for x in 0..w {
                let mut sum = V3::zeros();
                for pass in passes {
                    let tiles = pass.tiles.at(x, y);
                    if pass.depth {
                        let ray = b.ray(pass, x, y, 0);
                        range_row[x] = inverse(first_hit(scene, &ray, tiles));
                    }
                    for &k in &pass.colour_offsets {
                        let ray = b.ray(pass, x, y, k);
                        sum += shade(scene, &ray, first_hit(scene, &ray, tiles), angle);
                    }
                }
                quantise(&mut rgb_row[3 * x..3 * x + 3], sum, scale);
            }
        });
    (rgb, inverse_range)
}
