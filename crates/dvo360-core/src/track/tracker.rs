//! The run-time loop of spec §7: frames in, keyframe poses optimised by ODBA, a pose for every frame out.

use std::time::{Duration, Instant};

use nalgebra::{UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use super::config::{MotionModel, PatchSelection, RejectedFrames, TrackConfig};
use super::correlation::{CORR_DIM, CorrEdge, PATCH, PATCH_PIXELS, correlate};
use super::features::FramePyramid;
use super::graph::PatchGraph;
use super::patchify::{
    ContextMap, feature_gradient, gather_context, gather_patch, image_gradient, select_centres,
};
use crate::ba::{
    BaParams, BundleAdjuster, CpuAssembly, Edge, HessianAssembly, Observations, Patch, ResidualMode,
    ResidualParams,
};
use crate::camera::{FEATURE_STRIDE, Intrinsics, RangeGuard};
use crate::lie::Se3;
use crate::net::{EdgeGraph, FeatureMaps, FrameRgb, ModelDims, Networks, UpdateInput, UpdateOutput};
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// A frame whose edges' mean confidence is below this is counted as tracked with low confidence.
pub const LOW_CONFIDENCE: f64 = 0.1;

/// Damping of the reference's BA call (`lmbda = 1e-4`).
const BA_LAMBDA: f64 = 1e-4;

/// Wall time spent in each part of the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// Running the encoder.
    pub encoder: Duration,
    /// Choosing patches and storing the frame's features.
    pub patchify: Duration,
    /// Reprojection and correlation.
    pub correlation: Duration,
    /// Running the update operator.
    pub update: Duration,
    /// Bundle adjustment.
    pub bundle_adjustment: Duration,
    /// Everything else: motion model, edges, keyframe culling, trajectory.
    pub bookkeeping: Duration,
}

impl Timings {
    /// The sum of all parts.
    #[must_use]
    pub fn total(&self) -> Duration {
        self.encoder
            + self.patchify
            + self.correlation
            + self.update
            + self.bundle_adjustment
            + self.bookkeeping
    }
}

/// Counters of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackStats {
    /// Frames pushed.
    pub frames: usize,
    /// Keyframes alive now.
    pub keyframes: usize,
    /// Keyframes ever accepted (including culled ones).
    pub keyframes_accepted: usize,
    /// Keyframes removed by culling.
    pub keyframes_culled: usize,
    /// Frames rejected by the motion probe before initialisation.
    pub frames_rejected: usize,
    /// Edges alive now.
    pub edges: usize,
    /// The most edges any update saw.
    pub max_edges: usize,
    /// Update-operator + BA iterations run.
    pub updates: usize,
    /// BA calls whose reduced system was not positive definite.
    pub ba_cholesky_failures: usize,
    /// BA calls whose result was rejected (an error or a non-finite state) and rolled back.
    pub ba_rollbacks: usize,
    /// Frames after initialisation whose newest keyframe's edges had a mean confidence below
    /// [`LOW_CONFIDENCE`].
    pub low_confidence_frames: usize,
    /// Whether the initial optimisation has run.
    pub initialized: bool,
    /// Bytes held by the feature buffer.
    pub feature_bytes: usize,
    /// Time per module.
    pub timings: Timings,
}

/// What happened to one pushed frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameOutcome {
    /// Rejected by the motion probe (too little motion before initialisation); it chains to the previous frame.
    Rejected,
    /// Accepted as a keyframe.
    Keyframe,
}

/// The result of a run: a pose for every frame and the patch points.
#[derive(Clone, Debug, Default)]
pub struct TrackResult {
    /// `world_from_cam` for every frame pushed, at its timestamp.
    pub trajectory: Trajectory,
    /// World points of the patch centres of every keyframe, with their frame's colour.
    pub points: Vec<([f64; 3], [u8; 3])>,
    /// Counters and timings.
    pub stats: TrackStats,
}

/// How a frame that is not a keyframe is posed.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Link {
    /// Not linked (a keyframe, or the candidate of a push that failed).
    None,
    /// Rejected by the motion probe.
    Probe,
    /// A culled keyframe: `cam_self_from_cam_anchor` relative to frame `anchor`.
    Relative(usize, Se3),
}

/// What the feature buffer keeps of a keyframe.
#[derive(Clone, Debug, Default)]
struct Slot {
    pyramid: FramePyramid,
    /// `[M][3][3][fmap]` level-0 patch features.
    gmap: Vec<f32>,
    /// `[M][imap]` context vectors.
    imap: Vec<f32>,
}

/// Scratch buffers reused across updates.
#[derive(Default)]
struct Scratch {
    encoded: FeatureMaps,
    centres: Vec<(usize, usize)>,
    coords: Vec<[[f32; 2]; PATCH_PIXELS]>,
    corr: Vec<f32>,
    inp: Vec<f32>,
    outputs: UpdateOutput,
    targets: Vec<[f64; 2]>,
    weights: Vec<[f64; 2]>,
    edges: Vec<Edge>,
    /// The state before a BA call, restored if the call fails.
    saved_poses: Vec<Se3>,
    saved_patches: Vec<Patch>,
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
    adjuster: BundleAdjuster<A>,
    rng: StdRng,
    /// Image size `(H, W)` fixed by the first frame.
    size: Option<(usize, usize)>,
    intrinsics: Intrinsics,
    /// Keyframe poses `cam_from_world`, all keyframes; `poses[n]` is the candidate during a push.
    poses: Vec<Se3>,
    /// Frame number of each keyframe.
    tstamps: Vec<usize>,
    /// Patches of keyframes `patch_base..`, `M` per keyframe.
    patches: Vec<Patch>,
    /// Colours of those patches.
    colours: Vec<[u8; 3]>,
    patch_base: usize,
    slots: Vec<Slot>,
    graph: PatchGraph,
    /// Number of live keyframes `n`.
    n: usize,
    initialized: bool,
    timestamps: Vec<f64>,
    /// For frames that are not (or no longer) keyframes: the frame they hang off and `cam_frame_from_cam_that`.
    links: Vec<Link>,
    points: Vec<([f64; 3], [u8; 3])>,
    stats: TrackStats,
    scratch: Scratch,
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
        let slots = vec![Slot::default(); config.feature_slots()];
        Ok(Self {
            rng: StdRng::seed_from_u64(config.seed),
            networks,
            dims,
            adjuster: BundleAdjuster::with_assembly(assembly),
            size: None,
            intrinsics: Intrinsics::feature_level(16, 32),
            poses: Vec::new(),
            tstamps: Vec::new(),
            patches: Vec::new(),
            colours: Vec::new(),
            patch_base: 0,
            slots,
            graph: PatchGraph::new(dims.hidden),
            n: 0,
            initialized: false,
            timestamps: Vec::new(),
            links: Vec::new(),
            points: Vec::new(),
            stats: TrackStats::default(),
            scratch: Scratch::default(),
            config,
        })
    }

    /// The configuration in use.
    #[must_use]
    pub fn config(&self) -> &TrackConfig {
        &self.config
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
        stats.keyframes = self.n;
        stats.edges = self.graph.len();
        stats.initialized = self.initialized;
        stats.feature_bytes = self
            .slots
            .iter()
            .map(|s| s.pyramid.bytes() + 4 * (s.gmap.capacity() + s.imap.capacity()))
            .sum();
        stats
    }

    /// Frames pushed so far.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.timestamps.len()
    }

    /// Processes one frame taken at `timestamp` seconds (strictly after the previous frame's).
    pub fn push(&mut self, image: FrameRgb<'_>, timestamp: f64) -> Result<FrameOutcome> {
        self.check_frame(&image, timestamp)?;
        let m = self.config.patches_per_frame;
        let n = self.n;

        let t = Instant::now();
        self.networks
            .encode(&image, &mut self.scratch.encoded)
            .map_err(network_error)?;
        let (h, w) = (self.scratch.encoded.height, self.scratch.encoded.width);
        if h * 4 != image.height || w * 4 != image.width {
            return Err(Error::LengthMismatch {
                what: "encoder feature grid (image size / 4)",
                expected: image.height / 4 * (image.width / 4),
                found: h * w,
            });
        }
        self.stats.timings.encoder += t.elapsed();

        let t = Instant::now();
        self.store_features(image, n)?;
        self.stats.timings.patchify += t.elapsed();

        let t = Instant::now();
        self.timestamps.push(timestamp);
        self.links.push(Link::None);
        let frame = self.stats.frames;
        self.stats.frames += 1;
        self.tstamps.truncate(n);
        self.tstamps.push(frame);
        self.poses.truncate(n);
        let predicted = self.predict_pose();
        self.poses.push(predicted);
        self.init_depths(n);
        self.stats.timings.bookkeeping += t.elapsed();

        if n > 0
            && !self.initialized
            && self.probe_flow()? < self.flow_threshold(self.config.motion_probe_threshold)
        {
            // Chain to the previous frame with the identity; the slot is overwritten by the next frame.
            self.links[frame] = Link::Probe;
            self.stats.frames_rejected += 1;
            self.poses.truncate(n);
            self.tstamps.truncate(n);
            self.drop_patches_of(n);
            return Ok(FrameOutcome::Rejected);
        }

        let t = Instant::now();
        self.n += 1;
        self.stats.keyframes_accepted += 1;
        let n = self.n;
        let r = self.config.patch_lifetime;
        self.graph.add(m * n.saturating_sub(r)..m * (n - 1), n - 1..n, m);
        self.graph.add(m * (n - 1)..m * n, n.saturating_sub(r)..n, m);
        self.stats.timings.bookkeeping += t.elapsed();

        if self.initialized {
            self.update()?;
            self.note_confidence();
            self.keyframe();
        } else if n == self.config.init_keyframes {
            self.initialized = true;
            for _ in 0..self.config.init_iterations {
                self.update()?;
            }
        }
        Ok(FrameOutcome::Keyframe)
    }

    /// Runs the final iterations and returns a pose for every frame pushed.
    pub fn finish(mut self) -> Result<TrackResult> {
        if self.n > 1 {
            for _ in 0..self.config.final_iterations {
                self.update()?;
            }
        }
        let t = Instant::now();
        let trajectory = self.trajectory()?;
        let points = self.points();
        self.stats.timings.bookkeeping += t.elapsed();
        Ok(TrackResult {
            trajectory,
            points,
            stats: self.stats(),
        })
    }

    /// The patch points so far, world frame with their frame's colour: those of removed keyframes as they
    /// were at removal, those of live keyframes at their current estimate ([`Tracker::finish`] returns them
    /// after the final iterations).
    #[must_use]
    pub fn points(&self) -> Vec<([f64; 3], [u8; 3])> {
        let mut points = self.points.clone();
        for kf in self.patch_base..self.n {
            self.append_points(kf, &mut points);
        }
        points
    }

    /// The poses so far, as [`Tracker::finish`] would return them without the final iterations.
    pub fn trajectory(&self) -> Result<Trajectory> {
        let frames = self.timestamps.len();
        let mut keyframe_of = vec![None; frames];
        for (kf, &f) in self.tstamps.iter().enumerate().take(self.n) {
            keyframe_of[f] = Some(kf);
        }
        let mut cam_from_world: Vec<Se3> = Vec::with_capacity(frames);
        for (f, (&keyframe, &link)) in keyframe_of.iter().zip(&self.links).enumerate() {
            let pose = match (keyframe, link) {
                (Some(kf), _) => self.poses[kf],
                (None, Link::Relative(anchor, delta)) if anchor < f => delta * cam_from_world[anchor],
                // Rejected by the probe (placed below), or the candidate of a failed push: the last pose.
                _ => cam_from_world.last().copied().unwrap_or_else(Se3::identity),
            };
            cam_from_world.push(pose);
        }
        if self.config.rejected_frames == RejectedFrames::Interpolate {
            // Frames with a pose of their own: live keyframes and culled ones.
            let posed: Vec<bool> = keyframe_of
                .iter()
                .zip(&self.links)
                .map(|(kf, link)| kf.is_some() || matches!(link, Link::Relative(..)))
                .collect();
            self.interpolate_rejected(&posed, &mut cam_from_world);
        }
        let poses = cam_from_world.iter().map(Se3::inverse).collect();
        Trajectory::new(self.timestamps.clone(), poses)
    }

    /// Places each run of probe-rejected frames on the geodesic between the frames around it, by timestamp.
    /// A run that no posed frame follows (the stream ended, or the next push failed) keeps the last pose.
    fn interpolate_rejected(&self, posed: &[bool], cam_from_world: &mut [Se3]) {
        let frames = cam_from_world.len();
        let mut f = 0;
        while f < frames {
            if self.links[f] != Link::Probe || f == 0 {
                f += 1;
                continue;
            }
            let start = f - 1;
            let mut end = f;
            while end < frames && self.links[end] == Link::Probe {
                end += 1;
            }
            if end < frames && posed[end] {
                let (a, b) = (cam_from_world[start], cam_from_world[end]);
                let step = (b * a.inverse()).log();
                let (ta, tb) = (self.timestamps[start], self.timestamps[end]);
                for (pose, &t) in cam_from_world[start + 1..end]
                    .iter_mut()
                    .zip(&self.timestamps[start + 1..end])
                {
                    *pose = Se3::exp(&(step * ((t - ta) / (tb - ta)))) * a;
                }
            }
            f = end;
        }
    }

    fn check_frame(&mut self, image: &FrameRgb<'_>, timestamp: f64) -> Result<()> {
        image.validate()?;
        let (h, w) = (image.height, image.width);
        if h < 32 || w < 64 {
            return Err(Error::InvalidImageSize {
                width: w,
                height: h,
                expected: "at least 64x32 pixels",
            });
        }
        match self.size {
            None => {
                self.size = Some((h, w));
                self.intrinsics = Intrinsics::feature_level(h, w);
            }
            Some((h0, w0)) if (h0, w0) != (h, w) => {
                return Err(Error::InvalidImageSize {
                    width: w,
                    height: h,
                    expected: "the size of the first frame",
                });
            }
            Some(_) => {}
        }
        if !timestamp.is_finite() || self.timestamps.last().is_some_and(|&last| timestamp <= last) {
            return Err(Error::TimestampsNotIncreasing {
                what: "frames",
                index: self.timestamps.len(),
                timestamp,
            });
        }
        Ok(())
    }

    /// Chooses the new frame's patches and stores its features in keyframe slot `n`.
    fn store_features(&mut self, image: FrameRgb<'_>, n: usize) -> Result<()> {
        let m = self.config.patches_per_frame;
        let encoded = &self.scratch.encoded;
        let (h, w) = (encoded.height, encoded.width);
        let dims = self.dims;
        for (what, len, channels) in [
            (
                "encoder output fmap (dims.fmap · h · w)",
                encoded.fmap.len(),
                dims.fmap,
            ),
            (
                "encoder output imap (dims.imap · h · w)",
                encoded.imap.len(),
                dims.imap,
            ),
        ] {
            if len != channels * h * w {
                return Err(Error::LengthMismatch {
                    what,
                    expected: channels * h * w,
                    found: len,
                });
            }
        }
        let slots = self.slots.len();
        let slot = &mut self.slots[n % slots];
        slot.pyramid.fill(&encoded.fmap, dims.fmap, h, w)?;
        let level0 = &slot.pyramid.level0;
        select_centres(
            self.config.patch_selection,
            m,
            h,
            w,
            &mut self.rng,
            |selection, row, column| match selection {
                PatchSelection::ImageGradient => {
                    image_gradient(image.data, image.height, image.width, row, column)
                }
                _ => feature_gradient(level0, row, column),
            },
            &mut self.scratch.centres,
        );
        slot.gmap.clear();
        slot.imap.clear();
        let context = ContextMap {
            chw: &encoded.imap,
            channels: dims.imap,
            height: h,
            width: w,
        };
        for &(x, y) in &self.scratch.centres {
            gather_patch(level0, x, y, &mut slot.gmap);
            gather_context(&context, x, y, &mut slot.imap);
        }
        // Patches of keyframe n (depths are set by `init_depths`) and their colours.
        self.drop_patches_of(n);
        for &(x, y) in &self.scratch.centres {
            self.patches.push(Patch {
                x: x as f64,
                y: y as f64,
                inverse_range: 1.0,
            });
            let i = ((4 * y + 2) * image.width + 4 * x + 2) * 3;
            self.colours
                .push([image.data[i], image.data[i + 1], image.data[i + 2]]);
        }
        Ok(())
    }

    /// Truncates the patch store to keyframes `< kf`.
    fn drop_patches_of(&mut self, kf: usize) {
        let keep = (kf - self.patch_base) * self.config.patches_per_frame;
        self.patches.truncate(keep);
        self.colours.truncate(keep);
    }

    fn patch_range(&self, kf: usize) -> std::ops::Range<usize> {
        let m = self.config.patches_per_frame;
        (kf - self.patch_base) * m..(kf - self.patch_base + 1) * m
    }

    fn predict_pose(&self) -> Se3 {
        let n = self.n;
        if n <= 1 {
            return Se3::identity();
        }
        let (p1, p2) = (self.poses[n - 1], self.poses[n - 2]);
        let predicted = match self.config.motion_model {
            MotionModel::Constant => p1,
            MotionModel::DampedLinear => {
                Se3::exp(&((p1 * p2.inverse()).log() * self.config.motion_damping)) * p1
            }
        };
        if predicted.to_array().iter().all(|v| v.is_finite()) {
            predicted
        } else {
            p1
        }
    }

    /// Initial inverse ranges of keyframe `n`'s patches (spec §4.4).
    fn init_depths(&mut self, n: usize) {
        let range = self.patch_range(n);
        if self.initialized {
            let first = n.saturating_sub(3).max(self.patch_base);
            let mut depths: Vec<f64> = (first..n)
                .flat_map(|kf| self.patch_range(kf))
                .map(|k| self.patches[k].inverse_range)
                .collect();
            let d = if depths.is_empty() {
                1.0
            } else {
                let mid = (depths.len() - 1) / 2;
                *depths.select_nth_unstable_by(mid, f64::total_cmp).1
            };
            for p in &mut self.patches[range] {
                p.inverse_range = d;
            }
        } else {
            for p in &mut self.patches[range] {
                p.inverse_range = self.rng.random_range(0.0..1.0);
            }
        }
    }

    /// Reprojections of the nine pixels of patch `k` (keyframe `i`) into keyframe `j` (Python `proj` guard).
    fn reproject(&self, i: usize, j: usize, k: usize) -> [[f32; 2]; PATCH_PIXELS] {
        let g = self.poses[j] * self.poses[i].inverse();
        let patch = self.patches[k - self.patch_base * self.config.patches_per_frame];
        let mut out = [[0.0f32; 2]; PATCH_PIXELS];
        for p in 0..PATCH {
            for q in 0..PATCH {
                let (x, y) = (patch.x + q as f64 - 1.0, patch.y + p as f64 - 1.0);
                let point = g.act(&self.intrinsics.backproject(x, y, patch.inverse_range));
                let pixel = self.intrinsics.project(&point, RangeGuard::REPROJECTION).pixel;
                out[p * PATCH + q] = [pixel[0] as f32, pixel[1] as f32];
            }
        }
        out
    }

    /// Correlation features and contexts of edges `(ii, jj, kk)` into the scratch buffers.
    fn correlate_edges(&mut self, ii: &[usize], jj: &[usize], kk: &[usize]) -> Result<()> {
        let m = self.config.patches_per_frame;
        let slots = self.slots.len();
        // The previous call's buffer, refilled.
        let mut coords = std::mem::take(&mut self.scratch.coords);
        coords.clear();
        coords.extend((0..kk.len()).map(|e| self.reproject(ii[e], jj[e], kk[e])));
        let stride = PATCH_PIXELS * self.dims.fmap;
        let edges: Vec<CorrEdge<'_>> = (0..kk.len())
            .map(|e| {
                let (source, patch) = (&self.slots[ii[e] % slots], kk[e] % m);
                CorrEdge {
                    patch: &source.gmap[patch * stride..(patch + 1) * stride],
                    frame: &self.slots[jj[e] % slots].pyramid,
                    coords: &coords[e],
                }
            })
            .collect();
        let corr = &mut self.scratch.corr;
        corr.clear();
        corr.resize(kk.len() * CORR_DIM, 0.0);
        let correlated = correlate(&edges, self.config.correlation_mode, corr);
        let inp = &mut self.scratch.inp;
        inp.clear();
        let width = self.dims.imap;
        for e in 0..kk.len() {
            let slot = &self.slots[ii[e] % slots];
            let patch = kk[e] % m;
            inp.extend_from_slice(&slot.imap[patch * width..(patch + 1) * width]);
        }
        self.scratch.coords = coords;
        correlated
    }

    /// The motion probe of §7.3 step 6: median flow of the last keyframe's patches into the candidate.
    fn probe_flow(&mut self) -> Result<f64> {
        let t = Instant::now();
        let (m, n) = (self.config.patches_per_frame, self.n);
        let kk: Vec<usize> = (m * (n - 1)..m * n).collect();
        let ii = vec![n - 1; m];
        let jj = vec![n; m];
        self.correlate_edges(&ii, &jj, &kk)?;
        self.stats.timings.correlation += t.elapsed();
        let t = Instant::now();
        let net = vec![0.0f32; m * self.dims.hidden];
        let graph = edge_graph(&ii, &jj, &kk)?;
        let inputs = UpdateInput {
            net: &net,
            inp: &self.scratch.inp,
            corr: &self.scratch.corr,
            graph: &graph,
        };
        self.networks
            .update(&inputs, &mut self.scratch.outputs)
            .map_err(network_error)?;
        self.stats.timings.update += t.elapsed();
        check_outputs(&self.scratch.outputs, m, self.dims)?;
        let mut norms: Vec<f64> = self
            .scratch
            .outputs
            .delta
            .chunks_exact(2)
            .map(|d| f64::from(d[0]).hypot(f64::from(d[1])))
            .map(|v| if v.is_finite() { v } else { 0.0 })
            .collect();
        norms.sort_by(f64::total_cmp);
        Ok(quantile(&norms, 0.5))
    }

    /// One update of §7.4: correlation, update operator, bundle adjustment.
    fn update(&mut self) -> Result<()> {
        let edges = self.graph.len();
        if edges == 0 {
            return Ok(());
        }
        self.stats.updates += 1;
        self.stats.max_edges = self.stats.max_edges.max(edges);
        let t = Instant::now();
        let (ii, jj, kk) = (
            std::mem::take(&mut self.graph.ii),
            std::mem::take(&mut self.graph.jj),
            std::mem::take(&mut self.graph.kk),
        );
        let correlated = self.correlate_edges(&ii, &jj, &kk);
        self.stats.timings.correlation += t.elapsed();

        let t = Instant::now();
        let graph = correlated.and_then(|()| edge_graph(&ii, &jj, &kk));
        let result = graph.and_then(|graph| {
            let inputs = UpdateInput {
                net: &self.graph.net,
                inp: &self.scratch.inp,
                corr: &self.scratch.corr,
                graph: &graph,
            };
            self.networks
                .update(&inputs, &mut self.scratch.outputs)
                .map_err(network_error)
        });
        (self.graph.ii, self.graph.jj, self.graph.kk) = (ii, jj, kk);
        result?;
        check_outputs(&self.scratch.outputs, edges, self.dims)?;
        let outputs = &self.scratch.outputs;
        self.graph.net.copy_from_slice(&outputs.net);
        self.stats.timings.update += t.elapsed();

        let t = Instant::now();
        let centre = PATCH_PIXELS / 2;
        self.scratch.targets.clear();
        self.scratch.weights.clear();
        for e in 0..edges {
            let c = self.scratch.coords[e][centre];
            let (dx, dy) = (outputs.delta[2 * e], outputs.delta[2 * e + 1]);
            let (wx, wy) = (outputs.weight[2 * e], outputs.weight[2 * e + 1]);
            let target = [f64::from(c[0] + dx), f64::from(c[1] + dy)];
            let finite = target.iter().all(|v| v.is_finite()) && wx.is_finite() && wy.is_finite();
            // A non-finite output gets no say in the optimisation.
            self.scratch
                .targets
                .push(if finite { target } else { [0.0, 0.0] });
            self.scratch.weights.push(if finite {
                [f64::from(wx), f64::from(wy)]
            } else {
                [0.0, 0.0]
            });
        }
        self.bundle_adjust();
        self.stats.timings.bundle_adjustment += t.elapsed();
        Ok(())
    }

    fn bundle_adjust(&mut self) {
        let n = self.n;
        let t0 = if self.initialized {
            n.saturating_sub(self.config.optimization_window).max(1)
        } else {
            1
        };
        if t0 >= n {
            return;
        }
        let base = self
            .graph
            .ii
            .iter()
            .chain(&self.graph.jj)
            .copied()
            .min()
            .unwrap_or(0)
            .min(t0);
        let m = self.config.patches_per_frame;
        let patch_offset = self.patch_base * m;
        self.scratch.edges.clear();
        for e in 0..self.graph.len() {
            self.scratch.edges.push(Edge {
                source: (self.graph.ii[e] - base) as u32,
                target: (self.graph.jj[e] - base) as u32,
                patch: (self.graph.kk[e] - patch_offset) as u32,
            });
        }
        let mut params = BaParams::new(t0 - base, n - base);
        params.iterations = self.config.ba_iterations;
        params.residual = ResidualParams {
            mode: self.config.residual_mode,
            ..ResidualParams::default()
        };
        params.damping.depth = BA_LAMBDA;
        self.scratch.saved_poses.clear();
        self.scratch.saved_poses.extend_from_slice(&self.poses[t0..n]);
        self.scratch.saved_patches.clear();
        self.scratch.saved_patches.extend_from_slice(&self.patches);
        let observations = Observations {
            edges: &self.scratch.edges,
            targets: &self.scratch.targets,
            weights: &self.scratch.weights,
        };
        let result = self.adjuster.run(
            &self.intrinsics,
            &mut self.poses[base..n],
            &mut self.patches,
            observations,
            &params,
        );
        let finite = self.poses[t0..n]
            .iter()
            .all(|p| p.to_array().iter().all(|v| v.is_finite()))
            && self.patches.iter().all(|p| p.inverse_range.is_finite());
        match result {
            Ok(report) if finite => {
                if report.cholesky_failed {
                    self.stats.ba_cholesky_failures += 1;
                }
            }
            _ => {
                self.poses[t0..n].copy_from_slice(&self.scratch.saved_poses);
                self.patches.copy_from_slice(&self.scratch.saved_patches);
                self.stats.ba_rollbacks += 1;
            }
        }
    }

    fn note_confidence(&mut self) {
        let newest = self.n - 1;
        let (mut sum, mut count) = (0.0, 0usize);
        for e in 0..self.graph.len() {
            if self.graph.ii[e] == newest || self.graph.jj[e] == newest {
                let [wx, wy] = self.scratch.weights[e];
                sum += 0.5 * (wx + wy);
                count += 1;
            }
        }
        if count == 0 || sum / (count as f64) < LOW_CONFIDENCE {
            self.stats.low_confidence_frames += 1;
        }
    }

    /// A flow threshold of the configuration in feature pixels of this input ([`TrackConfig::flow_thresholds`]).
    fn flow_threshold(&self, threshold: f64) -> f64 {
        // The size is set by the first frame, before any threshold is read.
        let feature_width = self.size.map_or(0, |(_, w)| w / FEATURE_STRIDE);
        threshold * self.config.flow_threshold_scale(feature_width)
    }

    /// Mean flow magnitude (§7.7) over the nine pixels of every edge `a → b`; `None` without such edges.
    fn motion_magnitude(&self, a: usize, b: usize) -> Option<f64> {
        const BETA: f64 = 0.5;
        let g = self.poses[b] * self.poses[a].inverse();
        let g_translation = Se3::new(UnitQuaternion::identity(), g.translation);
        let wrap = self.config.residual_mode == ResidualMode::SeamAware;
        let (mut sum, mut count) = (0.0, 0usize);
        let offset = self.patch_base * self.config.patches_per_frame;
        for e in 0..self.graph.len() {
            if self.graph.ii[e] != a || self.graph.jj[e] != b {
                continue;
            }
            let patch = self.patches[self.graph.kk[e] - offset];
            for p in 0..PATCH {
                for q in 0..PATCH {
                    let (x, y) = (patch.x + q as f64 - 1.0, patch.y + p as f64 - 1.0);
                    let point = self.intrinsics.backproject(x, y, patch.inverse_range);
                    let project =
                        |v: &Vector3<f64>| self.intrinsics.project(v, RangeGuard::REPROJECTION).pixel;
                    let here = project(&point);
                    let dist = |there: [f64; 2]| {
                        let dx = there[0] - here[0];
                        let dx = if wrap { self.intrinsics.wrap_dx(dx) } else { dx };
                        dx.hypot(there[1] - here[1])
                    };
                    let flow = BETA * dist(project(&g.act(&point)))
                        + (1.0 - BETA) * dist(project(&g_translation.act(&point)));
                    sum += flow;
                    count += 1;
                }
            }
        }
        (count > 0).then(|| sum / count as f64)
    }

    /// Keyframe culling and edge removal of §7.6.
    fn keyframe(&mut self) {
        let t = Instant::now();
        let index = self.config.keyframe_index;
        let m = self.config.patches_per_frame;
        if self.n > index + 1 {
            let n = self.n;
            let (i, j, k) = (n - index - 1, n - index + 1, n - index);
            let flow = match (self.motion_magnitude(i, j), self.motion_magnitude(j, i)) {
                (Some(a), Some(b)) => Some(0.5 * (a + b)),
                _ => None,
            };
            let threshold = self.flow_threshold(self.config.keyframe_threshold);
            if flow.is_some_and(|f| f < threshold) && k > self.patch_base {
                let delta = self.poses[k] * self.poses[k - 1].inverse();
                self.links[self.tstamps[k]] = Link::Relative(self.tstamps[k - 1], delta);
                self.graph.remove_keyframe(k, m);
                self.tstamps.remove(k);
                self.poses.remove(k);
                let range = self.patch_range(k);
                self.patches.drain(range.clone());
                self.colours.drain(range);
                let slots = self.slots.len();
                for s in k..n - 1 {
                    self.slots.swap(s % slots, (s + 1) % slots);
                }
                self.n -= 1;
                self.stats.keyframes_culled += 1;
            }
        }
        let oldest = self.n.saturating_sub(self.config.removal_window);
        self.graph.retain(|i, _, _| i >= oldest);
        self.retire_patches(oldest.min(self.n.saturating_sub(3)));
        self.stats.timings.bookkeeping += t.elapsed();
    }

    /// Forgets the patches of keyframes before `first`, keeping their world points.
    fn retire_patches(&mut self, first: usize) {
        if first <= self.patch_base {
            return;
        }
        let mut points = std::mem::take(&mut self.points);
        for kf in self.patch_base..first {
            self.append_points(kf, &mut points);
        }
        self.points = points;
        let drop = (first - self.patch_base) * self.config.patches_per_frame;
        self.patches.drain(..drop);
        self.colours.drain(..drop);
        self.patch_base = first;
    }

    fn append_points(&self, kf: usize, out: &mut Vec<([f64; 3], [u8; 3])>) {
        let world_from_cam = self.poses[kf].inverse();
        for k in self.patch_range(kf) {
            let p = self.patches[k];
            let x = world_from_cam.act(&self.intrinsics.backproject(p.x, p.y, p.inverse_range));
            if x.iter().all(|v| v.is_finite()) {
                out.push(([x[0], x[1], x[2]], self.colours[k]));
            }
        }
    }
}

fn network_error(error: impl std::error::Error + Send + Sync + 'static) -> Error {
    Error::Backend {
        backend: "networks",
        source: Box::new(error),
    }
}

fn edge_graph(ii: &[usize], jj: &[usize], kk: &[usize]) -> Result<EdgeGraph> {
    EdgeGraph::from_edges(ii, jj, kk)
}

fn check_outputs(outputs: &UpdateOutput, edges: usize, dims: ModelDims) -> Result<()> {
    for (what, len, expected) in [
        ("update output net", outputs.net.len(), edges * dims.hidden),
        ("update output delta", outputs.delta.len(), edges * 2),
        ("update output weight", outputs.weight.len(), edges * 2),
    ] {
        if len != expected {
            return Err(Error::LengthMismatch {
                what,
                expected,
                found: len,
            });
        }
    }
    Ok(())
}

/// Linearly interpolated quantile of sorted values (`torch.quantile`).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_interpolates_like_torch() {
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        assert_eq!(quantile(&[1.0, 2.0, 3.0], 0.5), 2.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
    }
}
