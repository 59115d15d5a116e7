//! Turning a decoded picture into a delivered frame: working size, crop to multiples of 16, aspect check,
//! constant size.

use std::path::Path;

use crate::resample::{crop_to_16, resize_and_crop};
use crate::{Error, Result, Size, SourceOptions, WorkingSize};

/// Which kind of input a picture came from; the reference resizes videos but not image sequences.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Origin {
    Video,
    Images,
}

/// The size a `native` picture is resized to before cropping.
pub fn working_size(native: Size, size: WorkingSize, from_video: bool) -> Size {
    let scaled = |s: f64| {
        Size::new(
            (native.width as f64 * s).round() as usize,
            (native.height as f64 * s).round() as usize,
        )
    };
    match size {
        WorkingSize::Reference if from_video => scaled(0.5),
        WorkingSize::Reference | WorkingSize::Native => native,
        WorkingSize::Scale(s) => scaled(s),
        WorkingSize::Exact(exact) => exact,
        WorkingSize::Capped(max) => {
            let base = working_size(native, WorkingSize::Reference, from_video);
            let fit = (max.width as f64 / base.width.max(1) as f64)
                .min(max.height as f64 / base.height.max(1) as f64);
            if fit < 1.0 {
                Size::new(
                    (base.width as f64 * fit).round() as usize,
                    (base.height as f64 * fit).round() as usize,
                )
            } else {
                base
            }
        }
    }
}

/// The size of the frames delivered for `native` pictures: [`working_size`], then cropped to multiples of
/// 16.
pub fn delivered_size(native: Size, size: WorkingSize, from_video: bool) -> Size {
    crop_to_16(working_size(native, size, from_video))
}

/// Shapes every picture of one source and remembers the first frame's size.
#[derive(Debug)]
pub(crate) struct Shaper {
    size: WorkingSize,
    allow_aspect: bool,
    origin: Origin,
    first: Option<Size>,
}

impl Shaper {
    pub(crate) fn new(options: &SourceOptions, origin: Origin) -> Self {
        Self {
            size: options.size,
            allow_aspect: options.allow_aspect,
            origin,
            first: None,
        }
    }

    /// Resizes and crops `rgb` (`native`, tightly packed) of the picture at `index`, read from `path`.
    pub(crate) fn shape(
        &mut self,
        path: &Path,
        index: usize,
        rgb: Vec<u8>,
        native: Size,
    ) -> Result<(Vec<u8>, Size)> {
        let working = working_size(native, self.size, self.origin == Origin::Video);
        let kept = crop_to_16(working);
        if kept.width == 0 || kept.height == 0 {
            return Err(Error::TooSmall {
                path: path.to_path_buf(),
                index,
                width: working.width,
                height: working.height,
            });
        }
        if !self.allow_aspect && kept.width != 2 * kept.height {
            return Err(Error::Aspect {
                path: path.to_path_buf(),
                index,
                width: kept.width,
                height: kept.height,
            });
        }
        match self.first {
            Some(first) if first != kept => {
                return Err(Error::SizeChanged {
                    path: path.to_path_buf(),
                    index,
                    expected_width: first.width,
                    expected_height: first.height,
                    found_width: kept.width,
                    found_height: kept.height,
                });
            }
            Some(_) => {}
            None => self.first = Some(kept),
        }
        let out = if working == native && kept == native {
            rgb
        } else {
            resize_and_crop(&rgb, native, working, kept)
        };
        Ok((out, kept))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_halves_videos_only() {
        let native = Size::new(3840, 1920);
        assert_eq!(
            working_size(native, WorkingSize::Reference, true),
            Size::new(1920, 960)
        );
        assert_eq!(working_size(native, WorkingSize::Reference, false), native);
        assert_eq!(working_size(native, WorkingSize::Native, true), native);
        assert_eq!(
            working_size(Size::new(1001, 500), WorkingSize::Scale(0.5), false),
            Size::new(501, 250)
        );
        assert_eq!(
            delivered_size(Size::new(500, 250), WorkingSize::Native, false),
            Size::new(496, 240)
        );
        assert_eq!(
            delivered_size(native, WorkingSize::Exact(Size::new(256, 128)), true),
            Size::new(256, 128)
        );
    }

    #[test]
    fn a_cap_shrinks_large_inputs_to_fit_and_keeps_small_ones() {
        let cap = WorkingSize::Capped(crate::DEFAULT_MAX_SIZE);
        // A 5.7K camera's video: halved to 2880x1440, then shrunk to 1024x512.
        assert_eq!(
            working_size(Size::new(5760, 2880), cap, true),
            Size::new(1024, 512)
        );
        assert_eq!(
            working_size(Size::new(3840, 1920), cap, false),
            Size::new(1024, 512)
        );
        // Within the cap: the reference's size.
        assert_eq!(working_size(Size::new(1920, 960), cap, true), Size::new(960, 480));
        assert_eq!(working_size(Size::new(512, 256), cap, false), Size::new(512, 256));
        // Another aspect fits by its larger side, one factor for both.
        assert_eq!(
            working_size(
                Size::new(3000, 1000),
                WorkingSize::Capped(Size::new(1024, 512)),
                false
            ),
            Size::new(1024, 341)
        );
        assert_eq!(
            delivered_size(
                Size::new(3000, 1000),
                WorkingSize::Capped(Size::new(1024, 512)),
                false
            ),
            Size::new(1024, 336)
        );
        assert_eq!(WorkingSize::choose(None, None), WorkingSize::Reference);
        assert_eq!(
            WorkingSize::choose(Some(Size::new(64, 32)), Some(crate::DEFAULT_MAX_SIZE)),
            WorkingSize::Exact(Size::new(64, 32))
        );
        assert_eq!(WorkingSize::choose(None, Some(crate::DEFAULT_MAX_SIZE)), cap);
    }

    #[test]
    fn shaping_checks_aspect_size_and_constancy() {
        let path = Path::new("input");
        let strict = SourceOptions {
            size: WorkingSize::Native,
            ..SourceOptions::default()
        };
        let mut shaper = Shaper::new(&strict, Origin::Images);
        let err = shaper
            .shape(path, 0, vec![0; 500 * 250 * 3], Size::new(500, 250))
            .unwrap_err();
        assert!(
            matches!(
                err,
                Error::Aspect {
                    width: 496,
                    height: 240,
                    ..
                }
            ),
            "{err}"
        );

        let lenient = SourceOptions {
            allow_aspect: true,
            ..strict.clone()
        };
        let mut shaper = Shaper::new(&lenient, Origin::Images);
        let (rgb, size) = shaper
            .shape(path, 0, vec![9; 500 * 250 * 3], Size::new(500, 250))
            .unwrap();
        assert_eq!(size, Size::new(496, 240));
        assert_eq!(rgb.len(), 496 * 240 * 3);
        let err = shaper
            .shape(path, 1, vec![9; 64 * 32 * 3], Size::new(64, 32))
            .unwrap_err();
        assert!(matches!(err, Error::SizeChanged { index: 1, .. }), "{err}");

        let mut shaper = Shaper::new(&lenient, Origin::Images);
        let err = shaper
            .shape(path, 3, vec![0; 40 * 10 * 3], Size::new(40, 10))
            .unwrap_err();
        assert!(matches!(err, Error::TooSmall { index: 3, .. }), "{err}");
    }
}
