//! The tracker's answers to a map that cannot explain the pictures (docs/pipeline.md §7.11, §7.12): a keyframe
//! taken back out of the map, a new segment on a fresh map, a map begun again before its initialisation, and
//! the registration that joins a segment to an ended one.

use std::time::Instant;

use super::{SegmentEvent, Tracker};
use crate::Result;
use crate::ba::HessianAssembly;
use crate::lie::Sim3;
use crate::net::{FrameRgb, Networks};
use crate::track::graph::PatchGraph;
use crate::track::keyframes::Keyframes;
use crate::track::recovery::{
    COHERENT_SIMILARITY, INCOHERENT_RUN_SECONDS, Signature, UNLIKE_SIMILARITY, Withdrawals,
};
use crate::track::segments::{Anchors, JOIN_ATTEMPTS, JOIN_FRAMES, Probe, SEGMENTS_KEPT, SegmentInfo};

impl<N: Networks, A: HessianAssembly> Tracker<N, A> {
    /// Whether frame `frame`, the candidate after the `n` keyframes of a segment's map not yet initialised,
    /// shows a coherent scene (like the frame before it) unlike the first of them whose signature is kept: a map
    /// that a failed recovery began on a picture nothing else matches (the last frames of a scene the camera
    /// left, a card held over the lens) would never see motion, or would mix two scenes in one
    /// initialisation. Asked before the motion probe, which lets a changed picture through as motion. Only
    /// once per segment after the first: a first map, or one that began again already, waits for motion as
    /// the reference does.
    pub(super) fn unlike_the_first_keyframes(&self, n: usize, frame: usize) -> bool {
        if self.segments.len() < 2 || self.reseeded || !self.headings.coherent() {
            return false;
        }
        let frames = &self.keyframes.frames()[..n];
        let similarity = frames
            .iter()
            .find_map(|&f| self.headings.kept(f))
            .and_then(|s| s.similarity(self.headings.candidate()));
        similarity.is_some_and(|s| s < UNLIKE_SIMILARITY)
            && frames.last().is_some_and(|&newest| frame > newest)
    }

    /// Whether the candidate after the `n` keyframes of a map not yet initialised shows a picture unlike both
    /// the frame before it and each of the map's newest keyframes whose signatures are kept (four;
    /// [`UNLIKE_SIMILARITY`]): noise or a flash, which the motion probe would let through as motion. A new
    /// scene (a cut) is like itself from its second frame on, the first frame after a card held over the lens
    /// is like the keyframes before the card, and a turn of the camera keeps the signatures alike, so only
    /// such frames are left out. Not on a map that a new segment began and that has not begun again yet: there
    /// the first frame unlike the map's keyframes is the one [`Tracker::reseed_at_newest`] begins it again on.
    ///
    /// A run of such frames (`run`: its first frame and that frame's signature) goes on while each frame is
    /// like the run's first ([`COHERENT_SIMILARITY`]) and unlike those keyframes, for at most
    /// [`INCOHERENT_RUN_SECONDS`]: a card held over the lens is the same picture in each of its frames, and
    /// its second frame would otherwise complete the initial map. The walk after the card is unlike the card.
    pub(super) fn incoherent_before_initialisation(
        &self,
        n: usize,
        frame: usize,
        run: Option<&(usize, Signature)>,
    ) -> bool {
        let fresh_segment = self.segments.len() >= 2 && !self.reseeded;
        let continues = run.is_some_and(|(first, picture)| {
            self.poses.timestamp(frame) - self.poses.timestamp(*first) < INCOHERENT_RUN_SECONDS
                && picture
                    .similarity(self.headings.candidate())
                    .is_some_and(|s| s >= COHERENT_SIMILARITY)
        });
        if fresh_segment || (self.headings.coherent() && !continues) {
            return false;
        }
        let candidate = self.headings.candidate();
        let kept: Vec<_> = self.keyframes.frames()[..n]
            .iter()
            .filter_map(|&f| self.headings.kept(f))
            .collect();
        !kept.is_empty()
            && kept
                .iter()
                .all(|s| s.similarity(candidate).is_none_or(|v| v < UNLIKE_SIMILARITY))
    }

    /// Begins the map not yet initialised again at frame `frame` (§7.12): its keyframes so far are dropped
    /// and posed like skipped frames, and the frame becomes keyframe 0 at the segment's first pose.
    pub(super) fn reseed(&mut self, image: FrameRgb<'_>, frame: usize) -> Result<()> {
        let t = Instant::now();
        self.drop_for_reseed(self.keyframes.len());
        self.clear_map();
        self.open_first_keyframe(image, frame)?;
        self.stats.timings.bookkeeping += t.elapsed();
        Ok(())
    }

    /// Begins the map not yet initialised again at its newest keyframe (§7.12) when that keyframe is the frame
    /// just before `frame` and already shows the new scene (unlike the map's first keyframe, like the
    /// candidate): the keyframes before it are dropped and posed like skipped frames, it becomes keyframe 0,
    /// and the candidate is opened again as keyframe 1. The first frame of the new scene then keeps a pose of
    /// its own. False, with nothing changed, otherwise.
    pub(super) fn reseed_at_newest(&mut self, image: FrameRgb<'_>, frame: usize) -> Result<bool> {
        let n = self.keyframes.len();
        let frames = self.keyframes.frames();
        let (first, newest) = (frames[0], frames[n - 1]);
        let unlike = self
            .headings
            .similarity(first, newest)
            .is_some_and(|s| s < UNLIKE_SIMILARITY);
        if n < 2 || newest + 1 != frame || !unlike {
            return Ok(false);
        }
        let t = Instant::now();
        self.drop_for_reseed(n - 1);
        let mut keyframes = Keyframes::new(self.config.patches_per_frame);
        let (patches, colours) = self.keyframes.keyframe_patches(n - 1);
        keyframes.push_keyframe(newest, self.origin, patches, colours);
        let features = self.features.tail(n - 1, 1, 0);
        // The map emptied but for that keyframe.
        self.keyframes = keyframes;
        self.features.copy_from(0, &features, 0);
        self.graph = PatchGraph::new(self.dims.hidden);
        self.optimizer.forget();
        self.headings.keep_only(newest);
        self.loops.clear();
        self.connect(1);
        // The candidate again, after the one keyframe.
        self.patchify(image, 1)?;
        self.keyframes.open_candidate(frame, self.origin);
        self.keyframes.init_depths(1, false, &mut self.rng);
        self.stats.timings.bookkeeping += t.elapsed();
        Ok(true)
    }

    /// The first `count` keyframes of the map not yet initialised are dropped as it begins again: their frames
    /// are posed like skipped ones and no longer count as accepted keyframes.
    fn drop_for_reseed(&mut self, count: usize) {
        for &f in &self.keyframes.frames()[..count] {
            self.poses.skip(f);
        }
        self.stats.keyframes_accepted -= count;
        self.stats.maps_reseeded += 1;
        self.reseeded = true;
    }

    /// Empties the map: no keyframes, edges, rollback copy or keyframe signatures.
    pub(super) fn clear_map(&mut self) {
        self.keyframes = Keyframes::new(self.config.patches_per_frame);
        self.graph = PatchGraph::new(self.dims.hidden);
        self.optimizer.forget();
        self.headings.clear_kept();
        self.loops.clear();
    }

    /// Frame `frame` (encoded) becomes keyframe 0 of an empty map, at the segment's first pose.
    pub(super) fn open_first_keyframe(&mut self, image: FrameRgb<'_>, frame: usize) -> Result<()> {
        self.patchify(image, 0)?;
        self.keyframes.open_candidate(frame, self.origin);
        self.keyframes.init_depths(0, false, &mut self.rng);
        self.keyframes.accept();
        self.stats.keyframes_accepted += 1;
        self.headings.keep(frame);
        self.keep_signature(frame);
        self.connect(1);
        Ok(())
    }

    /// Ends the live segment before frame `frame`, the newest keyframe, which registered poorly (§7.12): the
    /// map's state from before the frame's update is restored, the frames so far keep their poses, the newest
    /// keyframes are kept as anchors, and the frame becomes the first keyframe of a fresh map at the pose of
    /// the last keyframe. False, with nothing changed, when the state before the update is not at hand.
    pub(super) fn restart(&mut self, image: FrameRgb<'_>, frame: usize) -> Result<bool> {
        let t = Instant::now();
        if !self.take_back_newest() {
            return Ok(false);
        }
        // The frames before this one keep the poses they resolve to now.
        let (cam_from_world, sources) =
            self.poses
                .resolve(self.keyframes.frames(), self.keyframes.poses(), &self.config);
        self.poses.freeze(frame, &cam_from_world, &sources);
        let ended = self.segments.len() - 1;
        self.segments[ended].end_frame = frame;
        let confidence = self.withdrawals.median().unwrap_or(0.0);
        let poses = &self.poses;
        let newest = self.keyframes.frames()[self.keyframes.len() - 1];
        let signature = self.headings.kept(newest).cloned().unwrap_or_default();
        if let Some(anchors) = Anchors::take(
            ended,
            frame,
            &self.keyframes,
            &self.features,
            confidence,
            signature,
            |f| poses.timestamp(f),
        ) {
            if self.anchors.len() == SEGMENTS_KEPT {
                self.anchors.remove(0);
            }
            self.anchors.push(anchors);
        }
        self.origin = self.keyframes.pose(self.keyframes.len() - 1);
        self.ended_points.extend(self.keyframes.points(&self.intrinsics));
        self.clear_map();
        self.withdrawals = Withdrawals::default();
        self.initialized = false;
        self.reseeded = false;
        self.skipped_since_keyframe = 0;
        self.unusable_since_keyframe = false;
        self.segments.push(SegmentInfo {
            first_frame: frame,
            end_frame: frame + 1,
            joined_to: None,
        });
        self.event = Some(SegmentEvent::Started {
            segment: self.segments.len() - 1,
        });
        self.stats.segments_started += 1;
        // The frame again, as keyframe 0 of the new map.
        self.open_first_keyframe(image, frame)?;
        self.stats.timings.bookkeeping += t.elapsed();
        Ok(true)
    }

    /// Registers the newest keyframe, frame `frame`, against the anchors of ended segments, newest first, when
    /// a registration is due (§7.12); on the first that is accepted, moves the live map into that segment's
    /// frame and scale.
    pub(super) fn try_join(&mut self, frame: usize) -> Result<()> {
        self.anchors
            .retain(|a| frame - a.end_frame <= JOIN_FRAMES && a.attempts < JOIN_ATTEMPTS);
        if self.anchors.is_empty() {
            return Ok(());
        }
        let t = Instant::now();
        // A keyframe a few updates old: its inverse ranges have settled.
        let kf = self
            .keyframes
            .len()
            .saturating_sub(3)
            .max(self.keyframes.first_kept());
        let frame = self.keyframes.frames()[kf];
        let Some(signature) = self.headings.kept(frame) else {
            return Ok(());
        };
        let (patches, colours) = self.keyframes.keyframe_patches(kf);
        let centre = |kf: usize| self.keyframes.pose(kf).inverse().translation;
        let speed = (kf >= 1)
            .then(|| {
                let dt = self.poses.timestamp(frame) - self.poses.timestamp(self.keyframes.frames()[kf - 1]);
                (centre(kf) - centre(kf - 1)).norm() / dt
            })
            .filter(|v| v.is_finite());
        let probe = Probe {
            frame,
            features: &self.features,
            keyframe: kf,
            height: self.encoded.height,
            signature,
            patches,
            colours,
            pose: self.keyframes.pose(kf),
            time: self.poses.timestamp(frame),
            speed,
        };
        let mut joined = None;
        for anchors in self.anchors.iter_mut().rev() {
            if !anchors.resembles(&probe) {
                continue;
            }
            self.stats.join_attempts += 1;
            if let Some(j) = anchors.register(
                &mut self.networks,
                self.dims,
                &probe,
                &self.intrinsics,
                &self.config,
            )? {
                joined = Some((anchors.segment, j));
                break;
            }
        }
        self.stats.timings.bookkeeping += t.elapsed();
        if let Some((to, joined)) = joined {
            self.join(to, &joined.world_old_from_world_new);
        }
        Ok(())
    }

    /// Moves the live segment into the frame of segment `to` by `world_old_from_world_new`.
    pub(super) fn join(&mut self, to: usize, world_old_from_world_new: &Sim3) {
        let live = self.segments.len() - 1;
        self.keyframes.transform(world_old_from_world_new);
        let first = self.segments[live].first_frame;
        self.poses.scale_links_from(first, world_old_from_world_new.scale);
        self.optimizer.forget();
        self.segments[live].joined_to = Some(to);
        self.anchors.clear();
        self.stats.segments_joined += 1;
        self.event = Some(SegmentEvent::Joined {
            segment: live,
            to,
            scale: world_old_from_world_new.scale,
        });
    }

    /// Withdraws the newest keyframe, frame `frame`, after its update (§7.11): it is taken back
    /// ([`Tracker::take_back_newest`]) and the frame posed like a skipped one. False, with nothing changed,
    /// when the state before the update is not at hand.
    pub(super) fn withdraw(&mut self, frame: usize) -> bool {
        let t = Instant::now();
        if !self.take_back_newest() {
            return false;
        }
        self.headings.forget(frame);
        self.loops.forget(frame);
        self.poses.skip(frame);
        self.stats.frames_withdrawn += 1;
        self.stats.timings.bookkeeping += t.elapsed();
        true
    }

    /// Takes the newest keyframe out of the map after its update: the poses and patches from before the
    /// update are restored from the optimiser's rollback copy, its edges and patches dropped. False, with
    /// nothing changed, when the state before the update is not at hand.
    pub(super) fn take_back_newest(&mut self) -> bool {
        let n = self.keyframes.len();
        // Its patches are still kept (retirement trails the newest keyframe by three), so it can go.
        if n < 2 || !self.keyframes.can_remove(n - 1) || !self.optimizer.restore(&mut self.keyframes) {
            return false;
        }
        self.graph.remove_keyframe(n - 1, self.config.patches_per_frame);
        self.keyframes.withdraw_newest();
        self.stats.keyframes_accepted -= 1;
        true
    }
}
