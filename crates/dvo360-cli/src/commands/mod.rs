//! One module per subcommand.

pub mod batch;
pub mod eval;
pub mod frames;
pub mod info;
pub mod synth;
pub mod track;
