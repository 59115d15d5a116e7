//! `dvo360 batch`: a folder and a manifest of short rendered walks (256×128, 20 frames) with broken items
//! among them (a file that is no video, a missing file, a video cut short), the summary, resuming without
//! redoing finished items (after a normal end and after a kill), and `--retry-failed`.
//!
//! Every run uses the training-free classic model with `fast` and the CPU bundle adjustment.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant, SystemTime};

mod common;

use common::{classic, dvo360, read, run};

const FRAMES: usize = 20;

fn scratch(label: &str) -> PathBuf {
    common::scratch("batch", label)
}

/// Renders a walk of `scene` into `dir` (and as a video when `video` names one).
fn synth(dir: &Path, scene: &str, seed: u32, video: Option<&Path>) {
    let mut command = dvo360();
    command
        .arg("synth")
        .arg(dir)
        .args(["--scene", scene, "--size", "256x128"]);
    command.args(["--frames", &FRAMES.to_string(), "--seed", &seed.to_string()]);
    if let Some(video) = video {
        command.arg("--video").arg(video);
    }
    assert!(run(&mut command).status.success());
}

/// The rendered inputs, made once: `walks/room` and `walks/street` (sequences with ground truth) and
/// `room.mp4`, the room walk as a video.
fn inputs() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("inputs");
        let walks = dir.join("walks");
        synth(&walks.join("room"), "room", 5, Some(&dir.join("room.mp4")));
        synth(&walks.join("street"), "street", 6, None);
        dir
    })
}

/// A folder holding copies of the two walks and `broken.mp4`, a file that is no video.
fn folder_with_broken_item(label: &str) -> PathBuf {
    let dir = scratch(label);
    for name in ["room", "street"] {
        copy_dir(&inputs().join("walks").join(name), &dir.join(name));
    }
    std::fs::write(dir.join("broken.mp4"), b"this is not a video").unwrap();
    dir
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// `dvo360 batch INPUTS --out OUT` with the classic model, `fast`, the CPU bundle adjustment and `extra`.
fn batch(inputs: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut command = dvo360();
    command.arg("batch").arg(inputs).arg("--out").arg(out);
    command.args([
        "--config",
        "fast",
        "--ba",
        "cpu",
        "--provider",
        "cpu",
        "--max-size",
        "256x128",
    ]);
    command.arg("--model").arg(classic()).args(extra);
    command
}

/// The rows of `summary.csv` by name: status, frames, ATE %, error.
fn summary(out: &Path) -> Vec<(String, String, usize, String, String)> {
    let text = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let headers = reader.headers().unwrap().clone();
    let column = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let (name, status, frames, ate, error) = (
        column("name"),
        column("status"),
        column("frames"),
        column("ate_percent"),
        column("error"),
    );
    reader
        .records()
        .map(|r| {
            let r = r.unwrap();
            (
                r[name].to_owned(),
                r[status].to_owned(),
                r[frames].parse().unwrap(),
                r[ate].to_owned(),
                r[error].to_owned(),
            )
        })
        .collect()
}

fn modified(path: &Path) -> SystemTime {
    std::fs::metadata(path).unwrap().modified().unwrap()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn a_folder_batch_tracks_every_item_keeps_going_past_a_broken_one_and_resumes() {
    let dir = folder_with_broken_item("folder");
    let out = scratch("folder-out");
    let output = run(&mut batch(&dir, &out, &["--jobs", "2"]));
    assert_eq!(output.status.code(), Some(4), "some item failed");
    let rows = summary(&out);
    let names: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
    assert_eq!(names, ["broken", "room", "street"]);
    let (_, status, frames, _, error) = &rows[0];
    assert_eq!((status.as_str(), *frames), ("failed", 0));
    assert!(error.contains("broken.mp4"), "{error}");
    for (name, status, frames, ate, error) in &rows[1..] {
        assert_eq!(
            (status.as_str(), *frames),
            ("completed", FRAMES),
            "{name}: {error}"
        );
        // The sequences' ground truth was found beside their frames.
        let ate: f64 = ate.parse().unwrap();
        assert!(ate.is_finite() && ate < 20.0, "{name}: ATE {ate} %");
        let item = out.join(name);
        for file in [
            "trajectory.tum",
            "stats.json",
            "plot.png",
            "points.ply",
            "frames.csv",
            "item.json",
        ] {
            assert!(item.join(file).is_file(), "{name}/{file}");
        }
        assert_eq!(read(&item.join("trajectory.tum")).len(), FRAMES);
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["counts"]["completed"], 2);
    assert_eq!(json["counts"]["failed"], 1);

    // Again: nothing is redone, the failure included.
    let records: Vec<SystemTime> = names
        .iter()
        .map(|n| modified(&out.join(n).join("item.json")))
        .collect();
    let output = run(&mut batch(&dir, &out, &[]));
    assert_eq!(output.status.code(), Some(4));
    assert!(
        stderr(&output).contains("0 to run (3 skipped as done)"),
        "{}",
        stderr(&output)
    );
    let again: Vec<SystemTime> = names
        .iter()
        .map(|n| modified(&out.join(n).join("item.json")))
        .collect();
    assert_eq!(records, again);

    // --retry-failed runs the failure again, and only it.
    let output = run(&mut batch(&dir, &out, &["--retry-failed"]));
    assert_eq!(output.status.code(), Some(4));
    assert!(
        stderr(&output).contains("1 to run (2 skipped as done)"),
        "{}",
        stderr(&output)
    );
    assert_ne!(modified(&out.join("broken/item.json")), records[0]);
    assert_eq!(modified(&out.join("room/item.json")), records[1]);
}

#[test]
fn a_manifest_gives_names_settings_ground_truth_and_names_each_broken_item() {
    let dir = scratch("manifest");
    let bytes = std::fs::read(inputs().join("room.mp4")).unwrap();
    std::fs::write(dir.join("cut.mp4"), &bytes[..bytes.len() * 6 / 10]).unwrap();
    let walks = inputs().join("walks");
    let manifest = dir.join("items.csv");
    std::fs::write(
        &manifest,
        format!(
            "path,gt,name,set\n{room}/frames,{room}/groundtruth.tum,room-32,patches_per_frame=32\n\
             missing.mp4,,,\ncut.mp4,,,\n",
            room = walks.join("room").display()
        ),
    )
    .unwrap();
    let out = scratch("manifest-out");
    let output = run(&mut batch(&manifest, &out, &["--quiet"]));
    assert_eq!(output.status.code(), Some(4));
    let rows = summary(&out);
    assert_eq!(rows.len(), 3);
    let (name, status, frames, ate, _) = &rows[0];
    assert_eq!(
        (name.as_str(), status.as_str(), *frames),
        ("room-32", "completed", FRAMES)
    );
    assert!(!ate.is_empty());
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("room-32/stats.json")).unwrap()).unwrap();
    assert_eq!(
        stats["config"]["patches_per_frame"], "32",
        "the item's own setting"
    );
    let (name, status, _, _, error) = &rows[1];
    assert_eq!((name.as_str(), status.as_str()), ("missing", "failed"));
    assert!(error.contains("missing.mp4"), "{error}");
    // The truncated video keeps the frames before the damage.
    let (name, status, frames, _, error) = &rows[2];
    assert_eq!((name.as_str(), status.as_str()), ("cut", "partial"), "{error}");
    assert!(*frames > 3 && *frames < FRAMES, "{frames} frames");
    assert!(error.contains("cut.mp4"), "{error}");
    assert_eq!(read(&out.join("cut/trajectory.tum")).len(), *frames);
}

#[test]
fn a_killed_batch_resumes_without_redoing_finished_items() {
    let dir = scratch("killed");
    for (i, name) in ["a", "b", "c", "d"].iter().enumerate() {
        copy_dir(
            &inputs()
                .join("walks")
                .join(if i % 2 == 0 { "room" } else { "street" }),
            &dir.join(name),
        );
    }
    let out = scratch("killed-out");
    let mut child = batch(&dir, &out, &["--quiet", "--threads", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first = out.join("a/item.json");
    let started = Instant::now();
    while !first.is_file() {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the first item never finished"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let finished: Vec<&str> = ["a", "b", "c", "d"]
        .into_iter()
        .filter(|n| out.join(n).join("item.json").is_file())
        .collect();
    assert!(finished.len() < 4, "the kill came before the end");
    let times: Vec<SystemTime> = finished
        .iter()
        .map(|n| modified(&out.join(n).join("item.json")))
        .collect();

    let output = run(&mut batch(&dir, &out, &[]));
    assert!(output.status.success());
    let expected = format!(
        "{} to run ({} skipped as done)",
        4 - finished.len(),
        finished.len()
    );
    assert!(stderr(&output).contains(&expected), "{}", stderr(&output));
    let rows = summary(&out);
    assert_eq!(rows.len(), 4);
    assert!(
        rows.iter().all(|r| r.1 == "completed" && r.2 == FRAMES),
        "{rows:?}"
    );
    let after: Vec<SystemTime> = finished
        .iter()
        .map(|n| modified(&out.join(n).join("item.json")))
        .collect();
    assert_eq!(times, after, "finished items are not redone");
}

#[test]
fn bad_batch_arguments_are_named_before_any_item_runs() {
    let out = scratch("bad-out");
    let output = run(&mut batch(&out.join("nowhere"), &out, &[]));
    assert_eq!(output.status.code(), Some(1));
    assert!(stderr(&output).contains("nowhere") && stderr(&output).contains("does not exist"));
    let dir = folder_with_broken_item("bad-config");
    let output = run(&mut batch(&dir, &out, &["--set", "patches_per_frame=many"]));
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("patches_per_frame"),
        "{}",
        stderr(&output)
    );
    assert!(!out.join("room").exists(), "no item ran");
}
