//! The run-time loop of docs/pipeline.md §7: frames in, keyframe poses optimised by ODBA, a pose for every frame out.
//!
//! [`Tracker`] owns one value of each stage and calls them in the pipeline's order; each stage owns its
//! state:
//!
//! | stage | module | state |
//! |---|---|---|
//! | encode | [`crate::net::Networks`] | — |
//! | patchify | [`super::patchify`], [`super::feature_buffer`] | the slot ring of keyframe features |
//! | keyframes | [`super::keyframes`] | poses, frames, patches, colours, retired points |
//! | motion | [`super::motion`] | — (prediction, probe, flow magnitude) |
//! | patch graph | [`super::graph`] | edges and hidden states |
//! | update | [`super::update`] | reprojections, correlation, targets and weights |
//! | optimize | [`super::optimize`] | the bundle adjuster, the rollback copy |
//! | poses | [`super::poses`] | timestamps and links of every frame |
//! | health | [`super::health`] | image statistics, registration and state of every frame |
//! | recovery | [`super::recovery`] | heading signatures of the newest keyframes, the withdrawal rule |
//! | segments | [`super::segments`] | the segments so far, the anchors of ended ones |
//! | stats | [`super::stats`] | counters and timings |
//!
//! What the tracker does when the map cannot explain the pictures (a keyframe taken back out, a new segment, a
//! map begun again, a join) is in its submodule `map_recovery`; the per-frame stages (checks, encoding, patches, the motion
//! probe, the update and bundle adjustment, culling) are in `stages`.

mod loop_closure;
mod map_recovery;
mod stages;

use std::time::Instant;

use rand::SeedableRng;
use rand::rngs::StdRng;

use super::config::{Loops, Recovery, TrackConfig, UnusableFrames};
use super::feature_buffer::FeatureRing;
use super::graph::PatchGraph;
use super::health::{Cause, HealthMonitor, HealthReport, ImageStats, Registration, Repeats, Transition};
use super::keyframes::{ColouredPoint, Keyframes};
use super::loops::{LoopCloser, LoopRecord};
use super::motion;
use super::optimize::Optimizer;
use super::poses::FramePoses;
use super::recovery::{Headings, Signature, UNLIKE_SIMILARITY, Verdict, Withdrawals};
use super::segments::{Anchors, SegmentInfo};
use super::stats::{TrackStats, low_confidence};
use super::store::FeatureStore;
use super::update::UpdateStage;
use crate::Result;
use crate::ba::{CpuAssembly, HessianAssembly};
use crate::camera::Intrinsics;
use crate::lie::Se3;
use crate::net::{FeatureMaps, FrameRgb, ModelDims, Networks};
use crate::trajectory::Trajectory;

/// What happened to one pushed frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameOutcome {
    /// Rejected by the motion probe (too little motion before initialisation); it chains to the previous frame.
    Rejected,
    /// Accepted as a keyframe.
    Keyframe,
    /// Unusable from its pixels (black, saturated, without texture): not tracked, posed between the frames
    /// around it ([`UnusableFrames::Skip`]).
    Skipped,
    /// Tracked, registered poorly and withdrawn from the map again ([`Recovery::On`]): posed between the
    /// frames around it.
    Withdrawn,
    /// Registered poorly after a run of withdrawn frames, showing a coherent scene: the map could not be
    /// recovered, and the frame is the first keyframe of a new segment on a fresh map ([`Recovery::On`]).
    Restarted,
}

/// A change of segments that the last pushed frame made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SegmentEvent {
    /// A segment started at this frame on a fresh map.
    Started {
        /// Its number (the first segment is 0).
        segment: usize,
    },
    /// A segment registered against an earlier one at this frame and was moved into its frame.
    Joined {
        /// Its number.
        segment: usize,
        /// The earlier segment's number.
        to: usize,
        /// The factor distances in it were multiplied by.
        scale: f64,
    },
}

/// The result of a run: a pose for every frame and the patch points.
#[derive(Clone, Debug, Default)]
pub struct TrackResult {
    /// `world_from_cam` for every frame pushed, at its timestamp.
    pub trajectory: Trajectory,
    /// World points of the patch centres of every keyframe, with their frame's colour.
    pub points: Vec<ColouredPoint>,
    /// Counters and timings.
    pub stats: TrackStats,
    /// The state of every frame and the spans of degraded and lost frames.
    pub health: HealthReport,
    /// The segments, in order: one unless recovery started fresh maps ([`FrameOutcome::Restarted`]).
    pub segments: Vec<SegmentInfo>,
    /// Every loop candidate verified, closed or not ([`Loops::On`]).
    pub loops: Vec<LoopRecord>,
}

impl TrackResult {
    /// The separate trajectories: segments with those joined to them, as the frames each covers.
    #[must_use]
    pub fn pieces(&self) -> Vec<Vec<usize>> {
        super::segments::pieces(&self.segments)
    }
}

/// The odometry loop. Push frames with [`Tracker::push`], then call [`Tracker::finish`].
///
/// Buffers are sized by the networks' [`Networks::dims`], read once at construction.
///
/// Memory is bounded by the configuration: the feature buffer holds [`TrackConfig::feature_slots`] frames, the
/// graph only edges of the last `removal_window` keyframes; per frame only a pose and a link are kept.
pub struct Tracker<N: Networks, A: HessianAssembly = CpuAssembly> {
    config: TrackConfig,
    networks: N,
    /// The networks' widths.
    dims: ModelDims,
    rng: StdRng,
    /// Image size `(H, W)` fixed by the first frame.
    size: Option<(usize, usize)>,
    intrinsics: Intrinsics,
    initialized: bool,
    /// The encoder's output for the frame being pushed.
    encoded: FeatureMaps,
    /// The encoder's output for the frame being pushed, when the caller ran the encoder
    /// ([`Tracker::push_encoded`]); swapped with `encoded` where the encoder would run.
    supplied: Option<FeatureMaps>,
    /// The maps `supplied` replaced, handed back to the caller.
    spare_encoded: FeatureMaps,
    /// The patch centres chosen in it.
    centres: Vec<(usize, usize)>,
    features: FeatureRing,
    keyframes: Keyframes,
    graph: PatchGraph,
    update: UpdateStage,
    optimizer: Optimizer<A>,
    poses: FramePoses,
    health: HealthMonitor,
    /// Frames skipped since the newest keyframe was accepted.
    skipped_since_keyframe: usize,
    /// Whether some of them were skipped as unusable (rather than withdrawn).
    unusable_since_keyframe: bool,
    /// Whether a bundle adjustment of the frame being pushed failed or was rolled back.
    ba_failed: bool,
    /// Whether the prediction of the frame being pushed was turned to the measured heading.
    turned: bool,
    /// Whether the frame being pushed was left out before initialisation as unlike the frames before it.
    incoherent: bool,
    /// The first frame of the run of frames left out so before the frame being pushed, and its signature, if
    /// the frame before it was one and the run may go on
    /// ([`Tracker::incoherent_before_initialisation`]).
    incoherent_run: Option<(usize, Signature)>,
    /// The first frame of the latest run of turned frames that came after initialisation: keyframes before
    /// it are held in the optimisation while it is in the window (§7.11).
    turn_start: Option<usize>,
    /// The last frame whose prediction was turned.
    last_turned: Option<usize>,
    /// Whether a frame repeats the one before it.
    repeats: Repeats,
    /// Heading signatures for re-aligning predictions.
    headings: Headings,
    /// The withdrawal rule's state.
    withdrawals: Withdrawals,
    /// The registration of a frame withdrawn by the push in progress.
    withdrawn: Option<Registration>,
    /// The segments so far; the last is live.
    segments: Vec<SegmentInfo>,
    /// The anchors of the newest ended segments not joined yet, oldest first.
    anchors: Vec<Anchors>,
    /// The pose the live segment's first keyframe takes: where the ended segment's newest keyframe was.
    origin: Se3,
    /// Points of ended segments' keyframes.
    ended_points: Vec<ColouredPoint>,
    /// The segment change of the push in progress.
    event: Option<SegmentEvent>,
    /// Whether the live segment's map already began again once before its initialisation.
    reseeded: bool,
    /// Remembered keyframes and loop edges ([`Loops::On`]).
    loops: LoopCloser,
    stats: TrackStats,
}

impl<N: Networks> Tracker<N, CpuAssembly> {
    /// A tracker with the CPU bundle adjustment.
    pub fn new(config: TrackConfig, networks: N) -> Result<Self> {
        Self::with_assembly(config, networks, CpuAssembly::default())
    }
}

impl<N: Networks, A: HessianAssembly> Tracker<N, A> {
    /// A tracker whose bundle adjustment assembles with `assembly`. Fails on an invalid configuration or
    /// networks whose [`Networks::dims`] cannot run ([`ModelDims::validate`]).
    pub fn with_assembly(config: TrackConfig, networks: N, assembly: A) -> Result<Self> {
        config.validate()?;
        let dims = networks.dims();
        dims.validate(std::any::type_name::<N>())?;
        let m = config.patches_per_frame;
        Ok(Self {
            rng: StdRng::seed_from_u64(config.seed),
            networks,
            dims,
            size: None,
            intrinsics: Intrinsics::feature_level(16, 32),
            initialized: false,
            encoded: FeatureMaps::default(),
            supplied: None,
            spare_encoded: FeatureMaps::default(),
            centres: Vec::new(),
            features: FeatureRing::new(config.feature_slots(), dims, m, config.feature_precision),
            keyframes: Keyframes::new(m),
            graph: PatchGraph::new(dims.hidden),
            update: UpdateStage::default(),
            optimizer: Optimizer::new(assembly),
            poses: FramePoses::default(),
            health: HealthMonitor::default(),
            skipped_since_keyframe: 0,
            unusable_since_keyframe: false,
            ba_failed: false,
            headings: Headings::default(),
            withdrawals: Withdrawals::default(),
            withdrawn: None,
            segments: vec![SegmentInfo {
                first_frame: 0,
                end_frame: 0,
                joined_to: None,
            }],
            anchors: Vec::new(),
            origin: Se3::identity(),
            ended_points: Vec::new(),
            event: None,
            reseeded: false,
            turned: false,
            incoherent: false,
            incoherent_run: None,
            turn_start: None,
            last_turned: None,
            repeats: Repeats::default(),
            loops: LoopCloser::with_budget(config.loop_memory_mb.saturating_mul(1 << 20)),
            stats: TrackStats::default(),
            config,
        })
    }

    /// The configuration in use.
    #[must_use]
    pub fn config(&self) -> &TrackConfig {
        &self.config
    }

    /// The networks the tracker runs.
    #[must_use]
    pub fn networks(&self) -> &N {
        &self.networks
    }

    /// The networks' widths the buffers are sized by.
    #[must_use]
    pub fn dims(&self) -> ModelDims {
        self.dims
    }

    /// Counters so far.
    #[must_use]
    pub fn stats(&self) -> TrackStats {
        let mut stats = self.stats;
        stats.keyframes = self.keyframes.len();
        stats.edges = self.graph.len();
        stats.initialized = self.initialized;
        stats.feature_bytes = self.features.bytes();
        stats.loop_keyframes = self.loops.remembered();
        stats.loop_bytes = self.loops.bytes();
        stats.loop_known_places = self.loops.known_places();
        stats.loop_stored_bytes = self.loops.stored_bytes();
        stats.loop_store_failures = self.loops.store_failures();
        stats
    }

    /// Keeps the features of the keyframes loop closure remembers in `store` instead of in memory, from the
    /// next one remembered on ([`FeatureStore`]): the resident memory of a long run then stays flat, and the
    /// trajectory is the same bit for bit.
    pub fn store_loop_features(&mut self, store: Box<dyn FeatureStore>) {
        self.loops.store_in(store);
    }

    /// What [`Tracker::store_loop_features`] was given, described ([`FeatureStore::describe`]).
    #[must_use]
    pub fn loop_feature_store(&self) -> Option<String> {
        self.loops.store_description()
    }

    /// Frames pushed so far.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.poses.len()
    }

    /// [`Tracker::push`] of a frame the caller already ran the encoder on, with these networks' model:
    /// `encoded` is its output for `image`. The tracker uses it where it would run the encoder, so the result
    /// is the same as [`Tracker::push`]'s, bit for bit, and a caller can encode the next frame on another
    /// thread while this one is tracked. `encoded` comes back holding a buffer to reuse (the maps of an
    /// earlier frame, or its own when the frame was skipped). Its size is checked as the encoder's output is.
    pub fn push_encoded(
        &mut self,
        image: FrameRgb<'_>,
        timestamp: f64,
        encoded: &mut FeatureMaps,
    ) -> Result<FrameOutcome> {
        self.supplied = Some(std::mem::take(encoded));
        let outcome = self.push(image, timestamp);
        if let Some(unused) = self.supplied.take() {
            *encoded = unused;
        } else {
            std::mem::swap(encoded, &mut self.spare_encoded);
        }
        outcome
    }

    /// Processes one frame taken at `timestamp` seconds (strictly after the previous frame's).
    pub fn push(&mut self, image: FrameRgb<'_>, timestamp: f64) -> Result<FrameOutcome> {
        self.check_frame(&image, timestamp)?;
        self.pad_health();
        self.event = None;
        let t = Instant::now();
        let pixels = ImageStats::measure(image.data, image.height, image.width);
        let repeated = self.repeats.check(image.data, image.height, image.width);
        let unusable = pixels.unusable().or_else(|| repeated.then_some(Cause::Frozen));
        self.stats.timings.bookkeeping += t.elapsed();
        if unusable.is_some() && self.config.unusable_frames == UnusableFrames::Skip {
            let frame = self.poses.push(timestamp);
            self.poses.skip(frame);
            self.stats.frames += 1;
            self.stats.frames_skipped += 1;
            self.skipped_since_keyframe += 1;
            self.unusable_since_keyframe = true;
            self.health.record(pixels, unusable, None);
            return Ok(FrameOutcome::Skipped);
        }
        self.ba_failed = false;
        self.turned = false;
        self.incoherent = false;
        let outcome = self.track(image, timestamp)?;
        let registration = match outcome {
            FrameOutcome::Keyframe if self.initialized => Some(self.registration()),
            FrameOutcome::Withdrawn | FrameOutcome::Restarted => self.withdrawn.take(),
            _ => None,
        };
        let cause = unusable
            .or_else(|| registration.and_then(|r| r.poor()))
            .or_else(|| self.turned.then_some(Cause::FastTurn))
            .or_else(|| self.incoherent.then_some(Cause::Incoherent));
        self.health.record(pixels, cause, registration);
        Ok(outcome)
    }

    /// The change of tracking state the last pushed frame made, if it made one: where a span of degraded or
    /// lost frames starts or ends.
    #[must_use]
    pub fn transition(&self) -> Option<Transition> {
        self.health.transition()
    }

    /// The segment change the last pushed frame made, if it made one.
    #[must_use]
    pub fn segment_event(&self) -> Option<SegmentEvent> {
        self.event
    }

    /// Records the frames of failed pushes (which have a pose but no health yet) as lost.
    fn pad_health(&mut self) {
        let image = ImageStats::default();
        while self.health.frames().len() < self.poses.len() {
            self.health.record(image, Some(Cause::Reprojection), None);
        }
    }

    /// How the newest keyframe registered in the last update.
    fn registration(&self) -> Registration {
        self.registration_of(self.keyframes.len().saturating_sub(1))
    }

    /// How keyframe `kf` registered in the last update.
    fn registration_of(&self, kf: usize) -> Registration {
        let valid = self.update.valid(self.encoded.height);
        Registration::measure(
            self.graph.edges(),
            self.update.weights(),
            self.update.deltas(),
            &valid,
            kf,
            self.ba_failed,
        )
    }

    /// Whether the prediction of the newest of the `n` keyframes, or of a frame after it, was turned to the
    /// heading the signatures measured (§7.11).
    fn turned_since_newest_keyframe(&self, n: usize) -> bool {
        let newest = self.keyframes.frames()[n - 1];
        self.last_turned.is_some_and(|turned| turned >= newest)
    }

    /// The steps of the motion model to the frame at `timestamp` ([`motion::predict`]): when frames were
    /// skipped since the newest keyframe, the time since it over the time between the last two keyframes
    /// (their count plus one where those times give no ratio); 1 otherwise.
    fn steps_since_newest(&self, timestamp: f64) -> f64 {
        let skipped = self.skipped_since_keyframe;
        let frames = self.keyframes.frames();
        if skipped == 0 || frames.len() < 2 {
            return 1.0;
        }
        let time = |k: usize| self.poses.timestamp(frames[k]);
        let (newest, before) = (time(frames.len() - 1), time(frames.len() - 2));
        let ratio = (timestamp - newest) / (newest - before);
        if ratio.is_finite() && ratio > 0.0 {
            ratio
        } else {
            (skipped + 1) as f64
        }
    }

    /// The pipeline for a frame that can be tracked.
    fn track(&mut self, image: FrameRgb<'_>, timestamp: f64) -> Result<FrameOutcome> {
        // The candidate keyframe.
        let mut n = self.keyframes.len();

        let t = Instant::now();
        self.encode(&image)?;
        self.stats.timings.encoder += t.elapsed();

        let t = Instant::now();
        self.patchify(image, n)?;
        self.stats.timings.patchify += t.elapsed();

        let t = Instant::now();
        let recovery = self.config.recovery == Recovery::On;
        if recovery {
            self.headings.measure(&self.encoded, self.dims.fmap);
        }
        let frame = self.poses.push(timestamp);
        self.stats.frames += 1;
        let mut predicted = if n == 0 {
            self.origin
        } else {
            motion::predict(
                self.keyframes.poses(),
                &self.config,
                self.steps_since_newest(timestamp),
            )
        };
        if n > 0 && !self.initialized && self.turned_since_newest_keyframe(n) {
            // Before initialisation, a heading the signatures turned is no motion to extrapolate: continued,
            // the turn between the keyframe before it and the turned one (180° in a few frames) would be
            // predicted again for every frame after it. The newest keyframe's pose is the prediction until a
            // keyframe after the turn is taken.
            predicted = self.keyframes.pose(n - 1);
        }
        // Before initialisation too: a spin among the first keyframes would enter the initial optimisation a
        // whole turn from its truth (§7.11).
        if recovery && n > 0 {
            let newest = (self.keyframes.frames()[n - 1], self.keyframes.pose(n - 1));
            if let Some(r) = self
                .headings
                .realign(newest.0, &newest.1, &predicted, self.intrinsics.fx)
            {
                predicted = r.pose;
                self.stats.headings_realigned += 1;
                self.turned = true;
                if self.initialized && self.last_turned.is_none_or(|l| l + 1 != frame) {
                    self.turn_start = Some(frame);
                }
                self.last_turned = Some(frame);
            }
        }
        self.keyframes.open_candidate(frame, predicted);
        self.keyframes.init_depths(n, self.initialized, &mut self.rng);
        self.stats.timings.bookkeeping += t.elapsed();

        let incoherent_run = self.incoherent_run.take();
        if n > 0 && !self.initialized && recovery && self.unlike_the_first_keyframes(n, frame) {
            if !self.reseed_at_newest(image, frame)? {
                self.reseed(image, frame)?;
                return Ok(FrameOutcome::Keyframe);
            }
            // The candidate goes on as the second keyframe of the map begun again.
            n = 1;
        }
        if n > 0
            && !self.initialized
            && recovery
            && self.incoherent_before_initialisation(n, frame, incoherent_run.as_ref())
        {
            // Noise or a flash among the first keyframes would enter the initial optimisation (the motion
            // probe takes a changed picture for motion); it is posed between the frames around it, like a
            // withdrawn frame, and the next frame is predicted across it.
            self.poses.skip(frame);
            self.keyframes.reject();
            self.stats.frames_withdrawn += 1;
            self.skipped_since_keyframe += 1;
            self.incoherent = true;
            // A run begun right after frames skipped as unusable does not go on: the walk after a black
            // gap can be unlike the keyframes before it (the camera moved on), and like itself.
            self.incoherent_run = incoherent_run.or_else(|| {
                (!self.unusable_since_keyframe).then(|| (frame, self.headings.candidate().clone()))
            });
            return Ok(FrameOutcome::Withdrawn);
        }
        if n > 0 && !self.initialized && self.too_little_motion(n, frame)? {
            // Chain to the previous frame; the slot is overwritten by the next frame.
            self.poses.reject(frame);
            self.stats.frames_rejected += 1;
            self.keyframes.reject();
            return Ok(FrameOutcome::Rejected);
        }

        let t = Instant::now();
        self.keyframes.accept();
        let skipped = std::mem::take(&mut self.skipped_since_keyframe);
        let after_unusable = std::mem::take(&mut self.unusable_since_keyframe);
        self.stats.keyframes_accepted += 1;
        if recovery {
            self.headings.keep(frame);
        }
        self.keep_signature(frame);
        self.connect(n + 1);
        self.stats.timings.bookkeeping += t.elapsed();

        if self.initialized {
            for _ in 0..self.config.frame_iterations {
                self.iterate()?;
            }
            if low_confidence(self.graph.edges(), self.update.weights(), n) {
                self.stats.low_confidence_frames += 1;
            }
            if recovery {
                let registration = self.registration();
                let (headings, newest) = (&self.headings, self.keyframes.frames()[n - 1]);
                // After frames skipped as unusable the map is stale and the picture has moved on: the frame is
                // kept to re-anchor the map, however it registered.
                let unlike = || {
                    !after_unusable
                        && headings
                            .similarity(newest, frame)
                            .is_none_or(|s| s < UNLIKE_SIMILARITY)
                };
                let verdict = self.withdrawals.judge(&registration, unlike);
                let verdict = match verdict {
                    // The map does not explain the pictures any more: a coherent scene starts a new segment,
                    // noise goes on being withdrawn.
                    Verdict::Exhausted if self.headings.coherent() => {
                        if self.restart(image, frame)? {
                            self.withdrawn = Some(registration);
                            return Ok(FrameOutcome::Restarted);
                        }
                        // Kept in this map after all (recorded below).
                        Verdict::Exhausted
                    }
                    Verdict::Exhausted => {
                        self.withdrawals.withdrawn();
                        Verdict::Withdraw
                    }
                    other => other,
                };
                if verdict == Verdict::Withdraw && self.withdraw(frame) {
                    self.withdrawn = Some(registration);
                    self.skipped_since_keyframe = skipped + 1;
                    return Ok(FrameOutcome::Withdrawn);
                }
                // A frame the rule meant to take out but that stayed: the rule learns it was kept.
                if verdict != Verdict::Keep {
                    self.withdrawals.kept(&registration);
                }
            }
            self.cull_and_retire();
            if recovery {
                self.try_join(frame)?;
            }
            if self.config.loops == Loops::On {
                self.close_loop()?;
            }
        } else if n + 1 == self.config.init_keyframes {
            self.initialized = true;
            for _ in 0..self.config.init_iterations {
                self.iterate()?;
                if self.update.settled(self.config.early_exit_delta) {
                    break;
                }
            }
            let confidences: Vec<f64> = (1..=n).map(|kf| self.registration_of(kf).confidence).collect();
            self.withdrawals.initialized(confidences);
        }
        Ok(FrameOutcome::Keyframe)
    }

    /// Runs the final iterations and returns a pose for every frame pushed.
    pub fn finish(mut self) -> Result<TrackResult> {
        if self.keyframes.len() > 1 {
            for _ in 0..self.config.final_iterations {
                self.iterate()?;
                if self.update.settled(self.config.early_exit_delta) {
                    break;
                }
            }
        }
        let t = Instant::now();
        let (trajectory, health) = self.resolve()?;
        let points = self.points();
        self.stats.timings.bookkeeping += t.elapsed();
        Ok(TrackResult {
            trajectory,
            points,
            stats: self.stats(),
            health,
            segments: self.segments_so_far(),
            loops: self.loops.records().to_vec(),
        })
    }

    /// The segments so far, the live one ending at the last frame pushed.
    fn segments_so_far(&self) -> Vec<SegmentInfo> {
        let mut segments = self.segments.clone();
        if let Some(live) = segments.last_mut() {
            live.end_frame = self.poses.len();
        }
        segments
    }

    /// The patch points so far, world frame with their frame's colour: those of removed keyframes as they
    /// were at removal, those of live keyframes at their current estimate ([`Tracker::finish`] returns them
    /// after the final iterations).
    #[must_use]
    pub fn points(&self) -> Vec<ColouredPoint> {
        let mut points = self.ended_points.clone();
        points.extend(self.keyframes.points(&self.intrinsics));
        points
    }

    /// The poses so far, as [`Tracker::finish`] would return them without the final iterations.
    pub fn trajectory(&self) -> Result<Trajectory> {
        Ok(self.resolve()?.0)
    }

    /// The health of every frame so far, with where each frame's pose comes from as
    /// [`Tracker::trajectory`] poses it.
    pub fn health(&self) -> Result<HealthReport> {
        Ok(self.resolve()?.1)
    }

    /// The result so far without the final iterations: what a front end saves when a run stops early.
    pub fn partial_result(&self) -> Result<TrackResult> {
        let (trajectory, health) = self.resolve()?;
        Ok(TrackResult {
            trajectory,
            points: self.points(),
            stats: self.stats(),
            health,
            segments: self.segments_so_far(),
            loops: self.loops.records().to_vec(),
        })
    }

    /// The trajectory so far and the health of every frame, with its pose source.
    fn resolve(&self) -> Result<(Trajectory, HealthReport)> {
        let (trajectory, sources) =
            self.poses
                .trajectory(self.keyframes.frames(), self.keyframes.poses(), &self.config)?;
        let mut frames = self.health.frames().to_vec();
        frames.resize(
            sources.len(),
            super::health::FrameHealth {
                state: super::health::HealthState::Lost,
                ..Default::default()
            },
        );
        for (health, source) in frames.iter_mut().zip(sources) {
            health.pose = source;
        }
        let mut report = HealthReport {
            frames,
            spans: self.health.spans().to_vec(),
        };
        // Within each segment: a new segment begins at a scale of its own.
        let centres: Vec<nalgebra::Vector3<f64>> = trajectory.poses.iter().map(|p| p.translation).collect();
        for segment in self.segments_so_far() {
            let range = segment.frames();
            let Some(part) = centres.get(range.clone()) else {
                continue;
            };
            let jumps: Vec<usize> = super::health::jumps(part)
                .into_iter()
                .map(|f| f + range.start)
                .collect();
            report.mark_jumps(&jumps);
        }
        Ok((trajectory, report))
    }
}
