//! Sources decode on demand: memory stays flat however long the video.

use std::process::Command;

use dvo360_io::{FrameSource, SourceOptions, WorkingSize, open};

use crate::common::{TempDir, read_code, write_video};

const CHILD_ENV: &str = "DVO360_IO_RSS_CHILD";
const FRAMES: usize = 300;
const WIDTH: usize = 512;
const HEIGHT: usize = 256;

/// Resident memory of this process in bytes.
fn resident_bytes() -> usize {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    let kib: usize = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    kib * 1024
}

/// Runs the measurement alone in a fresh process: other tests allocating in parallel threads would
/// blur the resident size of this one.
#[test]
fn decoding_a_long_video_keeps_memory_flat() {
    let out = Command::new(std::env::current_exe().unwrap())
        .args([
            "streaming::resident_memory_child",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, "1")
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    assert!(text.contains("1 passed"), "{text}");
}

#[test]
#[ignore = "run by decoding_a_long_video_keeps_memory_flat in a process of its own"]
fn resident_memory_child() {
    if std::env::var_os(CHILD_ENV).is_none() {
        return;
    }
    let dir = TempDir::new("rss");
    let path = dir.join("long.mp4");
    write_video(&path, FRAMES, WIDTH, HEIGHT, 30.0);

    let options = SourceOptions {
        size: WorkingSize::Native,
        ..SourceOptions::default()
    };
    let mut source = open(&path, &options).unwrap();
    let frame_bytes = WIDTH * HEIGHT * 3;
    let mut baseline = 0;
    let mut peak = 0;
    let mut count = 0;
    while let Some(frame) = source.next_frame().unwrap() {
        assert_eq!(read_code(&frame.rgb, WIDTH), count);
        count += 1;
        // Past the first frames every decoder buffer and pool exists.
        if count == 30 {
            baseline = resident_bytes();
        }
        if count > 30 {
            peak = peak.max(resident_bytes());
        }
    }
    assert_eq!(count, FRAMES);
    let growth = peak.saturating_sub(baseline);
    let collected = (FRAMES - 30) * frame_bytes;
    println!(
        "resident growth over {} frames: {growth} bytes (collecting them would take {collected})",
        FRAMES - 30
    );
    assert!(
        growth < collected / 8,
        "memory grew by {growth} bytes while streaming {FRAMES} frames"
    );
}
