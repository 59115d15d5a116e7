//! Correlation of patch features against a frame's feature pyramid (docs/pipeline.md §5.2–§5.3): for every edge and
//! patch pixel, the 7×7 window of bilinearly interpolated dot products around the reprojection, at two
//! levels, in the flat layout the update operator reads.

use pulp::{Arch, Simd, WithSimd};
use rayon::prelude::*;

use super::config::CorrelationMode;
use super::features::{Bf16, FeatureMap, FramePyramid, LEVEL1_POOL, PyramidRef};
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

/// Which code computes the dot products.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// The portable path: `f32` maps through pulp's run-time SIMD dispatch, bfloat16 maps widened one value at
    /// a time.
    Portable,
    /// The fastest kernel the CPU runs, found at run time: on x86-64 with AVX2 and FMA, eight taps of a
    /// window row at a time (channel counts that are multiples of 8 for `f32`, of 16 for bfloat16); anything
    /// else takes [`Kernel::Portable`]. On bfloat16 maps whose width is a multiple of 32, where the CPU has
    /// AVX-512 with its bfloat16 dot products (`avx512bf16`), each patch pixel's features are rounded to
    /// bfloat16 as well and `vdpbf16ps` multiplies 32 channels at once (products exact, sums in `f32`).
    Native,
    /// [`Kernel::Native`] without the AVX-512 bfloat16 kernel: patch features stay `f32` and bfloat16 taps are
    /// widened exactly, as on a CPU without `avx512bf16`. Where the CPU has AVX-512 (`avx512f`) the widening
    /// runs on 512-bit vectors, two taps a register, the same bit for bit as on 256-bit ones.
    NativeWidening,
    /// [`Kernel::NativeWidening`] on 256-bit vectors only, as on a CPU without AVX-512.
    NativeAvx2,
}

/// Which native kernels a run may use, beyond AVX2 and FMA (both `false` where the CPU has no native kernels).
#[derive(Clone, Copy, Debug)]
struct Extensions {
    /// The widening bfloat16 kernel on 512-bit vectors (only where `native::wide_available`).
    wide: bool,
    /// The bfloat16 dot-product kernel (only where `native::bf16_dot_available`).
    bf16_dot: bool,
}

/// Whether [`Kernel::Native`] has a kernel of its own on this CPU (otherwise it runs [`Kernel::Portable`]).
#[must_use]
pub fn native_kernel_available() -> bool {
    native::available()
}

/// Whether [`Kernel::Native`] multiplies bfloat16 maps with AVX-512's bfloat16 dot products on this CPU.
#[must_use]
pub fn bf16_dot_kernel_available() -> bool {
    native::bf16_dot_available()
}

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

/// The taps of one window: the 8×8 grid of map pixels whose bilinear blend gives the 7×7 window at a
/// reprojection, with its fractional offsets.
struct Taps {
    /// Map row of each grid row, `None` outside the map.
    rows: [Option<usize>; GRID],
    /// Map column of each grid column, `None` outside the map (only with [`CorrelationMode::Reference`]:
    /// the seam-aware mode wraps).
    columns: [Option<usize>; GRID],
    dx: f32,
    dy: f32,
}

impl Taps {
    /// The taps around `(x, y)` in a `height × width` map, or `None` for a reprojection too far off (or not
    /// finite), whose window is all zeros.
    #[inline(always)]
    fn new(height: usize, width: usize, [x, y]: [f32; 2], mode: CorrelationMode) -> Option<Self> {
        if !(x.is_finite() && y.is_finite()) || x.abs() > 1e6 || y.abs() > 1e6 {
            return None;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (dx, dy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64 - RADIUS as i64, y0 as i64 - RADIUS as i64);
        let (h, w) = (height as i64, width as i64);
        let rows = std::array::from_fn(|b| {
            let yy = y0 + b as i64;
            (yy >= 0 && yy < h).then_some(yy as usize)
        });
        let columns = std::array::from_fn(|a| {
            let xx = x0 + a as i64;
            if xx >= 0 && xx < w {
                Some(xx as usize)
            } else {
                match mode {
                    CorrelationMode::Reference => None,
                    CorrelationMode::SeamAware => Some(xx.rem_euclid(w) as usize),
                }
            }
        });
        Some(Self {
            rows,
            columns,
            dx,
            dy,
        })
    }
}

/// Zeros at `cell`'s positions of `out`.
#[inline(always)]
fn zero_window(cell: Cell, out: &mut [f32]) {
    let Cell { p, q, level } = cell;
    for alpha in 0..WINDOW {
        for beta in 0..WINDOW {
            out[corr_index(alpha, beta, p, q, level)] = 0.0;
        }
    }
}

/// The bilinear blend of the grid of dot products `raw` (`[row][column]`) into the 7×7 window at `cell`'s
/// positions of `out`.
#[inline(always)]
fn blend(raw: &[[f32; GRID]; GRID], dx: f32, dy: f32, cell: Cell, out: &mut [f32]) {
    let Cell { p, q, level } = cell;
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

/// The 7×7 window for one patch pixel at one level around `(x, y)`, written to `out` at `cell`'s positions
/// (portable `f32` path).
#[inline(always)]
fn window<S: Simd>(
    simd: S,
    feature: &[f32],
    map: &FeatureMap,
    xy: [f32; 2],
    mode: CorrelationMode,
    cell: Cell,
    out: &mut [f32],
) {
    let Some(taps) = Taps::new(map.height, map.width, xy, mode) else {
        zero_window(cell, out);
        return;
    };
    let mut raw = [[0.0f32; GRID]; GRID];
    for (row, yy) in raw.iter_mut().zip(taps.rows) {
        let Some(yy) = yy else { continue };
        for (cell, xx) in row.iter_mut().zip(taps.columns) {
            let Some(xx) = xx else { continue };
            // `feature.len()` is the map's channel count (checked by `correlate`); reading it here rather than
            // `map.channels` lets a constant width reach both operands of the dot product.
            let channels = feature.len();
            let start = (yy * map.width + xx) * channels;
            *cell = dot(simd, feature, &map.data[start..start + channels]);
        }
    }
    blend(&raw, taps.dx, taps.dy, cell, out);
}

/// The 7×7 window for one patch pixel at one level of a bfloat16 map (portable path: each tap widened as it
/// is read, products summed in `f32`).
fn window_bf16(
    feature: &[f32],
    map: &FeatureMap<Bf16>,
    xy: [f32; 2],
    mode: CorrelationMode,
    cell: Cell,
    out: &mut [f32],
) {
    let Some(taps) = Taps::new(map.height, map.width, xy, mode) else {
        zero_window(cell, out);
        return;
    };
    let mut raw = [[0.0f32; GRID]; GRID];
    for (row, yy) in raw.iter_mut().zip(taps.rows) {
        let Some(yy) = yy else { continue };
        for (cell, xx) in row.iter_mut().zip(taps.columns) {
            let Some(xx) = xx else { continue };
            let tap = map.at(yy, xx);
            *cell = feature.iter().zip(tap).map(|(a, b)| a * b.to_f32()).sum();
        }
    }
    blend(&raw, taps.dx, taps.dy, cell, out);
}

/// One edge's correlation input.
#[derive(Clone, Copy, Debug)]
pub struct CorrEdge<'a> {
    /// The patch's level-0 features, `[p][q][C]` with `C` the target frame's channels (the model's `fmap`
    /// width).
    pub patch: &'a [f32],
    /// The target frame's pyramid, in either precision.
    pub frame: PyramidRef<'a>,
    /// Reprojected `(x, y)` of the nine patch pixels in the target frame, row-major, feature pixels.
    pub coords: &'a [[f32; 2]; PATCH_PIXELS],
}

/// The portable correlation of a run of edges, monomorphised for one SIMD instruction set.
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
            match edge.frame {
                PyramidRef::F32(frame) => {
                    let channels = frame.level0.channels;
                    if channels == REFERENCE_CHANNELS {
                        // The reference width as a constant: the dot products get fixed trip counts
                        // (unrolled).
                        edge_windows(
                            simd,
                            edge.patch,
                            frame,
                            edge.coords,
                            REFERENCE_CHANNELS,
                            self.mode,
                            out,
                        );
                    } else {
                        edge_windows(simd, edge.patch, frame, edge.coords, channels, self.mode, out);
                    }
                }
                PyramidRef::Bf16(frame) => edge_windows_bf16(edge.patch, frame, edge.coords, self.mode, out),
            }
        }
    }
}

/// The reference model's matching width, for which the dot products are specialised.
const REFERENCE_CHANNELS: usize = crate::net::FMAP_DIM;

/// The two levels' reprojections of patch pixel `pixel`.
#[inline(always)]
fn level_coords(coords: &[[f32; 2]; PATCH_PIXELS], pixel: usize) -> [[f32; 2]; 2] {
    let [x, y] = coords[pixel];
    let s = LEVEL1_POOL as f32;
    [[x, y], [x / s, y / s]]
}

/// Both levels' windows of every patch pixel of one edge whose features have `channels` channels.
#[inline(always)]
fn edge_windows<S: Simd>(
    simd: S,
    patch: &[f32],
    frame: &FramePyramid,
    coords: &[[f32; 2]; PATCH_PIXELS],
    channels: usize,
    mode: CorrelationMode,
    out: &mut [f32],
) {
    for p in 0..PATCH {
        for q in 0..PATCH {
            let pixel = p * PATCH + q;
            let feature = &patch[pixel * channels..(pixel + 1) * channels];
            let [xy0, xy1] = level_coords(coords, pixel);
            window(
                simd,
                feature,
                &frame.level0,
                xy0,
                mode,
                Cell { p, q, level: 0 },
                out,
            );
            window(
                simd,
                feature,
                &frame.level1,
                xy1,
                mode,
                Cell { p, q, level: 1 },
                out,
            );
        }
    }
}

/// [`edge_windows`] for a bfloat16 pyramid, portable.
fn edge_windows_bf16(
    patch: &[f32],
    frame: &FramePyramid<Bf16>,
    coords: &[[f32; 2]; PATCH_PIXELS],
    mode: CorrelationMode,
    out: &mut [f32],
) {
    let channels = frame.level0.channels;
    for p in 0..PATCH {
        for q in 0..PATCH {
            let pixel = p * PATCH + q;
            let feature = &patch[pixel * channels..(pixel + 1) * channels];
            let [xy0, xy1] = level_coords(coords, pixel);
            window_bf16(feature, &frame.level0, xy0, mode, Cell { p, q, level: 0 }, out);
            window_bf16(feature, &frame.level1, xy1, mode, Cell { p, q, level: 1 }, out);
        }
    }
}

/// Fills `out` (`edges.len() · CORR_DIM`) with each edge's correlation features, edges in parallel, with
/// [`Kernel::Native`]. Dot products run over the feature channels (any number of them) in the widest SIMD the
/// CPU offers, so the last bits depend on the instruction set.
///
/// Each edge's patch must hold `PATCH_PIXELS` vectors as wide as its target frame's levels.
pub fn correlate(edges: &[CorrEdge<'_>], mode: CorrelationMode, out: &mut [f32]) -> Result<()> {
    correlate_with(edges, mode, Kernel::Native, out)
}

/// [`correlate`] with the dot products of `kernel`.
pub fn correlate_with(
    edges: &[CorrEdge<'_>],
    mode: CorrelationMode,
    kernel: Kernel,
    out: &mut [f32],
) -> Result<()> {
    if out.len() != edges.len() * CORR_DIM {
        return Err(Error::LengthMismatch {
            what: "correlation output (edges · 882)",
            expected: edges.len() * CORR_DIM,
            found: out.len(),
        });
    }
    for edge in edges {
        let (channels, level1) = edge.frame.channels();
        if edge.patch.len() != PATCH_PIXELS * channels {
            return Err(Error::LengthMismatch {
                what: "correlation patch (9 · the target frame's channels)",
                expected: PATCH_PIXELS * channels,
                found: edge.patch.len(),
            });
        }
        if level1 != channels {
            return Err(Error::LengthMismatch {
                what: "correlation level-1 channels (those of level 0)",
                expected: channels,
                found: level1,
            });
        }
    }
    let native = kernel != Kernel::Portable && native::available();
    let extensions = Extensions {
        wide: kernel != Kernel::NativeAvx2 && native::wide_available(),
        bf16_dot: kernel == Kernel::Native && native::bf16_dot_available(),
    };
    let arch = Arch::new();
    out.par_chunks_mut(CORR_DIM * EDGES_PER_TASK)
        .zip(edges.par_chunks(EDGES_PER_TASK))
        .for_each(|(out, edges)| {
            if native {
                native::correlate_run(edges, mode, extensions, out, |edges, out| {
                    arch.dispatch(Task { edges, mode, out });
                });
            } else {
                arch.dispatch(Task { edges, mode, out });
            }
        });
    Ok(())
}

/// The native kernels (x86-64 with AVX2 and FMA), the only `unsafe` code of the correlation.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod native;

/// No native kernels off x86-64: [`Kernel::Native`] runs the portable path.
#[cfg(not(target_arch = "x86_64"))]
mod native {
    use super::{CorrEdge, CorrelationMode, Extensions};

    pub(super) fn available() -> bool {
        false
    }

    pub(super) fn wide_available() -> bool {
        false
    }

    pub(super) fn bf16_dot_available() -> bool {
        false
    }

    pub(super) fn correlate_run(
        edges: &[CorrEdge<'_>],
        _: CorrelationMode,
        _: Extensions,
        out: &mut [f32],
        mut portable: impl FnMut(&[CorrEdge<'_>], &mut [f32]),
    ) {
        portable(edges, out);
    }
}

#[cfg(test)]
mod tests;
