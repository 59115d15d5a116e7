//! The native kernels: x86-64 with AVX2 and FMA, and one with AVX-512's bfloat16 dot products. The vector loads
//! and stores of the intrinsics take raw pointers, hence `unsafe` here (and only here), each use bounded by a
//! length checked beside it; the kernels run only after [`available`] (or [`bf16_dot_available`]) found the
//! instructions.

use std::arch::x86_64::{
    __m256, __m512, __m512bh, _mm256_add_ps, _mm256_and_si256, _mm256_castpd_ps, _mm256_castps_pd,
    _mm256_castsi256_ps, _mm256_fmadd_ps, _mm256_hadd_ps, _mm256_loadu_ps, _mm256_loadu_si256,
    _mm256_permute2f128_ps, _mm256_set1_epi32, _mm256_setzero_ps, _mm256_slli_epi32, _mm256_storeu_ps,
    _mm512_and_si512, _mm512_castpd_ps, _mm512_castpd256_pd512, _mm512_castps_pd, _mm512_castps512_ps256,
    _mm512_castsi256_si512, _mm512_castsi512_ps, _mm512_dpbf16_ps, _mm512_extractf64x4_pd, _mm512_fmadd_ps,
    _mm512_insertf64x4, _mm512_inserti64x4, _mm512_loadu_si512, _mm512_set1_epi32, _mm512_setzero_ps,
    _mm512_slli_epi32,
};

use super::{
    Bf16, CORR_DIM, Cell, CorrEdge, CorrelationMode, Extensions, FeatureMap, GRID, PATCH, PyramidRef, Taps,
    blend, level_coords, zero_window,
};

/// AVX2 and FMA, detected once.
pub(super) fn available() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// AVX-512 (foundation) as well, detected once: the widening kernel on 512-bit vectors.
pub(super) fn wide_available() -> bool {
    available() && std::is_x86_feature_detected!("avx512f")
}

/// AVX-512 with its bfloat16 dot products (`vdpbf16ps`) as well, detected once.
pub(super) fn bf16_dot_available() -> bool {
    available() && std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bf16")
}

/// The correlation of a run of edges; edges whose widths the kernels do not take go to `portable`, one
/// at a time. Only called when [`available`]. With `bf16_dot`, bfloat16 maps whose width is a multiple of
/// 32 take the AVX-512 BF16 kernel; with `wide`, the others the widening kernel on 512-bit vectors.
pub(super) fn correlate_run(
    edges: &[CorrEdge<'_>],
    mode: CorrelationMode,
    Extensions { wide, bf16_dot }: Extensions,
    out: &mut [f32],
    mut portable: impl FnMut(&[CorrEdge<'_>], &mut [f32]),
) {
    let mut scratch = Scratch::default();
    if bf16_dot {
        // A loop of its own; edges it does not take go to the widening kernels one at a time.
        for (e, (row, edge)) in out.chunks_exact_mut(CORR_DIM).zip(edges).enumerate() {
            match edge.frame {
                PyramidRef::Bf16(frame) if frame.level0.channels.is_multiple_of(32) => {
                    // SAFETY: the caller found AVX-512 with its bfloat16 instructions (`bf16_dot`).
                    unsafe {
                        edge_bf16_dot(
                            edge.patch,
                            [&frame.level0, &frame.level1],
                            edge.coords,
                            mode,
                            &mut scratch,
                            row,
                        )
                    };
                }
                _ => widening_run(&edges[e..=e], mode, wide, &mut scratch, row, &mut portable),
            }
        }
    } else {
        widening_run(edges, mode, wide, &mut scratch, out, &mut portable);
    }
}

/// [`correlate_run`] with the widening kernels (bfloat16 maps on 512-bit vectors with `wide`).
fn widening_run(
    edges: &[CorrEdge<'_>],
    mode: CorrelationMode,
    wide: bool,
    scratch: &mut Scratch,
    out: &mut [f32],
    portable: &mut impl FnMut(&[CorrEdge<'_>], &mut [f32]),
) {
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
                        scratch,
                        out,
                    )
                };
                true
            }
            PyramidRef::Bf16(frame) if frame.level0.channels.is_multiple_of(16) => {
                let levels = [&frame.level0, &frame.level1];
                if wide {
                    // SAFETY: the caller found AVX-512 (`wide`), and `available` AVX2 and FMA.
                    unsafe { edge_bf16_wide(edge.patch, levels, edge.coords, mode, scratch, out) };
                } else {
                    // SAFETY: as above.
                    unsafe { edge_bf16(edge.patch, levels, edge.coords, mode, scratch, out) };
                }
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
    /// A patch pixel's features rounded to bfloat16.
    rounded: Vec<Bf16>,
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

/// [`row_bf16`] on 512-bit vectors: each register holds the eight lanes of two taps, and every lane goes
/// through the same fused multiply-adds in the same order as in [`row_bf16`], so the sums are the same bit
/// for bit with half the instructions.
#[inline]
#[target_feature(enable = "avx2,fma,avx512f")]
fn row_bf16_wide(even: &[f32], odd: &[f32], taps: [&[Bf16]; GRID], out: &mut [f32; GRID]) {
    let n = even.len();
    debug_assert!(n.is_multiple_of(8) && odd.len() == n && taps.iter().all(|t| t.len() == 2 * n));
    if odd.len() != n || taps.iter().any(|t| t.len() != 2 * n) {
        return;
    }
    let high = _mm512_set1_epi32(0xffff_0000_u32 as i32);
    // The same eight values in both halves.
    let twice = |v: __m256| {
        let v = _mm256_castps_pd(v);
        _mm512_castpd_ps(_mm512_insertf64x4::<1>(_mm512_castpd256_pd512(v), v))
    };
    let mut acc = [_mm512_setzero_ps(); GRID / 2];
    let mut c = 0;
    while c + 8 <= n {
        // SAFETY: `c + 8 <= n`, and `even` and `odd` hold `n` values.
        let (ae, ao) = unsafe {
            (
                twice(_mm256_loadu_ps(even.as_ptr().add(c))),
                twice(_mm256_loadu_ps(odd.as_ptr().add(c))),
            )
        };
        for (k, acc) in acc.iter_mut().enumerate() {
            // SAFETY: each tap holds `2n` 16-bit values and this reads 16 of them from `2c`, `2c + 16 <= 2n`.
            let b = unsafe {
                let low = _mm256_loadu_si256(taps[2 * k].as_ptr().add(2 * c).cast());
                let high = _mm256_loadu_si256(taps[2 * k + 1].as_ptr().add(2 * c).cast());
                _mm512_inserti64x4::<1>(_mm512_castsi256_si512(low), high)
            };
            let be = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(b));
            let bo = _mm512_castsi512_ps(_mm512_and_si512(b, high));
            *acc = _mm512_fmadd_ps(ae, be, *acc);
            *acc = _mm512_fmadd_ps(ao, bo, *acc);
        }
        c += 8;
    }
    // Back to one eight-lane sum per tap, in the order of `row_bf16`.
    let half = |v: __m512, upper: bool| {
        if upper {
            _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(v)))
        } else {
            _mm512_castps512_ps256(v)
        }
    };
    let sums = [
        half(acc[0], false),
        half(acc[0], true),
        half(acc[1], false),
        half(acc[1], true),
        half(acc[2], false),
        half(acc[2], true),
        half(acc[3], false),
        half(acc[3], true),
    ];
    // SAFETY: `out` holds 8 values.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum8(sums)) };
}

/// The dot products of a feature rounded to bfloat16 with the eight bfloat16 taps of one grid row, all of a
/// length that is a multiple of 32: `vdpbf16ps` multiplies 32 pairs of bfloat16 values exactly and adds each
/// two neighbours' products into one of sixteen `f32` sums.
#[inline]
#[target_feature(enable = "avx2,fma,avx512f,avx512bf16")]
fn row_bf16_dot(feature: &[Bf16], taps: [&[Bf16]; GRID], out: &mut [f32; GRID]) {
    let n = feature.len();
    debug_assert!(n.is_multiple_of(32) && taps.iter().all(|t| t.len() == n));
    if taps.iter().any(|t| t.len() != n) {
        return;
    }
    let load = |values: &[Bf16], c: usize| -> __m512bh {
        // SAFETY: the loop below reads 32 values from `c` with `c + 32 <= n`, the length of `feature` and of
        // every tap; `__m512bh` is 32 bfloat16 values, the 64 bytes of the integer vector.
        unsafe { std::mem::transmute(_mm512_loadu_si512(values.as_ptr().add(c).cast())) }
    };
    let mut acc = [_mm512_setzero_ps(); GRID];
    let mut c = 0;
    while c + 32 <= n {
        let a = load(feature, c);
        for (acc, tap) in acc.iter_mut().zip(&taps) {
            *acc = _mm512_dpbf16_ps(*acc, a, load(tap, c));
        }
        c += 32;
    }
    // Each sum's sixteen lanes folded to eight, then the eight-lane sums of the AVX2 kernel.
    let halves = acc.map(|v: __m512| {
        let high = _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(v)));
        _mm256_add_ps(_mm512_castps512_ps256(v), high)
    });
    // SAFETY: `out` holds 8 values.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum8(halves)) };
}

/// The eight taps of grid row `yy` of `map` (zeros for columns outside it).
#[inline(always)]
fn row_taps<'m, T>(map: &'m FeatureMap<T>, taps: &Taps, yy: usize, zeros: &'m [T]) -> [&'m [T]; GRID] {
    // The eight taps written out: `std::array::from_fn`, shared by the kernels, was left as a call returning
    // the slices through memory once a third kernel used it, and a loop over a row of `zeros` compiled to
    // slower code (each a tenth slower in the tracker).
    const _: () = assert!(GRID == 8);
    let c = map.channels;
    let tap = |a: usize| match taps.columns[a] {
        Some(xx) => {
            let start = (yy * map.width + xx) * c;
            &map.data[start..start + c]
        }
        None => zeros,
    };
    [tap(0), tap(1), tap(2), tap(3), tap(4), tap(5), tap(6), tap(7)]
}

/// Both levels' windows of patch pixel `(p, q)` of an edge: the taps of each level around its reprojection,
/// `row` on each grid row inside the map (its eight taps, its eight dot products), and the blend into `out`;
/// zeros for a reprojection too far off.
#[inline(always)]
fn pixel_windows<T>(
    levels: [&FeatureMap<T>; 2],
    coords: &[[f32; 2]; super::PATCH_PIXELS],
    (p, q): (usize, usize),
    mode: CorrelationMode,
    zeros: &[T],
    out: &mut [f32],
    mut row: impl FnMut([&[T]; GRID], &mut [f32; GRID]),
) {
    for (level, (map, xy)) in levels.iter().zip(level_coords(coords, p * PATCH + q)).enumerate() {
        let cell = Cell { p, q, level };
        let Some(taps) = Taps::new(map.height, map.width, xy, mode) else {
            zero_window(cell, out);
            continue;
        };
        let mut raw = [[0.0f32; GRID]; GRID];
        for (sums, yy) in raw.iter_mut().zip(taps.rows) {
            if let Some(yy) = yy {
                row(row_taps(map, &taps, yy, zeros), sums);
            }
        }
        blend(&raw, taps.dx, taps.dy, cell, out);
    }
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
            pixel_windows(levels, coords, (p, q), mode, zeros, out, |taps, sums| {
                row_f32(feature, taps, sums);
            });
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
    edge_widening(
        patch,
        levels,
        coords,
        mode,
        scratch,
        out,
        |even, odd, taps, sums| {
            row_bf16(even, odd, taps, sums);
        },
    );
}

/// [`edge_bf16`] on 512-bit vectors ([`row_bf16_wide`]), the same bit for bit.
#[target_feature(enable = "avx2,fma,avx512f")]
fn edge_bf16_wide(
    patch: &[f32],
    levels: [&FeatureMap<Bf16>; 2],
    coords: &[[f32; 2]; super::PATCH_PIXELS],
    mode: CorrelationMode,
    scratch: &mut Scratch,
    out: &mut [f32],
) {
    edge_widening(
        patch,
        levels,
        coords,
        mode,
        scratch,
        out,
        |even, odd, taps, sums| {
            row_bf16_wide(even, odd, taps, sums);
        },
    );
}

/// Both levels' windows of every patch pixel of one edge on a bfloat16 pyramid, each pixel's features split
/// into even and odd channels for `row`.
#[inline(always)]
fn edge_widening(
    patch: &[f32],
    levels: [&FeatureMap<Bf16>; 2],
    coords: &[[f32; 2]; super::PATCH_PIXELS],
    mode: CorrelationMode,
    scratch: &mut Scratch,
    out: &mut [f32],
    row: impl Fn(&[f32], &[f32], [&[Bf16]; GRID], &mut [f32; GRID]),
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
            pixel_windows(levels, coords, (p, q), mode, zeros, out, |taps, sums| {
                row(even, odd, taps, sums);
            });
        }
    }
}

/// [`edge_bf16`] with each patch pixel's features rounded to bfloat16 and the AVX-512 dot products.
#[target_feature(enable = "avx2,fma,avx512f,avx512bf16")]
fn edge_bf16_dot(
    patch: &[f32],
    levels: [&FeatureMap<Bf16>; 2],
    coords: &[[f32; 2]; super::PATCH_PIXELS],
    mode: CorrelationMode,
    scratch: &mut Scratch,
    out: &mut [f32],
) {
    let channels = levels[0].channels;
    scratch.zeros_bf16.resize(channels, Bf16::default());
    scratch.rounded.resize(channels, Bf16::default());
    let Scratch {
        zeros_bf16: zeros,
        rounded,
        ..
    } = scratch;
    for p in 0..PATCH {
        for q in 0..PATCH {
            let pixel = p * PATCH + q;
            // One loop over a buffer of the right size, which the compiler turns into vector code.
            for (r, &v) in rounded
                .iter_mut()
                .zip(&patch[pixel * channels..(pixel + 1) * channels])
            {
                *r = Bf16::from_f32(v);
            }
            pixel_windows(levels, coords, (p, q), mode, zeros, out, |taps, sums| {
                row_bf16_dot(rounded, taps, sums);
            });
        }
    }
}
