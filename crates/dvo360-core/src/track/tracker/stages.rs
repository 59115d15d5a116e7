//! The tracker's per-frame stages (docs/pipeline.md §7.3): the frame checks, encoding, patch selection, the
//! motion probe, the patch graph's new edges, one update and bundle adjustment, culling and retirement.

use crate::ba::{Edge, HessianAssembly};
use crate::camera::Intrinsics;
use crate::net::{EdgeGraph, FrameRgb, Networks};
use crate::track::config::{Loops, PatchSelection};
use crate::track::motion;
use crate::track::optimize::{Fit, Optimized};
use crate::track::patchify::{feature_gradient, image_gradient, select_centres};
use crate::track::update::{Sources, network_error};
use crate::{Error, Result};
use std::time::Instant;

use super::Tracker;

impl<N: Networks, A: HessianAssembly> Tracker<N, A> {
    pub(super) fn check_frame(&mut self, image: &FrameRgb<'_>, timestamp: f64) -> Result<()> {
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
        if !timestamp.is_finite() || self.poses.last_timestamp().is_some_and(|last| timestamp <= last) {
            return Err(Error::TimestampsNotIncreasing {
                what: "frames",
                index: self.poses.len(),
                timestamp,
            });
        }
        Ok(())
    }

    /// The encoder (docs/pipeline.md §3): the frame's matching and context maps on the 1/4 grid.
    pub(super) fn encode(&mut self, image: &FrameRgb<'_>) -> Result<()> {
        match self.supplied.take() {
            Some(supplied) => self.spare_encoded = std::mem::replace(&mut self.encoded, supplied),
            None => self
                .networks
                .encode(image, &mut self.encoded)
                .map_err(network_error)?,
        }
        let encoded = &self.encoded;
        let (h, w) = (encoded.height, encoded.width);
        if h * 4 != image.height || w * 4 != image.width {
            return Err(Error::LengthMismatch {
                what: "encoder feature grid (image size / 4)",
                expected: image.height / 4 * (image.width / 4),
                found: h * w,
            });
        }
        for (what, len, channels) in [
            (
                "encoder output fmap (dims.fmap · h · w)",
                encoded.fmap.len(),
                self.dims.fmap,
            ),
            (
                "encoder output imap (dims.imap · h · w)",
                encoded.imap.len(),
                self.dims.imap,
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
        Ok(())
    }

    /// Patchification (docs/pipeline.md §4): the frame's pyramid into keyframe slot `n`, its patch centres chosen, their
    /// features, contexts, colours and unit inverse ranges stored.
    pub(super) fn patchify(&mut self, image: FrameRgb<'_>, n: usize) -> Result<()> {
        let (h, w) = (self.encoded.height, self.encoded.width);
        self.features.fill_pyramid(n, &self.encoded)?;
        let level0 = self.features.matching_map(&self.encoded);
        select_centres(
            self.config.patch_selection,
            self.config.patch_density,
            self.config.patches_per_frame,
            h,
            w,
            &mut self.rng,
            |selection, row, column| match selection {
                PatchSelection::ImageGradient => {
                    image_gradient(image.data, image.height, image.width, row, column)
                }
                _ => feature_gradient(&level0, row, column),
            },
            &mut self.centres,
        );
        self.features.gather(n, &self.encoded, &self.centres);
        self.keyframes
            .set_patches(n, &self.centres, image.data, image.width);
        Ok(())
    }

    /// The motion probe of §7.3 step 6: whether the median flow of the last keyframe's patches into the
    /// candidate `n` (frame `frame`), by one update from zero hidden states, is below the probe threshold.
    /// The flow is recorded for the frame's pose ([`crate::track::poses`]).
    pub(super) fn too_little_motion(&mut self, n: usize, frame: usize) -> Result<bool> {
        let m = self.config.patches_per_frame;
        let t = Instant::now();
        let edges: Vec<Edge> = (m * (n - 1)..m * n)
            .map(|k| Edge {
                source: (n - 1) as u32,
                target: n as u32,
                patch: k as u32,
            })
            .collect();
        let sources = Sources::new(&self.keyframes, &self.features, &self.intrinsics, &self.config);
        self.update.correlate(&edges, &sources)?;
        self.stats.timings.correlation += t.elapsed();
        let t = Instant::now();
        let net = vec![0.0f32; m * self.dims.hidden];
        let structure = EdgeGraph::from_edges(&edges)?;
        let outputs = self.update.run(&mut self.networks, &net, &structure, self.dims)?;
        let flow = motion::probe_statistic(&outputs.delta);
        self.stats.timings.update += t.elapsed();
        self.poses.probed(frame, flow);
        Ok(flow < self.flow_threshold(self.config.motion_probe_threshold))
    }

    /// New edges of keyframe `n − 1` (the newest of `n`): the patches of the last `patch_lifetime` keyframes
    /// into it, and its own patches into those keyframes and itself.
    pub(super) fn connect(&mut self, n: usize) {
        let (m, r) = (self.config.patches_per_frame, self.config.patch_lifetime);
        self.graph.add(m * n.saturating_sub(r)..m * (n - 1), n - 1..n, m);
        self.graph.add(m * (n - 1)..m * n, n.saturating_sub(r)..n, m);
    }

    /// One iteration of §7.4: correlation, update operator, bundle adjustment.
    pub(super) fn iterate(&mut self) -> Result<()> {
        let edges = self.graph.len();
        if edges == 0 {
            return Ok(());
        }
        self.stats.updates += 1;
        self.stats.max_edges = self.stats.max_edges.max(edges);

        let t = Instant::now();
        let sources = Sources::new(&self.keyframes, &self.features, &self.intrinsics, &self.config);
        self.update.correlate(self.graph.edges(), &sources)?;
        self.stats.timings.correlation += t.elapsed();

        let t = Instant::now();
        let (net, structure) = self.graph.update_inputs()?;
        let outputs = self.update.run(&mut self.networks, net, structure, self.dims)?;
        self.graph.set_net(&outputs.net);
        self.stats.timings.update += t.elapsed();

        let t = Instant::now();
        self.update.fit_targets();
        let fit = Fit {
            edges: self.graph.edges(),
            targets: self.update.targets(),
            weights: self.update.weights(),
        };
        // The keyframes before a fast turn stay where the map had them: the turned frames' edges, the least
        // certain of the window, would otherwise pull them along (§7.11).
        let hold = self
            .turn_start
            .and_then(|f| self.keyframes.frames().iter().position(|&k| k >= f));
        let optimized = self.optimizer.run(
            &mut self.keyframes,
            &fit,
            &self.intrinsics,
            &self.config,
            self.initialized,
            hold,
        );
        match optimized {
            Optimized::Kept {
                cholesky_failed: true,
            } => {
                self.stats.ba_cholesky_failures += 1;
                self.ba_failed = true;
            }
            Optimized::RolledBack => {
                self.stats.ba_rollbacks += 1;
                self.ba_failed = true;
            }
            Optimized::Kept { .. } | Optimized::Skipped => {}
        }
        self.stats.timings.bundle_adjustment += t.elapsed();
        Ok(())
    }

    /// A flow threshold of the configuration in feature pixels of this input.
    pub(super) fn flow_threshold(&self, threshold: f64) -> f64 {
        // The size is set by the first frame, before any threshold is read.
        let width = self.size.map_or(0, |(_, w)| w);
        motion::flow_threshold(&self.config, width, threshold)
    }

    /// Keyframe culling and edge removal of §7.6: the keyframe `keyframe_index` behind the newest is removed
    /// when the flow between its neighbours is small; edges from keyframes older than `removal_window` are
    /// dropped and their patches retired to world points.
    pub(super) fn cull_and_retire(&mut self) {
        let t = Instant::now();
        let index = self.config.keyframe_index;
        let n = self.keyframes.len();
        if n > index + 1 {
            let (i, j, k) = (n - index - 1, n - index + 1, n - index);
            let mode = self.config.residual_mode;
            let flow =
                |a, b| motion::flow_magnitude(&self.keyframes, &self.graph, &self.intrinsics, mode, a, b);
            let flow = match (flow(i, j), flow(j, i)) {
                (Some(a), Some(b)) => Some(0.5 * (a + b)),
                _ => None,
            };
            let threshold = self.flow_threshold(self.config.keyframe_threshold);
            let small = flow.is_some_and(|f| f < threshold) && self.keyframes.can_remove(k);
            let matched = || {
                let ratio = self.config.keyframe_match_ratio;
                motion::gap_matched(&self.graph, self.update.weights(), (i, k, j), ratio)
            };
            if small && !matched() {
                self.stats.keyframes_kept_unmatched += 1;
            } else if small {
                let (frame, anchor, delta) = self.keyframes.remove(k);
                self.poses.link(frame, anchor, delta);
                self.graph.remove_keyframe(k, self.config.patches_per_frame);
                self.features.remove(k, n);
                self.stats.keyframes_culled += 1;
            }
        }
        let n = self.keyframes.len();
        let oldest = n.saturating_sub(self.config.removal_window);
        self.graph.retain(|i, _, _| i >= oldest);
        let retire = oldest.min(n.saturating_sub(3));
        if self.config.loops == Loops::On {
            let kept = self.keyframes.first_kept();
            let poses = &self.poses;
            self.loops
                .remember(&self.keyframes, &self.features, (kept, retire), |f| {
                    poses.timestamp(f)
                });
        }
        self.keyframes.retire_patches(retire, &self.intrinsics);
        self.stats.timings.bookkeeping += t.elapsed();
    }
}
