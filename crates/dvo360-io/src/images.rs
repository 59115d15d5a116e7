//! Image sequences: a folder of images or a frame list, decoded one image at a time.
//!
//! Images must hold 8-bit RGB or RGBA; alpha is dropped (not composited). Anything else (grayscale,
//! 16-bit or floating-point samples) is an [`Error::PixelFormat`] naming the file and what it holds, unless
//! [`SourceOptions::convert_images`] is set: then gray is copied to the three channels and 16-bit samples
//! are scaled to 8 bits with rounding.

use std::path::{Path, PathBuf};

use crate::list::{Entry, read_list};
use crate::natural::natural_cmp;
use crate::shape::{Origin, Shaper};
use crate::{Error, Frame, FrameSource, Result, Size, SourceOptions};

/// File endings read from image folders, compared without case.
pub const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// Frames from still images, decoded when asked for.
#[derive(Debug)]
pub struct ImageSequence {
    origin: PathBuf,
    entries: Vec<Entry>,
    fps: f64,
    stride: usize,
    next: usize,
    shaper: Shaper,
    convert: bool,
    failed: bool,
}

impl ImageSequence {
    /// The images of folder `dir` in natural order (`frame2.png` before `frame10.png`): files ending in
    /// `.png`, `.jpg` or `.jpeg`, except hidden ones (names starting with `.`) and names that are
    /// not UTF-8. Timestamps are `index / fps`.
    pub fn from_dir(dir: &Path, options: &SourceOptions) -> Result<Self> {
        options.validate()?;
        let read_error = |source| Error::Read {
            path: dir.to_path_buf(),
            source,
        };
        let mut named = Vec::new();
        for item in std::fs::read_dir(dir).map_err(read_error)? {
            let path = item.map_err(read_error)?.path();
            let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
                continue;
            };
            if name.starts_with('.') || !is_image_name(name) || !path.is_file() {
                continue;
            }
            named.push((name.to_owned(), path));
        }
        if named.is_empty() {
            return Err(Error::NoImages {
                dir: dir.to_path_buf(),
            });
        }
        named.sort_by(|a, b| natural_cmp(&a.0, &b.0));
        let entries = named
            .into_iter()
            .map(|(_, path)| Entry {
                path,
                timestamp: None,
            })
            .collect();
        Self::new(dir, entries, options)
    }

    /// The images named by the list file `list`, in its order. Every listed image must exist.
    ///
    /// ```text
    /// # comment lines start with '#'; blank lines are ignored
    /// images/000001.png            # relative to the list's folder; time index / fps
    /// /data/run1/000002.png 0.0333 # or absolute; a second column is the time in seconds
    /// ```
    ///
    /// Columns are separated by whitespace (so paths cannot hold spaces), a column starting with `#`
    /// starts a comment, and either every entry has a timestamp or none has.
    pub fn from_list(list: &Path, options: &SourceOptions) -> Result<Self> {
        options.validate()?;
        let entries = read_list(list)?;
        Self::new(list, entries, options)
    }

    fn new(origin: &Path, entries: Vec<Entry>, options: &SourceOptions) -> Result<Self> {
        if options.skip >= entries.len() {
            return Err(Error::NoFrames {
                path: origin.to_path_buf(),
                skip: options.skip,
            });
        }
        Ok(Self {
            origin: origin.to_path_buf(),
            entries,
            fps: options.fps,
            stride: options.stride,
            next: options.skip,
            shaper: Shaper::new(options, Origin::Images),
            convert: options.convert_images,
            failed: false,
        })
    }

    /// Paths of the images still to be delivered, in order.
    pub fn paths(&self) -> impl Iterator<Item = &Path> {
        self.entries
            .iter()
            .skip(self.next)
            .step_by(self.stride)
            .map(|e| e.path.as_path())
    }
}

fn is_image_name(name: &str) -> bool {
    name.rsplit_once('.').is_some_and(|(_, ext)| {
        IMAGE_EXTENSIONS
            .iter()
            .any(|known| ext.eq_ignore_ascii_case(known))
    })
}

/// Decodes one image to tightly packed 8-bit RGB. Only 8-bit RGB and RGBA are accepted unless `convert`.
pub(crate) fn decode_rgb8(path: &Path, convert: bool) -> Result<(Vec<u8>, Size)> {
    let image_error = |source| Error::Image {
        path: path.to_path_buf(),
        source,
    };
    let decoded = image::ImageReader::open(path)
        .map_err(|e| image_error(image::ImageError::IoError(e)))?
        .with_guessed_format()
        .map_err(|e| image_error(image::ImageError::IoError(e)))?
        .decode()
        .map_err(image_error)?;
    if !convert && let Some(found) = unaccepted(decoded.color()) {
        return Err(Error::PixelFormat {
            path: path.to_path_buf(),
            found,
        });
    }
    let rgb = decoded.into_rgb8();
    let size = Size::new(rgb.width() as usize, rgb.height() as usize);
    Ok((rgb.into_raw(), size))
}

/// What an image of this colour type holds, in words, if it is not 8-bit RGB or RGBA.
fn unaccepted(color: image::ColorType) -> Option<&'static str> {
    use image::ColorType;
    match color {
        ColorType::Rgb8 | ColorType::Rgba8 => None,
        ColorType::L8 => Some("8-bit grayscale"),
        ColorType::La8 => Some("8-bit grayscale with alpha"),
        ColorType::L16 => Some("16-bit grayscale"),
        ColorType::La16 => Some("16-bit grayscale with alpha"),
        ColorType::Rgb16 => Some("16-bit RGB"),
        ColorType::Rgba16 => Some("16-bit RGBA"),
        ColorType::Rgb32F => Some("32-bit floating-point RGB"),
        ColorType::Rgba32F => Some("32-bit floating-point RGBA"),
        _ => Some("in a pixel format other than 8-bit RGB"),
    }
}

impl FrameSource for ImageSequence {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        if self.failed {
            return Ok(None);
        }
        let index = self.next;
        let Some(entry) = self.entries.get(index) else {
            return Ok(None);
        };
        self.next = index.saturating_add(self.stride);
        let shaped = decode_rgb8(&entry.path, self.convert)
            .and_then(|(rgb, native)| self.shaper.shape(&entry.path, index, rgb, native));
        let (rgb, size) = match shaped {
            Ok(shaped) => shaped,
            Err(err) => {
                self.failed = true;
                return Err(err);
            }
        };
        Ok(Some(Frame {
            index,
            timestamp_secs: entry.timestamp.unwrap_or(index as f64 / self.fps),
            width: size.width,
            height: size.height,
            rgb,
        }))
    }

    fn path(&self) -> &Path {
        &self.origin
    }

    fn remaining_hint(&self) -> Option<usize> {
        if self.failed {
            return Some(0);
        }
        let left = self.entries.len().saturating_sub(self.next);
        Some(left.div_ceil(self.stride))
    }
}

impl Iterator for ImageSequence {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_frame().transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_names_are_recognised_without_case() {
        for name in ["a.png", "b.JPG", "c.Jpeg", "x.y.png"] {
            assert!(is_image_name(name), "{name}");
        }
        for name in ["a.txt", "png", "b.pngx", "c.tif"] {
            assert!(!is_image_name(name), "{name}");
        }
    }

    #[test]
    fn only_8_bit_rgb_and_rgba_are_accepted_as_they_are() {
        use image::ColorType;
        assert_eq!(unaccepted(ColorType::Rgb8), None);
        assert_eq!(unaccepted(ColorType::Rgba8), None);
        for (color, words) in [
            (ColorType::L8, "8-bit grayscale"),
            (ColorType::La8, "8-bit grayscale with alpha"),
            (ColorType::L16, "16-bit grayscale"),
            (ColorType::La16, "16-bit grayscale with alpha"),
            (ColorType::Rgb16, "16-bit RGB"),
            (ColorType::Rgba16, "16-bit RGBA"),
            (ColorType::Rgb32F, "32-bit floating-point RGB"),
            (ColorType::Rgba32F, "32-bit floating-point RGBA"),
        ] {
            assert_eq!(unaccepted(color), Some(words), "{color:?}");
        }
    }
}
