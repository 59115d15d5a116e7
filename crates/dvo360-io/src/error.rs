//! The error type of dvo360-io.

use std::path::PathBuf;

/// Everything that can go wrong while reading or writing frames. Each variant names the input and says
/// what was expected of it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The input path does not exist.
    #[error("{path}: no such file or directory (expected a video file, an image folder or a .txt list)", path = .path.display())]
    NotFound {
        /// The path given.
        path: PathBuf,
    },
    /// A folder could not be listed, or a list file could not be read.
    #[error("{path}: cannot read it: {source}", path = .path.display())]
    Read {
        /// The folder or list.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// A folder holds no image the source can read.
    #[error("{dir}: no images in this folder (expected files ending in .png, .jpg or .jpeg)", dir = .dir.display())]
    NoImages {
        /// The folder.
        dir: PathBuf,
    },
    /// A line of a frame list cannot be parsed.
    #[error("{list}:{line}: {expected}, found `{found}`", list = .list.display())]
    ListSyntax {
        /// The list file.
        list: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What the line should hold.
        expected: &'static str,
        /// The offending text.
        found: String,
    },
    /// A frame list names an image that does not exist.
    #[error("{list}:{line}: the listed image {path} does not exist", list = .list.display(), path = .path.display())]
    ListedFileMissing {
        /// The list file.
        list: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The missing image, resolved against the list's folder.
        path: PathBuf,
    },
    /// An image file cannot be opened or decoded.
    #[error("{path}: cannot decode the image (expected a PNG or JPEG file): {source}", path = .path.display())]
    Image {
        /// The image.
        path: PathBuf,
        /// What the decoder said.
        source: image::ImageError,
    },
    /// An image holds something other than 8-bit RGB or RGBA (grayscale, 16-bit or floating-point samples)
    /// and conversion was not allowed ([`crate::SourceOptions::convert_images`]).
    #[error("{path}: the image is {found} (expected 8-bit RGB or RGBA; allow converting other images to 8-bit RGB explicitly)", path = .path.display())]
    PixelFormat {
        /// The image.
        path: PathBuf,
        /// What it holds, e.g. `16-bit grayscale`.
        found: &'static str,
    },
    /// FFmpeg cannot open the file as a container it knows.
    #[error("{path}: not a video FFmpeg can read: {source}", path = .path.display())]
    NotVideo {
        /// The file.
        path: PathBuf,
        /// What FFmpeg said.
        source: ffmpeg_next::Error,
    },
    /// The container holds no video stream, or none FFmpeg can decode.
    #[error("{path}: no decodable video stream (expected a file with a video track holding frames)", path = .path.display())]
    NoVideoStream {
        /// The file.
        path: PathBuf,
    },
    /// The decoder failed on a frame.
    #[error("{path}: decoding failed after {frames} frames: {source}", path = .path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// Frames decoded before the failure.
        frames: usize,
        /// What FFmpeg said.
        source: ffmpeg_next::Error,
    },
    /// The video ends in the middle of its data: the file was cut short or is damaged. Every frame before
    /// the damage has been delivered.
    #[error("{path}: the video is truncated or damaged after {frames} decoded frames (expected its data to continue to the end of the stream)", path = .path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Frames decoded before the damage.
        frames: usize,
    },
    /// An input yields no frame at all (after `skip` and `stride`).
    #[error("{path}: no frames (expected at least one after skipping {skip})", path = .path.display())]
    NoFrames {
        /// The input.
        path: PathBuf,
        /// Frames skipped at the start.
        skip: usize,
    },
    /// A frame is too small to keep anything after cropping to multiples of 16.
    #[error("{path}: frame {index} is {width}×{height} after resizing (expected at least 16×16)", path = .path.display())]
    TooSmall {
        /// The input.
        path: PathBuf,
        /// Position of the frame in the input.
        index: usize,
        /// Width after resizing.
        width: usize,
        /// Height after resizing.
        height: usize,
    },
    /// A frame is not equirectangular 2:1 after resizing and cropping.
    #[error("{path}: frame {index} is {width}×{height} after resizing and cropping to multiples of 16 (expected 2:1 equirectangular, width = 2 × height; allow other aspects explicitly)", path = .path.display())]
    Aspect {
        /// The input.
        path: PathBuf,
        /// Position of the frame in the input.
        index: usize,
        /// Width delivered.
        width: usize,
        /// Height delivered.
        height: usize,
    },
    /// A frame's size differs from the first frame's.
    #[error("{path}: frame {index} is {found_width}×{found_height} (expected {expected_width}×{expected_height} like the first frame)", path = .path.display())]
    SizeChanged {
        /// The input, or the image that differs.
        path: PathBuf,
        /// Position of the frame in the input.
        index: usize,
        /// Width of the first frame.
        expected_width: usize,
        /// Height of the first frame.
        expected_height: usize,
        /// Width of this frame.
        found_width: usize,
        /// Height of this frame.
        found_height: usize,
    },
    /// An option has a value outside its domain.
    #[error("invalid {option} `{value}`: expected {expected}")]
    InvalidOption {
        /// Which option.
        option: &'static str,
        /// The value given.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
    /// The output video cannot be created, or FFmpeg failed while encoding or finishing it.
    #[error("{path}: cannot {stage} the video: {source}", path = .path.display())]
    Encode {
        /// The output file.
        path: PathBuf,
        /// What was being done: `create`, `encode a frame of`, `finish`.
        stage: &'static str,
        /// What FFmpeg said.
        source: ffmpeg_next::Error,
    },
    /// No container format matches the output file's name.
    #[error("{path}: no video container matches this file name (expected an extension FFmpeg writes, such as .mp4, .mkv or .avi)", path = .path.display())]
    NoMuxer {
        /// The output file.
        path: PathBuf,
    },
    /// This FFmpeg has no encoder for the requested codec.
    #[error("{path}: this FFmpeg has no {codec} encoder", path = .path.display())]
    NoEncoder {
        /// The output file.
        path: PathBuf,
        /// The codec asked for.
        codec: &'static str,
    },
    /// A frame handed to the writer does not match the video's size.
    #[error("{path}: frame {index} holds {found} bytes (expected {expected}: {width}×{height} RGB)", path = .path.display())]
    FrameSize {
        /// The output file.
        path: PathBuf,
        /// Position of the frame in the output.
        index: usize,
        /// Bytes required.
        expected: usize,
        /// Bytes given.
        found: usize,
        /// Video width.
        width: usize,
        /// Video height.
        height: usize,
    },
}

/// Result with the dvo360-io [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
