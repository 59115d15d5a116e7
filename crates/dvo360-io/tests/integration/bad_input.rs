//! Bad input: every case is an error that names the input and says what was expected, never a panic.

use std::path::Path;

use dvo360_io::{Error, FrameSource, SourceOptions, VideoSource, VideoWriter, WorkingSize, open};

use crate::common::{H, TempDir, W, mean_abs_error, pattern, read_code, write_png, write_video};

fn native() -> SourceOptions {
    SourceOptions {
        size: WorkingSize::Native,
        ..SourceOptions::default()
    }
}

fn open_err(path: &Path, options: &SourceOptions) -> Error {
    match open(path, options) {
        Ok(source) => panic!("{} opened as {:?}", path.display(), source.kind()),
        Err(err) => err,
    }
}

fn mentions(err: &Error, path: &Path) {
    let text = err.to_string();
    assert!(
        text.contains(&path.display().to_string()),
        "`{text}` does not name {}",
        path.display()
    );
}

#[test]
fn a_missing_path_is_not_found() {
    let dir = TempDir::new("missing");
    for name in ["nothing.mp4", "nothing.txt", "nothing"] {
        let path = dir.join(name);
        let err = open_err(&path, &SourceOptions::default());
        assert!(matches!(err, Error::NotFound { .. }), "{err}");
        mentions(&err, &path);
        assert!(err.to_string().contains("expected a video file"), "{err}");
    }
    assert!(matches!(
        VideoSource::open(&dir.join("gone.mp4"), &native()),
        Err(Error::NotFound { .. })
    ));
}

#[test]
fn a_folder_without_images_says_which_files_it_expected() {
    let dir = TempDir::new("noimages");
    std::fs::write(dir.join("readme.md"), "no frames here").unwrap();
    std::fs::write(dir.join("frame.tif"), "not a supported kind").unwrap();
    let err = open_err(dir.path(), &SourceOptions::default());
    assert!(matches!(err, Error::NoImages { .. }), "{err}");
    mentions(&err, dir.path());
    assert!(err.to_string().contains(".png, .jpg or .jpeg"), "{err}");
}

#[test]
fn a_file_that_is_not_a_video_is_rejected_at_open() {
    let dir = TempDir::new("notvideo");
    for (name, bytes) in [
        ("text.mp4", b"this is not a video, just some text\n".to_vec()),
        (
            "noise.mkv",
            (0..4096u32).map(|i| (i * 7919 % 251) as u8).collect(),
        ),
        ("empty.avi", Vec::new()),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        let err = open_err(&path, &native());
        assert!(
            matches!(err, Error::NotVideo { .. } | Error::NoVideoStream { .. }),
            "{name}: {err}"
        );
        mentions(&err, &path);
    }
}

#[test]
fn a_video_without_frames_is_an_error_not_an_empty_source() {
    let dir = TempDir::new("zero");
    // Matroska keeps a track without frames, and the file ends before FFmpeg finds one.
    let path = dir.join("empty.mkv");
    VideoWriter::create(&path, W, H, 10.0).unwrap().finish().unwrap();
    let err = open_err(&path, &native());
    assert!(matches!(err, Error::NoFrames { skip: 0, .. }), "{err}");
    mentions(&err, &path);

    // MP4 drops a track without samples, so FFmpeg sees no video stream at all.
    let mp4 = dir.join("empty.mp4");
    VideoWriter::create(&mp4, W, H, 10.0).unwrap().finish().unwrap();
    let err = open_err(&mp4, &native());
    assert!(matches!(err, Error::NoVideoStream { .. }), "{err}");
    mentions(&err, &mp4);

    // Skipping past the end leaves no frame either.
    let clip = dir.join("clip.mp4");
    write_video(&clip, 4, W, H, 10.0);
    let past = SourceOptions { skip: 4, ..native() };
    let mut source = open(&clip, &past).unwrap();
    let err = source.next_frame().unwrap_err();
    assert!(matches!(err, Error::NoFrames { skip: 4, .. }), "{err}");
    assert!(
        source.next_frame().unwrap().is_none(),
        "a failed source stays ended"
    );

    let images = TempDir::new("zero-images");
    write_png(&images.join("0.png"), 0, W, H);
    let err = open_err(images.path(), &past);
    assert!(matches!(err, Error::NoFrames { skip: 4, .. }), "{err}");

    let list = images.join("empty.txt");
    std::fs::write(&list, "# nothing listed\n\n").unwrap();
    let err = open_err(&list, &SourceOptions::default());
    assert!(matches!(err, Error::NoFrames { .. }), "{err}");
    mentions(&err, &list);
}

/// A video cut short delivers every frame before the cut, then reports the truncation once and ends.
#[test]
fn a_truncated_video_keeps_its_decoded_frames_then_reports_the_cut() {
    let dir = TempDir::new("truncated");
    let whole = dir.join("whole.mp4");
    write_video(&whole, 30, W, H, 10.0);
    let bytes = std::fs::read(&whole).unwrap();
    let cut = dir.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();

    let mut source = open(&cut, &native()).unwrap();
    let mut frames = Vec::new();
    let err = loop {
        match source.next_frame() {
            Ok(Some(frame)) => frames.push(frame),
            Ok(None) => panic!("the cut went unnoticed after {} frames", frames.len()),
            Err(err) => break err,
        }
    };
    assert!(
        matches!(err, Error::Truncated { frames: n, .. } if n == frames.len()),
        "{err}"
    );
    mentions(&err, &cut);
    assert!(
        (5..30).contains(&frames.len()),
        "{} frames before the cut",
        frames.len()
    );
    // Frames before the cut are intact and in order; one that needed the lost data leaves a gap in the
    // indices, never a frame under another's index.
    for (n, frame) in frames.iter().take(5).enumerate() {
        assert_eq!(frame.index, n);
    }
    for pair in frames.windows(2) {
        assert!(pair[0].index < pair[1].index);
    }
    for frame in &frames {
        assert_eq!(read_code(&frame.rgb, W), frame.index);
        assert!((frame.timestamp_secs - frame.index as f64 * 0.1).abs() < 1e-6);
        let error = mean_abs_error(&frame.rgb, &pattern(frame.index, W, H));
        assert!(error < 4.0, "frame {}: mean abs error {error}", frame.index);
    }
    assert!(
        source.next_frame().unwrap().is_none(),
        "the error is reported once"
    );

    // Cut inside the header: nothing can be read, and opening says so.
    for keep in [16, 64, 400] {
        let stub = dir.join(&format!("stub{keep}.mp4"));
        std::fs::write(&stub, &bytes[..keep]).unwrap();
        let err = open_err(&stub, &native());
        assert!(
            matches!(err, Error::NotVideo { .. } | Error::NoVideoStream { .. }),
            "{keep} bytes: {err}"
        );
        mentions(&err, &stub);
    }
}

#[test]
fn a_list_naming_a_missing_file_names_the_list_line_and_file() {
    let dir = TempDir::new("listmissing");
    write_png(&dir.join("a.png"), 0, W, H);
    let list = dir.join("frames.txt");
    std::fs::write(&list, "# header\na.png\nimages/b.png\n").unwrap();
    let err = open_err(&list, &SourceOptions::default());
    let Error::ListedFileMissing {
        list: named,
        line,
        path,
    } = &err
    else {
        panic!("{err}");
    };
    assert_eq!((named.as_path(), *line), (list.as_path(), 3));
    assert_eq!(path, &dir.join("images/b.png"));
    let text = err.to_string();
    assert!(
        text.contains(&format!("{}:3", list.display())) && text.contains("images/b.png"),
        "{text}"
    );
}

#[test]
fn malformed_list_lines_are_rejected_with_their_line() {
    let dir = TempDir::new("listsyntax");
    write_png(&dir.join("a.png"), 0, W, H);
    for (text, line) in [
        ("a.png 0.1 extra\n", 1),
        ("a.png\na.png soon\n", 2),
        ("a.png 0.0\na.png\n", 2),
        ("a.png inf\n", 1),
    ] {
        let list = dir.join("frames.txt");
        std::fs::write(&list, text).unwrap();
        let err = open_err(&list, &SourceOptions::default());
        assert!(
            matches!(err, Error::ListSyntax { line: l, .. } if l == line),
            "{text:?}: {err}"
        );
        mentions(&err, &list);
    }
}

#[test]
fn an_undecodable_image_fails_after_the_good_ones() {
    let dir = TempDir::new("badimage");
    write_png(&dir.join("0.png"), 0, W, H);
    std::fs::write(dir.join("1.png"), "not really a png").unwrap();
    write_png(&dir.join("2.png"), 2, W, H);
    let mut source = open(dir.path(), &SourceOptions::default()).unwrap();
    let first = source.next_frame().unwrap().unwrap();
    assert_eq!(read_code(&first.rgb, W), 0);
    let err = source.next_frame().unwrap_err();
    assert!(matches!(err, Error::Image { .. }), "{err}");
    mentions(&err, &dir.join("1.png"));
    assert!(source.next_frame().unwrap().is_none());
}

#[test]
fn images_of_another_size_are_rejected() {
    let dir = TempDir::new("sizechange");
    write_png(&dir.join("0.png"), 0, W, H);
    write_png(&dir.join("1.png"), 1, 2 * W, 2 * H);
    let mut source = open(dir.path(), &SourceOptions::default()).unwrap();
    source.next_frame().unwrap().unwrap();
    let err = source.next_frame().unwrap_err();
    assert!(
        matches!(
            err,
            Error::SizeChanged {
                index: 1,
                expected_width: 256,
                found_width: 512,
                ..
            }
        ),
        "{err}"
    );
    mentions(&err, &dir.join("1.png"));
}

#[test]
fn frames_too_small_for_a_16_pixel_crop_are_rejected() {
    let dir = TempDir::new("tiny");
    write_png(&dir.join("0.png"), 0, 30, 15);
    let err = match open(dir.path(), &SourceOptions::default()) {
        Err(err) => err,
        Ok(mut source) => source.next_frame().unwrap_err(),
    };
    assert!(
        matches!(
            err,
            Error::TooSmall {
                width: 30,
                height: 15,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn options_and_writer_arguments_outside_their_domain_are_rejected() {
    let dir = TempDir::new("options");
    write_png(&dir.join("0.png"), 0, W, H);
    let zero_stride = SourceOptions {
        stride: 0,
        ..SourceOptions::default()
    };
    let err = open_err(dir.path(), &zero_stride);
    assert!(
        matches!(err, Error::InvalidOption { option: "stride", .. }),
        "{err}"
    );

    let path = dir.join("out.mp4");
    for (w, h, fps) in [(255, 128, 10.0), (0, 0, 10.0), (W, H, 0.0), (W, H, f64::NAN)] {
        let err = VideoWriter::create(&path, w, h, fps).unwrap_err();
        assert!(matches!(err, Error::InvalidOption { .. }), "{w}x{h}@{fps}: {err}");
    }
    let mut writer = VideoWriter::create(&path, W, H, 10.0).unwrap();
    let err = writer.write_rgb(&pattern(0, W, H - 2)).unwrap_err();
    assert!(
        matches!(err, Error::FrameSize { index: 0, expected, .. } if expected == W * H * 3),
        "{err}"
    );
    mentions(&err, &path);
    writer.write_rgb(&pattern(0, W, H)).unwrap();
    writer.finish().unwrap();

    let unknown = dir.join("out.not-a-container");
    let err = VideoWriter::create(&unknown, W, H, 10.0).unwrap_err();
    assert!(matches!(err, Error::NoMuxer { .. }), "{err}");
    mentions(&err, &unknown);
    assert!(err.to_string().contains(".mp4"), "{err}");

    let unwritable = dir.join("no/such/folder/out.mp4");
    let err = VideoWriter::create(&unwritable, W, H, 10.0).unwrap_err();
    assert!(matches!(err, Error::Encode { stage: "create", .. }), "{err}");
    mentions(&err, &unwritable);
}
