//! The feature buffer: a ring of slots, one keyframe's features each, addressed by keyframe number modulo the
//! slot count (docs/pipeline.md §7.2, §7.5).
//!
//! With [`crate::track::FeatureBuffer::Exact`] there are exactly enough slots that every live edge reads its
//! own frames; with [`crate::track::FeatureBuffer::Reference`] the reference's 32 slots, under which a few old
//! edges read another frame's features.

use super::correlation::PATCH_PIXELS;
use super::features::{FeatureMap, FramePyramid};
use super::patchify::{ContextMap, gather_context, gather_patch};
use crate::Result;
use crate::net::{FeatureMaps, ModelDims};

/// What the buffer keeps of a keyframe.
#[derive(Clone, Debug, Default)]
struct Slot {
    pyramid: FramePyramid,
    /// `[M][3][3][fmap]` level-0 patch features.
    gmap: Vec<f32>,
    /// `[M][imap]` context vectors.
    imap: Vec<f32>,
}

/// The slot ring.
#[derive(Clone, Debug)]
pub(super) struct FeatureRing {
    slots: Vec<Slot>,
    dims: ModelDims,
    patches_per_frame: usize,
}

impl FeatureRing {
    /// `slots` empty slots for features of widths `dims`, `patches_per_frame` patches each.
    pub(super) fn new(slots: usize, dims: ModelDims, patches_per_frame: usize) -> Self {
        Self {
            slots: vec![Slot::default(); slots],
            dims,
            patches_per_frame,
        }
    }

    fn slot(&self, kf: usize) -> &Slot {
        &self.slots[kf % self.slots.len()]
    }

    /// Fills keyframe `kf`'s pyramid from the encoder's matching map and returns its level 0, from which the
    /// patch centres are chosen before [`FeatureRing::gather`].
    pub(super) fn fill_pyramid(&mut self, kf: usize, encoded: &FeatureMaps) -> Result<&FeatureMap> {
        let slots = self.slots.len();
        let pyramid = &mut self.slots[kf % slots].pyramid;
        pyramid.fill(&encoded.fmap, self.dims.fmap, encoded.height, encoded.width)?;
        Ok(&pyramid.level0)
    }

    /// Stores the patch features and context vectors of keyframe `kf` at `centres` (feature `(column, row)`).
    pub(super) fn gather(&mut self, kf: usize, encoded: &FeatureMaps, centres: &[(usize, usize)]) {
        let slots = self.slots.len();
        let slot = &mut self.slots[kf % slots];
        slot.gmap.clear();
        slot.imap.clear();
        let context = ContextMap {
            chw: &encoded.imap,
            channels: self.dims.imap,
            height: encoded.height,
            width: encoded.width,
        };
        for &(x, y) in centres {
            gather_patch(&slot.pyramid.level0, x, y, &mut slot.gmap);
            gather_context(&context, x, y, &mut slot.imap);
        }
    }

    /// The `[3][3][fmap]` features of patch `k` (`i · M + m`), read from keyframe `i`'s slot.
    pub(super) fn patch(&self, i: usize, k: usize) -> &[f32] {
        let stride = PATCH_PIXELS * self.dims.fmap;
        let patch = k % self.patches_per_frame;
        &self.slot(i).gmap[patch * stride..(patch + 1) * stride]
    }

    /// The context vector of patch `k`, read from keyframe `i`'s slot.
    pub(super) fn context(&self, i: usize, k: usize) -> &[f32] {
        let width = self.dims.imap;
        let patch = k % self.patches_per_frame;
        &self.slot(i).imap[patch * width..(patch + 1) * width]
    }

    /// The pyramid of keyframe `j`'s slot.
    pub(super) fn pyramid(&self, j: usize) -> &FramePyramid {
        &self.slot(j).pyramid
    }

    /// Keyframe `k` of `n` was removed: the slots of keyframes `k + 1..n` move down by one.
    pub(super) fn remove(&mut self, k: usize, n: usize) {
        let slots = self.slots.len();
        for s in k..n - 1 {
            self.slots.swap(s % slots, (s + 1) % slots);
        }
    }

    /// Bytes held by the slots.
    pub(super) fn bytes(&self) -> usize {
        self.slots
            .iter()
            .map(|s| s.pyramid.bytes() + 4 * (s.gmap.capacity() + s.imap.capacity()))
            .sum()
    }
}
