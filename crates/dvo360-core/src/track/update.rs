//! The update of docs/pipeline.md §7.4 up to the bundle adjustment: reproject every edge's patch, correlate it with its
//! target frame's features (§5), run the update operator (§6) and turn its corrections and confidences into
//! the targets and weights the optimisation fits.

use rayon::prelude::*;

use super::config::{CorrelationMode, TrackConfig};
use super::correlation::{CORR_DIM, CorrEdge, Kernel, PATCH_PIXELS, correlate_with};
use super::feature_buffer::FeatureRing;
use super::keyframes::Keyframes;
use crate::ba::Edge;
use crate::camera::Intrinsics;
use crate::net::{EdgeGraph, ModelDims, Networks, UpdateInput, UpdateOutput};
use crate::{Error, Result};

/// The update stage's buffers, reused across updates: one row per edge of the last update.
#[derive(Default)]
pub(super) struct UpdateStage {
    /// Reprojections of each edge's nine patch pixels into its target frame.
    coords: Vec<[[f32; 2]; PATCH_PIXELS]>,
    /// `[E, CORR_DIM]` correlation features.
    corr: Vec<f32>,
    /// `[E, imap]` context vectors of each edge's patch.
    inp: Vec<f32>,
    outputs: UpdateOutput,
    /// Target pixel of each edge's patch centre (feature pixels).
    targets: Vec<[f64; 2]>,
    /// Confidence of each edge per axis.
    weights: Vec<[f64; 2]>,
}

/// What the stage reads to correlate edges.
pub(super) struct Sources<'a> {
    pub keyframes: &'a Keyframes,
    pub features: &'a FeatureRing,
    pub intrinsics: &'a Intrinsics,
    pub mode: CorrelationMode,
    pub kernel: Kernel,
}

impl<'a> Sources<'a> {
    /// The sources of a map's `keyframes` and `features`, correlated as `config` says.
    pub(super) fn new(
        keyframes: &'a Keyframes,
        features: &'a FeatureRing,
        intrinsics: &'a Intrinsics,
        config: &TrackConfig,
    ) -> Self {
        Self {
            keyframes,
            features,
            intrinsics,
            mode: config.correlation_mode,
            kernel: config.correlation_kernel(),
        }
    }
}

impl UpdateStage {
    /// Reprojects and correlates `edges` (global keyframe and patch numbers) and gathers their patches'
    /// context vectors.
    pub(super) fn correlate(&mut self, edges: &[Edge], sources: &Sources<'_>) -> Result<()> {
        // In parallel: nine spherical projections an edge.
        edges
            .par_iter()
            .map(|e| {
                let (i, j, k) = (e.source as usize, e.target as usize, e.patch as usize);
                sources.keyframes.reproject(sources.intrinsics, i, j, k)
            })
            .collect_into_vec(&mut self.coords);
        let coords = &self.coords;
        let corr_edges: Vec<CorrEdge<'_>> = edges
            .iter()
            .zip(coords.iter())
            .map(|(e, coords)| CorrEdge {
                patch: sources.features.patch(e.source as usize, e.patch as usize),
                frame: sources.features.pyramid(e.target as usize),
                coords,
            })
            .collect();
        // Every value is written by `correlate` (a window out of the map as zeros): only a longer buffer is
        // filled first, not the whole (up to 17 MB at 4 800 edges) at every iteration.
        self.corr.resize(edges.len() * CORR_DIM, 0.0);
        let correlated = correlate_with(&corr_edges, sources.mode, sources.kernel, &mut self.corr);
        self.inp.clear();
        for e in edges {
            let context = sources.features.context(e.source as usize, e.patch as usize);
            self.inp.extend_from_slice(context);
        }
        correlated
    }

    /// Runs the update operator on the correlated edges with hidden states `net` and their `structure`, and
    /// checks that every output has one row per edge.
    pub(super) fn run<N: Networks>(
        &mut self,
        networks: &mut N,
        net: &[f32],
        structure: &EdgeGraph,
        dims: ModelDims,
    ) -> Result<&UpdateOutput> {
        let inputs = UpdateInput {
            net,
            inp: &self.inp,
            corr: &self.corr,
            graph: structure,
        };
        networks
            .update(&inputs, &mut self.outputs)
            .map_err(network_error)?;
        check_outputs(&self.outputs, structure.edges(), dims)?;
        Ok(&self.outputs)
    }

    /// The targets and weights of the last update: each edge's patch centre reprojection moved by the
    /// operator's correction, weighted by its confidence. An edge with a non-finite output gets target
    /// `(0, 0)` and weight 0, so it has no say in the optimisation.
    pub(super) fn fit_targets(&mut self) {
        let centre = PATCH_PIXELS / 2;
        self.targets.clear();
        self.weights.clear();
        let outputs = &self.outputs;
        for (e, coords) in self.coords.iter().enumerate() {
            let c = coords[centre];
            let (dx, dy) = (outputs.delta[2 * e], outputs.delta[2 * e + 1]);
            let (wx, wy) = (outputs.weight[2 * e], outputs.weight[2 * e + 1]);
            let target = [f64::from(c[0] + dx), f64::from(c[1] + dy)];
            let finite = target.iter().all(|v| v.is_finite()) && wx.is_finite() && wy.is_finite();
            self.targets.push(if finite { target } else { [0.0, 0.0] });
            self.weights.push(if finite {
                [f64::from(wx), f64::from(wy)]
            } else {
                [0.0, 0.0]
            });
        }
    }

    /// Whether the last update's mean correction, `|delta|` over both axes of every edge with finite outputs, is
    /// below `threshold` (feature pixels); never with threshold 0 or no such edge.
    pub(super) fn settled(&self, threshold: f64) -> bool {
        let (mut sum, mut count) = (0.0f64, 0usize);
        for d in self.outputs.delta.chunks_exact(2) {
            if d.iter().all(|v| v.is_finite()) {
                sum += f64::from(d[0].abs()) + f64::from(d[1].abs());
                count += 2;
            }
        }
        count > 0 && sum / (count as f64) < threshold
    }

    /// The update operator's `(x, y)` corrections of the last update, two per edge.
    pub(super) fn deltas(&self) -> &[f32] {
        &self.outputs.delta
    }

    /// Whether each edge's patch-centre reprojection in the last update is finite and inside a feature map of
    /// `height` rows (columns wrap around the seam).
    pub(super) fn valid(&self, height: usize) -> Vec<bool> {
        let centre = PATCH_PIXELS / 2;
        self.coords
            .iter()
            .map(|coords| {
                let [x, y] = coords[centre];
                x.is_finite() && y.is_finite() && y >= 0.0 && y <= height as f32 - 1.0
            })
            .collect()
    }

    /// Target pixel of each edge of the last update.
    pub(super) fn targets(&self) -> &[[f64; 2]] {
        &self.targets
    }

    /// Per-axis confidence of each edge of the last update.
    pub(super) fn weights(&self) -> &[[f64; 2]] {
        &self.weights
    }
}

/// A network failure as the tracker reports it.
pub(super) fn network_error(error: impl std::error::Error + Send + Sync + 'static) -> Error {
    Error::Backend {
        backend: "networks",
        source: Box::new(error),
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settled_compares_the_mean_correction_of_finite_edges() {
        let mut stage = UpdateStage::default();
        assert!(!stage.settled(1.0), "no edges, no verdict");
        // Finite edges (0.1, −0.3) and (0.2, 0): mean |delta| 0.15; the edge with a NaN is left out.
        stage.outputs.delta = vec![0.1, -0.3, f32::NAN, 5.0, 0.2, 0.0];
        assert!(stage.settled(0.16));
        assert!(!stage.settled(0.14));
        assert!(!stage.settled(0.0), "threshold 0 never stops");
        stage.outputs.delta = vec![f32::INFINITY, 0.0];
        assert!(!stage.settled(1.0));
    }
}
