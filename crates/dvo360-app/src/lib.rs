//! What the dvo360 front ends (the `dvo360` command line and the `dvo360_rs` Python module) share, so that
//! both choose, load and report the same way:
//!
//! - [`config`]: a configuration from a preset name or a TOML file; [`DEFAULT_CONFIG`] when none is named.
//! - [`backend`]: where the bundle adjustment runs ([`BaChoice`] → [`Backend`]) with the one fall-back
//!   message, and where the networks come from ([`models`]).
//! - [`AnyTracker`]: the tracker on either bundle-adjustment backend.
//! - [`RunStats`]: the run statistics, one serde schema for `dvo360 track --stats` and `TrackResult.stats`.
//! - [`health`]: the tracking health as a line per change of state and a CSV table per frame.
//! - [`synth`]: rendered sequences from one set of options ([`synth::SynthOptions`]), with JPEG compression.
//! - [`outputs`]: the files a run writes, checked before the first frame ([`outputs::Outputs`]), and the
//!   frame loop over a source ([`outputs::track_source`]); [`plot`] and [`ply`] draw and write two of them.
//! - [`batch`]: a collection of inputs tracked item by item, resumably, with a summary.
//! - [`loop_store`]: where loop closure keeps remembered features (memory, or an unnamed file on disk).
//! - [`frame_rgb`]: a decoded [`dvo360_io::Frame`] as the tracker's input.

pub mod backend;
pub mod batch;
pub mod config;
pub mod health;
pub mod loop_store;
pub mod models;
pub mod outputs;
pub mod plot;
pub mod ply;
pub mod stats;
pub mod synth;
mod tracker;

pub use backend::{BaChoice, Backend};
pub use config::{ConfigError, DEFAULT_CONFIG, load_config};
pub use stats::{Graphs, Run, RunStats};
pub use tracker::AnyTracker;

use dvo360_core::net::FrameRgb;
use dvo360_io::Frame;

/// The pixels of `frame` as the tracker takes them.
#[must_use]
pub fn frame_rgb(frame: &Frame) -> FrameRgb<'_> {
    FrameRgb {
        width: frame.width,
        height: frame.height,
        data: &frame.rgb,
    }
}

/// How a failure on `frame` of `input` is introduced: `input: frame 12 (t = 0.4 s)`.
#[must_use]
pub fn frame_context(input: &str, frame: &Frame) -> String {
    format!("{input}: frame {} (t = {} s)", frame.index, frame.timestamp_secs)
}
