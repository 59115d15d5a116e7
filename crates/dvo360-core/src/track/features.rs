//! Per-frame feature maps in the layout the correlation reads: channels last, so every tap is one
//! contiguous vector.

use crate::{Error, Result};

/// Side of the average pooling that makes the coarse correlation level.
pub const LEVEL1_POOL: usize = 4;

/// A feature map stored `[row][column][channel]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FeatureMap {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Channels.
    pub channels: usize,
    /// `height · width · channels` values, channel fastest.
    pub data: Vec<f32>,
}

impl FeatureMap {
    /// Re-lays a `[channel][row][column]` map (the networks' output) channels-last, reusing `self`'s storage.
    pub fn fill_from_chw(&mut self, chw: &[f32], channels: usize, height: usize, width: usize) -> Result<()> {
        let len = channels * height * width;
        if chw.len() != len {
            return Err(Error::LengthMismatch {
                what: "feature map",
                expected: len,
                found: chw.len(),
            });
        }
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

    /// The channel vector at `(row, column)`; both must be in range.
    #[inline]
    #[must_use]
    pub fn at(&self, row: usize, column: usize) -> &[f32] {
        let start = (row * self.width + column) * self.channels;
        &self.data[start..start + self.channels]
    }

    /// The `pool × pool` average pooling with stride `pool` (floor of the size), as `avg_pool2d` computes it,
    /// into `out`.
    pub fn average_pool_into(&self, pool: usize, out: &mut FeatureMap) {
        let (h, w, c) = (self.height / pool, self.width / pool, self.channels);
        out.height = h;
        out.width = w;
        out.channels = c;
        out.data.clear();
        out.data.resize(h * w * c, 0.0);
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

/// What the tracker keeps of a frame: both correlation levels of its matching features.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FramePyramid {
    /// Level 0: the matching features at 1/4 of the image.
    pub level0: FeatureMap,
    /// Level 1: level 0 average-pooled 4×4.
    pub level1: FeatureMap,
}

impl FramePyramid {
    /// Rebuilds both levels from a `[channels][h][w]` matching map (`channels` is the model's
    /// [`crate::net::ModelDims::fmap`]).
    pub fn fill(&mut self, fmap_chw: &[f32], channels: usize, height: usize, width: usize) -> Result<()> {
        self.level0.fill_from_chw(fmap_chw, channels, height, width)?;
        self.level0.average_pool_into(LEVEL1_POOL, &mut self.level1);
        Ok(())
    }

    /// Bytes held.
    #[must_use]
    pub fn bytes(&self) -> usize {
        (self.level0.data.capacity() + self.level1.data.capacity()) * std::mem::size_of::<f32>()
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
