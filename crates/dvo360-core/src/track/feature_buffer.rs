//! The feature buffer: a ring of slots, one keyframe's features each, addressed by keyframe number modulo the
//! slot count (docs/pipeline.md §7.2, §7.5).
//!
//! With [`crate::track::FeatureBuffer::Exact`] there are exactly enough slots that every live edge reads its
//! own frames; with [`crate::track::FeatureBuffer::Reference`] the reference's 32 slots, under which a few old
//! edges read another frame's features.

use super::config::FeaturePrecision;
use super::correlation::{PATCH, PATCH_PIXELS};
use super::features::{Bf16, FeatureMap, FramePyramid, PyramidRef};
use super::patchify::{ChwMap, gather_context, gather_patch};
use crate::Result;
use crate::net::{FeatureMaps, ModelDims};

/// A keyframe's pyramid in the buffer's precision.
#[derive(Clone, Debug)]
enum StoredPyramid {
    F32(FramePyramid),
    Bf16(FramePyramid<Bf16>),
}

impl StoredPyramid {
    fn new(precision: FeaturePrecision) -> Self {
        match precision {
            FeaturePrecision::F32 => Self::F32(FramePyramid::default()),
            FeaturePrecision::Bf16 | FeaturePrecision::Bf16Dot => Self::Bf16(FramePyramid::default()),
        }
    }

    fn bytes(&self) -> usize {
        match self {
            Self::F32(p) => p.bytes(),
            Self::Bf16(p) => p.bytes(),
        }
    }
}

/// What the buffer keeps of a keyframe.
#[derive(Clone, Debug)]
struct Slot {
    pyramid: StoredPyramid,
    /// `[M][3][3][fmap]` level-0 patch features, `f32` in either precision (read from the `f32` pyramid
    /// before it is rounded).
    gmap: Vec<f32>,
    /// `[M][imap]` context vectors.
    imap: Vec<f32>,
}

/// The slot ring.
#[derive(Clone, Debug)]
pub(super) struct FeatureRing {
    slots: Vec<Slot>,
    /// The keyframe filled last, whose patch features are read from the encoder's `f32` map (the bfloat16
    /// slots of the others keep their features only rounded).
    staged: Option<usize>,
    /// Level 1 of the keyframe filled last in `f32`, before it is rounded.
    pooled: FeatureMap,
    dims: ModelDims,
    patches_per_frame: usize,
    precision: FeaturePrecision,
}

impl FeatureRing {
    /// `slots` empty slots for features of widths `dims` stored in `precision`, `patches_per_frame` patches
    /// each.
    pub(super) fn new(
        slots: usize,
        dims: ModelDims,
        patches_per_frame: usize,
        precision: FeaturePrecision,
    ) -> Self {
        let slot = Slot {
            pyramid: StoredPyramid::new(precision),
            gmap: Vec::new(),
            imap: Vec::new(),
        };
        Self {
            slots: vec![slot; slots],
            staged: None,
            pooled: FeatureMap::default(),
            dims,
            patches_per_frame,
            precision,
        }
    }

    fn slot(&self, kf: usize) -> &Slot {
        &self.slots[kf % self.slots.len()]
    }

    /// Fills keyframe `kf`'s pyramid from the encoder's matching map; its patch centres are chosen on
    /// [`FeatureRing::matching_map`] before [`FeatureRing::gather`].
    pub(super) fn fill_pyramid(&mut self, kf: usize, encoded: &FeatureMaps) -> Result<()> {
        let slots = self.slots.len();
        let (fmap, h, w) = (self.dims.fmap, encoded.height, encoded.width);
        self.staged = None;
        match &mut self.slots[kf % slots].pyramid {
            StoredPyramid::F32(pyramid) => pyramid.fill(&encoded.fmap, fmap, h, w)?,
            StoredPyramid::Bf16(pyramid) => {
                pyramid.fill_rounded_from_chw(&encoded.fmap, fmap, h, w, &mut self.pooled)?;
            }
        }
        self.staged = Some(kf);
        Ok(())
    }

    /// The encoder's matching map in `f32`, as patch selection and the newest keyframe's patches read it.
    pub(super) fn matching_map<'a>(&self, encoded: &'a FeatureMaps) -> ChwMap<'a> {
        ChwMap {
            chw: &encoded.fmap,
            channels: self.dims.fmap,
            height: encoded.height,
            width: encoded.width,
        }
    }

    /// Stores the patch features and context vectors of keyframe `kf` at `centres` (feature `(column, row)`):
    /// from `encoded` for the keyframe filled last, otherwise from its slot.
    pub(super) fn gather(&mut self, kf: usize, encoded: &FeatureMaps, centres: &[(usize, usize)]) {
        let matching = self.matching_map(encoded);
        let slots = self.slots.len();
        let slot = &mut self.slots[kf % slots];
        slot.gmap.clear();
        slot.imap.clear();
        let context = ChwMap {
            chw: &encoded.imap,
            channels: self.dims.imap,
            height: encoded.height,
            width: encoded.width,
        };
        let staged = self.staged == Some(kf);
        for &(x, y) in centres {
            match &slot.pyramid {
                _ if staged => gather_patch(&matching, x, y, &mut slot.gmap),
                StoredPyramid::F32(pyramid) => {
                    gather_slot_patch(&pyramid.level0, x, y, |v| v, &mut slot.gmap)
                }
                // Not the keyframe filled last: its features only survive rounded.
                StoredPyramid::Bf16(pyramid) => {
                    gather_slot_patch(&pyramid.level0, x, y, Bf16::to_f32, &mut slot.gmap);
                }
            }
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
    pub(super) fn pyramid(&self, j: usize) -> PyramidRef<'_> {
        match &self.slot(j).pyramid {
            StoredPyramid::F32(p) => PyramidRef::F32(p),
            StoredPyramid::Bf16(p) => PyramidRef::Bf16(p),
        }
    }

    /// Keyframe `k` of `n` was removed: the slots of keyframes `k + 1..n` move down by one.
    pub(super) fn remove(&mut self, k: usize, n: usize) {
        let slots = self.slots.len();
        for s in k..n - 1 {
            self.slots.swap(s % slots, (s + 1) % slots);
        }
        self.staged = None;
    }

    /// A ring of `count + spare` slots holding copies of keyframes `first..first + count` in slots
    /// `0..count`, and `spare` empty slots after them.
    pub(super) fn tail(&self, first: usize, count: usize, spare: usize) -> Self {
        let mut slots: Vec<Slot> = (first..first + count).map(|kf| self.slot(kf).clone()).collect();
        let empty = Slot {
            pyramid: match self.slot(first).pyramid {
                StoredPyramid::F32(_) => StoredPyramid::F32(FramePyramid::default()),
                StoredPyramid::Bf16(_) => StoredPyramid::Bf16(FramePyramid::default()),
            },
            gmap: Vec::new(),
            imap: Vec::new(),
        };
        slots.resize(count + spare, empty);
        Self {
            slots,
            staged: None,
            pooled: FeatureMap::default(),
            dims: self.dims,
            patches_per_frame: self.patches_per_frame,
            precision: self.precision,
        }
    }

    /// Copies keyframe `kf`'s slot of `other` (of the same widths and precision) into keyframe `into`'s slot.
    pub(super) fn copy_from(&mut self, into: usize, other: &Self, kf: usize) {
        let slots = self.slots.len();
        self.slots[into % slots].clone_from(other.slot(kf));
        if self.staged == Some(into) {
            self.staged = None;
        }
    }

    /// Bytes held by the slots (and the `f32` level 1 of the newest keyframe).
    pub(super) fn bytes(&self) -> usize {
        let slots: usize = self
            .slots
            .iter()
            .map(|s| s.pyramid.bytes() + 4 * (s.gmap.capacity() + s.imap.capacity()))
            .sum();
        slots + 4 * self.pooled.data.capacity()
    }
}

impl FeatureRing {
    /// Keyframe `kf`'s slot as bytes (little-endian), for a [`super::FeatureStore`]: its precision, both
    /// levels of its pyramid, its patch features and context vectors. [`FeatureRing::decode_slot`] restores it
    /// bit for bit.
    pub(super) fn encode_slot(&self, kf: usize, out: &mut Vec<u8>) {
        let slot = self.slot(kf);
        out.clear();
        match &slot.pyramid {
            StoredPyramid::F32(p) => {
                out.push(SLOT_F32);
                for level in [&p.level0, &p.level1] {
                    put_map(level, out, |v, o| o.extend_from_slice(&v.to_le_bytes()));
                }
            }
            StoredPyramid::Bf16(p) => {
                out.push(SLOT_BF16);
                for level in [&p.level0, &p.level1] {
                    put_map(level, out, |v, o| o.extend_from_slice(&v.0.to_le_bytes()));
                }
            }
        }
        for values in [&slot.gmap, &slot.imap] {
            put_len(values.len(), out);
            for v in values.iter() {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
    }

    /// Replaces keyframe `into`'s slot with the one [`FeatureRing::encode_slot`] wrote into `bytes`; bytes of
    /// another precision or widths, or cut short, are refused and leave the slot as it was.
    pub(super) fn decode_slot(&mut self, into: usize, bytes: &[u8]) -> std::io::Result<()> {
        let mut reader = Reader { bytes };
        let tag = reader.take(1)?[0];
        let pyramid = match (tag, &self.slot(into).pyramid) {
            (SLOT_F32, StoredPyramid::F32(_)) => StoredPyramid::F32(FramePyramid {
                level0: reader.map(self.dims.fmap, 4, |b| {
                    f32::from_le_bytes([b[0], b[1], b[2], b[3]])
                })?,
                level1: reader.map(self.dims.fmap, 4, |b| {
                    f32::from_le_bytes([b[0], b[1], b[2], b[3]])
                })?,
            }),
            (SLOT_BF16, StoredPyramid::Bf16(_)) => StoredPyramid::Bf16(FramePyramid {
                level0: reader.map(self.dims.fmap, 2, |b| Bf16(u16::from_le_bytes([b[0], b[1]])))?,
                level1: reader.map(self.dims.fmap, 2, |b| Bf16(u16::from_le_bytes([b[0], b[1]])))?,
            }),
            _ => return Err(invalid("a feature slot of another precision")),
        };
        let stride = PATCH_PIXELS * self.dims.fmap;
        let gmap = reader.f32s()?;
        let imap = reader.f32s()?;
        if !gmap.len().is_multiple_of(stride)
            || gmap.len() / stride != imap.len() / self.dims.imap.max(1)
            || !imap.len().is_multiple_of(self.dims.imap.max(1))
            || !reader.bytes.is_empty()
        {
            return Err(invalid("patch features of other widths"));
        }
        let slots = self.slots.len();
        self.slots[into % slots] = Slot { pyramid, gmap, imap };
        if self.staged == Some(into) {
            self.staged = None;
        }
        Ok(())
    }

    /// Slots in the ring.
    #[cfg(test)]
    pub(super) fn slot_count(&self) -> usize {
        self.slots.len()
    }

    /// A ring of `slots` empty slots of this ring's widths and precision.
    pub(super) fn like(&self, slots: usize) -> Self {
        Self::new(slots, self.dims, self.patches_per_frame, self.precision)
    }
}

/// The first byte of an encoded slot: its pyramid's precision.
const SLOT_F32: u8 = 0;
const SLOT_BF16: u8 = 1;

fn put_len(len: usize, out: &mut Vec<u8>) {
    out.extend_from_slice(&(len as u64).to_le_bytes());
}

fn put_map<T: Copy>(map: &FeatureMap<T>, out: &mut Vec<u8>, put: impl Fn(T, &mut Vec<u8>)) {
    for n in [map.height, map.width, map.channels] {
        put_len(n, out);
    }
    for &v in &map.data {
        put(v, out);
    }
}

fn invalid(what: &str) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidData,
        format!("stored features: {what}"),
    )
}

/// Reads an encoded slot from the front.
struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> std::io::Result<&'a [u8]> {
        if self.bytes.len() < n {
            return Err(invalid("cut short"));
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }

    fn len(&mut self) -> std::io::Result<usize> {
        let b = self.take(8)?;
        let n = u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]);
        usize::try_from(n).map_err(|_| invalid("a length beyond this machine"))
    }

    /// `len` values of `size` bytes each, read by `read`.
    fn values<T>(&mut self, len: usize, size: usize, read: impl Fn(&[u8]) -> T) -> std::io::Result<Vec<T>> {
        let bytes = self.take(
            len.checked_mul(size)
                .ok_or_else(|| invalid("a length beyond this machine"))?,
        )?;
        Ok(bytes.chunks_exact(size).map(read).collect())
    }

    fn map<T>(
        &mut self,
        channels: usize,
        size: usize,
        read: impl Fn(&[u8]) -> T,
    ) -> std::io::Result<FeatureMap<T>> {
        let (height, width, found) = (self.len()?, self.len()?, self.len()?);
        if found != channels {
            return Err(invalid("a pyramid of another width"));
        }
        let len = height
            .checked_mul(width)
            .and_then(|n| n.checked_mul(channels))
            .ok_or_else(|| invalid("a length beyond this machine"))?;
        Ok(FeatureMap {
            height,
            width,
            channels,
            data: self.values(len, size, read)?,
        })
    }

    fn f32s(&mut self) -> std::io::Result<Vec<f32>> {
        let len = self.len()?;
        self.values(len, 4, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
}

/// [`gather_patch`] from a slot's channels-last level 0: the 3×3 window's features centred at `(column, row)`,
/// each value widened to `f32` by `widen`.
fn gather_slot_patch<T: Copy>(
    map: &FeatureMap<T>,
    column: usize,
    row: usize,
    widen: impl Fn(T) -> f32,
    out: &mut Vec<f32>,
) {
    for p in 0..PATCH {
        for q in 0..PATCH {
            out.extend(map.at(row + p - 1, column + q - 1).iter().map(|&v| widen(v)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn maps(dims: ModelDims, height: usize, width: usize, seed: f32) -> FeatureMaps {
        let wave = |n: usize| (0..n).map(|i| (i as f32 * 0.37 + seed).sin()).collect();
        FeatureMaps {
            height,
            width,
            fmap: wave(dims.fmap * height * width),
            imap: wave(dims.imap * height * width),
        }
    }

    /// Small widths, and two patch centres, for the rings of these tests.
    const DIMS: ModelDims = ModelDims {
        fmap: 16,
        imap: 4,
        hidden: 8,
    };
    const CENTRES: [(usize, usize); 2] = [(3, 2), (5, 5)];

    #[test]
    fn bfloat16_slots_keep_f32_patches_and_rounded_pyramids() {
        let (dims, centres) = (DIMS, CENTRES);
        let mut exact = FeatureRing::new(3, dims, 2, FeaturePrecision::F32);
        let mut half = FeatureRing::new(3, dims, 2, FeaturePrecision::Bf16);
        for kf in 0..3 {
            let encoded = maps(dims, 8, 12, kf as f32);
            exact.fill_pyramid(kf, &encoded).unwrap();
            half.fill_pyramid(kf, &encoded).unwrap();
            exact.gather(kf, &encoded, &centres);
            half.gather(kf, &encoded, &centres);
        }
        for kf in 0..3 {
            for k in 0..2 {
                assert_eq!(exact.patch(kf, k), half.patch(kf, k));
                assert_eq!(exact.context(kf, k), half.context(kf, k));
            }
            let (PyramidRef::F32(f), PyramidRef::Bf16(b)) = (exact.pyramid(kf), half.pyramid(kf)) else {
                panic!("each ring keeps its own precision");
            };
            let mut rounded = FramePyramid::<Bf16>::default();
            rounded.fill_rounded(f);
            assert_eq!(&rounded, b);
        }
        // Three bfloat16 slots and one f32 level 1 against three f32 slots.
        assert!(half.bytes() < exact.bytes());
        // Gathered again once another frame is staged, the patches come from the rounded slot.
        let encoded = maps(dims, 8, 12, 1.0);
        half.gather(1, &encoded, &centres);
        let PyramidRef::Bf16(b) = half.pyramid(1) else {
            panic!("bfloat16 ring");
        };
        let expect: Vec<f32> = b.level0.at(5, 5).iter().map(|v| v.to_f32()).collect();
        assert_eq!(&half.patch(1, 1)[4 * 16..5 * 16], &expect[..]);
        assert_ne!(half.patch(1, 1), exact.patch(1, 1));
    }

    #[test]
    fn an_encoded_slot_comes_back_bit_for_bit_and_damaged_bytes_are_refused() {
        let (dims, centres) = (DIMS, CENTRES);
        for precision in [FeaturePrecision::F32, FeaturePrecision::Bf16] {
            let mut ring = FeatureRing::new(2, dims, 2, precision);
            for kf in 0..2 {
                let encoded = maps(dims, 8, 12, kf as f32);
                ring.fill_pyramid(kf, &encoded).unwrap();
                ring.gather(kf, &encoded, &centres);
            }
            let mut bytes = Vec::new();
            ring.encode_slot(1, &mut bytes);
            let mut restored = ring.like(3);
            restored.decode_slot(2, &bytes).unwrap();
            let same = match (restored.pyramid(2), ring.pyramid(1)) {
                (PyramidRef::F32(a), PyramidRef::F32(b)) => a == b,
                (PyramidRef::Bf16(a), PyramidRef::Bf16(b)) => a == b,
                _ => false,
            };
            assert!(same, "{precision:?}");
            for k in 0..2 {
                assert_eq!(restored.patch(2, k), ring.patch(1, k));
                assert_eq!(restored.context(2, k), ring.context(1, k));
            }
            // Cut short anywhere, or with a byte too many, the bytes are refused and the slot stays empty.
            for cut in [0, 1, 9, bytes.len() / 2, bytes.len() - 1] {
                let e = restored.decode_slot(0, &bytes[..cut]).unwrap_err();
                assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
                assert!(e.to_string().contains("stored features"), "{e}");
            }
            let mut longer = bytes.clone();
            longer.push(0);
            assert!(restored.decode_slot(0, &longer).is_err());
            assert_eq!(restored.slot(0).gmap.len(), 0);
            // A slot of the other precision is refused.
            let other = match precision {
                FeaturePrecision::F32 => FeaturePrecision::Bf16,
                _ => FeaturePrecision::F32,
            };
            let mut wrong = FeatureRing::new(1, dims, 2, other);
            let e = wrong.decode_slot(0, &bytes).unwrap_err();
            assert!(e.to_string().contains("precision"), "{e}");
            // ... and so is one of other widths.
            let narrow = ModelDims { fmap: 8, ..dims };
            let mut narrow = FeatureRing::new(1, narrow, 2, precision);
            assert!(narrow.decode_slot(0, &bytes).is_err());
        }
    }
}
