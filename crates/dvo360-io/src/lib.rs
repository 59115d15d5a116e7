//! # dvo360-io
//!
//! Frames for dvo360: equirectangular video files, image folders and image lists read one frame at a
//! time, shaped the way the reference (360DVO) shapes them, and an MP4 writer for synthetic sequences.
//!
//! - [`open`] picks the source for a path: a folder → [`ImageSequence::from_dir`] (natural order), a
//!   `.txt` file → [`ImageSequence::from_list`], anything else → [`VideoSource`] (whatever FFmpeg decodes).
//! - Every source implements [`FrameSource`] and `Iterator<Item = Result<Frame>>`, decoding on demand.
//! - Each picture becomes 8-bit RGB, resized to the [`WorkingSize`] (by default the reference's: videos
//!   halved, images kept), cropped to the top-left multiples of 16, and checked to be 2:1 unless
//!   [`SourceOptions::allow_aspect`]. Shrinking averages exact pixel areas (OpenCV's `INTER_AREA`, which
//!   the reference uses); enlarging is bilinear.
//! - Images must hold 8-bit RGB or RGBA (alpha is dropped); grayscale and 16-bit images are an
//!   [`Error::PixelFormat`] naming the file and what it holds, unless [`SourceOptions::convert_images`]
//!   converts them (gray replicated, 16-bit scaled). Videos are converted by FFmpeg whatever their format.
//! - [`SourceOptions::skip`] and [`SourceOptions::stride`] select frames like the reference's
//!   `[skip::stride]`; [`Frame::index`] keeps each frame's position in the input.
//! - [`VideoWriter`] encodes RGB frames to H.264 (libx264) or MPEG-4 part 2, yuv420p.
//!
//! Frames are RGB, HWC, `u8`. The reference network reads BGR: swapping channels is the consumer's job.

#![deny(missing_docs)]

mod error;
mod ffmpeg;
mod frame;
mod images;
mod list;
mod natural;
mod options;
mod read_ahead;
mod resample;
mod shape;
mod source;
mod video;
mod writer;

pub use error::{Error, Result};
pub use frame::Frame;
pub use images::{IMAGE_EXTENSIONS, ImageSequence};
pub use natural::natural_cmp;
pub use options::{DEFAULT_MAX_SIZE, Size, SourceOptions, WorkingSize};
pub use read_ahead::ReadAhead;
pub use resample::crop_to_16;
pub use shape::{delivered_size, working_size};
pub use source::{FrameSource, InputKind, Source, open};
pub use video::VideoSource;
pub use writer::{VideoCodec, VideoWriter};
