//! End-to-end tests of `dvo360 frames` on generated inputs.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::{Command, Output};

use dvo360_io::VideoWriter;

fn dvo360() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dvo360"))
}

fn temp_dir(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dvo360-cli-frames-{}-{label}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn frames_reports_count_size_and_times_of_a_video() {
    let dir = temp_dir("video");
    let path = dir.join("clip.mp4");
    let (w, h) = (256, 128);
    let mut writer = VideoWriter::create(&path, w, h, 10.0).unwrap();
    for n in 0..12u8 {
        writer.write_rgb(&vec![n * 20; w * h * 3]).unwrap();
    }
    writer.finish().unwrap();

    let out = dvo360()
        .arg("frames")
        .arg(&path)
        .args(["--size", "256x128"])
        .output()
        .unwrap();
    let report = text(&out);
    assert!(out.status.success(), "{report}");
    for line in [
        "(video)",
        "frames: 12",
        "size: 256x128",
        "first: 0.000000 s",
        "last: 1.100000 s",
    ] {
        assert!(report.contains(line), "missing `{line}` in {report}");
    }

    // By default videos are halved, as the reference does.
    let out = dvo360().arg("frames").arg(&path).output().unwrap();
    assert!(text(&out).contains("size: 128x64"), "{}", text(&out));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn frames_rejects_bad_inputs_naming_them() {
    let dir = temp_dir("bad");
    let image = dir.join("0.png");
    image::RgbImage::new(500, 250).save(&image).unwrap();

    let out = dvo360().arg("frames").arg(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let report = text(&out);
    assert!(
        report.contains(&image.display().to_string()) && report.contains("2:1"),
        "{report}"
    );

    let out = dvo360()
        .arg("frames")
        .arg(&dir)
        .arg("--allow-aspect")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("size: 496x240"), "{}", text(&out));

    let missing = dir.join("missing.mp4");
    let out = dvo360().arg("frames").arg(&missing).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out).contains(&missing.display().to_string()),
        "{}",
        text(&out)
    );

    let out = dvo360()
        .args(["frames", "x.mp4", "--size", "wide"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Each bad input of every kind ends `dvo360 frames` with status 1 and one message that names the input and
/// says what was expected, never a panic.
#[test]
fn every_kind_of_bad_input_exits_with_a_message_naming_it() {
    let dir = temp_dir("bad-kinds");
    let (w, h) = (256, 128);
    let clip = dir.join("clip.mp4");
    let mut writer = VideoWriter::create(&clip, w, h, 10.0).unwrap();
    for n in 0..30usize {
        let frame: Vec<u8> = (0..w * h * 3).map(|i| ((i * 7 + n * 31) % 251) as u8).collect();
        writer.write_rgb(&frame).unwrap();
    }
    writer.finish().unwrap();
    let bytes = std::fs::read(&clip).unwrap();
    let truncated = dir.join("truncated.mp4");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let not_video = dir.join("notes.mp4");
    std::fs::write(&not_video, "plain text, not a video\n").unwrap();
    let empty_video = dir.join("empty.mkv");
    VideoWriter::create(&empty_video, w, h, 10.0)
        .unwrap()
        .finish()
        .unwrap();
    let no_images = dir.join("no-images");
    std::fs::create_dir_all(&no_images).unwrap();
    std::fs::write(no_images.join("readme.md"), "nothing").unwrap();
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    image::RgbImage::new(256, 128).save(images.join("0.png")).unwrap();
    let bad_list = dir.join("frames.txt");
    std::fs::write(&bad_list, "images/0.png\nimages/0.png not-a-time\n").unwrap();
    let empty_list = dir.join("empty.txt");
    std::fs::write(&empty_list, "# nothing\n").unwrap();
    let missing = dir.join("missing.mp4");

    for (input, what, expected) in [
        (&missing, missing.display().to_string(), "no such file"),
        (&no_images, no_images.display().to_string(), ".png, .jpg or .jpeg"),
        (&not_video, not_video.display().to_string(), "not a video"),
        (&empty_video, empty_video.display().to_string(), "no frames"),
        (&truncated, truncated.display().to_string(), "truncated"),
        (
            &bad_list,
            format!("{}:2", bad_list.display()),
            "a timestamp in seconds",
        ),
        (&empty_list, empty_list.display().to_string(), "no frames"),
    ] {
        let out = dvo360().arg("frames").arg(input).output().unwrap();
        let report = text(&out);
        assert_eq!(out.status.code(), Some(1), "{}: {report}", input.display());
        assert!(!report.contains("panicked"), "{report}");
        assert!(
            report.contains(&what) && report.contains(expected),
            "{}: expected `{what}` and `{expected}` in {report}",
            input.display()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
