//! The error type of dvo360-core.

/// Everything that can go wrong in dvo360-core. Each variant says which input was wrong and how.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// An edge refers to a pose or patch that does not exist.
    #[error("edge {edge}: {field} index {index} is out of range (there are {len})")]
    EdgeOutOfRange {
        /// Position of the edge in the edge list.
        edge: usize,
        /// Which index of the edge: `source`, `target` or `patch`.
        field: &'static str,
        /// The offending index.
        index: usize,
        /// Number of poses or patches available.
        len: usize,
    },
    /// Two inputs that must have one entry per edge (or per pose) differ in length.
    #[error("{what}: expected {expected} entries, found {found}")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// Length required.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// The optimisation window `[t0, t1)` does not fit the poses.
    #[error("optimisation window [{t0}, {t1}) is invalid for {poses} poses (need t0 <= t1 <= poses)")]
    InvalidWindow {
        /// First free pose.
        t0: usize,
        /// One past the last free pose.
        t1: usize,
        /// Number of poses.
        poses: usize,
    },
    /// An input value is not finite.
    #[error("{what} {index} is not finite")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Its position.
        index: usize,
    },
}

/// Result with the dvo360-core [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
