//! How a source shapes its frames: working size, aspect check, frame selection, fallback frame rate,
//! which images are accepted.

use std::fmt;
use std::str::FromStr;

use crate::{Error, Result};

/// The size frames are resized to before they are cropped to multiples of 16.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum WorkingSize {
    /// What the reference does: videos are halved, image sequences keep their size.
    #[default]
    Reference,
    /// Keep the decoded size.
    Native,
    /// Multiply both sides by this factor, rounding to the nearest pixel (as OpenCV's `fx`/`fy` do).
    Scale(f64),
    /// Resize to exactly this size, whatever the input's aspect.
    Exact(Size),
    /// The reference's size, shrunk by one factor for both sides to fit within this size (never enlarged):
    /// what `dvo360 track` does by default, with [`DEFAULT_MAX_SIZE`].
    Capped(Size),
}

/// The largest working size `dvo360 track` and `dvo360_rs.track` use unless told otherwise: the speed and
/// accuracy of the default model are measured up to it (benches/README.md), and larger inputs mostly cost time.
pub const DEFAULT_MAX_SIZE: Size = Size::new(1024, 512);

impl WorkingSize {
    /// The working size a front end's options name: `exact` (`--size`) wins; else the reference's size capped
    /// at `max` (`--max-size`), or uncapped without one.
    #[must_use]
    pub fn choose(exact: Option<Size>, max: Option<Size>) -> Self {
        match (exact, max) {
            (Some(size), _) => Self::Exact(size),
            (None, Some(max)) => Self::Capped(max),
            (None, None) => Self::Reference,
        }
    }
}

/// A width and a height in pixels, written `WxH` (`1920x960`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Size {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

impl Size {
    /// A size of `width × height`.
    pub const fn new(width: usize, height: usize) -> Self {
        Self { width, height }
    }
}

impl fmt::Display for Size {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

impl FromStr for Size {
    type Err = Error;

    fn from_str(text: &str) -> Result<Self> {
        let invalid = || Error::InvalidOption {
            option: "size",
            value: text.to_owned(),
            expected: "WIDTHxHEIGHT with both at least 1, e.g. 1920x960",
        };
        let (w, h) = text.trim().split_once(['x', 'X', '×']).ok_or_else(invalid)?;
        let width: usize = w.trim().parse().map_err(|_| invalid())?;
        let height: usize = h.trim().parse().map_err(|_| invalid())?;
        if width == 0 || height == 0 {
            return Err(invalid());
        }
        Ok(Self { width, height })
    }
}

/// Options shared by every frame source.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceOptions {
    /// Size to resize to before cropping to multiples of 16.
    pub size: WorkingSize,
    /// Accept frames that are not 2:1 after resizing and cropping.
    pub allow_aspect: bool,
    /// Frames dropped at the start of the input.
    pub skip: usize,
    /// Deliver every `stride`-th frame after `skip` (at least 1).
    pub stride: usize,
    /// Frame rate for timestamps `index / fps` where the input has none: image folders, lists without a
    /// timestamp column, videos without presentation times.
    pub fps: f64,
    /// Convert images that are not 8-bit RGB or RGBA (grayscale, 16-bit) to 8-bit RGB: gray is copied to
    /// the three channels, 16-bit samples are scaled to 8 bits with rounding. When off (the default), such
    /// an image is an [`Error::PixelFormat`].
    pub convert_images: bool,
}

impl Default for SourceOptions {
    fn default() -> Self {
        Self {
            size: WorkingSize::Reference,
            allow_aspect: false,
            skip: 0,
            stride: 1,
            fps: 30.0,
            convert_images: false,
        }
    }
}

impl SourceOptions {
    /// Checks every value against its domain.
    pub fn validate(&self) -> Result<()> {
        if self.stride == 0 {
            return Err(Error::InvalidOption {
                option: "stride",
                value: self.stride.to_string(),
                expected: "at least 1",
            });
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(Error::InvalidOption {
                option: "fps",
                value: self.fps.to_string(),
                expected: "a finite frame rate above 0",
            });
        }
        match self.size {
            WorkingSize::Scale(s) if !(s.is_finite() && s > 0.0) => Err(Error::InvalidOption {
                option: "scale",
                value: s.to_string(),
                expected: "a finite factor above 0",
            }),
            WorkingSize::Exact(size) if size.width == 0 || size.height == 0 => Err(Error::InvalidOption {
                option: "size",
                value: size.to_string(),
                expected: "WIDTHxHEIGHT with both at least 1",
            }),
            _ => Ok(()),
        }
    }

    /// Whether the frame at position `index` of the input is delivered.
    pub fn selects(&self, index: usize) -> bool {
        index >= self.skip && (index - self.skip).is_multiple_of(self.stride.max(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_and_print() {
        let size: Size = "1920x960".parse().unwrap();
        assert_eq!(size, Size::new(1920, 960));
        assert_eq!(size.to_string(), "1920x960");
        assert_eq!(" 64X32 ".parse::<Size>().unwrap(), Size::new(64, 32));
        for bad in ["", "1920", "0x10", "10x0", "axb", "-4x2", "4x2x1"] {
            let err = bad.parse::<Size>().unwrap_err();
            assert!(
                matches!(err, Error::InvalidOption { option: "size", .. }),
                "{bad}: {err}"
            );
        }
    }

    #[test]
    fn skip_and_stride_select_like_a_slice() {
        let opts = SourceOptions {
            skip: 2,
            stride: 3,
            ..SourceOptions::default()
        };
        let picked: Vec<usize> = (0..12).filter(|&i| opts.selects(i)).collect();
        assert_eq!(picked, (0..12).skip(2).step_by(3).collect::<Vec<_>>());
    }

    #[test]
    fn out_of_domain_options_are_rejected() {
        let base = SourceOptions::default();
        assert!(base.validate().is_ok());
        for bad in [
            SourceOptions {
                stride: 0,
                ..base.clone()
            },
            SourceOptions {
                fps: 0.0,
                ..base.clone()
            },
            SourceOptions {
                fps: f64::NAN,
                ..base.clone()
            },
            SourceOptions {
                size: WorkingSize::Scale(-1.0),
                ..base.clone()
            },
            SourceOptions {
                size: WorkingSize::Exact(Size::new(0, 4)),
                ..base.clone()
            },
        ] {
            assert!(
                matches!(bad.validate(), Err(Error::InvalidOption { .. })),
                "{bad:?}"
            );
        }
    }
}
