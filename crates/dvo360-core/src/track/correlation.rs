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
    /// else takes [`Kernel::Portable`].
    Native,
}

/// Whether [`Kernel::Native`] has a kernel of its own on this CPU (otherwise it runs [`Kernel::Portable`]).
#[must_use]
pub fn native_kernel_available() -> bool {
    native::available()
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
    let native = kernel == Kernel::Native && native::available();
    let arch = Arch::new();
    out.par_chunks_mut(CORR_DIM * EDGES_PER_TASK)
        .zip(edges.par_chunks(EDGES_PER_TASK))
        .for_each(|(out, edges)| {
            if native {
                native::correlate_run(edges, mode, out, |edges, out| {
                    arch.dispatch(Task { edges, mode, out });
                });
            } else {
                arch.dispatch(Task { edges, mode, out });
            }
        });
    Ok(())
}

/// The native kernels: x86-64 with AVX2 and FMA. The vector loads and stores of the intrinsics take raw
/// pointers, hence `unsafe` here (and only here), each use bounded by a length checked beside it; the kernels
/// run only after [`available`] found the instructions.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod native {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_and_si256, _mm256_castsi256_ps, _mm256_fmadd_ps, _mm256_hadd_ps,
        _mm256_loadu_ps, _mm256_loadu_si256, _mm256_permute2f128_ps, _mm256_set1_epi32, _mm256_setzero_ps,
        _mm256_slli_epi32, _mm256_storeu_ps,
    };

    use super::{
        Bf16, CORR_DIM, Cell, CorrEdge, CorrelationMode, FeatureMap, GRID, PATCH, PyramidRef, Taps, blend,
        level_coords, zero_window,
    };

    /// AVX2 and FMA, detected once.
    pub(super) fn available() -> bool {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }

    /// The correlation of a run of edges; edges whose widths the kernels do not take go to `portable`, one
    /// at a time. Only called when [`available`].
    pub(super) fn correlate_run(
        edges: &[CorrEdge<'_>],
        mode: CorrelationMode,
        out: &mut [f32],
        mut portable: impl FnMut(&[CorrEdge<'_>], &mut [f32]),
    ) {
        let mut scratch = Scratch::default();
        for (e, (out, edge)) in out.chunks_exact_mut(CORR_DIM).zip(edges).enumerate() {
            let taken = match edge.frame {
                PyramidRef::F32(frame) if frame.level0.channels.is_multiple_of(8) => {
                    // SAFETY: `available` found AVX2 and FMA (the caller's contract).
                    unsafe {
                        edge_f32(
                            edge.patch,
                            [&frame.level0, &frame.level1],
                            edge.coords,
                            mode,
                            &mut scratch,
                            out,
                        )
                    };
                    true
                }
                PyramidRef::Bf16(frame) if frame.level0.channels.is_multiple_of(16) => {
                    // SAFETY: as above.
                    unsafe {
                        edge_bf16(
                            edge.patch,
                            [&frame.level0, &frame.level1],
                            edge.coords,
                            mode,
                            &mut scratch,
                            out,
                        )
                    };
                    true
                }
                _ => false,
            };
            if !taken {
                portable(&edges[e..=e], out);
            }
        }
    }

    /// Buffers reused across a run's edges.
    #[derive(Default)]
    struct Scratch {
        zeros_f32: Vec<f32>,
        zeros_bf16: Vec<Bf16>,
        /// A patch pixel's features split into even and odd channels.
        even: Vec<f32>,
        odd: Vec<f32>,
    }

    /// The eight lane sums of `acc`, in order, in one register.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn sum8(acc: [__m256; GRID]) -> __m256 {
        // Pairwise horizontal adds: after two rounds lane `i` of the low (high) 128 bits holds the sum of the
        // low (high) half of accumulator `i` (`i` in 0..4 from the first pair, 4..8 from the second).
        let h01 = _mm256_hadd_ps(acc[0], acc[1]);
        let h23 = _mm256_hadd_ps(acc[2], acc[3]);
        let h45 = _mm256_hadd_ps(acc[4], acc[5]);
        let h67 = _mm256_hadd_ps(acc[6], acc[7]);
        let h0123 = _mm256_hadd_ps(h01, h23);
        let h4567 = _mm256_hadd_ps(h45, h67);
        let low = _mm256_permute2f128_ps::<0x20>(h0123, h4567);
        let high = _mm256_permute2f128_ps::<0x31>(h0123, h4567);
        _mm256_add_ps(low, high)
    }

    /// The dot products of `feature` with the eight `f32` taps of one grid row, each as long as `feature`,
    /// whose length is a multiple of 8.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn row_f32(feature: &[f32], taps: [&[f32]; GRID], out: &mut [f32; GRID]) {
        let n = feature.len();
        debug_assert!(n.is_multiple_of(8) && taps.iter().all(|t| t.len() == n));
        if taps.iter().any(|t| t.len() != n) {
            return;
        }
        let mut acc = [_mm256_setzero_ps(); GRID];
        let mut c = 0;
        while c + 8 <= n {
            // SAFETY: `c + 8 <= n` and every slice read here holds `n` values.
            let a = unsafe { _mm256_loadu_ps(feature.as_ptr().add(c)) };
            for (acc, tap) in acc.iter_mut().zip(&taps) {
                // SAFETY: as above.
                let b = unsafe { _mm256_loadu_ps(tap.as_ptr().add(c)) };
                *acc = _mm256_fmadd_ps(a, b, *acc);
            }
            c += 8;
        }
        // SAFETY: `out` holds 8 values.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum8(acc)) };
    }

    /// The dot products of a feature (split into its even channels `even` and odd channels `odd`) with the
    /// eight bfloat16 taps of one grid row, each twice as long as `even`, whose length is a multiple of 8.
    ///
    /// A 256-bit load holds 16 bfloat16 channels, two per 32-bit lane: shifted up 16 bits the lane is the even
    /// channel's `f32`, masked to its upper half the odd one's, both exact.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn row_bf16(even: &[f32], odd: &[f32], taps: [&[Bf16]; GRID], out: &mut [f32; GRID]) {
        let n = even.len();
        debug_assert!(n.is_multiple_of(8) && odd.len() == n && taps.iter().all(|t| t.len() == 2 * n));
        if odd.len() != n || taps.iter().any(|t| t.len() != 2 * n) {
            return;
        }
        let high = _mm256_set1_epi32(0xffff_0000_u32 as i32);
        let mut acc = [_mm256_setzero_ps(); GRID];
        let mut c = 0;
        while c + 8 <= n {
            // SAFETY: `c + 8 <= n`, and `even` and `odd` hold `n` values.
            let (ae, ao) = unsafe {
                (
                    _mm256_loadu_ps(even.as_ptr().add(c)),
                    _mm256_loadu_ps(odd.as_ptr().add(c)),
                )
            };
            for (acc, tap) in acc.iter_mut().zip(&taps) {
                // SAFETY: the tap holds `2n` 16-bit values and this reads 16 of them from `2c`, `2c + 16 <= 2n`.
                let b = unsafe { _mm256_loadu_si256(tap.as_ptr().add(2 * c).cast()) };
                let be = _mm256_castsi256_ps(_mm256_slli_epi32::<16>(b));
                let bo = _mm256_castsi256_ps(_mm256_and_si256(b, high));
                *acc = _mm256_fmadd_ps(ae, be, *acc);
                *acc = _mm256_fmadd_ps(ao, bo, *acc);
            }
            c += 8;
        }
        // SAFETY: `out` holds 8 values.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum8(acc)) };
    }

    /// The eight taps of grid row `yy` of `map` (zeros for columns outside it).
    #[inline(always)]
    fn row_taps<'m, T>(map: &'m FeatureMap<T>, taps: &Taps, yy: usize, zeros: &'m [T]) -> [&'m [T]; GRID] {
        let c = map.channels;
        std::array::from_fn(|a| match taps.columns[a] {
            Some(xx) => {
                let start = (yy * map.width + xx) * c;
                &map.data[start..start + c]
            }
            None => zeros,
        })
    }

    /// Both levels' windows of every patch pixel of one edge on an `f32` pyramid (`levels`).
    #[target_feature(enable = "avx2,fma")]
    fn edge_f32(
        patch: &[f32],
        levels: [&FeatureMap; 2],
        coords: &[[f32; 2]; super::PATCH_PIXELS],
        mode: CorrelationMode,
        scratch: &mut Scratch,
        out: &mut [f32],
    ) {
        let channels = levels[0].channels;
        scratch.zeros_f32.resize(channels, 0.0);
        let zeros = &scratch.zeros_f32;
        for p in 0..PATCH {
            for q in 0..PATCH {
                let pixel = p * PATCH + q;
                let feature = &patch[pixel * channels..(pixel + 1) * channels];
                for (level, (map, xy)) in levels.iter().zip(level_coords(coords, pixel)).enumerate() {
                    let cell = Cell { p, q, level };
                    let Some(taps) = Taps::new(map.height, map.width, xy, mode) else {
                        zero_window(cell, out);
                        continue;
                    };
                    let mut raw = [[0.0f32; GRID]; GRID];
                    for (row, yy) in raw.iter_mut().zip(taps.rows) {
                        if let Some(yy) = yy {
                            row_f32(feature, row_taps(map, &taps, yy, zeros), row);
                        }
                    }
                    blend(&raw, taps.dx, taps.dy, cell, out);
                }
            }
        }
    }

    /// [`edge_f32`] on a bfloat16 pyramid.
    #[target_feature(enable = "avx2,fma")]
    fn edge_bf16(
        patch: &[f32],
        levels: [&FeatureMap<Bf16>; 2],
        coords: &[[f32; 2]; super::PATCH_PIXELS],
        mode: CorrelationMode,
        scratch: &mut Scratch,
        out: &mut [f32],
    ) {
        let channels = levels[0].channels;
        scratch.zeros_bf16.resize(channels, Bf16::default());
        let Scratch {
            zeros_bf16: zeros,
            even,
            odd,
            ..
        } = scratch;
        for p in 0..PATCH {
            for q in 0..PATCH {
                let pixel = p * PATCH + q;
                let feature = &patch[pixel * channels..(pixel + 1) * channels];
                even.clear();
                odd.clear();
                even.extend(feature.iter().step_by(2));
                odd.extend(feature.iter().skip(1).step_by(2));
                for (level, (map, xy)) in levels.iter().zip(level_coords(coords, pixel)).enumerate() {
                    let cell = Cell { p, q, level };
                    let Some(taps) = Taps::new(map.height, map.width, xy, mode) else {
                        zero_window(cell, out);
                        continue;
                    };
                    let mut raw = [[0.0f32; GRID]; GRID];
                    for (row, yy) in raw.iter_mut().zip(taps.rows) {
                        if let Some(yy) = yy {
                            row_bf16(even, odd, row_taps(map, &taps, yy, zeros), row);
                        }
                    }
                    blend(&raw, taps.dx, taps.dy, cell, out);
                }
            }
        }
    }
}

/// No native kernels off x86-64: [`Kernel::Native`] runs the portable path.
#[cfg(not(target_arch = "x86_64"))]
mod native {
    use super::{CorrEdge, CorrelationMode};

    pub(super) fn available() -> bool {
        false
    }

    pub(super) fn correlate_run(
        edges: &[CorrEdge<'_>],
        _: CorrelationMode,
        out: &mut [f32],
        mut portable: impl FnMut(&[CorrEdge<'_>], &mut [f32]),
    ) {
        portable(edges, out);
    }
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
            frame: PyramidRef::F32(&frame),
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
            frame: PyramidRef::F32(&frame),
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
            frame: PyramidRef::F32(&frame),
            coords: &coords,
        }];
        let mut out = vec![1.0; CORR_DIM];
        correlate(&edges, CorrelationMode::SeamAware, &mut out).unwrap();
        assert!(out.iter().all(|&v| v == 0.0));
    }

    /// `edges` random edges on `frames`: patches of random features, reprojections spread over the map,
    /// beyond its borders and across the seam, a few not finite.
    fn random_edges(channels: usize, edges: usize, seed: u64) -> (Vec<f32>, Vec<[[f32; 2]; PATCH_PIXELS]>) {
        let mut r = rng(seed);
        let patches: Vec<f32> = (0..edges * PATCH_PIXELS * channels)
            .map(|_| r.random_range(-1.0f32..1.0))
            .collect();
        let coords = (0..edges)
            .map(|e| {
                let (x, y) = (r.random_range(-4.0f32..36.0), r.random_range(-4.0f32..20.0));
                let skew = r.random_range(-0.3f32..0.3);
                std::array::from_fn(|i| {
                    let (q, p) = ((i % 3) as f32, (i / 3) as f32);
                    if e % 17 == 5 && i == 4 {
                        [f32::NAN, y]
                    } else {
                        [x + q + skew * p, y + p - skew * q]
                    }
                })
            })
            .collect();
        (patches, coords)
    }

    fn run(
        patches: &[f32],
        coords: &[[[f32; 2]; PATCH_PIXELS]],
        frame: PyramidRef<'_>,
        mode: CorrelationMode,
        kernel: Kernel,
    ) -> Vec<f32> {
        let stride = patches.len() / coords.len();
        let edges: Vec<CorrEdge<'_>> = coords
            .iter()
            .enumerate()
            .map(|(e, coords)| CorrEdge {
                patch: &patches[e * stride..(e + 1) * stride],
                frame,
                coords,
            })
            .collect();
        let mut out = vec![f32::NAN; coords.len() * CORR_DIM];
        correlate_with(&edges, mode, kernel, &mut out).unwrap();
        out
    }

    /// A bfloat16 pyramid widened back to `f32`: the exact values the bfloat16 path multiplies.
    fn widened(p: &FramePyramid<Bf16>) -> FramePyramid {
        let widen = |m: &FeatureMap<Bf16>| FeatureMap {
            height: m.height,
            width: m.width,
            channels: m.channels,
            data: m.data.iter().map(|v| v.to_f32()).collect(),
        };
        FramePyramid {
            level0: widen(&p.level0),
            level1: widen(&p.level1),
        }
    }

    /// The kernels sum in different orders: outputs agree to `f32` rounding of sums of about `C` terms of
    /// magnitude ≤ 1.
    fn assert_close(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(x.is_finite() && y.is_finite(), "{what}: output {i} not finite");
            assert!(
                (x - y).abs() <= 1e-5 * (1.0 + x.abs()) * 16.0,
                "{what}: output {i}: {x} vs {y}"
            );
        }
    }

    #[test]
    fn native_and_portable_kernels_agree() {
        // 128 and 64 take the native kernels in both precisions, 24 the native f32 kernel and the portable
        // bfloat16 one, 20 the portable ones.
        for channels in [128, 64, 24, 20] {
            let frame = random_pyramid(channels, 16, 32, 5);
            let mut rounded = FramePyramid::<Bf16>::default();
            rounded.fill_rounded(&frame);
            let (patches, coords) = random_edges(channels, 70, 6);
            for mode in [CorrelationMode::SeamAware, CorrelationMode::Reference] {
                for pyramid in [PyramidRef::F32(&frame), PyramidRef::Bf16(&rounded)] {
                    let portable = run(&patches, &coords, pyramid, mode, Kernel::Portable);
                    let native = run(&patches, &coords, pyramid, mode, Kernel::Native);
                    assert_close(&native, &portable, &format!("{channels} channels, {mode:?}"));
                }
            }
        }
    }

    #[test]
    fn bfloat16_maps_correlate_their_own_values() {
        // The bfloat16 path is the f32 path on the rounded values (products and sums in f32), for either
        // kernel.
        for channels in [128, 32, 20] {
            let frame = random_pyramid(channels, 16, 32, 7);
            let mut rounded = FramePyramid::<Bf16>::default();
            rounded.fill_rounded(&frame);
            let wide = widened(&rounded);
            let (patches, coords) = random_edges(channels, 40, 8);
            let mode = CorrelationMode::SeamAware;
            let exact = run(&patches, &coords, PyramidRef::F32(&wide), mode, Kernel::Portable);
            for kernel in [Kernel::Portable, Kernel::Native] {
                let got = run(&patches, &coords, PyramidRef::Bf16(&rounded), mode, kernel);
                assert_close(&got, &exact, &format!("{channels} channels, {kernel:?}"));
            }
        }
    }

    #[test]
    fn bfloat16_parity_with_the_f32_path() {
        // Rounding a tap to bfloat16 moves it by at most 2⁻⁸ of its magnitude, so each output moves by at most
        // 2⁻⁸ of the same correlation taken over magnitudes (|patch| against |map|), plus f32 rounding.
        let channels = FMAP;
        let frame = random_pyramid(channels, 16, 32, 9);
        let mut rounded = FramePyramid::<Bf16>::default();
        rounded.fill_rounded(&frame);
        let (patches, coords) = random_edges(channels, 60, 10);
        let mut magnitudes = frame.clone();
        for v in magnitudes
            .level0
            .data
            .iter_mut()
            .chain(magnitudes.level1.data.iter_mut())
        {
            *v = v.abs();
        }
        let abs_patches: Vec<f32> = patches.iter().map(|v| v.abs()).collect();
        let mode = CorrelationMode::SeamAware;
        let exact = run(&patches, &coords, PyramidRef::F32(&frame), mode, Kernel::Portable);
        let bound = run(
            &abs_patches,
            &coords,
            PyramidRef::F32(&magnitudes),
            mode,
            Kernel::Portable,
        );
        let got = run(
            &patches,
            &coords,
            PyramidRef::Bf16(&rounded),
            mode,
            Kernel::Native,
        );
        let (mut err_sum, mut abs_sum) = (0.0f64, 0.0f64);
        for (i, ((g, e), b)) in got.iter().zip(&exact).zip(&bound).enumerate() {
            let allowed = b / 256.0 + 1e-4 * (1.0 + b);
            assert!(
                (g - e).abs() <= allowed,
                "output {i}: {g} vs {e} (allowed {allowed})"
            );
            err_sum += f64::from((g - e).abs());
            abs_sum += f64::from(e.abs());
        }
        // The rounding errors are unbiased and average out well below the bound.
        let relative = err_sum / abs_sum;
        assert!(
            relative > 0.0 && relative < 1e-2,
            "mean relative error {relative}"
        );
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
