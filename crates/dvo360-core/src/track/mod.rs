//! The odometry loop of docs/pipeline.md §7 and the pieces it is made of.
//!
//! - [`TrackConfig`]: the presets (`default`, `fast`) and every setting by name.
//! - [`features`], [`patchify`], [`correlation`], [`graph`]: feature pyramids, patch selection, the
//!   correlation of §5.2, the patch graph with its hidden states.
//! - [`Tracker`]: frames in ([`Tracker::push`]), a pose for every frame out ([`Tracker::finish`]), through a
//!   [`crate::net::Networks`] implementation and the bundle adjustment of [`crate::ba`]. It calls one stage
//!   after another, each a module that owns its state: `feature_buffer` (the slot ring), `keyframes` (poses,
//!   patches, culling, retirement), `motion` (prediction, probe, flow magnitude), `update` (correlation and the
//!   update operator's targets and weights), `optimize` (window, BA call, rollback), `poses` (a pose for every
//!   frame) and `stats`.
//!
//! Where the loop deliberately departs from the reference, the faithful behaviour stays selectable:
//! [`FeatureBuffer::Reference`] keeps the 32-slot ring whose old edges read other frames' features,
//! [`CorrelationMode::Reference`] zero-pads the correlation at the seam and
//! [`crate::ba::ResidualMode::Reference`] leaves residuals (and flow magnitudes) unwrapped and
//! [`RejectedFrames::Chain`] gives frames rejected by the motion probe the previous frame's pose and
//! [`FlowThresholds::Reference`] reads the keyframe and probe thresholds in feature pixels at any input size and
//! [`UnusableFrames::Track`] tracks black, saturated and textureless frames like any other.
//!
//! [`health`](HealthReport) gives every frame a state (`tracking`, `degraded`, `lost`) from its pixels and its
//! registration. With [`Recovery::On`] a map that cannot be recovered gives way to a new segment, joined to the
//! ended one by a similarity when a keyframe registers against both ([`SegmentInfo`]). With [`Loops::On`] a
//! keyframe that passes a place seen long before closes a loop: a Sim(3) pose graph over every keyframe
//! corrects the map ([`LoopRecord`]).

mod config;
mod config_serde;
mod config_toml;
pub mod correlation;
mod feature_buffer;
pub mod features;
pub mod graph;
mod health;
mod keyframes;
mod loops;
mod motion;
mod optimize;
pub mod patchify;
mod poses;
mod recovery;
mod segments;
mod stats;
mod store;
mod tracker;
mod update;

pub use config::{
    CorrelationMode, FeatureBuffer, FeaturePrecision, FlowThresholds, GraphPrecision, Loops, MotionModel,
    PRESETS, PatchDensity, PatchSelection, REFERENCE_FEATURE_WIDTH, Recovery, RejectedFrames, TrackConfig,
    UnusableFrames,
};
pub use health::{
    BLACK_LUMA, Cause, FrameHealth, HealthReport, HealthState, ImageStats, JUMP_FACTOR, LOST_AFTER,
    PoseSource, RECOVER_AFTER, Registration, SATURATED_LUMA, Span, TEXTURE_MIN, Transition, UNUSABLE_SHARE,
    VALID_REPROJECTION_MIN,
};
pub use keyframes::ColouredPoint;
pub use loops::{
    LOOP_DETOUR, LOOP_EVERY, LOOP_MAX_DRIFT, LOOP_MAX_SCALE, LOOP_MAX_TURN_DEG, LOOP_MEMORY_BYTES,
    LOOP_MIN_GAP, LOOP_NEAR_SIMILARITY, LOOP_NEAR_STEPS, LOOP_PROBE_AGE, LOOP_SIMILARITY, LoopRecord,
    LoopRejection,
};
pub use recovery::{
    COHERENT_SIMILARITY, MATCH_NOTHING_RATIO, UNLIKE_SIMILARITY, WITHDRAW_CONFIDENCE_RATIO, WITHDRAW_LIMIT,
};
pub use segments::{
    JOIN_ANCHORS, JOIN_ATTEMPTS, JOIN_CONFIDENCE_RATIO, JOIN_FRAMES, JOIN_SIMILARITY, SegmentInfo, pieces,
};
pub use stats::{LOW_CONFIDENCE, Timings, TrackStats};
pub use store::{FeatureStore, MemoryFeatureStore};
pub use tracker::{FrameOutcome, SegmentEvent, TrackResult, Tracker};
