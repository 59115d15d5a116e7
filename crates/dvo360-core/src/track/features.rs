//! Per-frame feature maps in the layout the correlation reads: channels last, so every tap is one
//! contiguous vector. Maps hold `f32` or [`Bf16`] values ([`crate::track::FeaturePrecision`]).

use crate::{Error, Result};

/// Side of the average pooling that makes the coarse correlation level.
pub const LEVEL1_POOL: usize = 4;

/// A bfloat16 value: the upper half of an IEEE `f32` (8 exponent bits, 8 significant bits), so that widening
/// it back is a shift.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[repr(transparent)]
pub struct Bf16(pub u16);

impl Bf16 {
    /// `value` rounded to the nearest bfloat16, ties to even; NaN stays a (quiet) NaN, infinities stay
    /// infinite, and finite values beyond the largest bfloat16 round to infinity as in IEEE arithmetic.
    #[inline]
    #[must_use]
    pub fn from_f32(value: f32) -> Self {
        let bits = value.to_bits();
        if value.is_nan() {
            return Self(((bits >> 16) as u16) | 0x0040);
        }
        let lsb = (bits >> 16) & 1;
        let rounded = bits.wrapping_add(0x7fff + lsb);
        Self((rounded >> 16) as u16)
    }

    /// The exact `f32` value.
    #[inline]
    #[must_use]
    pub fn to_f32(self) -> f32 {
        f32::from_bits(u32::from(self.0) << 16)
    }
}

/// A feature map stored `[row][column][channel]`, in `f32` or [`Bf16`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FeatureMap<T = f32> {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Channels.
    pub channels: usize,
    /// `height · width · channels` values, channel fastest.
    pub data: Vec<T>,
}

impl<T: Clone> FeatureMap<T> {
    /// `height × width × channels` copies of `value`, reusing `self`'s storage.
    fn reset(&mut self, height: usize, width: usize, channels: usize, value: T) {
        self.height = height;
        self.width = width;
        self.channels = channels;
        self.data.clear();
        self.data.resize(height * width * channels, value);
    }
}

impl<T> FeatureMap<T> {
    /// The channel vector at `(row, column)`; both must be in range.
    #[inline]
    #[must_use]
    pub fn at(&self, row: usize, column: usize) -> &[T] {
        let start = (row * self.width + column) * self.channels;
        &self.data[start..start + self.channels]
    }
}

impl FeatureMap<Bf16> {
    /// `source` rounded to bfloat16, reusing `self`'s storage.
    pub fn fill_rounded(&mut self, source: &FeatureMap) {
        self.height = source.height;
        self.width = source.width;
        self.channels = source.channels;
        self.data.clear();
        self.data.extend(source.data.iter().map(|&v| Bf16::from_f32(v)));
    }
}

impl FeatureMap {
    /// Re-lays a `[channel][row][column]` map (the networks' output) channels-last, reusing `self`'s storage.
    pub fn fill_from_chw(&mut self, chw: &[f32], channels: usize, height: usize, width: usize) -> Result<()> {
        let len = check_chw(chw, channels, height, width)?;
        self.height = height;
        self.width = width;
        self.channels = channels;
        self.data.resize(len, 0.0);
        let plane = height * width;
        for (pixel, out) in self.data.chunks_exact_mut(channels).enumerate() {
            for (c, v) in out.iter_mut().enumerate() {
                *v = chw[c * plane + pixel];
            }
        }
        Ok(())
    }

    /// The `pool × pool` average pooling with stride `pool` (floor of the size), as `avg_pool2d` computes it,
    /// into `out`.
    pub fn average_pool_into(&self, pool: usize, out: &mut FeatureMap) {
        let (h, w, c) = (self.height / pool, self.width / pool, self.channels);
        out.reset(h, w, c, 0.0);
        let scale = 1.0 / (pool * pool) as f32;
        for y in 0..h {
            for x in 0..w {
                let dst = &mut out.data[(y * w + x) * c..(y * w + x + 1) * c];
                for dy in 0..pool {
                    for dx in 0..pool {
                        let src = self.at(y * pool + dy, x * pool + dx);
                        for (d, s) in dst.iter_mut().zip(src) {
                            *d += s;
                        }
                    }
                }
                for d in dst.iter_mut() {
                    *d *= scale;
                }
            }
        }
    }
}

/// What the tracker keeps of a frame: both correlation levels of its matching features, in `f32` or [`Bf16`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FramePyramid<T = f32> {
    /// Level 0: the matching features at 1/4 of the image.
    pub level0: FeatureMap<T>,
    /// Level 1: level 0 average-pooled 4×4.
    pub level1: FeatureMap<T>,
}

impl<T> FramePyramid<T> {
    /// Bytes held.
    #[must_use]
    pub fn bytes(&self) -> usize {
        (self.level0.data.capacity() + self.level1.data.capacity()) * std::mem::size_of::<T>()
    }
}

impl FramePyramid<Bf16> {
    /// Both levels of `source` rounded to bfloat16 (level 1 pooled in `f32` first, then rounded), reusing
    /// `self`'s storage.
    pub fn fill_rounded(&mut self, source: &FramePyramid) {
        self.level0.fill_rounded(&source.level0);
        self.level1.fill_rounded(&source.level1);
    }

    /// Rebuilds both levels from a `[channels][h][w]` matching map, rounded to bfloat16: the values of
    /// [`FramePyramid::fill`] followed by [`FramePyramid::fill_rounded`], bit for bit, without the `f32` level 0
    /// (level 1 is pooled in `f32` into `pooled`, then rounded).
    pub fn fill_rounded_from_chw(
        &mut self,
        fmap_chw: &[f32],
        channels: usize,
        height: usize,
        width: usize,
        pooled: &mut FeatureMap,
    ) -> Result<()> {
        let len = check_chw(fmap_chw, channels, height, width)?;
        let level0 = &mut self.level0;
        level0.height = height;
        level0.width = width;
        level0.channels = channels;
        level0.data.resize(len, Bf16::default());
        let plane = height * width;
        for (pixel, out) in level0.data.chunks_exact_mut(channels).enumerate() {
            for (c, v) in out.iter_mut().enumerate() {
                *v = Bf16::from_f32(fmap_chw[c * plane + pixel]);
            }
        }
        average_pool_chw_into(fmap_chw, channels, height, width, LEVEL1_POOL, pooled);
        self.level1.fill_rounded(pooled);
        Ok(())
    }
}

/// The length of a `[channels][height][width]` map, checked against `chw`.
fn check_chw(chw: &[f32], channels: usize, height: usize, width: usize) -> Result<usize> {
    let len = channels * height * width;
    if chw.len() != len {
        return Err(Error::LengthMismatch {
            what: "feature map",
            expected: len,
            found: chw.len(),
        });
    }
    Ok(len)
}

/// [`FeatureMap::average_pool_into`] of the channels-last form of the `[channels][height][width]` map `chw`, read
/// from `chw` itself: the same sums in the same order, so the same values.
fn average_pool_chw_into(
    chw: &[f32],
    channels: usize,
    height: usize,
    width: usize,
    pool: usize,
    out: &mut FeatureMap,
) {
    let (h, w) = (height / pool, width / pool);
    out.reset(h, w, channels, 0.0);
    let scale = 1.0 / (pool * pool) as f32;
    for (c, plane) in chw.chunks_exact(height * width).enumerate() {
        for y in 0..h {
            for x in 0..w {
                let mut sum = 0.0f32;
                for dy in 0..pool {
                    let row = &plane[(y * pool + dy) * width + x * pool..][..pool];
                    for &v in row {
                        sum += v;
                    }
                }
                out.data[(y * w + x) * channels + c] = sum * scale;
            }
        }
    }
}

/// A frame pyramid in either precision, as the correlation reads it.
#[derive(Clone, Copy, Debug)]
pub enum PyramidRef<'a> {
    /// `f32` features.
    F32(&'a FramePyramid),
    /// bfloat16 features.
    Bf16(&'a FramePyramid<Bf16>),
}

impl PyramidRef<'_> {
    /// Channels of level 0 and of level 1.
    #[must_use]
    pub fn channels(&self) -> (usize, usize) {
        match self {
            Self::F32(p) => (p.level0.channels, p.level1.channels),
            Self::Bf16(p) => (p.level0.channels, p.level1.channels),
        }
    }
}

impl<'a> From<&'a FramePyramid> for PyramidRef<'a> {
    fn from(pyramid: &'a FramePyramid) -> Self {
        Self::F32(pyramid)
    }
}

impl<'a> From<&'a FramePyramid<Bf16>> for PyramidRef<'a> {
    fn from(pyramid: &'a FramePyramid<Bf16>) -> Self {
        Self::Bf16(pyramid)
    }
}

impl FramePyramid {
    /// Rebuilds both levels from a `[channels][h][w]` matching map (`channels` is the model's
    /// [`crate::net::ModelDims::fmap`]).
    pub fn fill(&mut self, fmap_chw: &[f32], channels: usize, height: usize, width: usize) -> Result<()> {
        self.level0.fill_from_chw(fmap_chw, channels, height, width)?;
        self.level0.average_pool_into(LEVEL1_POOL, &mut self.level1);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chw_relayout_and_pooling() {
        let (c, h, w) = (3, 8, 12);
        let chw: Vec<f32> = (0..c * h * w).map(|i| i as f32).collect();
        let mut m = FeatureMap::default();
        m.fill_from_chw(&chw, c, h, w).unwrap();
        assert_eq!(m.at(2, 5)[1], chw[h * w + 2 * w + 5]);
        let mut p = FeatureMap::default();
        m.average_pool_into(4, &mut p);
        assert_eq!((p.height, p.width), (2, 3));
        let mut expect = 0.0;
        for y in 4..8 {
            for x in 8..12 {
                expect += chw[2 * h * w + y * w + x];
            }
        }
        assert!((p.at(1, 2)[2] - expect / 16.0).abs() < 1e-4);
        assert!(m.fill_from_chw(&chw[1..], c, h, w).is_err());
    }

    #[test]
    fn bfloat16_rounds_to_nearest_even() {
        let bits = |v: f32| Bf16::from_f32(v).0;
        assert_eq!(bits(1.0), 0x3f80);
        assert_eq!(bits(-2.0), 0xc000);
        assert_eq!(bits(0.0), 0x0000);
        assert_eq!(bits(-0.0), 0x8000);
        // Halfway cases go to the even neighbour, anything above half rounds up.
        assert_eq!(bits(f32::from_bits(0x3f80_8000)), 0x3f80);
        assert_eq!(bits(f32::from_bits(0x3f81_8000)), 0x3f82);
        assert_eq!(bits(f32::from_bits(0x3f80_8001)), 0x3f81);
        assert_eq!(bits(f32::from_bits(0x3f80_7fff)), 0x3f80);
        assert_eq!(bits(f32::INFINITY), 0x7f80);
        assert_eq!(bits(f32::NEG_INFINITY), 0xff80);
        assert_eq!(bits(f32::MAX), 0x7f80, "beyond the largest bfloat16: infinity");
        assert!(Bf16::from_f32(f32::NAN).to_f32().is_nan());
        assert!(
            Bf16::from_f32(f32::from_bits(0x7f80_0001)).to_f32().is_nan(),
            "a NaN with low payload"
        );
        let mut v = 1e-30f32;
        while v < 1e30 {
            for x in [v, -v, v * 1.337, -v * 1.9] {
                let r = Bf16::from_f32(x).to_f32();
                assert!((r - x).abs() <= x.abs() / 256.0, "{x} -> {r}");
            }
            v *= 3.7;
        }
    }

    #[test]
    fn rounded_pyramids_round_every_value() {
        let (c, h, w) = (16, 8, 12);
        let chw: Vec<f32> = (0..c * h * w).map(|i| (i as f32 * 0.731).sin()).collect();
        let mut p = FramePyramid::default();
        p.fill(&chw, c, h, w).unwrap();
        let mut r = FramePyramid::<Bf16>::default();
        r.fill_rounded(&p);
        for (level, rounded) in [(&p.level0, &r.level0), (&p.level1, &r.level1)] {
            assert_eq!(
                (rounded.height, rounded.width, rounded.channels),
                (level.height, level.width, level.channels)
            );
            assert_eq!(rounded.data.len(), level.data.len());
            assert!(
                level
                    .data
                    .iter()
                    .zip(&rounded.data)
                    .all(|(&v, &b)| b == Bf16::from_f32(v))
            );
        }
        assert_eq!(r.bytes() * 2, p.bytes());
    }

    #[test]
    fn rounded_pyramids_from_the_encoder_layout_equal_those_rounded_from_f32() {
        // Sizes that are not multiples of the pooling (the last rows and columns left out of level 1).
        for (c, h, w) in [(16, 8, 12), (128, 10, 19), (3, 4, 4)] {
            let chw: Vec<f32> = (0..c * h * w).map(|i| (i as f32 * 0.731).sin() * 3.0).collect();
            let mut p = FramePyramid::default();
            p.fill(&chw, c, h, w).unwrap();
            let mut expect = FramePyramid::<Bf16>::default();
            expect.fill_rounded(&p);
            let (mut direct, mut pooled) = (FramePyramid::<Bf16>::default(), FeatureMap::default());
            direct.fill_rounded_from_chw(&chw, c, h, w, &mut pooled).unwrap();
            assert_eq!(direct, expect);
            assert_eq!(pooled, p.level1, "level 1 pooled to the same f32 values");
            assert!(
                direct
                    .fill_rounded_from_chw(&chw[1..], c, h, w, &mut pooled)
                    .is_err()
            );
        }
    }

    #[test]
    fn pyramids_keep_the_model_width() {
        for channels in [128, 64, 20] {
            let (h, w) = (8, 16);
            let chw: Vec<f32> = (0..channels * h * w).map(|i| (i % 13) as f32).collect();
            let mut p = FramePyramid::default();
            p.fill(&chw, channels, h, w).unwrap();
            assert_eq!((p.level0.channels, p.level1.channels), (channels, channels));
            assert_eq!(p.level1.data.len(), channels * 2 * 4);
            assert_eq!(
                p.level0.at(3, 5)[channels - 1],
                chw[(channels - 1) * h * w + 3 * w + 5]
            );
            assert!(p.fill(&chw, channels + 1, h, w).is_err());
        }
    }
}
