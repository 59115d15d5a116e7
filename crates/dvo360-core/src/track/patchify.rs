//! Choosing patch centres on a new frame and cutting the patches out of its feature maps (docs/pipeline.md §4).

use rand::RngExt;
use rand::rngs::StdRng;

use super::config::{PatchDensity, PatchSelection, SPHERE_LATITUDE_DEG};
use super::correlation::{PATCH, PATCH_PIXELS};

/// Candidates drawn per kept patch when selecting by gradient.
pub const CANDIDATES_PER_PATCH: usize = 3;

/// The feature-gradient score of §4.2 at `(row, column)` of the matching map: the mean over channels of the
/// forward-difference gradient norm; the last row and column score 0.
#[must_use]
pub fn feature_gradient(map: &ChwMap<'_>, row: usize, column: usize) -> f32 {
    if row + 1 >= map.height || column + 1 >= map.width {
        return 0.0;
    }
    let plane = map.height * map.width;
    let at = row * map.width + column;
    let sum: f32 = map
        .chw
        .chunks_exact(plane)
        .map(|channel| {
            let (a, b, c) = (channel[at], channel[at + 1], channel[at + map.width]);
            ((b - a) * (b - a) + (c - a) * (c - a) + 1e-8).sqrt()
        })
        .sum();
    sum / map.channels as f32
}

/// The image-gradient score of §4.2 at feature pixel `(row, column)`: the 4×4 mean, over the image pixels of
/// that cell, of the forward-difference gradient norm of the channel sum. `rgb` is `height · width · 3`.
#[must_use]
pub fn image_gradient(rgb: &[u8], height: usize, width: usize, row: usize, column: usize) -> f32 {
    let gray = |y: usize, x: usize| -> f32 {
        let i = (y * width + x) * 3;
        f32::from(rgb[i]) + f32::from(rgb[i + 1]) + f32::from(rgb[i + 2])
    };
    let mut sum = 0.0;
    for y in 4 * row..4 * row + 4 {
        for x in 4 * column..4 * column + 4 {
            if y + 1 < height && x + 1 < width {
                let g = gray(y, x);
                let (gx, gy) = (gray(y, x + 1) - g, gray(y + 1, x) - g);
                sum += (gx * gx + gy * gy).sqrt();
            }
        }
    }
    sum / 16.0
}

/// A row of an equirectangular grid of `height` rows drawn by `density`: uniformly among rows `1..h−2`
/// ([`PatchDensity::Grid`]), or with the density of the sphere's area between ±[`SPHERE_LATITUDE_DEG`]
/// ([`PatchDensity::Sphere`]: the sine of the latitude uniform; row centres at latitude `π (½ − (r + ½)/h)`),
/// then kept to rows `1..h−2`.
fn draw_row(density: PatchDensity, height: usize, rng: &mut StdRng) -> usize {
    match density {
        PatchDensity::Grid => rng.random_range(1..height - 1),
        PatchDensity::Sphere => {
            let limit = SPHERE_LATITUDE_DEG.to_radians().sin();
            let latitude = rng.random_range(-limit..=limit).asin();
            let row = (0.5 - latitude / std::f64::consts::PI) * height as f64 - 0.5;
            (row.round().max(0.0) as usize).clamp(1, height - 2)
        }
    }
}

/// Chooses `count` patch centres `(column, row)` on an `h × w` feature grid, rows `1..h−2` and columns
/// `1..w−2`, by `selection`, their candidates drawn by `density`. Gradient selections draw `3 · count`
/// candidates and keep the highest scores (ties keep the earlier draw); `score` is called only for them.
#[allow(clippy::too_many_arguments)]
pub fn select_centres(
    selection: PatchSelection,
    density: PatchDensity,
    count: usize,
    height: usize,
    width: usize,
    rng: &mut StdRng,
    mut score: impl FnMut(PatchSelection, usize, usize) -> f32,
    out: &mut Vec<(usize, usize)>,
) {
    out.clear();
    let draw = |rng: &mut StdRng| {
        let column = rng.random_range(1..width - 1);
        (column, draw_row(density, height, rng))
    };
    match selection {
        PatchSelection::Random => out.extend((0..count).map(|_| draw(rng))),
        PatchSelection::FeatureGradient | PatchSelection::ImageGradient => {
            let mut candidates: Vec<(f32, (usize, usize))> = (0..CANDIDATES_PER_PATCH * count)
                .map(|_| {
                    let (x, y) = draw(rng);
                    (score(selection, y, x), (x, y))
                })
                .collect();
            candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
            out.extend(candidates.iter().take(count).map(|&(_, c)| c));
        }
    }
}

/// Level-0 features of the 3×3 window centred at `(column, row)` of the matching map, `[p][q][map.channels]`,
/// appended to `out`.
pub fn gather_patch(map: &ChwMap<'_>, column: usize, row: usize, out: &mut Vec<f32>) {
    for p in 0..PATCH {
        for q in 0..PATCH {
            gather_context(map, column + q - 1, row + p - 1, out);
        }
    }
    debug_assert_eq!(out.len() % (PATCH_PIXELS * map.channels), 0);
}

/// A map as the encoder returns it, matching or context: `[channels][height][width]`.
#[derive(Clone, Copy, Debug)]
pub struct ChwMap<'a> {
    /// `channels · height · width` values.
    pub chw: &'a [f32],
    /// Channels (the model's [`crate::net::ModelDims::fmap`] or [`crate::net::ModelDims::imap`]).
    pub channels: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

/// The context vector at `(column, row)` of `map`, `map.channels` values appended to `out`.
pub fn gather_context(map: &ChwMap<'_>, column: usize, row: usize, out: &mut Vec<f32>) {
    let plane = map.height * map.width;
    let at = row * map.width + column;
    out.extend((0..map.channels).map(|c| map.chw[c * plane + at]));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::rng;

    #[test]
    fn centres_stay_inside_and_follow_the_score() {
        let mut r = rng(5);
        let mut out = Vec::new();
        select_centres(
            PatchSelection::FeatureGradient,
            PatchDensity::Grid,
            20,
            16,
            32,
            &mut r,
            |_, y, x| (x + 100 * y) as f32,
            &mut out,
        );
        assert_eq!(out.len(), 20);
        assert!(
            out.iter()
                .all(|&(x, y)| (1..31).contains(&x) && (1..15).contains(&y))
        );
        let scores: Vec<usize> = out.iter().map(|&(x, y)| x + 100 * y).collect();
        assert!(scores.windows(2).all(|w| w[0] >= w[1]));
        // Same seed, same centres.
        let mut again = Vec::new();
        select_centres(
            PatchSelection::FeatureGradient,
            PatchDensity::Grid,
            20,
            16,
            32,
            &mut rng(5),
            |_, y, x| (x + 100 * y) as f32,
            &mut again,
        );
        assert_eq!(out, again);
        select_centres(
            PatchSelection::Random,
            PatchDensity::Grid,
            7,
            16,
            32,
            &mut r,
            |_, _, _| unreachable!(),
            &mut out,
        );
        assert_eq!(out.len(), 7);
    }

    #[test]
    fn sphere_density_draws_each_solid_angle_alike_within_its_latitudes() {
        // 64 rows: row r's centre is at latitude 180° (½ − (r + ½)/64).
        let (h, w, n) = (64, 128, 20_000);
        let latitude = |row: usize| 180.0 * (0.5 - (row as f64 + 0.5) / h as f64);
        let mut out = Vec::new();
        select_centres(
            PatchSelection::Random,
            PatchDensity::Sphere,
            n,
            h,
            w,
            &mut rng(8),
            |_, _, _| unreachable!(),
            &mut out,
        );
        // No centre beyond the limit (half a row of rounding).
        let step = 180.0 / h as f64;
        assert!(
            out.iter()
                .all(|&(_, y)| latitude(y).abs() <= SPHERE_LATITUDE_DEG + 0.5 * step)
        );
        // The rows whose centres are within ±30° (21..=42) take the draws between their outer edges, at
        // ±30.94°: the sphere's share of that band is sin 30.94° / sin 75° = 0.534 (the grid's would be
        // 22/62 = 0.355), ± 0.015 (four standard deviations of 20 000 draws).
        let near = out.iter().filter(|&&(_, y)| latitude(y).abs() < 30.0).count() as f64 / n as f64;
        let first = (0..h).find(|&r| latitude(r) < 30.0).unwrap();
        let edge = 180.0 * (0.5 - first as f64 / h as f64);
        let expected = edge.to_radians().sin() / SPHERE_LATITUDE_DEG.to_radians().sin();
        assert!((near - expected).abs() < 0.015, "{near} against {expected}");
        // North and south alike, and the columns uniform as before.
        let north = out.iter().filter(|&&(_, y)| latitude(y) > 0.0).count() as f64 / n as f64;
        assert!((north - 0.5).abs() < 0.015, "{north}");
        assert!(out.iter().all(|&(x, _)| (1..w - 1).contains(&x)));
    }

    #[test]
    fn gradients_follow_their_definitions() {
        let (c, h, w) = (2, 4, 5);
        let chw: Vec<f32> = (0..c * h * w).map(|i| ((i * 7) % 11) as f32).collect();
        let map = ChwMap {
            chw: &chw,
            channels: c,
            height: h,
            width: w,
        };
        let f = |ch: usize, y: usize, x: usize| chw[ch * h * w + y * w + x];
        let expect = (0..c)
            .map(|ch| {
                let (a, b, d) = (f(ch, 1, 2), f(ch, 1, 3), f(ch, 2, 2));
                ((b - a).powi(2) + (d - a).powi(2) + 1e-8).sqrt()
            })
            .sum::<f32>()
            / c as f32;
        assert!((feature_gradient(&map, 1, 2) - expect).abs() < 1e-5);
        assert_eq!(feature_gradient(&map, 3, 1), 0.0);
        // A horizontal ramp of slope 1 per channel: gradient 3 everywhere inside.
        let (hh, ww) = (8, 8);
        let rgb: Vec<u8> = (0..hh * ww).flat_map(|i| [(i % ww) as u8; 3]).collect();
        assert!((image_gradient(&rgb, hh, ww, 0, 0) - 3.0).abs() < 1e-6);
    }

    #[test]
    fn patches_and_contexts_have_the_model_widths() {
        let (h, w) = (6, 9);
        for (fmap, imap) in [(128, 384), (16, 64)] {
            let chw: Vec<f32> = (0..fmap * h * w).map(|i| i as f32).collect();
            let map = ChwMap {
                chw: &chw,
                channels: fmap,
                height: h,
                width: w,
            };
            let mut patch = Vec::new();
            gather_patch(&map, 4, 2, &mut patch);
            assert_eq!(patch.len(), PATCH_PIXELS * fmap);
            // Pixel (p, q) = (2, 0) is (row 3, column 3); channel 1 of it.
            assert_eq!(patch[6 * fmap + 1], chw[h * w + 3 * w + 3]);
            let context: Vec<f32> = (0..imap * h * w).map(|i| -(i as f32)).collect();
            let context = ChwMap {
                chw: &context,
                channels: imap,
                height: h,
                width: w,
            };
            let mut out = vec![7.0];
            gather_context(&context, 4, 2, &mut out);
            assert_eq!(out.len(), 1 + imap);
            assert_eq!(out[imap], -(((imap - 1) * h * w + 2 * w + 4) as f32));
        }
    }
}
