//! The tracker on either bundle-adjustment backend, behind one type.

use dvo360_core::ba::CpuAssembly;
use dvo360_core::net::FrameRgb;
use dvo360_core::track::{
    FeatureStore, FrameOutcome, GraphPrecision, HealthReport, TrackConfig, TrackResult, TrackStats, Tracker,
    Transition,
};
use dvo360_core::trajectory::Trajectory;
use dvo360_gpu::GpuAssembly;
use dvo360_onnx::OnnxNetworks;

use crate::Backend;
use crate::stats::Graphs;

/// A [`Tracker`] with CPU or GPU assembly of the normal equations.
pub enum AnyTracker {
    /// CPU assembly.
    Cpu(Box<Tracker<OnnxNetworks, CpuAssembly>>),
    /// GPU assembly.
    Gpu(Box<Tracker<OnnxNetworks, GpuAssembly>>),
}

macro_rules! each {
    ($self:expr, $t:ident => $body:expr) => {
        match $self {
            AnyTracker::Cpu($t) => $body,
            AnyTracker::Gpu($t) => $body,
        }
    };
}

impl AnyTracker {
    /// A tracker with `networks` on `backend`.
    pub fn new(config: TrackConfig, networks: OnnxNetworks, backend: &Backend) -> dvo360_core::Result<Self> {
        Ok(match backend {
            Backend::Cpu => Self::Cpu(Box::new(Tracker::with_assembly(
                config,
                networks,
                CpuAssembly::default(),
            )?)),
            Backend::Gpu(context) => Self::Gpu(Box::new(Tracker::with_assembly(
                config,
                networks,
                GpuAssembly::new(context.clone()),
            )?)),
        })
    }

    /// `"cpu"` or `"gpu"`: the backend in use.
    #[must_use]
    pub fn backend(&self) -> &'static str {
        match self {
            Self::Cpu(_) => "cpu",
            Self::Gpu(_) => "gpu",
        }
    }

    /// The graphs the networks run (what `encoder_precision` and `update_precision` resolved to).
    #[must_use]
    pub fn graphs(&self) -> Graphs {
        let name = |precision| match precision {
            GraphPrecision::Int8 => "int8",
            GraphPrecision::F32 | GraphPrecision::Auto => "f32",
        };
        let networks = each!(self, t => t.networks());
        Graphs {
            encoder: name(networks.encoder_precision()),
            update: name(networks.update_precision()),
        }
    }

    /// [`Tracker::store_loop_features`].
    pub fn store_loop_features(&mut self, store: Box<dyn FeatureStore>) {
        each!(self, t => t.store_loop_features(store));
    }

    /// [`Tracker::loop_feature_store`].
    #[must_use]
    pub fn loop_feature_store(&self) -> Option<String> {
        each!(self, t => t.loop_feature_store())
    }

    /// [`Tracker::push`].
    pub fn push(&mut self, image: FrameRgb<'_>, timestamp: f64) -> dvo360_core::Result<FrameOutcome> {
        each!(self, t => t.push(image, timestamp))
    }

    /// [`Tracker::push_encoded`].
    pub fn push_encoded(
        &mut self,
        image: FrameRgb<'_>,
        timestamp: f64,
        encoded: &mut dvo360_core::net::FeatureMaps,
    ) -> dvo360_core::Result<FrameOutcome> {
        each!(self, t => t.push_encoded(image, timestamp, encoded))
    }

    /// [`Tracker::trajectory`].
    pub fn trajectory(&self) -> dvo360_core::Result<Trajectory> {
        each!(self, t => t.trajectory())
    }

    /// [`Tracker::health`].
    pub fn health(&self) -> dvo360_core::Result<HealthReport> {
        each!(self, t => t.health())
    }

    /// [`Tracker::transition`].
    #[must_use]
    pub fn transition(&self) -> Option<Transition> {
        each!(self, t => t.transition())
    }

    /// [`Tracker::segment_event`].
    #[must_use]
    pub fn segment_event(&self) -> Option<dvo360_core::track::SegmentEvent> {
        each!(self, t => t.segment_event())
    }

    /// [`Tracker::partial_result`].
    pub fn partial_result(&self) -> dvo360_core::Result<TrackResult> {
        each!(self, t => t.partial_result())
    }

    /// [`Tracker::points`].
    #[must_use]
    pub fn points(&self) -> Vec<([f64; 3], [u8; 3])> {
        each!(self, t => t.points())
    }

    /// [`Tracker::stats`].
    #[must_use]
    pub fn stats(&self) -> TrackStats {
        each!(self, t => t.stats())
    }

    /// [`Tracker::config`].
    #[must_use]
    pub fn config(&self) -> &TrackConfig {
        each!(self, t => t.config())
    }

    /// [`Tracker::frames`].
    #[must_use]
    pub fn frames(&self) -> usize {
        each!(self, t => t.frames())
    }

    /// [`Tracker::finish`].
    pub fn finish(self) -> dvo360_core::Result<TrackResult> {
        each!(self, t => t.finish())
    }
}
