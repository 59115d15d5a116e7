//! Resizing and cropping interleaved 8-bit RGB.
//!
//! Shrinking averages over exact pixel areas (each output pixel is the coverage-weighted mean of the input
//! pixels under its footprint), which is what OpenCV's `INTER_AREA` computes when it downscales — the
//! reference halves its videos that way. Enlarging interpolates linearly between pixel centres. Each axis
//! chooses on its own, so an exact `WxH` that shrinks one side and stretches the other does both.
//!
//! Kept by hand because no resizing crate computes the same numbers: `image`'s and `fast_image_resize`'s
//! filters (box, triangle, Lanczos) are convolutions with a fixed support, not exact-area coverage weights, so
//! at a non-integer ratio they average different pixels than `INTER_AREA`, and their rounding differs too.
//! The frames must match the reference's to the byte, since the trajectories are compared bit for bit.

use crate::Size;

/// Crops `size` to the top-left multiples of 16, as the reference does before the network sees a frame.
pub const fn crop_to_16(size: Size) -> Size {
    Size::new(size.width - size.width % 16, size.height - size.height % 16)
}

/// Resizes `rgb` (`from.height × from.width × 3` bytes) to `to`.
#[cfg(test)]
pub fn resize_rgb(rgb: &[u8], from: Size, to: Size) -> Vec<u8> {
    resize_and_crop(rgb, from, to, to)
}

/// Resizes `rgb` from `from` to `to` and keeps only the top-left `keep` of the result; only the kept
/// pixels are computed. `keep` is clamped to `to`; `rgb` must hold `from`'s pixels.
pub(crate) fn resize_and_crop(rgb: &[u8], from: Size, to: Size, keep: Size) -> Vec<u8> {
    let keep = Size::new(keep.width.min(to.width), keep.height.min(to.height));
    if keep.width == 0 || keep.height == 0 || from.width == 0 || from.height == 0 {
        return Vec::new();
    }
    if from == to {
        return crop(rgb, from, keep);
    }
    let columns = axis_taps(from.width, to.width, keep.width);
    let rows = axis_taps(from.height, to.height, keep.height);
    let first_row = rows.first().map_or(0, |t| t.start);
    let last_row = rows.last().map_or(0, |t| t.start + t.weights.len());

    // Horizontal pass over only the input rows the kept output rows read.
    let mut horizontal = vec![0f32; (last_row - first_row) * keep.width * 3];
    for (r, y) in (first_row..last_row).enumerate() {
        let src = &rgb[y * from.width * 3..(y + 1) * from.width * 3];
        let dst = &mut horizontal[r * keep.width * 3..(r + 1) * keep.width * 3];
        for (x, tap) in columns.iter().enumerate() {
            let mut acc = [0f32; 3];
            for (k, &w) in tap.weights.iter().enumerate() {
                let p = &src[(tap.start + k) * 3..(tap.start + k) * 3 + 3];
                acc[0] += w * f32::from(p[0]);
                acc[1] += w * f32::from(p[1]);
                acc[2] += w * f32::from(p[2]);
            }
            dst[x * 3..x * 3 + 3].copy_from_slice(&acc);
        }
    }

    let stride = keep.width * 3;
    let mut out = vec![0u8; keep.height * stride];
    for (y, tap) in rows.iter().enumerate() {
        let dst = &mut out[y * stride..(y + 1) * stride];
        let mut acc = vec![0f32; stride];
        for (k, &w) in tap.weights.iter().enumerate() {
            let r = tap.start + k - first_row;
            for (a, &v) in acc.iter_mut().zip(&horizontal[r * stride..(r + 1) * stride]) {
                *a += w * v;
            }
        }
        for (d, a) in dst.iter_mut().zip(acc) {
            *d = (a + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    out
}

fn crop(rgb: &[u8], from: Size, keep: Size) -> Vec<u8> {
    if keep == from {
        return rgb.to_vec();
    }
    let mut out = Vec::with_capacity(keep.width * keep.height * 3);
    for y in 0..keep.height {
        let row = y * from.width * 3;
        out.extend_from_slice(&rgb[row..row + keep.width * 3]);
    }
    out
}

/// The input pixels one output pixel reads along an axis: a run from `start` with one weight each.
#[derive(Debug, Clone, PartialEq)]
struct Tap {
    start: usize,
    weights: Vec<f32>,
}

/// Taps of the first `keep` output pixels when `src` pixels become `dst`.
fn axis_taps(src: usize, dst: usize, keep: usize) -> Vec<Tap> {
    let scale = src as f64 / dst as f64;
    (0..keep)
        .map(|i| {
            if scale >= 1.0 {
                area_tap(i, scale, src)
            } else {
                linear_tap(i, scale, src)
            }
        })
        .collect()
}

fn area_tap(i: usize, scale: f64, src: usize) -> Tap {
    let lo = i as f64 * scale;
    let hi = ((i + 1) as f64 * scale).min(src as f64);
    // Overlaps thinner than this are rounding noise of `scale`, not coverage.
    const SLIVER: f64 = 1e-9;
    let first = (lo + SLIVER).floor() as usize;
    let end = ((hi - SLIVER).ceil() as usize).clamp(first + 1, src);
    let weights = (first..end)
        .map(|j| {
            let overlap = hi.min((j + 1) as f64) - lo.max(j as f64);
            (overlap.max(0.0) / scale) as f32
        })
        .collect();
    Tap {
        start: first,
        weights,
    }
}

fn linear_tap(i: usize, scale: f64, src: usize) -> Tap {
    let centre = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, (src - 1) as f64);
    let left = centre.floor() as usize;
    let frac = (centre - left as f64) as f32;
    if left + 1 < src && frac > 0.0 {
        Tap {
            start: left,
            weights: vec![1.0 - frac, frac],
        }
    } else {
        Tap {
            start: left,
            weights: vec![1.0],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(size: Size) -> Vec<u8> {
        (0..size.height)
            .flat_map(|y| (0..size.width).flat_map(move |x| [x as u8, y as u8, (x + y) as u8]))
            .collect()
    }

    #[test]
    fn halving_is_the_mean_of_each_two_by_two_block() {
        let from = Size::new(8, 4);
        let src = ramp(from);
        let out = resize_rgb(&src, from, Size::new(4, 2));
        assert_eq!(out.len(), 4 * 2 * 3);
        for y in 0..2 {
            for x in 0..4 {
                for c in 0..3 {
                    let at = |xx: usize, yy: usize| f32::from(src[(yy * 8 + xx) * 3 + c]);
                    let mean = (at(2 * x, 2 * y)
                        + at(2 * x + 1, 2 * y)
                        + at(2 * x, 2 * y + 1)
                        + at(2 * x + 1, 2 * y + 1))
                        / 4.0;
                    assert_eq!(out[(y * 4 + x) * 3 + c], (mean + 0.5).floor() as u8);
                }
            }
        }
    }

    #[test]
    fn area_weights_cover_each_output_pixel_exactly_once() {
        for (src, dst) in [(10, 3), (1920, 960), (7, 7), (500, 256), (3, 1)] {
            for tap in axis_taps(src, dst, dst) {
                let sum: f32 = tap.weights.iter().sum();
                assert!((sum - 1.0).abs() < 1e-5, "{src}->{dst}: {tap:?}");
                assert!(tap.start + tap.weights.len() <= src);
            }
        }
    }

    #[test]
    fn constant_images_stay_constant_both_ways() {
        let from = Size::new(20, 10);
        let src = vec![77u8; 20 * 10 * 3];
        for to in [Size::new(7, 3), Size::new(41, 23), Size::new(13, 30)] {
            assert!(resize_rgb(&src, from, to).iter().all(|&v| v == 77), "{to}");
        }
    }

    #[test]
    fn cropping_keeps_the_top_left_of_the_resized_image() {
        let from = Size::new(40, 20);
        let src = ramp(from);
        let full = resize_rgb(&src, from, Size::new(30, 15));
        let kept = resize_and_crop(&src, from, Size::new(30, 15), Size::new(16, 8));
        for y in 0..8 {
            assert_eq!(
                &kept[y * 16 * 3..(y + 1) * 16 * 3],
                &full[y * 30 * 3..y * 30 * 3 + 16 * 3]
            );
        }
        assert_eq!(crop_to_16(Size::new(500, 250)), Size::new(496, 240));
        assert_eq!(crop_to_16(Size::new(15, 32)), Size::new(0, 32));
    }
}
