//! Video files: the writer and the decoder end to end.

use dvo360_io::{
    FrameSource, InputKind, Size, SourceOptions, VideoCodec, VideoSource, VideoWriter, WorkingSize, open,
};

use crate::common::{H, TempDir, W, collect, mean_abs_error, pattern, read_code, write_video};

/// Mean absolute error (0–255 scale) a lossy round trip may reach on the smooth test pattern; CRF 18
/// H.264 and quantiser-2 MPEG-4 stay well below it.
const LOSSY_BOUND: f64 = 4.0;

fn native() -> SourceOptions {
    SourceOptions {
        size: WorkingSize::Native,
        ..SourceOptions::default()
    }
}

#[test]
fn a_written_video_decodes_to_the_same_frames_and_times() {
    let dir = TempDir::new("roundtrip");
    let path = dir.join("clip.mp4");
    write_video(&path, 12, W, H, 10.0);

    let source = dvo360_io::open(&path, &native()).unwrap();
    assert_eq!(source.kind(), InputKind::Video);
    assert_eq!(source.remaining_hint(), Some(12));
    let frames = collect(source);
    assert_eq!(frames.len(), 12);
    for (n, frame) in frames.iter().enumerate() {
        assert_eq!(frame.index, n);
        assert_eq!((frame.width, frame.height), (W, H));
        assert_eq!(frame.rgb.len(), W * H * 3);
        assert!(
            (frame.timestamp_secs - n as f64 * 0.1).abs() < 1e-6,
            "frame {n} at {}",
            frame.timestamp_secs
        );
        assert_eq!(read_code(&frame.rgb, W), n, "frames out of order");
        let error = mean_abs_error(&frame.rgb, &pattern(n, W, H));
        assert!(error < LOSSY_BOUND, "frame {n}: mean abs error {error}");
    }
}

#[test]
fn h264_is_the_default_here_and_mpeg4_works_as_the_fallback() {
    assert!(VideoCodec::H264.is_available(), "Debian's FFmpeg has libx264");
    let dir = TempDir::new("mpeg4");
    let path = dir.join("clip.mp4");
    let mut writer = VideoWriter::create_with(&path, W, H, 25.0, VideoCodec::Mpeg4).unwrap();
    assert_eq!(writer.codec(), VideoCodec::Mpeg4);
    for n in 0..5 {
        writer.write_rgb(&pattern(n, W, H)).unwrap();
    }
    assert_eq!(writer.frames_written(), 5);
    writer.finish().unwrap();

    let frames = collect(VideoSource::open(&path, &native()).unwrap());
    assert_eq!(frames.len(), 5);
    for (n, frame) in frames.iter().enumerate() {
        assert!((frame.timestamp_secs - n as f64 / 25.0).abs() < 1e-6);
        let error = mean_abs_error(&frame.rgb, &pattern(n, W, H));
        assert!(error < LOSSY_BOUND, "frame {n}: mean abs error {error}");
    }

    let h264 = dir.join("h264.mp4");
    let writer = VideoWriter::create(&h264, W, H, 25.0).unwrap();
    assert_eq!(writer.codec(), VideoCodec::H264);
    writer.finish().unwrap();
}

#[test]
fn videos_are_halved_by_default_like_the_reference() {
    let dir = TempDir::new("halved");
    let path = dir.join("clip.mp4");
    write_video(&path, 3, 2 * W, 2 * H, 10.0);
    let frames = collect(open(&path, &SourceOptions::default()).unwrap());
    assert_eq!(frames.len(), 3);
    for (n, frame) in frames.iter().enumerate() {
        assert_eq!((frame.width, frame.height), (W, H));
        // The halved pattern is the area mean of the full one; compare against a 2×2 mean of the original.
        let full = pattern(n, 2 * W, 2 * H);
        let expected: Vec<u8> = (0..H)
            .flat_map(|y| (0..W).map(move |x| (x, y)))
            .flat_map(|(x, y)| {
                let full = &full;
                (0..3).map(move |c| {
                    let at = |xx: usize, yy: usize| u32::from(full[(yy * 2 * W + xx) * 3 + c]);
                    let sum = at(2 * x, 2 * y)
                        + at(2 * x + 1, 2 * y)
                        + at(2 * x, 2 * y + 1)
                        + at(2 * x + 1, 2 * y + 1);
                    ((sum + 2) / 4) as u8
                })
            })
            .collect();
        let error = mean_abs_error(&frame.rgb, &expected);
        assert!(error < LOSSY_BOUND, "frame {n}: mean abs error {error}");
    }
}

#[test]
fn exact_size_scale_skip_and_stride_apply_to_videos() {
    let dir = TempDir::new("select");
    let path = dir.join("clip.mp4");
    write_video(&path, 12, W, H, 10.0);

    let exact = SourceOptions {
        size: WorkingSize::Exact(Size::new(128, 64)),
        skip: 2,
        stride: 3,
        ..SourceOptions::default()
    };
    let source = open(&path, &exact).unwrap();
    assert_eq!(source.remaining_hint(), Some(4));
    let frames = collect(source);
    let indices: Vec<usize> = frames.iter().map(|f| f.index).collect();
    assert_eq!(indices, [2, 5, 8, 11]);
    for frame in &frames {
        assert_eq!((frame.width, frame.height), (128, 64));
        assert!((frame.timestamp_secs - frame.index as f64 * 0.1).abs() < 1e-6);
    }

    // 256×128 × 0.75 = 192×96, already multiples of 16.
    let scaled = SourceOptions {
        size: WorkingSize::Scale(0.75),
        ..SourceOptions::default()
    };
    let first = open(&path, &scaled).unwrap().next().unwrap().unwrap();
    assert_eq!((first.width, first.height), (192, 96));
}

#[test]
fn video_frames_are_cropped_to_multiples_of_16_and_checked_for_aspect() {
    let dir = TempDir::new("crop");
    let path = dir.join("clip.mp4");
    // 264×136 crops to 256×128.
    write_video(&path, 2, 264, 136, 10.0);
    let frames = collect(open(&path, &native()).unwrap());
    assert_eq!((frames[0].width, frames[0].height), (256, 128));
    assert_eq!(frames[0].rgb.len(), 256 * 128 * 3);
    // The crop keeps the top-left, so the frame code is still there.
    assert_eq!(read_code(&frames[1].rgb, 256), 1);
}
