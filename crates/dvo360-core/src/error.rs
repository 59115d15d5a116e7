//! The error type of dvo360-core.

/// Everything that can go wrong in dvo360-core. Each variant says which input was wrong and how.
///
/// [`Error::Backend`] keeps the backend's own error as its [`std::error::Error::source`]: print the whole
/// chain (for example with anyhow's `{:#}`) to see why a backend failed.
#[derive(Debug, thiserror::Error)]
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
    /// A line of a trajectory text could not be parsed.
    #[error("{input}:{line}: {problem}")]
    TrajectoryParse {
        /// The name of the input as the caller gave it (usually its path).
        input: String,
        /// 1-based line number.
        line: usize,
        /// What was wrong with the line.
        problem: crate::trajectory::ParseProblem,
    },
    /// A trajectory text could not be read from its stream.
    #[error("{input}:{line}: cannot read: {message}")]
    TrajectoryRead {
        /// The name of the input as the caller gave it (usually its path).
        input: String,
        /// 1-based number of the line being read.
        line: usize,
        /// The underlying I/O error.
        message: String,
    },
    /// Trajectory timestamps that must strictly increase do not.
    #[error("{what}: timestamp {index} ({timestamp}) does not come after the previous one")]
    TimestampsNotIncreasing {
        /// Which trajectory.
        what: &'static str,
        /// Position of the offending timestamp.
        index: usize,
        /// Its value (seconds).
        timestamp: f64,
    },
    /// No estimated pose lies close enough in time to a reference pose.
    #[error(
        "no estimated pose lies within {max_dt} s of a reference pose \
         ({reference} reference poses, {estimate} estimated poses)"
    )]
    NoAssociation {
        /// Reference poses.
        reference: usize,
        /// Estimated poses.
        estimate: usize,
        /// The time tolerance used (seconds).
        max_dt: f64,
    },
    /// The associated positions are too few or too close to a line for a Umeyama alignment.
    #[error(
        "cannot align {points} associated positions: they must span at least a plane \
         (covariance rank {rank}, need 2)"
    )]
    DegenerateAlignment {
        /// Number of associated positions.
        points: usize,
        /// Rank of their cross-covariance.
        rank: usize,
    },
    /// Too few associated poses for the relative pose error at the requested frame distance.
    #[error(
        "the relative pose error with delta {delta} frames needs at least {needed} associated poses, found {found}"
    )]
    TooFewPoses {
        /// Frame distance.
        delta: usize,
        /// Associated poses needed.
        needed: usize,
        /// Associated poses available.
        found: usize,
    },
    /// An evaluation option is out of its range.
    #[error("{option} = {value}: expected {expected}")]
    InvalidOption {
        /// Which option.
        option: &'static str,
        /// The value given.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
    /// An image size the renderer cannot produce.
    #[error("image size {width}x{height}: expected {expected}")]
    InvalidImageSize {
        /// Width given, pixels.
        width: usize,
        /// Height given, pixels.
        height: usize,
        /// What is accepted.
        expected: &'static str,
    },
    /// A name that is not one of those accepted.
    #[error("unknown {what} {name:?}: expected one of {expected}")]
    UnknownName {
        /// What the name was for.
        what: &'static str,
        /// The name given.
        name: String,
        /// The accepted names.
        expected: &'static str,
    },
    /// A rendering setting is out of its range.
    #[error("{what} = {value}: expected {expected}")]
    InvalidSetting {
        /// Which setting.
        what: &'static str,
        /// The value given.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
    /// A configuration field has a value it cannot take.
    #[error("configuration field {field} = {value:?}: expected {expected}")]
    InvalidConfig {
        /// The field.
        field: String,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: std::borrow::Cow<'static, str>,
    },
    /// A configuration file is not valid TOML.
    #[error("{input}: not a valid TOML file: {message}")]
    ConfigSyntax {
        /// The name of the file as the caller gave it.
        input: String,
        /// The parser's message.
        message: String,
    },
    /// A pose-graph vertex index that does not exist.
    #[error("pose-graph vertex {index} is out of range (there are {len})")]
    VertexOutOfRange {
        /// The offending index.
        index: usize,
        /// Number of vertices.
        len: usize,
    },
    /// A pose graph without a fixed vertex: Sim(3) pose-graph costs are invariant to a similarity of the
    /// whole graph, so at least one vertex must be held to remove that gauge freedom.
    #[error(
        "pose graph with {vertices} vertices has no fixed vertex: \
         fix at least one to remove the Sim(3) gauge freedom"
    )]
    NoFixedVertex {
        /// Number of vertices.
        vertices: usize,
    },
    /// A pose-graph vertex or edge with a value it cannot take.
    #[error("pose-graph {what} {index}: {value}: expected {expected}")]
    InvalidPoseGraphInput {
        /// Which input: `vertex scale`, `edge information`, `edge kernel width`, `edge to` ...
        what: &'static str,
        /// Position of the vertex or edge.
        index: usize,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// A pluggable backend (the networks, the GPU assembly) failed; its own error is the source.
    #[error("{backend} backend failed")]
    Backend {
        /// Which backend.
        backend: &'static str,
        /// The backend's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

/// Displays an error followed by each of its causes ([`std::error::Error::source`]), joined by `": "`, the
/// way anyhow's `{:#}` does: for front ends that print an error as one line of text.
#[derive(Clone, Copy, Debug)]
pub struct ErrorChain<'a>(pub &'a (dyn std::error::Error + 'static));

impl std::fmt::Display for ErrorChain<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)?;
        let mut cause = self.0.source();
        while let Some(error) = cause {
            write!(f, ": {error}")?;
            cause = error.source();
        }
        Ok(())
    }
}

/// Result with the dvo360-core [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
