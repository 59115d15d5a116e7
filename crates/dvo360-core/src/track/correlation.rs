//! Correlation of patch features against a frame's feature pyramid (docs/pipeline.md §5.2–§5.3): for every edge and
//! patch pixel, the 7×7 window of bilinearly interpolated dot products around the reprojection, at two
//! levels, in the flat layout the update operator reads.

use pulp::{Arch, Simd, WithSimd};
use rayon::prelude::*;

use super::config::CorrelationMode;
use super::features::{FeatureMap, FramePyramid, LEVEL1_POOL};
use crate::{Error, Result};

/// Window radius.
pub const RADIUS: usize = 3;
/// Window side `2R + 1`.
pub const WINDOW: usize = 2 * RADIUS + 1;
/// Patch side.
pub const PATCH: usize = 3;
/// Pixels per patch.
pub const PATCH_PIXELS: usize = PATCH * PATCH;
/// Correlation features per edge: `2 levels · 7 · 7 · 3 · 3`.
pub const CORR_DIM: usize = 2 * WINDOW * WINDOW * PATCH_PIXELS;

const GRID: usize = WINDOW + 1;

/// Flat index of correlation feature `(alpha = x offset, beta = y offset, p, q, level)`.
#[inline]
#[must_use]
pub fn corr_index(alpha: usize, beta: usize, p: usize, q: usize, level: usize) -> usize {
    ((((alpha * WINDOW + beta) * PATCH + p) * PATCH + q) * 2) + level
}

/// Edges per parallel task.
const EDGES_PER_TASK: usize = 32;

/// The dot product of two feature vectors of any (equal) length, in the widest SIMD the CPU offers (two
/// accumulators, the remainder that fills no register summed in scalar).
#[inline(always)]
fn dot<S: Simd>(simd: S, a: &[f32], b: &[f32]) -> f32 {
    let (va, ta) = S::as_simd_f32s(a);
    let (vb, tb) = S::as_simd_f32s(b);
    let (mut acc0, mut acc1) = (simd.splat_f32s(0.0), simd.splat_f32s(0.0));
    let mut pairs = va.chunks_exact(2).zip(vb.chunks_exact(2));
    for (x, y) in &mut pairs {
        acc0 = simd.mul_add_f32s(x[0], y[0], acc0);
        acc1 = simd.mul_add_f32s(x[1], y[1], acc1);
    }
    if va.len() % 2 == 1 {
        acc0 = simd.mul_add_f32s(va[va.len() - 1], vb[vb.len() - 1], acc0);
    }
    let tail: f32 = ta.iter().zip(tb).map(|(x, y)| x * y).sum();
    simd.reduce_sum_f32s(simd.add_f32s(acc0, acc1)) + tail
}

/// Which output cells a window fills: patch pixel `(p, q)` at `level`.
#[derive(Clone, Copy)]
struct Cell {
    p: usize,
    q: usize,
    level: usize,
}

/// The 7×7 window for one patch pixel at one level around `(x, y)`, written to `out` at `cell`'s positions.
#[inline(always)]
fn window<S: Simd>(
    simd: S,
    feature: &[f32],
    map: &FeatureMap,
    [x, y]: [f32; 2],
    mode: CorrelationMode,
    cell: Cell,
    out: &mut [f32],
) {
    let Cell { p, q, level } = cell;
    if !(x.is_finite() && y.is_finite()) || x.abs() > 1e6 || y.abs() > 1e6 {
        for alpha in 0..WINDOW {
            for beta in 0..WINDOW {
                out[corr_index(alpha, beta, p, q, level)] = 0.0;
            }
        }
        return;
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (dx, dy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i64 - RADIUS as i64, y0 as i64 - RADIUS as i64);
    let (h, w) = (map.height as i64, map.width as i64);
    let mut raw = [[0.0f32; GRID]; GRID];
    for (b, row) in raw.iter_mut().enumerate() {
        let yy = y0 + b as i64;
        if yy < 0 || yy >= h {
            continue;
        }
        for (a, cell) in row.iter_mut().enumerate() {
            let mut xx = x0 + a as i64;
            if xx < 0 || xx >= w {
                match mode {
                    CorrelationMode::Reference => continue,
                    CorrelationMode::SeamAware => xx = xx.rem_euclid(w),
                }
            }
            // `feature.len()` is the map's channel count (checked by `correlate`); reading it here rather than
            // `map.channels` lets a constant width reach both operands of the dot product.
            let channels = feature.len();
            let start = (yy as usize * map.width + xx as usize) * channels;
            *cell = dot(simd, feature, &map.data[start..start + channels]);
        }
    }
    let (w00, w10, w01, w11) = ((1.0 - dx) * (1.0 - dy), dx * (1.0 - dy), (1.0 - dx) * dy, dx * dy);
    for alpha in 0..WINDOW {
        for beta in 0..WINDOW {
            out[corr_index(alpha, beta, p, q, level)] = w00 * raw[beta][alpha]
                + w10 * raw[beta][alpha + 1]
                + w01 * raw[beta + 1][alpha]
                + w11 * raw[beta + 1][alpha + 1];
        }
    }
}

/// One edge's correlation input.
#[derive(Clone, Copy, Debug)]
pub struct CorrEdge<'a> {
    /// The patch's level-0 features, `[p][q][C]` with `C` the target frame's channels (the model's `fmap`
    /// width).
    pub patch: &'a [f32],
    /// The target frame's pyramid.
    pub frame: &'a FramePyramid,
    /// Reprojected `(x, y)` of the nine patch pixels in the target frame, row-major, feature pixels.
    pub coords: &'a [[f32; 2]; PATCH_PIXELS],
}

/// The correlation of a run of edges, monomorphised for one SIMD instruction set.
struct Task<'a, 'e> {
    edges: &'a [CorrEdge<'e>],
    mode: CorrelationMode,
    out: &'a mut [f32],
}

impl WithSimd for Task<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        for (out, edge) in self.out.chunks_exact_mut(CORR_DIM).zip(self.edges) {
            let channels = edge.frame.level0.channels;
            if channels == REFERENCE_CHANNELS {
                // The reference width as a constant: the dot products get fixed trip counts (unrolled).
                edge_windows(simd, edge, REFERENCE_CHANNELS, self.mode, out);
            } else {
                edge_windows(simd, edge, channels, self.mode, out);
            }
        }
    }
}

/// The reference model's matching width, for which the dot products are specialised.
const REFERENCE_CHANNELS: usize = crate::net::FMAP_DIM;

/// Both levels' windows of every patch pixel of one edge whose features have `channels` channels.
#[inline(always)]
fn edge_windows<S: Simd>(
    simd: S,
    edge: &CorrEdge<'_>,
    channels: usize,
    mode: CorrelationMode,
    out: &mut [f32],
) {
    for p in 0..PATCH {
        for q in 0..PATCH {
            let pixel = p * PATCH + q;
            let feature = &edge.patch[pixel * channels..(pixel + 1) * channels];
            let [x, y] = edge.coords[pixel];
            let level0 = Cell { p, q, level: 0 };
            window(simd, feature, &edge.frame.level0, [x, y], mode, level0, out);
            let s = LEVEL1_POOL as f32;
            let level1 = Cell { p, q, level: 1 };
            window(
                simd,
                feature,
                &edge.frame.level1,
                [x / s, y / s],
                mode,
                level1,
                out,
            );
        }
    }
}

/// Fills `out` (`edges.len() · CORR_DIM`) with each edge's correlation features, edges in parallel, dot
/// products over the feature channels (any number of them) in the widest SIMD the CPU offers (so the last
/// bits depend on the instruction set).
///
/// Each edge's patch must hold `PATCH_PIXELS` vectors as wide as its target frame's levels.
pub fn correlate(edges: &[CorrEdge<'_>], mode: CorrelationMode, out: &mut [f32]) -> Result<()> {
    if out.len() != edges.len() * CORR_DIM {
        return Err(Error::LengthMismatch {
            what: "correlation output (edges · 882)",
            expected: edges.len() * CORR_DIM,
            found: out.len(),
        });
    }
    for edge in edges {
        let channels = edge.frame.level0.channels;
        if edge.patch.len() != PATCH_PIXELS * channels {
            return Err(Error::LengthMismatch {
                what: "correlation patch (9 · the target frame's channels)",
                expected: PATCH_PIXELS * channels,
                found: edge.patch.len(),
            });
        }
        if edge.frame.level1.channels != channels {
            return Err(Error::LengthMismatch {
                what: "correlation level-1 channels (those of level 0)",
                expected: channels,
                found: edge.frame.level1.channels,
            });
        }
    }
    let arch = Arch::new();
    out.par_chunks_mut(CORR_DIM * EDGES_PER_TASK)
        .zip(edges.par_chunks(EDGES_PER_TASK))
        .for_each(|(out, edges)| arch.dispatch(Task { edges, mode, out }));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::rng;
    use rand::RngExt;

    /// The reference model's matching width.
    const FMAP: usize = crate::net::FMAP_DIM;

    fn random_pyramid(channels: usize, h: usize, w: usize, seed: u64) -> FramePyramid {
        let mut r = rng(seed);
        let chw: Vec<f32> = (0..channels * h * w)
            .map(|_| r.random_range(-1.0f32..1.0))
            .collect();
        let mut p = FramePyramid::default();
        p.fill(&chw, channels, h, w).unwrap();
        p
    }

    /// Bilinear sample with zero padding per corner, straight from the definition.
    fn sample(map: &FeatureMap, x: f64, y: f64, c: usize, wrap: bool) -> f64 {
        let (x0, y0) = (x.floor(), y.floor());
        let mut v = 0.0;
        for (xi, wx) in [(x0, 1.0 - (x - x0)), (x0 + 1.0, x - x0)] {
            for (yi, wy) in [(y0, 1.0 - (y - y0)), (y0 + 1.0, y - y0)] {
                let (mut xi, yi) = (xi as i64, yi as i64);
                if wrap {
                    xi = xi.rem_euclid(map.width as i64);
                }
                if xi >= 0 && yi >= 0 && xi < map.width as i64 && yi < map.height as i64 {
                    v += wx * wy * f64::from(map.at(yi as usize, xi as usize)[c]);
                }
            }
        }
        v
    }

    fn check(mode: CorrelationMode, coords: [[f32; 2]; PATCH_PIXELS]) {
        check_width(FMAP, mode, coords);
    }

    fn check_width(channels: usize, mode: CorrelationMode, coords: [[f32; 2]; PATCH_PIXELS]) {
        let frame = random_pyramid(channels, 16, 32, 1);
        let mut r = rng(2);
        let patch: Vec<f32> = (0..PATCH_PIXELS * channels)
            .map(|_| r.random_range(-1.0f32..1.0))
            .collect();
        let edges = [CorrEdge {
            patch: &patch,
            frame: &frame,
            coords: &coords,
        }];
        let mut out = vec![f32::NAN; CORR_DIM];
        correlate(&edges, mode, &mut out).unwrap();
        let wrap = mode == CorrelationMode::SeamAware;
        for p in 0..3 {
            for q in 0..3 {
                for level in 0..2 {
                    let map = if level == 0 { &frame.level0 } else { &frame.level1 };
                    let s = if level == 0 { 1.0 } else { 4.0 };
                    let [x, y] = coords[p * 3 + q];
                    for alpha in 0..WINDOW {
                        for beta in 0..WINDOW {
                            let (sx, sy) = (
                                f64::from(x / s) + alpha as f64 - 3.0,
                                f64::from(y / s) + beta as f64 - 3.0,
                            );
                            let expect: f64 = (0..channels)
                                .map(|c| {
                                    f64::from(patch[(p * 3 + q) * channels + c])
                                        * sample(map, sx, sy, c, wrap)
                                })
                                .sum();
                            let got = f64::from(out[corr_index(alpha, beta, p, q, level)]);
                            assert!(
                                (got - expect).abs() < 1e-3 * (1.0 + expect.abs()),
                                "{channels} channels: {got} vs {expect}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn matches_the_definition_inside_the_map() {
        let coords = std::array::from_fn(|i| [10.3 + (i % 3) as f32, 7.6 + (i / 3) as f32]);
        check(CorrelationMode::Reference, coords);
        check(CorrelationMode::SeamAware, coords);
    }

    #[test]
    fn borders_are_zero_padded_or_wrapped() {
        // Straddles the right edge (seam) and the top row.
        let coords = std::array::from_fn(|i| [30.7 + (i % 3) as f32, 0.4 + (i / 3) as f32]);
        check(CorrelationMode::Reference, coords);
        check(CorrelationMode::SeamAware, coords);
        let coords = std::array::from_fn(|i| [-1.2 + (i % 3) as f32, 14.5 + (i / 3) as f32]);
        check(CorrelationMode::Reference, coords);
        check(CorrelationMode::SeamAware, coords);
    }

    #[test]
    fn any_feature_width_matches_the_definition() {
        // Widths whose SIMD split leaves an odd register count or a scalar tail on every instruction set.
        let coords = std::array::from_fn(|i| [30.7 + (i % 3) as f32, 0.4 + (i / 3) as f32]);
        for channels in [1, 3, 17, 64, 96, 100, 129, 256] {
            check_width(channels, CorrelationMode::SeamAware, coords);
            check_width(channels, CorrelationMode::Reference, coords);
        }
    }

    #[test]
    fn mismatched_widths_and_lengths_are_errors() {
        let frame = random_pyramid(64, 16, 32, 4);
        let coords = [[3.0, 4.0]; PATCH_PIXELS];
        let patch = vec![1.0f32; PATCH_PIXELS * FMAP];
        let edges = [CorrEdge {
            patch: &patch,
            frame: &frame,
            coords: &coords,
        }];
        let mut out = vec![0.0; CORR_DIM];
        let err = correlate(&edges, CorrelationMode::SeamAware, &mut out).unwrap_err();
        assert!(matches!(
            err,
            Error::LengthMismatch {
                what: "correlation patch (9 · the target frame's channels)",
                expected: 576,
                found: 1152,
            }
        ));
        let fits = [CorrEdge {
            patch: &patch[..PATCH_PIXELS * 64],
            ..edges[0]
        }];
        correlate(&fits, CorrelationMode::SeamAware, &mut out).unwrap();
        let err = correlate(&fits, CorrelationMode::SeamAware, &mut out[1..]).unwrap_err();
        assert!(err.to_string().contains("correlation output"), "{err}");
    }

    #[test]
    fn non_finite_coordinates_give_zeros() {
        let frame = random_pyramid(FMAP, 16, 32, 3);
        let patch = vec![1.0f32; PATCH_PIXELS * FMAP];
        let coords = [[f32::NAN, 1.0]; PATCH_PIXELS];
        let edges = [CorrEdge {
            patch: &patch,
            frame: &frame,
            coords: &coords,
        }];
        let mut out = vec![1.0; CORR_DIM];
        correlate(&edges, CorrelationMode::SeamAware, &mut out).unwrap();
        assert!(out.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn layout_matches_the_reference_formula() {
        assert_eq!(CORR_DIM, crate::net::CORR_DIM);
        assert_eq!(corr_index(0, 0, 0, 0, 1), 1);
        assert_eq!(corr_index(0, 0, 0, 1, 0), 2);
        assert_eq!(corr_index(0, 1, 0, 0, 0), 18);
        assert_eq!(corr_index(1, 0, 0, 0, 0), 7 * 18);
        assert_eq!(corr_index(6, 6, 2, 2, 1), 881);
    }
}
