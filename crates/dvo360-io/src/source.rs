//! The frame-source abstraction and opening an input by its kind.

use std::path::Path;

use crate::{Error, Frame, ImageSequence, Result, SourceOptions, VideoSource};

/// Something that yields frames one at a time, decoding each when asked, so memory does not grow with
/// the length of the input.
///
/// After it returns an error or `Ok(None)` a source is exhausted: later calls return `Ok(None)`.
pub trait FrameSource {
    /// The next frame, `Ok(None)` at the end, or what went wrong. Frames delivered before an error stay
    /// valid.
    fn next_frame(&mut self) -> Result<Option<Frame>>;

    /// The input this source reads.
    fn path(&self) -> &Path;

    /// How many frames are still to come, when that is known without decoding (for image sequences
    /// exactly; for videos as the container declares it).
    fn remaining_hint(&self) -> Option<usize>;
}

/// What an input path holds, as [`open`] decides it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum InputKind {
    /// A video file for FFmpeg.
    Video,
    /// A folder of images.
    ImageFolder,
    /// A `.txt` list of images.
    ImageList,
}

impl InputKind {
    /// A folder is an image folder, a file ending in `.txt` (any case) a list, anything else a video.
    pub fn of(path: &Path) -> Result<Self> {
        if !path.exists() {
            return Err(Error::NotFound {
                path: path.to_path_buf(),
            });
        }
        if path.is_dir() {
            return Ok(Self::ImageFolder);
        }
        let is_list = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("txt"));
        Ok(if is_list { Self::ImageList } else { Self::Video })
    }
}

/// Any of the frame sources, as [`open`] returns it.
#[derive(Debug)]
#[non_exhaustive]
pub enum Source {
    /// A video file (boxed: its decoder state is much larger than an image list).
    Video(Box<VideoSource>),
    /// An image folder or list.
    Images(ImageSequence),
}

/// Opens `path` with the source its [`InputKind`] calls for.
pub fn open(path: &Path, options: &SourceOptions) -> Result<Source> {
    options.validate()?;
    Ok(match InputKind::of(path)? {
        InputKind::Video => Source::Video(Box::new(VideoSource::open(path, options)?)),
        InputKind::ImageFolder => Source::Images(ImageSequence::from_dir(path, options)?),
        InputKind::ImageList => Source::Images(ImageSequence::from_list(path, options)?),
    })
}

impl Source {
    /// The kind of input.
    pub fn kind(&self) -> InputKind {
        match self {
            Self::Video(_) => InputKind::Video,
            Self::Images(images) if images.path().is_dir() => InputKind::ImageFolder,
            Self::Images(_) => InputKind::ImageList,
        }
    }
}

impl FrameSource for Source {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        match self {
            Self::Video(video) => video.next_frame(),
            Self::Images(images) => images.next_frame(),
        }
    }

    fn path(&self) -> &Path {
        match self {
            Self::Video(video) => video.path(),
            Self::Images(images) => images.path(),
        }
    }

    fn remaining_hint(&self) -> Option<usize> {
        match self {
            Self::Video(video) => video.remaining_hint(),
            Self::Images(images) => images.remaining_hint(),
        }
    }
}

impl Iterator for Source {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_frame().transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn is_send<T: Send>() {}

    #[test]
    fn frames_and_image_sequences_can_cross_threads() {
        is_send::<Frame>();
        is_send::<ImageSequence>();
        is_send::<Error>();
    }
}
