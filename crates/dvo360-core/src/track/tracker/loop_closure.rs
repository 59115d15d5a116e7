//! The tracker's loop closure (docs/pipeline.md §7.13, [`crate::track::loops`]): a probe keyframe registered
//! against the remembered keyframes of the place it resembles, and the pose graph's correction applied to the
//! map.

use std::time::Instant;

use super::Tracker;
use crate::Result;
use crate::ba::HessianAssembly;
use crate::net::Networks;
use crate::track::config::{Loops, Recovery};
use crate::track::loops::LoopRejection;
use crate::track::recovery::Signature;
use crate::track::segments::Probe;

impl<N: Networks, A: HessianAssembly> Tracker<N, A> {
    /// Keeps the heading signature of the new keyframe, frame `frame`, for loop closure: the one recovery
    /// measured, or its own.
    pub(super) fn keep_signature(&mut self, frame: usize) {
        if self.config.loops == Loops::Off {
            return;
        }
        let signature = if self.config.recovery == Recovery::On {
            self.headings.candidate().clone()
        } else {
            Signature::measure(&self.encoded, self.dims.fmap)
        };
        self.loops.keep(frame, signature);
    }

    /// Looks for a loop at the probe keyframe due now, if any; closes it when its registration and the
    /// correction pass, moving every keyframe by its correction.
    pub(super) fn close_loop(&mut self) -> Result<()> {
        let kept = self.keyframes.first_kept();
        let Some(kf) = self.loops.due(
            self.keyframes.len(),
            self.config.keyframe_index,
            kept,
            &self.keyframes,
        ) else {
            return Ok(());
        };
        self.loops.probed(self.keyframes.frames()[kf]);
        let t = Instant::now();
        let closed = self.close_loop_at(kf);
        self.stats.timings.loops += t.elapsed();
        closed
    }

    /// [`Self::close_loop`] at probe keyframe `kf`.
    fn close_loop_at(&mut self, kf: usize) -> Result<()> {
        let Some(candidate) = self
            .loops
            .candidate(&self.keyframes, kf, self.config.patch_lifetime)
        else {
            return Ok(());
        };
        let confidence = self.withdrawals.median().unwrap_or(0.0);
        let Some(mut anchors) = self.loops.anchors(&candidate, &self.keyframes, confidence) else {
            return Ok(());
        };
        let frame = self.keyframes.frames()[kf];
        self.stats.loop_attempts += 1;
        let joined = {
            let Some(signature) = self.loops.signature_of(frame) else {
                return Ok(());
            };
            let (patches, colours) = self.keyframes.keyframe_patches(kf);
            let probe = Probe {
                frame,
                features: &self.features,
                keyframe: kf,
                height: self.encoded.height,
                patches,
                colours,
                signature,
                pose: self.keyframes.pose(kf),
                time: self.poses.timestamp(frame),
                speed: None,
            };
            anchors.register(
                &mut self.networks,
                self.dims,
                &probe,
                &self.intrinsics,
                &self.config,
            )?
        };
        let Some(joined) = joined else {
            self.loops
                .reject(frame, &candidate, LoopRejection::Registration, None);
            return Ok(());
        };
        let Some(corrections) = self.loops.close(
            &self.keyframes,
            kf,
            &candidate,
            &joined.world_old_from_world_new,
            joined.confidence,
        ) else {
            return Ok(());
        };
        self.keyframes.correct(&corrections);
        // A culled keyframe hangs off the newest live keyframe before it (or off one culled after it, in
        // between).
        let frames = self.keyframes.frames();
        self.poses.scale_links(|f| {
            let k = frames.partition_point(|&kf| kf <= f);
            k.checked_sub(1)
                .and_then(|k| corrections.get(k))
                .map_or(1.0, |c| c.scale)
        });
        self.optimizer.forget();
        self.stats.loops_closed += 1;
        Ok(())
    }
}
