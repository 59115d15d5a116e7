//! Image folders and lists: order, timestamps, accepted pixel formats and opt-in conversion to RGB, resizing
//! and cropping.

use dvo360_io::{Error, FrameSource, ImageSequence, InputKind, Size, SourceOptions, WorkingSize, open};

use crate::common::{H, TempDir, W, collect, pattern, read_code, write_png};

#[test]
fn folders_are_read_in_natural_order_with_index_over_fps_times() {
    let dir = TempDir::new("natural");
    // Written out of order, unpadded, mixed case, plus files that are not frames.
    for n in [10, 2, 0, 1, 11, 3] {
        write_png(&dir.join(&format!("frame{n}.png")), n, W, H);
    }
    std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
    std::fs::write(dir.join(".hidden.png"), "not an image").unwrap();
    std::fs::create_dir(dir.join("sub.png")).unwrap();

    let options = SourceOptions {
        fps: 20.0,
        ..SourceOptions::default()
    };
    let source = open(dir.path(), &options).unwrap();
    assert_eq!(source.kind(), InputKind::ImageFolder);
    assert_eq!(source.remaining_hint(), Some(6));
    let frames = collect(source);
    let codes: Vec<usize> = frames.iter().map(|f| read_code(&f.rgb, W)).collect();
    assert_eq!(codes, [0, 1, 2, 3, 10, 11]);
    for (i, frame) in frames.iter().enumerate() {
        assert_eq!(frame.index, i);
        assert!((frame.timestamp_secs - i as f64 / 20.0).abs() < 1e-12);
        assert_eq!((frame.width, frame.height), (W, H));
        // PNG is lossless and nothing was resized: the frame is the pattern, exactly.
        assert_eq!(frame.rgb, pattern(codes[i], W, H));
    }
}

#[test]
fn the_default_frame_rate_is_30_and_skip_stride_select_like_a_slice() {
    let dir = TempDir::new("stride");
    for n in 0..10 {
        write_png(&dir.join(&format!("{n:04}.PNG")), n, W, H);
    }
    let options = SourceOptions {
        skip: 1,
        stride: 4,
        ..SourceOptions::default()
    };
    let images = ImageSequence::from_dir(dir.path(), &options).unwrap();
    assert_eq!(images.paths().count(), 3);
    let frames = collect(images);
    let indices: Vec<usize> = frames.iter().map(|f| f.index).collect();
    assert_eq!(indices, [1, 5, 9]);
    for frame in &frames {
        assert_eq!(read_code(&frame.rgb, W), frame.index);
        assert!((frame.timestamp_secs - frame.index as f64 / 30.0).abs() < 1e-12);
    }
}

#[test]
fn lists_resolve_paths_against_their_folder_and_read_timestamps() {
    let dir = TempDir::new("list");
    std::fs::create_dir(dir.join("img")).unwrap();
    for n in 0..3 {
        write_png(&dir.join(&format!("img/{n}.png")), n, W, H);
    }
    let absolute = dir.join("img/0.png");
    let list = dir.join("frames.txt");
    std::fs::write(
        &list,
        format!(
            "# frame list\n\nimg/2.png 0.5\n  img/1.png\t0.75   # trailing comment\n{} 1.25\n",
            absolute.display()
        ),
    )
    .unwrap();
    let source = open(&list, &SourceOptions::default()).unwrap();
    assert_eq!(source.kind(), InputKind::ImageList);
    let frames = collect(source);
    let got: Vec<(usize, usize, f64)> = frames
        .iter()
        .map(|f| (f.index, read_code(&f.rgb, W), f.timestamp_secs))
        .collect();
    assert_eq!(got, [(0, 2, 0.5), (1, 1, 0.75), (2, 0, 1.25)]);

    let untimed = dir.join("untimed.TXT");
    std::fs::write(&untimed, "img/0.png\nimg/1.png\n").unwrap();
    let frames = collect(open(&untimed, &SourceOptions::default()).unwrap());
    assert!((frames[1].timestamp_secs - 1.0 / 30.0).abs() < 1e-12);
}

/// Writes the images of `gray_and_16_bit_images_*`: 8-bit gray PNG, 16-bit RGB PNG, 16-bit gray PNG, 8-bit
/// RGBA PNG and 8-bit gray JPEG, named 0 to 4 in that order.
fn write_mixed_formats(dir: &TempDir) {
    let gray = image::GrayImage::from_fn(W as u32, H as u32, |x, _| image::Luma([x as u8]));
    gray.save(dir.join("0.png")).unwrap();
    let deep = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(W as u32, H as u32, |x, y| {
        image::Rgb([(x * 257) as u16, 65535, (y * 257) as u16])
    });
    deep.save(dir.join("1.png")).unwrap();
    let deep_gray = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(W as u32, H as u32, |x, _| {
        image::Luma([(x * 257 + 100).min(65535) as u16])
    });
    deep_gray.save(dir.join("2.png")).unwrap();
    let alpha = image::RgbaImage::from_pixel(W as u32, H as u32, image::Rgba([10, 20, 30, 0]));
    alpha.save(dir.join("3.png")).unwrap();
    let gray_jpeg = image::GrayImage::from_pixel(W as u32, H as u32, image::Luma([128]));
    gray_jpeg.save(dir.join("4.jpg")).unwrap();
}

#[test]
fn gray_and_16_bit_images_are_rejected_by_default_naming_the_file_and_its_format() {
    let dir = TempDir::new("reject");
    write_mixed_formats(&dir);
    for (name, found) in [
        ("0.png", "8-bit grayscale"),
        ("1.png", "16-bit RGB"),
        ("2.png", "16-bit grayscale"),
        ("4.jpg", "8-bit grayscale"),
    ] {
        let path = dir.join(name);
        let list = dir.join(&format!("{name}.txt"));
        std::fs::write(&list, format!("{}\n", path.display())).unwrap();
        let err = collect_err(&list, &SourceOptions::default());
        assert!(
            matches!(&err, Error::PixelFormat { path: p, found: f } if *p == path && *f == found),
            "{name}: {err}"
        );
        let text = err.to_string();
        for needle in [&path.display().to_string(), found, "expected 8-bit RGB or RGBA"] {
            assert!(text.contains(needle), "{name}: `{text}` lacks `{needle}`");
        }
    }
    // In a folder the first image, 0.png, stops the sequence; nothing after it is delivered.
    let mut folder = open(dir.path(), &SourceOptions::default()).unwrap();
    assert!(matches!(folder.next(), Some(Err(Error::PixelFormat { .. }))));
    assert!(folder.next().is_none());
}

#[test]
fn gray_and_16_bit_images_become_8_bit_rgb_when_conversion_is_allowed() {
    let dir = TempDir::new("convert");
    write_mixed_formats(&dir);
    let convert = SourceOptions {
        convert_images: true,
        ..SourceOptions::default()
    };
    let frames = collect(open(dir.path(), &convert).unwrap());
    assert_eq!(frames.len(), 5);
    for frame in &frames {
        assert_eq!(frame.rgb.len(), W * H * 3);
    }
    assert_eq!(frames[0].pixel(77, 5), Some([77, 77, 77]));
    // 16-bit samples scale to 8 bits with rounding: v·257 → v, v·257 + 100 → v.
    assert_eq!(frames[1].pixel(200, 100), Some([200, 255, 100]));
    assert_eq!(frames[2].pixel(200, 100), Some([200, 200, 200]));
    assert_eq!(frames[3].pixel(3, 3), Some([10, 20, 30]));
    // JPEG is lossy: within 2 levels of the encoded 128.
    let [r, g, b] = frames[4].pixel(40, 40).unwrap();
    assert!(r == g && g == b && r.abs_diff(128) <= 2, "{r} {g} {b}");
}

#[test]
fn rgba_images_are_accepted_without_conversion_with_alpha_dropped() {
    let dir = TempDir::new("rgba");
    let alpha = image::RgbaImage::from_pixel(W as u32, H as u32, image::Rgba([10, 20, 30, 0]));
    alpha.save(dir.join("0.png")).unwrap();
    let frames = collect(open(dir.path(), &SourceOptions::default()).unwrap());
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].pixel(3, 3), Some([10, 20, 30]));
}

#[test]
fn images_are_cropped_resized_and_aspect_checked() {
    let dir = TempDir::new("shape");
    write_png(&dir.join("a.png"), 5, 500, 250);

    // 500×250 crops to 496×240, which is not 2:1.
    let err = collect_err(dir.path(), &SourceOptions::default());
    assert!(
        matches!(
            err,
            Error::Aspect {
                width: 496,
                height: 240,
                index: 0,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("a.png") || err.to_string().contains(&dir.path().display().to_string()));

    let allowed = SourceOptions {
        allow_aspect: true,
        ..SourceOptions::default()
    };
    let frame = open(dir.path(), &allowed).unwrap().next().unwrap().unwrap();
    assert_eq!((frame.width, frame.height), (496, 240));
    // Cropping keeps the top-left pixels unchanged.
    let original = pattern(5, 500, 250);
    for y in [0, 17, 239] {
        assert_eq!(
            &frame.rgb[y * 496 * 3..(y + 1) * 496 * 3],
            &original[y * 500 * 3..y * 500 * 3 + 496 * 3]
        );
    }

    let exact = SourceOptions {
        size: WorkingSize::Exact(Size::new(256, 128)),
        ..SourceOptions::default()
    };
    let frame = open(dir.path(), &exact).unwrap().next().unwrap().unwrap();
    assert_eq!((frame.width, frame.height), (256, 128));
    // Area averaging preserves each channel's mean.
    for c in 0..3 {
        let mean = |rgb: &[u8]| {
            rgb.iter().skip(c).step_by(3).map(|&v| f64::from(v)).sum::<f64>() / (rgb.len() / 3) as f64
        };
        let (got, want) = (mean(&frame.rgb), mean(&original));
        assert!((got - want).abs() < 0.5, "channel {c}: {got} vs {want}");
    }

    // 500×250 × 0.5 = 250×125 → 240×112: not 2:1 either.
    let halved = SourceOptions {
        size: WorkingSize::Scale(0.5),
        ..SourceOptions::default()
    };
    assert!(matches!(
        collect_err(dir.path(), &halved),
        Error::Aspect {
            width: 240,
            height: 112,
            ..
        }
    ));
}

fn collect_err(path: &std::path::Path, options: &SourceOptions) -> Error {
    match open(path, options) {
        Err(err) => err,
        Ok(source) => source.into_iter().find_map(Result::err).expect("an error"),
    }
}
