//! Loop closure (docs/pipeline.md §7.13): a keyframe that passes a place the map saw long before, at any
//! heading, is registered against the keyframes of that place, and a Sim(3) pose graph over every keyframe
//! spreads the correction along the way back.
//!
//! - **Memory.** A keyframe leaving the optimisation window (its patches about to be retired) is remembered:
//!   its number, its patches with their inverse ranges, its features and its heading signature
//!   ([`super::recovery::Signature`]: a turn about the vertical only shifts it circularly, so its best circular
//!   correlation compares places whatever the heading). The memory holds at most `loop_memory_mb` MiB
//!   ([`LOOP_MEMORY_BYTES`] by default); when full, every second entry is forgotten, so the remembered
//!   keyframes stay spread along the path.
//! - **Candidates.** Once [`LOOP_EVERY`] keyframes have settled since the last probe, the keyframe
//!   [`LOOP_PROBE_AGE`] behind the one culling may remove (out of its reach, its inverse ranges settled) is the
//!   probe. Remembered keyframes at least [`LOOP_MIN_GAP`] keyframes older than the probe's reach (the
//!   `patch_lifetime` keyframes before it, the oldest its edges join), from which
//!   the estimated path to the probe is at least [`LOOP_DETOUR`] times their distance (the camera went away and
//!   came back), are candidates when their signature's similarity with the probe's is at least
//!   [`LOOP_SIMILARITY`], or at least [`LOOP_NEAR_SIMILARITY`] when the estimated trajectory puts them within
//!   [`LOOP_NEAR_STEPS`] keyframe steps of the probe (the second source, proximity). The most similar is
//!   verified.
//! - **Verification.** The candidate and its remembered neighbours are anchors ([`super::segments::Anchors`]
//!   with [`Starts::Revisit`]): the probe's features are correlated with their patches and its patches with
//!   their frames, the update operator runs, and a bundle adjustment moves the probe's pose and the inverse
//!   ranges, from a start at each anchor's position. It is accepted on the tests that join segments
//!   (convergence, confidence against the map's median, one scale for the probe's patches in both, every start
//!   ending at one pose), and when the correction it implies is plausible for the path since the candidate
//!   (at most [`LOOP_MAX_DRIFT`] of it in position, [`LOOP_MAX_TURN_DEG`] in rotation, a scale within
//!   [`LOOP_MAX_SCALE`]), when the candidate's near scene can locate the probe against that path
//!   ([`LOOP_MAX_REACH`]) and the registered probe is close to the candidate's place ([`LOOP_MAX_BASELINE`]).
//! - **Correction.** The similarity `C` that maps the probe's pose in the map onto its registered pose gives a
//!   loop edge `S_i⁻¹ C S_p` from each anchor `i` to the probe `p` (its scale unweighted:
//!   [`loop_information`]); odometry edges join consecutive keyframes as the map has them now. The pose graph ([`crate::pose_graph`]) over every keyframe of the map, the first
//!   fixed, with every loop edge accepted so far, gives each keyframe a correction, which moves its pose, its
//!   kept patches, its retired points and its remembered patches. Frames that are no keyframes follow the
//!   keyframe they are linked to.

use serde::Serialize;

use super::feature_buffer::FeatureRing;
use super::keyframes::Keyframes;
use super::recovery::Signature;
use super::segments::{Anchors, Starts};
use super::store::FeatureStore;
use crate::ba::Patch;
use crate::lie::{Se3, Sim3};
use crate::pose_graph::{GraphEdge, Information, Kernel, PoseGraph, PoseGraphParams};
use crate::{Error, Result};
use nalgebra::Vector3;

/// Bytes the memory of remembered keyframes holds at most by default (`loop_memory_mb`); their features
/// dominate: about 3 MB a keyframe at 512×256 in bfloat16.
pub const LOOP_MEMORY_BYTES: usize = 384 << 20;
/// A probe is chosen once this many keyframes have settled since the last one.
pub const LOOP_EVERY: usize = 1;
/// The probe is this many keyframes behind the one culling may remove (`keyframe_index` behind the newest).
pub const LOOP_PROBE_AGE: usize = 2;
/// A candidate is at least this many keyframes older than the probe's reach (the keyframes within
/// `patch_lifetime` of the probe are joined to it by edges of the patch graph).
pub const LOOP_MIN_GAP: usize = 2;
/// ... and the estimated path from it to the probe is at least this many times their distance: the camera went
/// away and came back (a keyframe just behind the window of a straight walk is no loop).
pub const LOOP_DETOUR: f64 = 3.0;
/// Signature similarity of a candidate found by appearance alone.
pub const LOOP_SIMILARITY: f64 = 0.8;
/// Signature similarity of a candidate near the probe in the estimated trajectory.
pub const LOOP_NEAR_SIMILARITY: f64 = 0.4;
/// "Near": within this many median keyframe steps of the probe.
pub const LOOP_NEAR_STEPS: f64 = 6.0;
/// The position correction at the probe, at most this share of the path since the candidate.
pub const LOOP_MAX_DRIFT: f64 = 0.25;
/// The rotation correction at the probe, at most this (degrees).
pub const LOOP_MAX_TURN_DEG: f64 = 30.0;
/// The scale correction at the probe, within `[1 / this, this]`.
pub const LOOP_MAX_SCALE: f64 = 4.0;
/// The registered probe's distance from the candidate, at most this many times the range of the candidate's
/// nearer patches (the quarter with the largest inverse ranges): a revisit sees the same near scene, from
/// close to where the candidate saw it. Two places of an open field a lap apart can register (the far scene
/// and a ground of one texture look alike from both), but never this close.
pub const LOOP_MAX_BASELINE: f64 = 1.0;
/// The range of the candidate's nearer patches, at most this share of the path from the candidate to the
/// probe: a registration locates the probe to a fraction of the range of the scene it sees, which must be
/// small against the drift it corrects. In an open field whose nearest features are far against the lap,
/// a place cannot be told from one a lap's width away.
pub const LOOP_MAX_REACH: f64 = 0.25;
/// The inverse-range quantile of the candidate's patches that [`LOOP_MAX_BASELINE`] and [`LOOP_MAX_REACH`] are
/// measured with.
const LOOP_NEAR_QUANTILE: f64 = 0.75;
/// Weight of a loop edge's position and rotation against an odometry edge's 1.
const LOOP_WEIGHT: f64 = 10.0;

/// The information of a loop edge: [`LOOP_WEIGHT`] on position and rotation, none on scale. The registration's
/// scale, the ratio of the probe's inverse ranges in the two registrations, is noisy (on the rendered loops it
/// swung by ±20 % between two closures ten frames apart, and weighting it undid half the correction); the
/// positions around the loop fix the scale drift through the odometry edges.
fn loop_information() -> Information {
    let mut diagonal = nalgebra::SVector::<f64, 7>::repeat(LOOP_WEIGHT);
    diagonal[6] = 0.0;
    Information::Diagonal(diagonal)
}

/// What became of one verified loop candidate; `--stats` lists them all.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LoopRecord {
    /// The probe's frame.
    pub frame: usize,
    /// The candidate's frame.
    pub candidate: usize,
    /// Their signatures' similarity.
    pub similarity: f64,
    /// Whether the candidate was near the probe in the estimated trajectory.
    pub near: bool,
    /// The registration's mean confidence, when one passed verification.
    pub confidence: Option<f64>,
    /// Whether the loop was closed.
    pub accepted: bool,
    /// Why not, when it was not.
    pub rejected: Option<LoopRejection>,
    /// The correction at the probe, in position (map units), rotation (degrees) and scale, when the
    /// registration passed.
    pub correction: Option<[f64; 3]>,
    /// The registered probe's distance from the candidate over the range of the candidate's nearer patches
    /// ([`LOOP_MAX_BASELINE`]), when the registration passed.
    pub baseline: Option<f64>,
    /// The range of the candidate's nearer patches over the estimated path from it to the probe
    /// ([`LOOP_MAX_REACH`]), when the registration passed.
    pub reach: Option<f64>,
}

/// What a registration that passed gave: its confidence, the correction at the probe, the baseline and the
/// reach ([`LoopRecord`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct Registered {
    confidence: f64,
    correction: [f64; 3],
    baseline: f64,
    reach: f64,
}

/// Why a loop candidate was not closed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LoopRejection {
    /// The registration against the candidate's keyframes did not pass its tests.
    Registration,
    /// The registration passed, but the correction it implies is larger than drift along the path explains.
    Implausible,
    /// The pose graph did not solve.
    Graph,
}

/// A remembered keyframe.
struct Entry {
    /// Its keyframe number in the map.
    keyframe: usize,
    frame: usize,
    time: f64,
    patches: Vec<Patch>,
    colours: Vec<[u8; 3]>,
    features: Held,
    signature: Signature,
    bytes: usize,
}

/// Where a remembered keyframe's features are.
enum Held {
    /// In memory: a ring of one slot.
    Here(FeatureRing),
    /// In the loop closer's [`FeatureStore`], under `key`, `bytes` long.
    Stored { key: u64, bytes: usize },
}

/// An accepted loop edge, by frames (keyframe numbers of live keyframes move when one is culled).
struct LoopEdge {
    anchor: usize,
    probe: usize,
    /// `S_anchor⁻¹ S_probe`.
    measurement: Sim3,
}

/// The loop closer's state: signatures of live keyframes, remembered keyframes, accepted loop edges, records.
pub(super) struct LoopCloser {
    /// Bytes the memory may hold.
    budget: usize,
    /// `(frame, signature)` of keyframes not yet remembered.
    signatures: Vec<(usize, Signature)>,
    entries: Vec<Entry>,
    bytes: usize,
    edges: Vec<LoopEdge>,
    records: Vec<LoopRecord>,
    /// The frame of the last probe.
    last_probe: Option<usize>,
    /// Keyframes not remembered because the memory held their place.
    known_places: usize,
    /// Where remembered features go, if not into memory.
    store: Option<Box<dyn FeatureStore>>,
    /// A ring of no slots with the widths and precision of the remembered features (set by the first
    /// keyframe remembered), to read stored ones back into.
    like: Option<FeatureRing>,
    /// Bytes the store holds.
    stored_bytes: usize,
    /// Features the store could not take (kept in memory) or give back (their place left unverified).
    store_failures: usize,
    /// Scratch for encoded features.
    scratch: Vec<u8>,
}

/// A candidate chosen for verification.
pub(super) struct Candidate {
    /// Positions in the memory of the candidate and its neighbours, oldest first.
    entries: Vec<usize>,
    similarity: f64,
    near: bool,
}

impl LoopCloser {
    /// An empty loop closer whose memory holds at most `budget` bytes.
    pub(super) fn with_budget(budget: usize) -> Self {
        Self {
            budget,
            signatures: Vec::new(),
            entries: Vec::new(),
            bytes: 0,
            edges: Vec::new(),
            records: Vec::new(),
            last_probe: None,
            known_places: 0,
            store: None,
            like: None,
            stored_bytes: 0,
            store_failures: 0,
            scratch: Vec::new(),
        }
    }

    /// Keeps remembered keyframes' features in `store` from now on (those already remembered stay where they
    /// are).
    pub(super) fn store_in(&mut self, store: Box<dyn FeatureStore>) {
        self.store = Some(store);
    }

    /// What the store is ([`FeatureStore::describe`]), if there is one.
    pub(super) fn store_description(&self) -> Option<String> {
        self.store.as_ref().map(|s| s.describe())
    }

    /// Bytes of remembered features in the store.
    pub(super) fn stored_bytes(&self) -> usize {
        self.stored_bytes
    }

    /// Features the store could not take or give back.
    pub(super) fn store_failures(&self) -> usize {
        self.store_failures
    }

    /// Forgets features `held` from the store, if they are there.
    fn release(&mut self, held: &Held) {
        if let (Held::Stored { key, bytes }, Some(store)) = (held, self.store.as_mut()) {
            store.remove(*key);
            self.stored_bytes -= bytes;
        }
    }

    /// Records the signature of a new keyframe, frame `frame`.
    pub(super) fn keep(&mut self, frame: usize, signature: Signature) {
        self.signatures.push((frame, signature));
    }

    /// Forgets the signature of frame `frame` (a keyframe withdrawn again).
    pub(super) fn forget(&mut self, frame: usize) {
        self.signatures.retain(|(f, _)| *f != frame);
    }

    /// Forgets everything of the map (a new segment, a map begun again); the records and counts stay.
    pub(super) fn clear(&mut self) {
        for entry in std::mem::take(&mut self.entries) {
            self.release(&entry.features);
        }
        let records = std::mem::take(&mut self.records);
        *self = Self {
            records,
            known_places: self.known_places,
            store: self.store.take(),
            like: self.like.take(),
            stored_bytes: self.stored_bytes,
            store_failures: self.store_failures,
            ..Self::with_budget(self.budget)
        };
    }

    /// The records so far.
    pub(super) fn records(&self) -> &[LoopRecord] {
        &self.records
    }

    /// Bytes the memory holds.
    pub(super) fn bytes(&self) -> usize {
        self.bytes
    }

    /// Keyframes remembered.
    pub(super) fn remembered(&self) -> usize {
        self.entries.len()
    }

    /// Remembers keyframes `first..end` of `keyframes` (their patches are kept still, their slots in
    /// `features` hold their features), before their patches are retired.
    pub(super) fn remember(
        &mut self,
        keyframes: &Keyframes,
        features: &FeatureRing,
        (first, end): (usize, usize),
        time_of: impl Fn(usize) -> f64,
    ) {
        // Called at every frame's bookkeeping, mostly with nothing to remember: the path is built only when
        // a keyframe is.
        if first >= end {
            return;
        }
        let path = KeyframePath::new(keyframes, end - 1);
        for kf in first..end {
            let frame = keyframes.frames()[kf];
            let Some(at) = self.signatures.iter().position(|(f, _)| *f == frame) else {
                continue;
            };
            // Signatures of keyframes culled before they were remembered go with it.
            let signature = self
                .signatures
                .drain(..=at)
                .next_back()
                .map(|(_, s)| s)
                .unwrap_or_default();
            if self.holds_place(&path, kf, &signature) {
                self.known_places += 1;
                continue;
            }
            let (patches, colours) = keyframes.keyframe_patches(kf);
            if self.like.is_none() {
                self.like = Some(features.like(0));
            }
            let (features, held_bytes) = self.hold(features, kf);
            let bytes = held_bytes
                + std::mem::size_of_val(patches)
                + std::mem::size_of_val(colours)
                + signature.bytes();
            self.bytes += bytes;
            self.entries.push(Entry {
                keyframe: kf,
                frame,
                time: time_of(frame),
                patches: patches.to_vec(),
                colours: colours.to_vec(),
                features,
                signature,
                bytes,
            });
        }
        while self.bytes > self.budget && self.entries.len() > 1 {
            let entries = std::mem::take(&mut self.entries);
            for (k, entry) in entries.into_iter().enumerate() {
                if k % 2 == 0 {
                    self.entries.push(entry);
                } else {
                    self.release(&entry.features);
                }
            }
            self.bytes = self.entries.iter().map(|e| e.bytes).sum();
        }
    }

    /// Keyframe `kf`'s features of `features`, in the store if there is one and it takes them (otherwise in
    /// memory), and their size in bytes.
    fn hold(&mut self, features: &FeatureRing, kf: usize) -> (Held, usize) {
        if let Some(store) = self.store.as_mut() {
            features.encode_slot(kf, &mut self.scratch);
            match store.put(&self.scratch) {
                Ok(key) => {
                    let bytes = self.scratch.len();
                    self.stored_bytes += bytes;
                    return (Held::Stored { key, bytes }, bytes);
                }
                Err(_) => self.store_failures += 1,
            }
        }
        let ring = features.tail(kf, 1, 0);
        let bytes = ring.bytes();
        (Held::Here(ring), bytes)
    }

    /// Whether the memory holds the place of keyframe `kf` (of `path`, whose signature is `signature`) from an
    /// earlier pass: a remembered keyframe the camera went away from and came back near ([`KeyframePath::returned`],
    /// [`KeyframePath::near`]), at least [`LOOP_SIMILARITY`] alike. A probe at that place finds the remembered one
    /// as it would find `kf`, so remembering both would only spend memory (a walk that passes the same rooms
    /// again and again would fill it at the rate of its frames).
    fn holds_place(&self, path: &KeyframePath, kf: usize, signature: &Signature) -> bool {
        self.entries.iter().any(|e| {
            e.keyframe < kf
                && path.returned(e.keyframe, kf)
                && path.near(e.keyframe, kf)
                && e.signature
                    .similarity(signature)
                    .is_some_and(|s| s >= LOOP_SIMILARITY)
        })
    }

    /// Keyframes not remembered because the memory held their place ([`Self::holds_place`]).
    pub(super) fn known_places(&self) -> usize {
        self.known_places
    }

    /// The probe due now, keyframe number, if any: [`LOOP_PROBE_AGE`] behind the keyframe culling may remove
    /// (`keyframe_index` behind the newest of `n`), with its patches kept (`first_kept` on) and its signature
    /// known, once [`LOOP_EVERY`] keyframes have settled since the last probe.
    pub(super) fn due(
        &self,
        n: usize,
        keyframe_index: usize,
        first_kept: usize,
        keyframes: &Keyframes,
    ) -> Option<usize> {
        if self.entries.is_empty() {
            return None;
        }
        let kf = n.checked_sub(keyframe_index + LOOP_PROBE_AGE + 1)?;
        let frames = &keyframes.frames()[..=kf];
        let settled = frames
            .iter()
            .rev()
            .take_while(|&&f| self.last_probe.is_none_or(|last| f > last))
            .count();
        (settled >= LOOP_EVERY && kf >= first_kept && self.signature_of(frames[kf]).is_some()).then_some(kf)
    }

    /// Keyframe frame `frame` was the probe (verified or not).
    pub(super) fn probed(&mut self, frame: usize) {
        self.last_probe = Some(frame);
    }

    /// The signature of live keyframe `frame`.
    pub(super) fn signature_of(&self, frame: usize) -> Option<&Signature> {
        self.signatures.iter().find(|(f, _)| *f == frame).map(|(_, s)| s)
    }

    /// The candidate for probe keyframe `probe` of `keyframes`, if one passes the appearance or proximity
    /// test; `reach` is the patch lifetime: the probe's edges join it to the keyframes that many before it and
    /// no older ones (edges join a patch to the frames within its lifetime, in both directions).
    ///
    /// Not the removal window, which is longer: where keyframes are sparse (a slow walk at 10 frames/s keeps
    /// about one frame in ten at 256×128) its 16–22 keyframes span more than a lap of a room, and the previous
    /// lap, the one a revisit passes closest, would never be a candidate.
    pub(super) fn candidate(&self, keyframes: &Keyframes, probe: usize, reach: usize) -> Option<Candidate> {
        let signature = self.signature_of(keyframes.frames()[probe])?;
        let oldest = probe.checked_sub(reach + LOOP_MIN_GAP)?;
        let path = KeyframePath::new(keyframes, probe);
        let mut best: Option<(usize, f64, bool)> = None;
        for (at, entry) in self.entries.iter().enumerate() {
            if entry.keyframe > oldest {
                break;
            }
            if !path.returned(entry.keyframe, probe) {
                continue;
            }
            let Some(similarity) = entry.signature.similarity(signature) else {
                continue;
            };
            let near = path.near(entry.keyframe, probe);
            let passes = similarity >= LOOP_SIMILARITY || (near && similarity >= LOOP_NEAR_SIMILARITY);
            if passes && best.is_none_or(|(_, s, _)| similarity > s) {
                best = Some((at, similarity, near));
            }
        }
        let (at, similarity, near) = best?;
        let last = self
            .entries
            .iter()
            .rposition(|e| e.keyframe <= oldest)
            .unwrap_or(at);
        let entries = (at.saturating_sub(1)..=(at + 1).min(last)).collect();
        Some(Candidate {
            entries,
            similarity,
            near,
        })
    }

    /// Anchors of `candidate` for a registration, at the keyframes' current poses in `keyframes`; `confidence`
    /// is the map's median registration confidence.
    /// `None` when the candidate's features cannot be read back from the store (counted in
    /// [`Self::store_failures`]).
    pub(super) fn anchors(
        &mut self,
        candidate: &Candidate,
        keyframes: &Keyframes,
        confidence: f64,
    ) -> Option<Anchors> {
        let chosen: Vec<&Entry> = candidate
            .entries
            .iter()
            .filter_map(|&k| self.entries.get(k))
            .collect();
        let first = chosen.first()?;
        let mut store = Keyframes::new(first.patches.len());
        // Slots `0..a` for the anchors, slot `a` for the probe.
        let mut features = self.like.as_ref()?.like(chosen.len() + 1);
        let mut failed = false;
        for (slot, entry) in chosen.iter().enumerate() {
            store.push_keyframe(
                entry.frame,
                keyframes.pose(entry.keyframe),
                &entry.patches,
                &entry.colours,
            );
            match &entry.features {
                Held::Here(ring) => features.copy_from(slot, ring, 0),
                Held::Stored { key, .. } => {
                    let read = self.store.as_ref().map(|s| s.get(*key, &mut self.scratch));
                    let decoded = match read {
                        Some(Ok(())) => features.decode_slot(slot, &self.scratch),
                        Some(Err(e)) => Err(e),
                        None => Err(std::io::Error::other("no store")),
                    };
                    failed |= decoded.is_err();
                }
            }
        }
        if failed {
            self.store_failures += 1;
            return None;
        }
        let times = chosen.iter().map(|e| e.time).collect();
        let signature = chosen
            .get(chosen.len() / 2)
            .map(|e| e.signature.clone())
            .unwrap_or_default();
        Some(Anchors::new(
            0,
            0,
            (store, features, times),
            confidence,
            signature,
            Starts::Revisit,
        ))
    }

    /// The keyframe numbers of `candidate`'s entries.
    pub(super) fn anchor_keyframes(&self, candidate: &Candidate) -> Vec<usize> {
        candidate
            .entries
            .iter()
            .filter_map(|&k| self.entries.get(k).map(|e| e.keyframe))
            .collect()
    }

    /// Records a candidate that did not pass verification.
    pub(super) fn reject(
        &mut self,
        frame: usize,
        candidate: &Candidate,
        rejected: LoopRejection,
        passed: Option<Registered>,
    ) {
        self.record(frame, candidate, Some(rejected), passed);
    }

    /// Records what became of `candidate` at the probe's frame `frame`: closed (`rejected` none) or why not,
    /// with the registration's confidence and the correction when it passed.
    fn record(
        &mut self,
        frame: usize,
        candidate: &Candidate,
        rejected: Option<LoopRejection>,
        passed: Option<Registered>,
    ) {
        self.records.push(LoopRecord {
            frame,
            candidate: self.frame_of(candidate),
            similarity: candidate.similarity,
            near: candidate.near,
            confidence: passed.map(|p| p.confidence),
            accepted: rejected.is_none(),
            rejected,
            correction: passed.map(|p| p.correction),
            baseline: passed.map(|p| p.baseline),
            reach: passed.map(|p| p.reach),
        });
    }

    /// The remembered candidate itself (the middle of its entries).
    fn middle(&self, candidate: &Candidate) -> Option<&Entry> {
        let middle = candidate.entries.get(candidate.entries.len() / 2).copied();
        middle.and_then(|k| self.entries.get(k))
    }

    fn frame_of(&self, candidate: &Candidate) -> usize {
        self.middle(candidate).map_or(0, |e| e.frame)
    }

    /// The range of `candidate`'s nearer patches: at the [`LOOP_NEAR_QUANTILE`] of their inverse ranges
    /// (map units; infinite when it has no patch in front).
    fn near_range(&self, candidate: &Candidate) -> f64 {
        let Some(entry) = self.middle(candidate) else {
            return f64::INFINITY;
        };
        let mut inverse: Vec<f64> = entry
            .patches
            .iter()
            .map(|p| p.inverse_range)
            .filter(|d| d.is_finite() && *d > 0.0)
            .collect();
        inverse.sort_by(f64::total_cmp);
        let at = (inverse.len().saturating_sub(1) as f64 * LOOP_NEAR_QUANTILE).round() as usize;
        inverse.get(at).map_or(f64::INFINITY, |d| 1.0 / d)
    }

    /// Closes the loop of `candidate` at probe keyframe `probe`, whose registration gave the similarity
    /// `world_old_from_world_new` (`C`) with mean confidence `confidence`: checks the correction is plausible,
    /// solves the pose graph over every keyframe of `keyframes` with the new loop edges and every earlier one,
    /// and returns one correction `world_new_from_world` per keyframe. `None` (recorded) when the loop is not
    /// closed.
    pub(super) fn close(
        &mut self,
        keyframes: &Keyframes,
        probe: usize,
        candidate: &Candidate,
        world_old_from_world_new: &Sim3,
        confidence: f64,
    ) -> Option<Vec<Sim3>> {
        let n = keyframes.len();
        let frame = keyframes.frames()[probe];
        let world_from_cam = |kf: usize| Sim3::from_se3(&keyframes.pose(kf).inverse());
        let anchors = self.anchor_keyframes(candidate);
        let correction = correction_at(world_old_from_world_new, &keyframes.pose(probe));
        let path: f64 = (anchors.first().copied().unwrap_or(probe) + 1..=probe)
            .map(|k| (world_from_cam(k).translation - world_from_cam(k - 1).translation).norm())
            .sum();
        let probe_pose = *world_old_from_world_new * world_from_cam(probe);
        let range = self.near_range(candidate);
        let place = self.middle(candidate).map_or(f64::INFINITY, |e| {
            (probe_pose.translation - world_from_cam(e.keyframe).translation).norm()
        });
        let registered = Registered {
            confidence,
            correction,
            baseline: place / range,
            reach: range / path,
        };
        let plausible = correction[0] <= LOOP_MAX_DRIFT * path
            && correction[1] <= LOOP_MAX_TURN_DEG
            && (1.0 / LOOP_MAX_SCALE..=LOOP_MAX_SCALE).contains(&correction[2])
            && registered.baseline <= LOOP_MAX_BASELINE
            && registered.reach <= LOOP_MAX_REACH;
        if !plausible {
            self.reject(frame, candidate, LoopRejection::Implausible, Some(registered));
            return None;
        }
        let added: Vec<LoopEdge> = anchors
            .iter()
            .map(|&a| LoopEdge {
                anchor: keyframes.frames()[a],
                probe: frame,
                measurement: world_from_cam(a).inverse() * probe_pose,
            })
            .collect();
        let vertices: Vec<Sim3> = (0..n).map(world_from_cam).collect();
        let solved = solve(keyframes, &vertices, self.edges.iter().chain(&added));
        let Ok(solved) = solved else {
            self.reject(frame, candidate, LoopRejection::Graph, Some(registered));
            return None;
        };
        self.edges.extend(added);
        self.record(frame, candidate, None, Some(registered));
        let corrections: Vec<Sim3> = solved
            .iter()
            .zip(&vertices)
            .map(|(new, old)| *new * old.inverse())
            .collect();
        for entry in &mut self.entries {
            if let Some(c) = corrections.get(entry.keyframe) {
                for p in &mut entry.patches {
                    p.inverse_range /= c.scale;
                }
            }
        }
        Some(corrections)
    }
}

/// The estimated path through keyframes `0..=last` of a map: each one's centre, the length of the path from
/// keyframe 0 to it (steps that are not finite count as none) and the median step.
struct KeyframePath {
    centres: Vec<Vector3<f64>>,
    along: Vec<f64>,
    step: f64,
}

impl KeyframePath {
    fn new(keyframes: &Keyframes, last: usize) -> Self {
        let centres: Vec<Vector3<f64>> = (0..=last)
            .map(|k| keyframes.pose(k).inverse().translation)
            .collect();
        let steps: Vec<Option<f64>> = centres
            .windows(2)
            .map(|w| Some((w[1] - w[0]).norm()).filter(|d| d.is_finite()))
            .collect();
        let step = super::recovery::median(steps.iter().flatten().copied()).unwrap_or(0.0);
        let mut along = vec![0.0; centres.len()];
        for (k, d) in steps.iter().enumerate() {
            along[k + 1] = along[k] + d.unwrap_or(0.0);
        }
        Self { centres, along, step }
    }

    fn distance(&self, a: usize, b: usize) -> f64 {
        (self.centres[a] - self.centres[b]).norm()
    }

    /// Whether the camera went away from keyframe `old` and came back at keyframe `new`: the path between them
    /// is at least [`LOOP_DETOUR`] times their distance.
    fn returned(&self, old: usize, new: usize) -> bool {
        self.along[new] - self.along[old] >= LOOP_DETOUR * self.distance(old, new)
    }

    /// Whether keyframes `a` and `b` are within [`LOOP_NEAR_STEPS`] median steps of each other.
    fn near(&self, a: usize, b: usize) -> bool {
        self.step > 0.0 && self.distance(a, b) <= LOOP_NEAR_STEPS * self.step
    }
}

/// The correction `C` makes at a keyframe at `cam_from_world`: how far it moves the camera's centre (map
/// units), how far it turns it (degrees) and its scale.
fn correction_at(world_old_from_world_new: &Sim3, cam_from_world: &Se3) -> [f64; 3] {
    let centre = cam_from_world.inverse().translation;
    let moved = (world_old_from_world_new.act(&centre) - centre).norm();
    [
        moved,
        world_old_from_world_new.rotation.angle().to_degrees(),
        world_old_from_world_new.scale,
    ]
}

/// The pose graph over `vertices` (`world_from_cam` of every keyframe of `keyframes`, the first fixed):
/// odometry edges between consecutive keyframes as they are, and `loops`. Loop edges whose keyframes are gone
/// are left out.
fn solve<'a>(
    keyframes: &Keyframes,
    vertices: &[Sim3],
    loops: impl Iterator<Item = &'a LoopEdge>,
) -> Result<Vec<Sim3>> {
    let mut graph = PoseGraph::new(vertices.to_vec())?;
    graph.fix(0)?;
    for k in 1..vertices.len() {
        graph.add_edge(GraphEdge {
            from: k - 1,
            to: k,
            measurement: vertices[k - 1].inverse() * vertices[k],
            information: Information::Scalar(1.0),
            kernel: Kernel::None,
        })?;
    }
    let index = |frame: usize| keyframes.frames().binary_search(&frame).ok();
    for edge in loops {
        let (Some(from), Some(to)) = (index(edge.anchor), index(edge.probe)) else {
            continue;
        };
        graph.add_edge(GraphEdge {
            from,
            to,
            measurement: edge.measurement,
            information: loop_information(),
            kernel: Kernel::None,
        })?;
    }
    let report = graph.optimize(&PoseGraphParams::default())?;
    if !report.final_cost.is_finite() {
        return Err(Error::NonFinite {
            what: "pose graph cost",
            index: 0,
        });
    }
    Ok(graph.vertices().to_vec())
}

#[cfg(test)]
mod tests;
