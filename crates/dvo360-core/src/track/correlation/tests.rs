//! Tests of the correlation: the kernels against each other and against the exact `f32` path, and the bfloat16
//! storage.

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
                                f64::from(patch[(p * 3 + q) * channels + c]) * sample(map, sx, sy, c, wrap)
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
                let native = run(&patches, &coords, pyramid, mode, Kernel::NativeWidening);
                assert_close(&native, &portable, &format!("{channels} channels, {mode:?}"));
            }
            // On f32 maps the fastest kernel is the widening one.
            let wide = run(&patches, &coords, PyramidRef::F32(&frame), mode, Kernel::Native);
            let portable = run(&patches, &coords, PyramidRef::F32(&frame), mode, Kernel::Portable);
            assert_close(&wide, &portable, &format!("{channels} channels, {mode:?}, f32"));
        }
    }
}

#[test]
fn the_widening_kernel_gives_the_same_bits_on_512_and_256_bit_vectors() {
    // Where the CPU has AVX-512 the widening kernel puts two taps in a register; every lane takes the same
    // fused multiply-adds in the same order, so the outputs must be equal, not close. Widths that are
    // multiples of 16 take it; reprojections off the map and across the seam included.
    if !native_kernel_available() {
        eprintln!("no AVX2 on this CPU: the widening kernels do not run");
        return;
    }
    if !native::wide_available() {
        eprintln!("no AVX-512 on this CPU: both kernels run on 256-bit vectors");
    }
    for channels in [128, 64, 48, 16] {
        let frame = random_pyramid(channels, 16, 32, 13);
        let mut rounded = FramePyramid::<Bf16>::default();
        rounded.fill_rounded(&frame);
        let (patches, coords) = random_edges(channels, 90, 14);
        for mode in [CorrelationMode::SeamAware, CorrelationMode::Reference] {
            let on = |kernel| run(&patches, &coords, PyramidRef::Bf16(&rounded), mode, kernel);
            let (wide, narrow) = (on(Kernel::NativeWidening), on(Kernel::NativeAvx2));
            let differing = wide
                .iter()
                .zip(&narrow)
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            assert_eq!(
                differing, 0,
                "{channels} channels, {mode:?}: {differing} outputs differ"
            );
            assert!(
                wide.iter().any(|&v| v != 0.0),
                "{channels} channels, {mode:?}: all zero"
            );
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
        for kernel in [Kernel::Portable, Kernel::NativeWidening, Kernel::NativeAvx2] {
            let got = run(&patches, &coords, PyramidRef::Bf16(&rounded), mode, kernel);
            assert_close(&got, &exact, &format!("{channels} channels, {kernel:?}"));
        }
    }
}

#[test]
fn the_bfloat16_dot_kernel_multiplies_the_rounded_patch_features() {
    // With AVX-512 BF16, bfloat16 maps whose width is a multiple of 32 are correlated with each patch pixel's
    // features rounded to bfloat16: the f32 path on rounded maps and rounded features. Other widths keep the
    // widening kernel, bit for bit.
    if !bf16_dot_kernel_available() {
        eprintln!("no AVX-512 BF16 on this CPU: the bfloat16 dot kernel does not run");
        return;
    }
    for channels in [128, 64, 32, 48] {
        let frame = random_pyramid(channels, 16, 32, 11);
        let mut rounded = FramePyramid::<Bf16>::default();
        rounded.fill_rounded(&frame);
        let (patches, coords) = random_edges(channels, 50, 12);
        let rounded_patches: Vec<f32> = patches.iter().map(|&v| Bf16::from_f32(v).to_f32()).collect();
        for mode in [CorrelationMode::SeamAware, CorrelationMode::Reference] {
            let what = format!("{channels} channels, {mode:?}");
            let on_rounded = |kernel| run(&patches, &coords, PyramidRef::Bf16(&rounded), mode, kernel);
            let (got, widening) = (on_rounded(Kernel::Native), on_rounded(Kernel::NativeWidening));
            if channels % 32 == 0 {
                let wide = widened(&rounded);
                let exact = run(
                    &rounded_patches,
                    &coords,
                    PyramidRef::F32(&wide),
                    mode,
                    Kernel::Portable,
                );
                assert_close(&got, &exact, &what);
                assert_ne!(got, widening, "{what}: the patch features were not rounded");
            } else {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&widening), "{what}");
            }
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
    // With the bfloat16 dot kernel the patch features are rounded as well: each product moves by at most
    // 2⁻⁸ + 2⁻⁸ + 2⁻¹⁶ of its magnitude, under 2⁻⁷.
    let dot = bf16_dot_kernel_available();
    for (kernel, share) in [
        (Kernel::NativeWidening, 256.0),
        (Kernel::Native, if dot { 128.0 } else { 256.0 }),
    ] {
        let got = run(&patches, &coords, PyramidRef::Bf16(&rounded), mode, kernel);
        let (mut err_sum, mut abs_sum) = (0.0f64, 0.0f64);
        for (i, ((g, e), b)) in got.iter().zip(&exact).zip(&bound).enumerate() {
            let allowed = b / share + 1e-4 * (1.0 + b);
            assert!(
                (g - e).abs() <= allowed,
                "{kernel:?}, output {i}: {g} vs {e} (allowed {allowed})"
            );
            err_sum += f64::from((g - e).abs());
            abs_sum += f64::from(e.abs());
        }
        // The rounding errors are unbiased and average out well below the bound.
        let relative = err_sum / abs_sum;
        assert!(
            relative > 0.0 && relative < 1e-2,
            "{kernel:?}: mean relative error {relative}"
        );
    }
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
