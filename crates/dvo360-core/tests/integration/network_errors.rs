//! A network's failure reaches the caller of the tracker whole: [`Error::Backend`] with the network's own error
//! as its source, and that error's causes after it.

use std::error::Error as _;

use dvo360_core::net::{FeatureMaps, FrameRgb, Networks, UpdateInput, UpdateOutput};
use dvo360_core::track::{TrackConfig, Tracker};
use dvo360_core::{Error, ErrorChain};

/// The error of [`FailingNetwork`]: a failure with a cause of its own.
#[derive(Debug, thiserror::Error)]
enum Failure {
    #[error("encoder session lost")]
    Lost(#[source] std::io::Error),
    #[error(transparent)]
    Core(#[from] Error),
}

/// Networks whose encoder always fails.
struct FailingNetwork;

impl Networks for FailingNetwork {
    type Error = Failure;

    fn encode(&mut self, _frame: &FrameRgb<'_>, _out: &mut FeatureMaps) -> Result<(), Failure> {
        Err(Failure::Lost(std::io::Error::other("device unplugged")))
    }

    fn update(&mut self, _input: &UpdateInput<'_>, _out: &mut UpdateOutput) -> Result<(), Failure> {
        Err(Failure::Lost(std::io::Error::other("device unplugged")))
    }
}

#[test]
fn a_failing_network_reaches_the_caller_with_its_cause() {
    let mut tracker = Tracker::new(TrackConfig::default(), FailingNetwork).unwrap();
    // Textured, so that the frame is not skipped as unusable before the networks see it.
    let data: Vec<u8> = (0..64 * 32 * 3).map(|i| (i * 37 % 251) as u8).collect();
    let frame = FrameRgb {
        width: 64,
        height: 32,
        data: &data,
    };
    let err = tracker.push(frame, 0.0).unwrap_err();
    assert!(
        matches!(
            err,
            Error::Backend {
                backend: "networks",
                ..
            }
        ),
        "{err:?}"
    );
    let source = err.source().unwrap();
    assert!(
        matches!(source.downcast_ref::<Failure>(), Some(Failure::Lost(_))),
        "{source:?}"
    );
    assert_eq!(
        ErrorChain(&err).to_string(),
        "networks backend failed: encoder session lost: device unplugged"
    );
}
