//! Integration tests of dvo360-io, built as one binary. Every input is generated here, in fresh folders
//! under the system's temporary directory.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod bad_input;
mod common;
mod images;
mod streaming;
mod video;
