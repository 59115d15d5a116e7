//! Loop closure (on by default; `--no-loops` is odometry alone) on rendered walks: laps of the room that pass
//! their start again at another heading close loops and correct the trajectory; a long walk through a corridor
//! of one texture that never comes back closes none.
//!
//! These runs use the shipped learned model `models/das128` with `fast` at 256×128, its float32 encoder and the
//! CPU bundle adjustment: loop closure is a feature of the learned front end (the classic model's own drift at
//! this size is too large for its registrations to pass). The bounds leave room for the rounding of other CPUs:
//! the laps measured 0.207 m without and 0.066 m with loop closure (13 loops). The float32 encoder is pinned
//! because its maps are the same on every CPU, where the 8-bit kernels onnxruntime picks depend on the
//! instruction set; with the 8-bit encoder (the default on the CPU, the README's loop table) these laps go from
//! 0.169 to 0.075 m here.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

mod common;

use common::{das128, dvo360, run};

fn scratch(label: &str) -> std::path::PathBuf {
    common::scratch("loops", label)
}

/// Renders `frames` frames of `motion` through `scene` at 10 frames/s, 256×128, seed `seed`, into `dir`.
fn synth(dir: &Path, scene: &str, motion: &str, frames: usize, seed: u64) {
    assert!(
        run(dvo360().arg("synth").arg(dir).args([
            "--scene",
            scene,
            "--motion",
            motion,
            "--frames",
            &frames.to_string(),
            "--fps",
            "10",
            "--seed",
            &seed.to_string(),
            "--size",
            "256x128",
        ]))
        .status
        .success()
    );
}

/// Tracks the walk in `dir` with das128 (its float32 encoder), `fast`, the CPU bundle adjustment and `extra`
/// flags; the statistics.
fn track(dir: &Path, label: &str, extra: &[&str]) -> serde_json::Value {
    let stats = dir.join(format!("{label}.json"));
    let output = run(dvo360()
        .arg("track")
        .arg(dir.join("frames"))
        .args(["--fps", "10", "--config", "fast", "--ba", "cpu", "--quiet"])
        .args(["--set", "encoder_precision=f32"])
        .args(extra)
        .arg("--model")
        .arg(das128())
        .arg("--gt")
        .arg(dir.join("groundtruth.tum"))
        .arg("--out")
        .arg(dir.join(format!("{label}.tum")))
        .arg("--stats")
        .arg(&stats));
    assert!(output.status.success());
    serde_json::from_str(&std::fs::read_to_string(stats).unwrap()).unwrap()
}

fn ate(stats: &serde_json::Value) -> f64 {
    stats["evaluation"]["ate"]["rmse"].as_f64().unwrap()
}

#[test]
fn laps_that_pass_their_start_again_close_loops_and_halve_the_error() {
    // 300 frames, 30 m: the room's walk loop is 13.6 m (122 frames), so the second and the third lap pass the
    // places of the laps before, turned by the motion's slow yaw.
    let dir = scratch("lap");
    synth(&dir, "room", "loop", 300, 7);
    let odometry = track(&dir, "odometry", &["--no-loops"]);
    assert_eq!(odometry["loops"]["attempts"], 0);
    assert_eq!(odometry["config"]["loops"], "off");
    // The remembered features in a file in a folder of the test's own (the default is the temporary folder).
    let store = dir.join("store");
    std::fs::create_dir_all(&store).unwrap();
    let closed = track(&dir, "closed", &["--loop-store", store.to_str().unwrap()]);
    assert_eq!(closed["config"]["loops"], "on");
    let loops = &closed["loops"];
    let count = loops["closed"].as_u64().unwrap();
    assert!(count >= 1, "{loops}");
    let candidates = loops["candidates"].as_array().unwrap();
    let accepted: Vec<&serde_json::Value> = candidates.iter().filter(|c| c["accepted"] == true).collect();
    assert_eq!(accepted.len() as u64, count);
    for c in &accepted {
        // A later lap (the second begins at frame 122) against an earlier one.
        let (probe, old) = (c["frame"].as_u64().unwrap(), c["candidate"].as_u64().unwrap());
        assert!(probe > 110 && probe - old > 100, "{c}");
        assert!(c["confidence"].as_f64().unwrap() > 0.0 && c["rejected"].is_null());
        assert_eq!(c["correction"].as_array().unwrap().len(), 3);
    }
    assert!(loops["remembered_keyframes"].as_u64().unwrap() > 0);
    assert!(loops["memory_bytes"].as_u64().unwrap() > 0);
    assert!(loops["known_places"].is_u64(), "{loops}");
    assert!(closed["timing_ms"]["loops"].as_f64().unwrap() > 0.0);
    assert_eq!(closed["frames"], 300);
    // Every remembered keyframe's features were in the file, which left no name in the folder.
    assert_eq!(loops["store"], format!("a file in {}", store.display()));
    let stored = loops["stored_bytes"].as_u64().unwrap();
    assert!(
        stored > 0 && stored < loops["memory_bytes"].as_u64().unwrap(),
        "{loops}"
    );
    assert_eq!(loops["store_failures"], 0);
    assert_eq!(std::fs::read_dir(&store).unwrap().count(), 0);
    // With the features in memory the run is the same, bit for bit.
    let here = track(&dir, "memory", &["--loop-store", "memory"]);
    assert_eq!(
        (&here["loops"]["store"], &here["loops"]["stored_bytes"]),
        (&"memory".into(), &0.into())
    );
    assert_eq!(here["loops"]["candidates"], loops["candidates"]);
    assert_eq!(
        std::fs::read(dir.join("memory.tum")).unwrap(),
        std::fs::read(dir.join("closed.tum")).unwrap()
    );
    let (before, after) = (ate(&odometry), ate(&closed));
    assert!(
        after < 0.5 * before,
        "ATE {after} m with loops, {before} m without"
    );
}

#[test]
fn a_loop_store_folder_that_cannot_hold_the_file_is_named() {
    let dir = scratch("store");
    synth(&dir, "room", "easy", 4, 3);
    let missing = dir.join("no-such-folder");
    let output = run(dvo360()
        .arg("track")
        .arg(dir.join("frames"))
        .args(["--model", "classic", "--ba", "cpu", "--quiet", "--loop-store"])
        .arg(&missing)
        .arg("--out")
        .arg(dir.join("t.tum")));
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("--loop-store") && stderr.contains(&missing.display().to_string()),
        "{stderr}"
    );
    assert!(stderr.contains("writable folder"), "{stderr}");
    // Odometry alone needs no store.
    let output = run(dvo360()
        .arg("track")
        .arg(dir.join("frames"))
        .args([
            "--model",
            "classic",
            "--ba",
            "cpu",
            "--quiet",
            "--no-loops",
            "--loop-store",
        ])
        .arg(&missing)
        .arg("--out")
        .arg(dir.join("t.tum")));
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn a_corridor_walk_that_never_comes_back_closes_no_loop() {
    // 300 frames, 30 m down a corridor and back up its other side, 4.4 m from the way out: walls of one
    // texture all along, and no place passed twice.
    let dir = scratch("corridor");
    synth(&dir, "corridor", "easy", 300, 5);
    let stats = track(&dir, "closed", &[]);
    assert_eq!(stats["config"]["loops"], "on");
    let loops = &stats["loops"];
    assert_eq!(loops["closed"], 0, "{loops}");
    assert!(loops["remembered_keyframes"].as_u64().unwrap() > 0, "{loops}");
    assert!(
        loops["candidates"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["accepted"] == false && !c["rejected"].is_null())
    );
}
