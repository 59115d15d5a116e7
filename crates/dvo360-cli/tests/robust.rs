//! How `dvo360 track` copes with frames it cannot use and with bad outputs: faults injected by
//! `dvo360 synth --fault` into the 64-frame room walk of the other tests (512×256, seed 21), the tracking
//! health in `--stats`, `--frames-csv` and on stderr, output paths checked before the first frame, a video
//! cut short, and what the GPU probe prints on a headless machine.
//!
//! Every run uses the training-free classic model with `fast` and the CPU bundle adjustment, so the numbers do
//! not depend on the default model. The accuracy bound of a faulted run is the clean run's ATE (over the same
//! frames, those no fault touched) times 1.5, plus 0.002 m for the rounding of other CPUs (the clean ATE is
//! about 0.005 m on a 2.2 m path).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

mod common;

use common::{classic, das128, dvo360, read, run};
use dvo360_core::eval::{EvalOptions, evaluate};
use dvo360_core::trajectory::Trajectory;

/// Renders the walk into `dir`, with `faults` (`KIND:START:FRAMES`).
fn synth(dir: &Path, faults: &[&str], video: bool) {
    synth_seeded(dir, 21, faults, video);
}

/// [`synth`] of the room walk of another seed.
fn synth_seeded(dir: &Path, seed: u64, faults: &[&str], video: bool) {
    let mut command = dvo360();
    command
        .arg("synth")
        .arg(dir)
        .args(["--scene", "room", "--frames", "64", "--size", "512x256", "--seed"]);
    command.arg(seed.to_string());
    for fault in faults {
        command.args(["--fault", fault]);
    }
    if video {
        command.arg("--video").arg(dir.join("walk.mp4"));
    }
    assert!(run(&mut command).status.success());
}

/// What one tracking run left.
struct Tracked {
    output: Output,
    trajectory: Trajectory,
    stats: serde_json::Value,
    csv: String,
}

/// Tracks `input` with the classic model, `fast`, the CPU bundle adjustment; outputs into `out`.
fn track(input: &Path, out: &Path, extra: &[&str]) -> Tracked {
    track_with(input, out, &classic(), "fast", extra)
}

/// [`track`] with `model` and configuration preset `config`.
fn track_with(input: &Path, out: &Path, model: &Path, config: &str, extra: &[&str]) -> Tracked {
    let output = run(dvo360()
        .arg("track")
        .arg(input)
        .args(["--config", config, "--ba", "cpu", "--quiet"])
        .args(extra)
        .arg("--model")
        .arg(model)
        .arg("--out")
        .arg(out.join("est.tum"))
        .arg("--stats")
        .arg(out.join("stats.json"))
        .arg("--frames-csv")
        .arg(out.join("frames.csv")));
    let stats = std::fs::read_to_string(out.join("stats.json"))
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or(serde_json::Value::Null);
    Tracked {
        trajectory: read(&out.join("est.tum")),
        csv: std::fs::read_to_string(out.join("frames.csv")).unwrap_or_default(),
        stats,
        output,
    }
}

/// The clean walk and its ground truth, tracked once for every test of this binary.
fn clean() -> &'static (PathBuf, Trajectory) {
    static CLEAN: OnceLock<(PathBuf, Trajectory)> = OnceLock::new();
    CLEAN.get_or_init(|| {
        let dir = scratch("clean");
        synth(&dir, &[], true);
        let tracked = track(&dir.join("frames"), &dir, &[]);
        assert!(tracked.output.status.success());
        (dir, tracked.trajectory)
    })
}

/// ATE rmse (Sim(3)) of `estimate` against `truth` over the frames of `truth` not in `excluded`.
fn ate_outside(truth: &Trajectory, estimate: &Trajectory, excluded: &[usize]) -> f64 {
    let kept: Vec<usize> = (0..truth.len()).filter(|i| !excluded.contains(i)).collect();
    let reference = Trajectory::new(
        kept.iter().map(|&i| truth.timestamps[i]).collect(),
        kept.iter().map(|&i| truth.poses[i]).collect(),
    )
    .unwrap();
    evaluate(&reference, estimate, &EvalOptions::default())
        .unwrap()
        .ate
        .rmse
}

/// The written frames a fault touched, from `faults.json`.
fn faulted(dir: &Path) -> Vec<usize> {
    let faults: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("faults.json")).unwrap()).unwrap();
    faults["faulted_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect()
}

/// The rows of the per-frame table, split into fields, without the header.
fn rows(csv: &str) -> Vec<Vec<String>> {
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(dvo360_app::health::FRAMES_CSV_HEADER), "{csv}");
    lines.map(|l| l.split(',').map(str::to_owned).collect()).collect()
}

/// Tracks the walk with `fault`, checks what every faulted run must give, and returns the run, the ground
/// truth, the faulted frames and the ATE outside them against the clean run's over the same frames.
fn faulted_run(label: &str, fault: &str) -> (Tracked, Vec<usize>, f64, f64) {
    faulted_run_ending(label, fault, 0)
}

/// [`faulted_run`] of a run that ends with exit status `code`.
fn faulted_run_ending(label: &str, fault: &str, code: i32) -> (Tracked, Vec<usize>, f64, f64) {
    let (clean_dir, clean_estimate) = clean();
    let dir = scratch(label);
    synth(&dir, &[fault], false);
    let rendered_truth = read(&dir.join("groundtruth.tum"));
    let faulted = faulted(&dir);
    let tracked = track(&dir.join("frames"), &dir, &[]);
    assert_eq!(tracked.output.status.code(), Some(code), "{fault}");
    // Every frame has a finite pose and a state.
    assert_eq!(tracked.trajectory.len(), rendered_truth.len(), "{fault}");
    assert!(
        tracked
            .trajectory
            .poses
            .iter()
            .all(|p| p.to_array().iter().all(|v| v.is_finite())),
        "{fault}: a pose is not finite"
    );
    let rows = rows(&tracked.csv);
    assert_eq!(rows.len(), rendered_truth.len(), "{fault}");
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row[0], i.to_string());
        assert!(
            ["tracking", "degraded", "lost"].contains(&row[2].as_str()),
            "{row:?}"
        );
    }
    let (ate, clean_ate) = ates_outside(clean_dir, clean_estimate, &dir, &tracked, &faulted);
    eprintln!("{fault}: ATE outside the fault {ate:.4} m, clean {clean_ate:.4} m");
    (tracked, faulted, ate, clean_ate)
}

/// The ATE outside the `faulted` frames of the run `tracked` of the sequence in `dir`, and that of the clean
/// run `clean_estimate` of the sequence in `clean_dir` over the same frames (a drop keeps fewer frames, at the
/// times they had). An image folder is timed by --fps, so after a drop the frames are compared with the
/// ground truth by number.
fn ates_outside(
    clean_dir: &Path,
    clean_estimate: &Trajectory,
    dir: &Path,
    tracked: &Tracked,
    faulted: &[usize],
) -> (f64, f64) {
    let rendered_truth = read(&dir.join("groundtruth.tum"));
    let truth = Trajectory::new(
        tracked.trajectory.timestamps.clone(),
        rendered_truth.poses.clone(),
    )
    .unwrap();
    let clean_truth = read(&clean_dir.join("groundtruth.tum"));
    let faulted_times: Vec<f64> = faulted.iter().map(|&i| rendered_truth.timestamps[i]).collect();
    let clean_excluded: Vec<usize> = (0..clean_truth.len())
        .filter(|&i| {
            let t = clean_truth.timestamps[i];
            faulted_times.contains(&t) || !rendered_truth.timestamps.contains(&t)
        })
        .collect();
    let clean_ate = ate_outside(&clean_truth, clean_estimate, &clean_excluded);
    (ate_outside(&truth, &tracked.trajectory, faulted), clean_ate)
}

fn assert_within_bound(fault: &str, ate: f64, clean_ate: f64) {
    assert!(
        ate <= 1.5 * clean_ate + 0.002,
        "{fault}: ATE outside the fault {ate} m against {clean_ate} m clean"
    );
}

/// The run lost tracking exactly over `frames`, skipped them as `cause` and interpolated their poses.
fn assert_lost_over(tracked: &Tracked, frames: &[usize], cause: &str) {
    let spans = tracked.stats["health"]["spans"].as_array().unwrap();
    let lost: Vec<&serde_json::Value> = spans.iter().filter(|s| s["state"] == "lost").collect();
    assert_eq!(lost.len(), 1, "{spans:?}");
    let (first, last) = (*frames.first().unwrap(), *frames.last().unwrap());
    assert_eq!(lost[0]["first_frame"], first, "{spans:?}");
    assert_eq!(lost[0]["last_frame"], last, "{spans:?}");
    assert_eq!(lost[0]["cause"], cause);
    assert_eq!(tracked.stats["frames_skipped_unusable"], frames.len());
    assert_eq!(tracked.stats["health"]["lost"], frames.len());
    let rows = rows(&tracked.csv);
    for &f in frames {
        assert_eq!(rows[f][2..5], ["lost", "interpolated", cause], "frame {f}");
    }
    let stderr = String::from_utf8_lossy(&tracked.output.stderr);
    assert!(
        stderr.contains(&format!("frame {first} (t = ")) && stderr.contains("tracking lost"),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!(
            "lost from frame {first} to {last} ({} frames), now",
            frames.len()
        )),
        "{stderr}"
    );
}

#[test]
fn black_frames_are_skipped_reported_and_leave_the_rest_of_the_walk_as_it_was() {
    let (tracked, frames, ate, clean_ate) = faulted_run("black", "black:22:15");
    assert_eq!(frames, (22..37).collect::<Vec<_>>());
    assert_lost_over(&tracked, &frames, "black");
    assert_within_bound("black", ate, clean_ate);
}

#[test]
fn saturated_frames_are_skipped_and_reported() {
    let (tracked, frames, ate, clean_ate) = faulted_run("saturated", "saturated:30:8");
    assert_lost_over(&tracked, &frames, "saturated");
    assert_within_bound("saturated", ate, clean_ate);
}

#[test]
fn a_clean_walk_is_tracking_throughout() {
    let (dir, _) = clean();
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("stats.json")).unwrap()).unwrap();
    let health = &stats["health"];
    assert_eq!(health["tracking"], 64, "{health}");
    assert_eq!(health["spans"].as_array().unwrap().len(), 0, "{health}");
    assert_eq!(stats["frames_skipped_unusable"], 0);
    assert_eq!(health["poses"]["extrapolated"], 0);
}

#[test]
fn a_trailing_run_of_black_frames_is_extrapolated_and_reported_as_open() {
    let dir = scratch("trailing");
    synth(&dir, &["black:56:8"], false);
    let tracked = track(&dir.join("frames"), &dir, &[]);
    assert!(tracked.output.status.success());
    assert_eq!(tracked.trajectory.len(), 64);
    let rows = rows(&tracked.csv);
    for row in &rows[56..] {
        assert_eq!(row[2..5], ["lost", "extrapolated", "black"], "{row:?}");
    }
    assert_eq!(tracked.stats["health"]["poses"]["extrapolated"], 8);
    let stderr = String::from_utf8_lossy(&tracked.output.stderr);
    assert!(
        stderr.contains("lost from frame 56 to 63 (8 frames) at the end of the input"),
        "{stderr}"
    );
    // The extrapolated poses continue the walk: they stay within 0.2 m of the truth after alignment.
    let truth = read(&dir.join("groundtruth.tum"));
    let ate = ate_outside(&truth, &tracked.trajectory, &[]);
    assert!(ate < 0.2, "ATE {ate} m with the extrapolated tail");
}

#[test]
fn a_jump_leaves_the_rest_of_the_walk_as_it_was() {
    // Six frames left out (the folder's frames are timed by --fps, so the tracker sees one large step).
    // The step is found on the trajectory once the run ends: frame 30 is a degraded span of its own,
    // caused by a jump, in the statistics, the frame table and on stderr.
    let (tracked, frames, ate, clean_ate) = faulted_run("drop", "drop:30:6");
    assert_eq!(frames, [30]);
    assert_eq!(tracked.stats["frames"], tracked.trajectory.len());
    assert_within_bound("drop", ate, clean_ate);
    let spans = tracked.stats["health"]["spans"].as_array().unwrap();
    let jumps: Vec<(u64, u64)> = spans
        .iter()
        .filter(|s| s["cause"] == "jump")
        .map(|s| {
            (
                s["first_frame"].as_u64().unwrap(),
                s["last_frame"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(jumps, [(30, 30)], "{spans:?}");
    let rows: Vec<Vec<&str>> = tracked
        .csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!((rows[30][2], rows[30][4]), ("degraded", "jump"));
    let stderr = String::from_utf8_lossy(&tracked.output.stderr);
    assert!(
        stderr.contains("frame 30 (t = 1.000 s): degraded (jump"),
        "{stderr}"
    );
    // The clean walk has none.
    let clean: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(clean().0.join("stats.json")).unwrap()).unwrap();
    assert!(
        clean["health"]["spans"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["cause"] != "jump"),
        "{}",
        clean["health"]
    );
}

#[test]
fn a_frozen_picture_is_skipped_reported_and_leaves_the_rest_of_the_walk_as_it_was() {
    // The picture frozen for six frames (each a repeat of frame 29) while the camera walks on: skipped like
    // a black frame and posed between the frames around the stall.
    let (tracked, frames, ate, clean_ate) = faulted_run("frozen", "frozen:30:6");
    assert_eq!(frames, (30..36).collect::<Vec<_>>());
    assert_lost_over(&tracked, &frames, "frozen");
    assert_within_bound("frozen", ate, clean_ate);
}

#[test]
fn noise_frames_are_withdrawn_reported_and_leave_the_rest_of_the_walk_as_it_was() {
    // Frames that can be encoded but match nothing: tracked, registered poorly and withdrawn from the map
    // (`recovery = on`), posed between the frames around them. The reference keeps them as keyframes, and the
    // walk after them is off by 0.15 m.
    let (tracked, frames, ate, clean_ate) = faulted_run("noise", "noise:30:3");
    assert_eq!(frames, [30, 31, 32]);
    assert_eq!(tracked.stats["frames_withdrawn"], 3);
    let rows = rows(&tracked.csv);
    for &f in &frames {
        assert_eq!(
            rows[f][2..5],
            ["degraded", "interpolated", "low_confidence"],
            "frame {f}"
        );
    }
    let spans = tracked.stats["health"]["spans"].as_array().unwrap();
    assert_eq!(spans.len(), 1, "{spans:?}");
    assert_eq!(spans[0]["first_frame"], 30, "{spans:?}");
    let stderr = String::from_utf8_lossy(&tracked.output.stderr);
    assert!(
        stderr.contains("frame 30 (t = ") && stderr.contains("tracking degraded (low update confidence)"),
        "{stderr}"
    );
    assert_within_bound("noise", ate, clean_ate);
}

#[test]
fn a_card_over_the_lens_ends_the_map_and_the_walk_after_it_is_a_segment_of_its_own() {
    // Sixteen frames of the same textured card: its first frames register poorly and look like nothing the
    // map holds, so they are withdrawn until the map counts as lost; the card is a coherent picture, so a new
    // segment starts on it, waits for motion, and begins again on the first frame of the walk after the card.
    // That segment never registers against the map before the card (the camera walked on a metre), so the run
    // ends with two trajectories, each tracked as well as the clean run over the same frames.
    let (tracked, frames, _, _) = faulted_run_ending("cover", "cover:24:16", 5);
    assert_eq!(frames, (24..40).collect::<Vec<_>>());
    assert_eq!(
        tracked.stats["frames_withdrawn"],
        dvo360_core::track::WITHDRAW_LIMIT
    );
    assert_eq!(tracked.stats["maps_reseeded"], 1);
    let segments = tracked.stats["segments"].as_array().unwrap();
    assert_eq!(segments.len(), 2, "{segments:?}");
    let restart = segments[1]["first_frame"].as_u64().unwrap() as usize;
    assert_eq!(restart, 24 + dvo360_core::track::WITHDRAW_LIMIT, "{segments:?}");
    let rows = rows(&tracked.csv);
    for (f, row) in rows.iter().enumerate().take(restart).skip(24) {
        assert_eq!(row[2], if f < 28 { "degraded" } else { "lost" }, "frame {f}");
        assert_eq!(row[4], "low_confidence", "frame {f}");
    }
    let stderr = String::from_utf8_lossy(&tracked.output.stderr);
    assert!(
        stderr.contains("frame 24 (t = ")
            && stderr.contains("trajectory has 2 segments that could not be joined"),
        "{stderr}"
    );
    let (clean_dir, clean_estimate) = clean();
    let truth = read(&clean_dir.join("groundtruth.tum"));
    for (first, end) in [(0, restart), (restart, 64)] {
        let excluded: Vec<usize> = (0..64)
            .filter(|f| !(first..end).contains(f) || frames.contains(f))
            .collect();
        let (ate, clean_ate) = (
            ate_outside(&truth, &tracked.trajectory, &excluded),
            ate_outside(&truth, clean_estimate, &excluded),
        );
        eprintln!("segment from frame {first}: ATE outside the card {ate:.4} m, clean {clean_ate:.4} m");
        assert_within_bound(&format!("segment from frame {first}"), ate, clean_ate);
    }
}

#[test]
fn a_fast_spin_is_followed_by_turning_the_prediction_to_the_measured_heading() {
    // 180° in three frames, 60° a frame: far beyond the correlation window, and the motion model then
    // predicts half a frame's turn after the camera has stopped. The predictions are turned to the heading
    // the circular alignment of the pictures measures. The ATE outside the spin is about twice the clean
    // run's here (0.0100 against 0.0052 m), short of the 1.5× bound of the other faults; with the reference's
    // prediction (`recovery = off`) the walk after the spin is lost (0.45 m).
    let (tracked, frames, ate, clean_ate) = faulted_run("spin", "spin:30:3");
    assert_eq!(frames, [30, 31, 32]);
    let realigned = tracked.stats["headings_realigned"].as_u64().unwrap();
    assert!((3..=6).contains(&realigned), "{realigned} predictions turned");
    // The turned frames are reported as a degraded span, from the spin's first frame, never as lost.
    let spans = tracked.stats["health"]["spans"].as_array().unwrap();
    assert_eq!(spans.len(), 1, "{spans:?}");
    assert_eq!(
        (&spans[0]["state"], &spans[0]["first_frame"], &spans[0]["cause"]),
        (&"degraded".into(), &30.into(), &"fast_turn".into()),
        "{spans:?}"
    );
    let rows = rows(&tracked.csv);
    for &f in &frames {
        assert_eq!(rows[f][2], "degraded", "frame {f}");
        assert_eq!(rows[f][4], "fast_turn", "frame {f}");
    }
    let stderr = String::from_utf8_lossy(&tracked.output.stderr);
    assert!(
        stderr.contains("frame 30 (t = ") && stderr.contains("tracking degraded (fast turn"),
        "{stderr}"
    );
    assert_eq!(tracked.stats["frames_withdrawn"], 0);
    assert!(
        ate <= 2.5 * clean_ate + 0.002,
        "spin: ATE outside the fault {ate} m against {clean_ate} m clean"
    );
    let spin = common::scratch_path("robust", "spin");
    let off = track(
        &spin.join("frames"),
        &scratch("spin-off"),
        &["--set", "recovery=off"],
    );
    assert_eq!(off.stats["headings_realigned"], 0);
    let truth = read(&spin.join("groundtruth.tum"));
    let off_ate = ate_outside(&truth, &off.trajectory, &frames);
    assert!(off_ate > 10.0 * ate, "recovery off: {off_ate} m, on: {ate} m");
}

#[test]
fn the_default_model_keeps_the_walk_around_a_fast_spin_within_the_bound() {
    // The default model and configuration on the spin above. While the spin's first keyframe is in the
    // optimisation window the keyframes before it are held (§7.11); without that the ATE outside the spin was
    // 1.91× the clean run's here (0.0063 against 0.0033 m), with it 1.26× (0.0041 m). The allowance for the
    // rounding of other CPUs is a quarter of the other faults': the clean run is more accurate.
    let spin = scratch("spin-default");
    synth(&spin, &["spin:30:3"], false);
    let frames = faulted(&spin);
    assert_eq!(frames, [30, 31, 32]);
    let (clean_dir, _) = clean();
    let clean = track_with(
        &clean_dir.join("frames"),
        &scratch("clean-default"),
        &das128(),
        "default",
        &[],
    );
    let spun = track_with(&spin.join("frames"), &spin, &das128(), "default", &[]);
    assert!(clean.output.status.success() && spun.output.status.success());
    assert!(spun.stats["headings_realigned"].as_u64().unwrap() >= 3);
    let clean_ate = ate_outside(
        &read(&clean_dir.join("groundtruth.tum")),
        &clean.trajectory,
        &frames,
    );
    let ate = ate_outside(&read(&spin.join("groundtruth.tum")), &spun.trajectory, &frames);
    eprintln!("spin, default model: ATE outside the fault {ate:.4} m, clean {clean_ate:.4} m");
    assert!(
        ate <= 1.5 * clean_ate + 0.0005,
        "spin, default model: ATE outside the fault {ate} m against {clean_ate} m clean"
    );
}

/// The run ended with exit status 0, in one segment.
fn assert_one_segment(tracked: &Tracked) {
    assert_eq!(tracked.output.status.code(), Some(0));
    assert_eq!(tracked.stats["segments"].as_array().unwrap().len(), 1);
}

/// The room walk of `seed` clean and with `fault`, tracked with the default model and configuration: the
/// faulted run, the faulted frames and the ATE outside them against the clean run's over the same frames.
fn default_model_run(seed: u64, fault: &str) -> (Tracked, Vec<usize>, f64, f64) {
    let label = fault.split(':').next().unwrap();
    let clean_dir = scratch(&format!("clean-{seed}-{label}-default"));
    let faulted_dir = scratch(&format!("{label}-{seed}-default"));
    synth_seeded(&clean_dir, seed, &[], false);
    synth_seeded(&faulted_dir, seed, &[fault], false);
    let frames = faulted(&faulted_dir);
    let clean = track_with(&clean_dir.join("frames"), &clean_dir, &das128(), "default", &[]);
    let tracked = track_with(
        &faulted_dir.join("frames"),
        &faulted_dir,
        &das128(),
        "default",
        &[],
    );
    assert!(clean.output.status.success());
    let (ate, clean_ate) = ates_outside(&clean_dir, &clean.trajectory, &faulted_dir, &tracked, &frames);
    eprintln!("{fault}, seed {seed}, default model: ATE outside {ate:.4} m, clean {clean_ate:.4} m");
    (tracked, frames, ate, clean_ate)
}

#[test]
fn the_default_model_carries_a_map_just_initialised_across_saturated_frames() {
    // Seed 25 with the default model and configuration: the map is initialised at frame 29 from keyframes
    // four frames apart (the motion probe rejected the frames between), and eight saturated frames follow at
    // once. The first frame after them is nine frames after the newest keyframe, a bit over two of the last
    // keyframe step's spans. Its prediction takes the damped step once and the rest of the gap whole
    // (docs/pipeline.md §7.10); taking the four-frame step damped once per frame skipped, as before, put it
    // 18 frames on instead of 9, every frame after the gap was withdrawn, and the run ended in two segments
    // (exit 5, the second never initialised: ATE outside the fault 0.37 m).
    let (tracked, frames, ate, clean_ate) = default_model_run(25, "saturated:30:8");
    assert_eq!(frames, (30..38).collect::<Vec<_>>());
    assert_eq!(tracked.output.status.code(), Some(0));
    assert_eq!(tracked.stats["frames_withdrawn"], 0);
    assert_eq!(tracked.stats["segments"].as_array().unwrap().len(), 1);
    assert_lost_over(&tracked, &frames, "saturated");
    assert_within_bound("saturated after initialisation", ate, clean_ate);
}

#[test]
fn noise_before_initialisation_is_left_out_of_the_first_keyframes() {
    // Seed 23 with the default model and configuration: three noise frames at frame 30, while the map still
    // waits for its eighth keyframe. The motion probe takes noise for motion; before the rule for pictures
    // unlike the frames before them (§7.11), the first noise frame completed the initial map, the walk after
    // it never registered against that map, and the run ended in two segments (exit 5, the second from frame
    // 42; ATE outside the noise 0.59 m over the whole walk).
    let (tracked, frames, ate, clean_ate) = default_model_run(23, "noise:30:3");
    assert_eq!(frames, [30, 31, 32]);
    assert_one_segment(&tracked);
    assert_eq!(tracked.stats["frames_withdrawn"], 3);
    let rows = rows(&tracked.csv);
    for &f in &frames {
        assert_eq!(
            rows[f][2..5],
            ["degraded", "interpolated", "incoherent"],
            "frame {f}"
        );
    }
    let spans = tracked.stats["health"]["spans"].as_array().unwrap();
    assert!(
        spans
            .iter()
            .any(|s| s["first_frame"] == 30 && s["cause"] == "incoherent"),
        "{spans:?}"
    );
    assert_within_bound("noise before initialisation", ate, clean_ate);
}

#[test]
fn a_card_over_the_lens_before_initialisation_is_left_out_of_the_first_keyframes() {
    // Seed 26 with the default model and configuration: sixteen frames of the same card at frame 24, while
    // the map still waits for its eighth keyframe. The first card frame is unlike the frame before it and is
    // left out as noise is; the second is like the first, so it completed the initial map, nothing after the
    // card registered against it, and the run ended in two segments (exit 5, 11.8 times the clean run's ATE
    // in the worse). A run of left-out frames now goes on while its frames are like its first and unlike the
    // map's keyframes, for up to a second (docs/pipeline.md §7.11).
    let (tracked, frames, ate, clean_ate) = default_model_run(26, "cover:24:16");
    assert_eq!(frames, (24..40).collect::<Vec<_>>());
    assert_one_segment(&tracked);
    assert_eq!(tracked.stats["frames_withdrawn"], 16);
    let rows = rows(&tracked.csv);
    for &f in &frames {
        assert_eq!(rows[f][3..5], ["interpolated", "incoherent"], "frame {f}");
    }
    assert_eq!(rows[40][4], "", "the walk after the card is taken in again");
    assert_within_bound("card before initialisation", ate, clean_ate);
}

#[test]
fn the_walk_after_black_frames_before_initialisation_is_taken_in_again() {
    // Seed 21 with the default model and configuration: fifteen black frames at frame 22, before
    // initialisation. The first frame after them is unlike the black frame before it and unlike the keyframes
    // (the camera walked on half a metre), and is left out; the walk after it is like that frame. Had it begun
    // a run of left-out frames as a card's first frame does, every frame to the end of the walk would have been
    // left out (20.9 times the clean run's ATE outside the black frames).
    let (tracked, frames, ate, clean_ate) = default_model_run(21, "black:22:15");
    assert_eq!(frames, (22..37).collect::<Vec<_>>());
    assert_one_segment(&tracked);
    assert_eq!(tracked.stats["frames_skipped_unusable"], 15);
    assert_eq!(tracked.stats["frames_withdrawn"], 1);
    assert_within_bound("black before initialisation", ate, clean_ate);
}

#[test]
fn frames_dropped_just_before_initialisation_leave_the_frames_before_the_gap_where_they_were() {
    // Seed 24 with the default model and configuration: six frames dropped at frame 30, while the map still
    // waits for its eighth keyframe. The motion probe rejected frames 28 and 29 (too little motion since
    // keyframe 27), and frame 30, nine frames of motion on, became the eighth keyframe. The folder's frames
    // are evenly timed, so placed by timestamp frames 28 and 29 took a third and two thirds of that jump
    // (ATE outside the drop 5.1 times the clean run's). The probe's flows say they moved a ninth and two
    // ninths of it, and they are placed so (docs/pipeline.md §7.9).
    let (tracked, frames, ate, clean_ate) = default_model_run(24, "drop:30:6");
    assert_eq!(frames, [30]);
    assert_one_segment(&tracked);
    let rows = rows(&tracked.csv);
    for f in [28, 29] {
        assert_eq!(rows[f][3], "interpolated", "frame {f}");
    }
    assert_eq!(rows[30][2..5], ["degraded", "tracked", "jump"]);
    assert_within_bound("drop before initialisation", ate, clean_ate);
}

#[test]
fn a_spin_before_initialisation_does_not_carry_its_turn_into_the_frames_after_it() {
    // Seed 23 with the default model and configuration: the walk initialises at frame 43, so the spin at
    // frame 30 comes while the map has six keyframes. The spin's first keyframe is turned to the measured
    // heading; the motion model then continued the turn from the keyframe before it (180° in seven frames)
    // onto every frame after it, each turned back by the signatures (20 predictions turned), and the map
    // initialised across the turn at a confidence of 0.07–0.1, was lost at frame 49 and ended in two
    // segments (exit 5, 75 times the clean run's ATE in its worst). Before initialisation the pose of a
    // turned keyframe is now the prediction until the next keyframe (docs/pipeline.md §7.11).
    let (tracked, frames, ate, clean_ate) = default_model_run(23, "spin:30:3");
    assert_eq!(frames, [30, 31, 32]);
    assert_one_segment(&tracked);
    let realigned = tracked.stats["headings_realigned"].as_u64().unwrap();
    assert!((3..=10).contains(&realigned), "{realigned} predictions turned");
    assert_eq!(tracked.stats["health"]["lost"], 0);
    let spans = tracked.stats["health"]["spans"].as_array().unwrap();
    assert!(
        spans
            .iter()
            .any(|s| s["first_frame"] == 30 && s["cause"] == "fast_turn"),
        "{spans:?}"
    );
    assert_within_bound("spin before initialisation, default model", ate, clean_ate);
}

#[test]
fn a_spin_among_the_first_keyframes_is_turned_out_before_the_initial_optimisation() {
    // The walk initialises at frame 15; a spin at frame 6 would enter the initial optimisation with its
    // frames a whole turn from their truth (recovery off: 0.13 m). Turned to the measured heading, the frames
    // that only turned show the probe no motion, initialisation waits for translation, and the walk stays
    // within the bound (0.0066 against 0.0054 m clean).
    let (tracked, frames, ate, clean_ate) = faulted_run("spin-early", "spin:6:3");
    assert_eq!(frames, [6, 7, 8]);
    let realigned = tracked.stats["headings_realigned"].as_u64().unwrap();
    assert!(realigned >= 3, "{realigned} predictions turned");
    assert_within_bound("spin before initialisation", ate, clean_ate);
    let spin = common::scratch_path("robust", "spin-early");
    let off = track(
        &spin.join("frames"),
        &scratch("spin-early-off"),
        &["--set", "recovery=off"],
    );
    let truth = read(&spin.join("groundtruth.tum"));
    let off_ate = ate_outside(&truth, &off.trajectory, &frames);
    assert!(off_ate > 10.0 * ate, "recovery off: {off_ate} m, on: {ate} m");
}

/// Renders `frames` frames of a walk through `scene` (seed 21, 512×256) into `dir`.
fn synth_scene(dir: &Path, scene: &str, frames: usize) {
    assert!(
        run(dvo360().arg("synth").arg(dir).args([
            "--scene",
            scene,
            "--frames",
            &frames.to_string(),
            "--seed",
            "21",
            "--size",
            "512x256",
        ]))
        .status
        .success()
    );
}

/// `truth`'s poses at the frames `frames`, timed like `estimate`'s frames (an image folder is timed by --fps).
fn truth_at(truth: &Trajectory, estimate: &Trajectory, frames: &[usize]) -> Trajectory {
    Trajectory::new(
        frames.iter().map(|&f| estimate.timestamps[f]).collect(),
        frames.iter().map(|&f| truth.poses[f]).collect(),
    )
    .unwrap()
}

/// ATE rmse (Sim(3)) of `estimate` against `truth`.
fn ate(truth: &Trajectory, estimate: &Trajectory) -> f64 {
    evaluate(truth, estimate, &EvalOptions::default())
        .unwrap()
        .ate
        .rmse
}

#[test]
fn a_cut_to_another_place_ends_in_separate_segments_and_says_so() {
    // The first 40 frames of the room walk, then 64 frames of a walk down a street: nothing after the cut
    // resembles the map, so its frames are withdrawn until the map counts as lost, a new segment starts on the
    // street, and the two can never be joined. The run says so in its exit status, writes each segment as its
    // own trajectory, and each is tracked as well as the clean run of its walk over the same frames.
    const CUT: usize = 40;
    const STREET: usize = 64;
    let total = CUT + STREET;
    let (clean_dir, clean_estimate) = clean();
    let dir = scratch("cut");
    let street = dir.join("street");
    synth_scene(&street, "street", STREET);
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for i in 0..total {
        let source = if i < CUT {
            clean_dir.join(format!("frames/{i:06}.png"))
        } else {
            street.join(format!("frames/{:06}.png", i - CUT))
        };
        std::fs::copy(&source, frames.join(format!("{i:06}.png"))).unwrap();
    }
    let tracked = track(&frames, &dir, &[]);
    assert_eq!(tracked.output.status.code(), Some(5));
    let stderr = String::from_utf8_lossy(&tracked.output.stderr);
    assert!(
        stderr.contains("trajectory has 2 segments that could not be joined"),
        "{stderr}"
    );
    assert_eq!(tracked.trajectory.len(), total);
    assert_eq!(tracked.stats["trajectories"], 2);
    let segments = tracked.stats["segments"].as_array().unwrap();
    assert_eq!(segments.len(), 2, "{segments:?}");
    assert!(segments.iter().all(|s| s["joined_to"].is_null()), "{segments:?}");
    let restart = segments[1]["first_frame"].as_u64().unwrap() as usize;
    assert!(
        (CUT..CUT + 2 * dvo360_core::track::WITHDRAW_LIMIT).contains(&restart),
        "{segments:?}"
    );
    // Each segment is a trajectory of its own, the first up to the restart.
    let first = read(&dir.join("est.segment-1.tum"));
    let second = read(&dir.join("est.segment-2.tum"));
    assert!(!dir.join("est.segment-3.tum").exists());
    assert_eq!(first.len(), restart);
    assert_eq!(second.len(), total - restart);
    assert_eq!(first.timestamps[..], tracked.trajectory.timestamps[..restart]);
    assert_eq!(second.timestamps[..], tracked.trajectory.timestamps[restart..]);

    // The room's frames before the cut, against the clean run over the same frames.
    let room_truth = read(&clean_dir.join("groundtruth.tum"));
    let before: Vec<usize> = (0..CUT).collect();
    let room_ate = ate(
        &truth_at(&room_truth, &tracked.trajectory, &before),
        &tracked.trajectory,
    );
    let room_clean = ate(&truth_at(&room_truth, clean_estimate, &before), clean_estimate);
    eprintln!("room: ATE {room_ate:.4} m, clean {room_clean:.4} m");
    assert_within_bound("the room before the cut", room_ate, room_clean);
    // The street's frames of the new segment, against the street walk tracked on its own from the same frame.
    let alone = dir.join("alone");
    std::fs::create_dir_all(alone.join("frames")).unwrap();
    for i in restart - CUT..STREET {
        std::fs::copy(
            street.join(format!("frames/{i:06}.png")),
            alone.join(format!("frames/{:06}.png", i + CUT - restart)),
        )
        .unwrap();
    }
    let street_alone = track(&alone.join("frames"), &alone, &[]);
    assert!(street_alone.output.status.success());
    // Both timed from the segment's first frame, against the street's ground truth over its frames.
    let street_truth = read(&street.join("groundtruth.tum"));
    let since = |t: &Trajectory| {
        Trajectory::new(
            t.timestamps.iter().map(|s| s - t.timestamps[0]).collect(),
            t.poses.clone(),
        )
        .unwrap()
    };
    let own: Vec<usize> = (restart - CUT..STREET).collect();
    let second = since(&second);
    let truth = Trajectory::new(
        second.timestamps.clone(),
        own.iter().map(|&f| street_truth.poses[f]).collect(),
    )
    .unwrap();
    let street_ate = ate(&truth, &second);
    let street_alone = ate(&truth, &since(&street_alone.trajectory));
    eprintln!("street: ATE {street_ate:.4} m, alone {street_alone:.4} m");
    assert_within_bound("the street after the cut", street_ate, street_alone);
}

#[test]
fn recovery_changes_nothing_on_a_clean_walk() {
    let (dir, _) = clean();
    let out = scratch("clean-off");
    let off = track(&dir.join("frames"), &out, &["--set", "recovery=off"]);
    assert_eq!(
        std::fs::read(dir.join("est.tum")).unwrap(),
        std::fs::read(out.join("est.tum")).unwrap(),
        "the clean walk's trajectory with recovery on and off"
    );
    assert_eq!(off.stats["config"]["recovery"], "off");
}

#[test]
fn unusable_frames_can_be_tracked_as_the_reference_does() {
    let dir = scratch("track-unusable");
    synth(&dir, &["black:40:4"], false);
    let tracked = track(
        &dir.join("frames"),
        &dir,
        &["--set", "unusable_frames=track", "--set", "recovery=off"],
    );
    assert!(tracked.output.status.success());
    assert_eq!(tracked.stats["frames_skipped_unusable"], 0);
    assert_eq!(tracked.stats["config"]["unusable_frames"], "track");
    // Still reported as lost, from their pixels, but posed as keyframes.
    let rows = rows(&tracked.csv);
    for row in &rows[40..44] {
        assert_eq!(row[2..5], ["lost", "tracked", "black"], "{row:?}");
    }
}

#[test]
fn output_paths_are_checked_before_the_first_frame() {
    let (dir, _) = clean();
    let out = scratch("outputs");
    let frames = dir.join("frames");
    let fails_with = |args: &[&std::ffi::OsStr], needles: &[&str]| {
        let output = run(dvo360()
            .arg("track")
            .arg(&frames)
            .args(["--ba", "cpu", "--quiet"])
            .args(args));
        assert_eq!(output.status.code(), Some(1), "{args:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        for needle in needles {
            assert!(
                stderr.contains(needle),
                "{args:?}: `{needle}` missing from {stderr}"
            );
        }
        // Nothing was tracked.
        assert!(!stderr.contains("tracked"), "{stderr}");
    };
    let missing = out.join("no-such-folder");
    let est = out.join("est.tum");
    for flag in ["--out", "--stats", "--plot", "--ply", "--kitti", "--frames-csv"] {
        let path = missing.join("file");
        let mut args = vec![std::ffi::OsStr::new(flag), path.as_os_str()];
        if flag != "--out" {
            args.extend([std::ffi::OsStr::new("--out"), est.as_os_str()]);
        }
        fails_with(&args, &[flag, &missing.display().to_string(), "does not exist"]);
    }
    fails_with(
        &[std::ffi::OsStr::new("--out"), out.as_os_str()],
        &["--out", "is a folder"],
    );
    fails_with(
        &[
            std::ffi::OsStr::new("--out"),
            est.as_os_str(),
            std::ffi::OsStr::new("--kitti"),
            est.as_os_str(),
        ],
        &["--kitti", "--out names the same file"],
    );
    // The checks leave no file behind.
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
}

#[test]
fn a_video_cut_short_keeps_the_frames_before_the_damage() {
    let (dir, _) = clean();
    let out = scratch("cut");
    let bytes = std::fs::read(dir.join("walk.mp4")).unwrap();
    let cut = out.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let output = run(dvo360()
        .arg("track")
        .arg(&cut)
        .args(["--config", "fast", "--size", "512x256", "--ba", "cpu", "--quiet"])
        .arg("--model")
        .arg(classic())
        .arg("--out")
        .arg(out.join("est.tum")));
    assert_eq!(output.status.code(), Some(3));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("truncated") && stderr.contains("cut.mp4"),
        "{stderr}"
    );
    let posed = read(&out.join("est.tum")).len();
    assert!(posed > 10 && posed < 64, "{posed} frames posed");
}

#[test]
fn the_gpu_probe_of_ba_auto_prints_nothing_on_a_headless_machine() {
    let (dir, _) = clean();
    let out = scratch("headless");
    let frames = out.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for i in 0..10 {
        let name = format!("{i:06}.png");
        std::fs::copy(dir.join("frames").join(&name), frames.join(&name)).unwrap();
    }
    let track = |ba: &str| {
        run(dvo360()
            .arg("track")
            .arg(&frames)
            .args(["--config", "fast", "--quiet", "--ba", ba])
            .arg("--model")
            .arg(classic())
            .arg("--out")
            .arg(out.join("est.tum"))
            .env_remove("XDG_RUNTIME_DIR"))
    };
    let auto = track("auto");
    assert!(auto.status.success());
    let stderr = String::from_utf8_lossy(&auto.stderr);
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{stderr}");
}

fn scratch(label: &str) -> PathBuf {
    common::scratch("robust", label)
}

#[test]
fn reading_ahead_gives_the_same_trajectory_bit_for_bit() {
    let (dir, _) = clean();
    for (label, input) in [("video", dir.join("walk.mp4")), ("images", dir.join("frames"))] {
        let serial = scratch(&format!("serial-{label}"));
        let ahead = scratch(&format!("ahead-{label}"));
        let size = ["--size", "512x256"];
        assert!(
            track(&input, &serial, &[&size[..], &["--read-ahead", "0"]].concat())
                .output
                .status
                .success()
        );
        assert!(
            track(&input, &ahead, &[&size[..], &["--read-ahead", "4"]].concat())
                .output
                .status
                .success()
        );
        let text = |d: &Path| std::fs::read_to_string(d.join("est.tum")).unwrap();
        assert_eq!(text(&serial), text(&ahead), "{label}");
        assert_eq!(read(&ahead.join("est.tum")).len(), 64);
    }
}

#[test]
fn encoding_ahead_gives_the_same_trajectory_bit_for_bit() {
    // A walk whose black frames are skipped before the tracker would encode them (the maps encoded ahead for
    // them go unused), and a video cut short (the frames before the damage, exit 3).
    let (dir, _) = clean();
    let black = scratch("ahead-black-input");
    synth(&black, &["black:22:6"], false);
    let out = scratch("ahead-cut-input");
    let bytes = std::fs::read(dir.join("walk.mp4")).unwrap();
    let cut = out.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    for (label, input, code) in [("black", black.join("frames"), 0), ("cut", cut, 3)] {
        let serial = scratch(&format!("encode-serial-{label}"));
        let ahead = scratch(&format!("encode-ahead-{label}"));
        let size = ["--size", "512x256"];
        let first = track(&input, &serial, &size);
        assert_eq!(first.output.status.code(), Some(code), "{label}");
        let second = track(&input, &ahead, &[&size[..], &["--encode-ahead"]].concat());
        assert_eq!(second.output.status.code(), Some(code), "{label}");
        let text = |d: &Path| std::fs::read_to_string(d.join("est.tum")).unwrap();
        assert_eq!(text(&serial), text(&ahead), "{label}");
        assert_eq!(first.csv, second.csv, "{label}");
        assert_eq!(
            first.stats["frames_skipped_unusable"], second.stats["frames_skipped_unusable"],
            "{label}"
        );
        if label == "black" {
            assert_eq!(second.stats["frames_skipped_unusable"], 6);
        }
        // With the encoder on its own thread the tracker only checks the maps it is handed.
        let encoder = |t: &Tracked| t.stats["timing_ms"]["encoder"].as_f64().unwrap();
        assert!(
            encoder(&second) < 0.01 * encoder(&first),
            "{label}: {} against {} ms",
            encoder(&second),
            encoder(&first)
        );
    }
}
