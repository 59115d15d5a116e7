//! End-to-end tests of `dvo360 track`: an image folder and a video rendered by `dvo360 synth`, the outputs,
//! the GPU assembly (lavapipe in CI) against the CPU one, a mid-run failure that keeps the poses so far,
//! grayscale/16-bit images (rejected unless `--convert-images`), and bad arguments.
//!
//! The sequence is 512×256 (the resolution the shipped models are validated at), 64 frames of the easy walk in
//! the room scene with seed 21. The tests of accuracy and timing name the training-free classic model, so that
//! their numbers hold whichever model is the default: ATE 0.30 % of the path from the frames and 0.39 % from
//! the H.264 video on this machine; the bounds (1 % and 1.5 %) leave room for other CPUs' rounding, and a
//! broken loop gives 50 % or more. The other tests run the default model, the learned das128 (0.17 % on the
//! frames with `fast`; bound 1 %).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

mod common;

use common::{classic, dvo360, read, run};

/// The rendered sequence, shared by the tests of this binary.
fn sequence() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("sequence");
        let out = run(dvo360()
            .arg("synth")
            .arg(&dir)
            .args([
                "--scene", "room", "--frames", "64", "--seed", "21", "--size", "512x256",
            ])
            .arg("--video")
            .arg(dir.join("walk.mp4")));
        assert!(out.status.success());
        dir
    })
}

fn ate_percent(stdout: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("ATE"))
        .expect("an ATE line");
    let start = line.find("m (").unwrap() + 3;
    line[start..].split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn tracks_an_image_folder_and_writes_every_output() {
    let seq = sequence();
    let out = scratch("folder");
    let output = run(dvo360()
        .arg("track")
        .arg(seq.join("frames"))
        .args(["--config", "fast", "--ba", "cpu"])
        .arg("--model")
        .arg(classic())
        .arg("--gt")
        .arg(seq.join("groundtruth.tum"))
        .arg("--out")
        .arg(out.join("est.tum"))
        .arg("--kitti")
        .arg(out.join("est.kitti"))
        .arg("--ply")
        .arg(out.join("points.ply"))
        .arg("--plot")
        .arg(out.join("plot.png"))
        .arg("--stats")
        .arg(out.join("stats.json")));
    assert!(output.status.success());
    let stdout = String::from_utf8_lossy(&output.stdout);
    let ate = ate_percent(&stdout);
    assert!(ate < 1.0, "ATE {ate} % of the path");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("warning"), "{stderr}");

    let estimate = read(&out.join("est.tum"));
    let truth = read(&seq.join("groundtruth.tum"));
    assert_eq!(estimate.len(), truth.len());
    assert_eq!(estimate.timestamps, truth.timestamps);
    assert_eq!(
        std::fs::read_to_string(out.join("est.kitti"))
            .unwrap()
            .lines()
            .count(),
        64
    );
    assert!(
        std::fs::read(out.join("points.ply"))
            .unwrap()
            .starts_with(b"ply\n")
    );
    assert!(image::open(out.join("plot.png")).is_ok());
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stats.json")).unwrap()).unwrap();
    assert_eq!(stats["frames"], 64);
    assert_eq!(stats["config"]["patches_per_frame"], "48");
    for module in [
        "encoder",
        "patchify",
        "correlation",
        "update",
        "ba",
        "bookkeeping",
    ] {
        assert!(stats["timing_ms"][module].as_f64().unwrap() >= 0.0, "{module}");
    }
    assert!(stats["peak_memory_bytes"].as_u64().unwrap() > 0);
    assert!(stats["evaluation"]["ate"]["rmse"].as_f64().unwrap() > 0.0);
    assert!(
        stats["evaluation"]["rpe"]["translation"]["rmse"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    assert_eq!(stats["evaluation"]["alignment"], "sim3");
    assert_eq!(stats["ba"], "cpu");

    // The same run with the GPU assembly. Single-precision normal equations agree with the CPU's to ~1e-6
    // relative, but keyframe decisions branch on thresholds, so trajectories drift apart slowly (0.27 % here
    // against the CPU's 0.30 %): the bound is half a percentage point of the path length.
    if dvo360_gpu::GpuContext::new(dvo360_gpu::AdapterChoice::Any).is_err() {
        eprintln!("SKIPPED the GPU comparison: no GPU adapter at all can be created here");
        return;
    }
    let output = run(dvo360()
        .arg("track")
        .arg(seq.join("frames"))
        .args(["--config", "fast", "--ba", "gpu"])
        .arg("--model")
        .arg(classic())
        .arg("--gt")
        .arg(seq.join("groundtruth.tum"))
        .arg("--out")
        .arg(out.join("gpu.tum")));
    assert!(output.status.success());
    assert_eq!(read(&out.join("gpu.tum")).len(), 64);
    let gpu = ate_percent(&String::from_utf8_lossy(&output.stdout));
    assert!((gpu - ate).abs() <= 0.5, "ATE {gpu} % (gpu) vs {ate} % (cpu)");
}

/// A car at 5 frames/s (1.5 m a frame) down a street: the flow the estimate computes between a keyframe's
/// neighbours stays under the culling threshold while the update cannot match across the gaps culling leaves.
/// With `keyframe_match_ratio = 0.7` a gap matched poorly is not culled; with 0 (the default, as the reference)
/// one keyframe in three or four is kept and the scale runs away.
#[test]
fn fast_driving_keeps_the_keyframes_whose_gap_the_update_cannot_match() {
    let seq = scratch("car");
    let out = run(dvo360().arg("synth").arg(&seq).args([
        "--scene", "driving", "--motion", "car", "--fps", "5", "--frames", "60", "--seed", "32", "--size",
        "512x256",
    ]));
    assert!(out.status.success());
    let track = |ratio: &str| {
        let stats = seq.join(format!("stats-{ratio}.json"));
        let output = run(dvo360()
            .arg("track")
            .arg(seq.join("frames"))
            .args([
                "--config", "fast", "--ba", "cpu", "--fps", "5", "--quiet", "--set",
            ])
            .arg(format!("keyframe_match_ratio={ratio}"))
            .arg("--model")
            .arg(common::das128())
            .arg("--gt")
            .arg(seq.join("groundtruth.tum"))
            .arg("--out")
            .arg(seq.join(format!("est-{ratio}.tum")))
            .arg("--stats")
            .arg(&stats));
        assert!(output.status.success());
        let stats: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(stats).unwrap()).unwrap();
        let ate = ate_percent(&String::from_utf8_lossy(&output.stdout));
        (
            ate,
            stats["keyframes"].as_u64().unwrap(),
            stats["keyframes_kept_unmatched"].as_u64().unwrap(),
        )
    };
    let (ate, keyframes, kept) = track("0.7");
    let (reference_ate, reference_keyframes, reference_kept) = track("0");
    // Measured: 1.48 % with 28 keyframes (16 kept), against 8.75 % with 17.
    assert_eq!(reference_kept, 0);
    assert!(
        kept >= 8 && keyframes >= reference_keyframes + 8,
        "{keyframes} ({kept} kept) against {reference_keyframes}"
    );
    assert!(
        ate < 3.0 && reference_ate > 2.0 * ate,
        "ATE {ate} % against {reference_ate} % culling on flow alone"
    );
}

#[test]
fn an_image_folder_timed_at_another_rate_than_its_ground_truth_is_evaluated_with_a_warning() {
    // The walk was rendered at 30 frames/s; read at 10 per second, its poses pair with every third
    // ground-truth pose by time, each with the wrong one.
    let seq = sequence();
    let out = scratch("rate");
    let output = run(dvo360()
        .arg("track")
        .arg(seq.join("frames"))
        .args([
            "--config", "fast", "--ba", "cpu", "--size", "256x128", "--fps", "10",
        ])
        .arg("--model")
        .arg(classic())
        .arg("--gt")
        .arg(seq.join("groundtruth.tum"))
        .arg("--out")
        .arg(out.join("est.tum")));
    assert!(output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    for part in [
        "dvo360: warning: only 22 of the 64 estimated poses are within 0.01 s of a ground-truth pose",
        "the estimate's poses are 0.1000 s apart (10.000 per second), the ground truth's 0.0333 s apart",
        "--fps",
    ] {
        assert!(stderr.contains(part), "{part:?} missing from\n{stderr}");
    }
    assert!(String::from_utf8_lossy(&output.stdout).contains("coverage 34.4 %"));
}

/// Tracks the walk with `fast` and the CPU bundle adjustment from the working directory `cwd`, with `model`
/// (the arguments that choose it, if any), and checks that every frame is posed by the model in
/// `models/<expected>`, with the encoder graph of precision `encoder` (`encoder_precision = auto`) and the
/// float32 update (`update_precision = f32`, the default), with an ATE below 1 % of the path.
fn tracks_with_the_shipped_model(label: &str, cwd: &Path, model: &[&str], expected: &str, encoder: &str) {
    let seq = sequence();
    let out = scratch(label);
    let output = run(dvo360()
        .current_dir(cwd)
        .arg("track")
        .arg(seq.join("frames"))
        .args(model)
        .args(["--config", "fast", "--ba", "cpu", "--quiet"])
        .arg("--gt")
        .arg(seq.join("groundtruth.tum"))
        .arg("--stats")
        .arg(out.join("stats.json"))
        .arg("--out")
        .arg(out.join("est.tum")));
    assert!(output.status.success());
    assert_eq!(read(&out.join("est.tum")).len(), 64);
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stats.json")).unwrap()).unwrap();
    let used = Path::new(stats["model"].as_str().unwrap());
    assert!(
        used.ends_with(Path::new("models").join(expected)),
        "{}",
        used.display()
    );
    assert_eq!(stats["config"]["encoder_precision"], "auto");
    assert_eq!(stats["config"]["update_precision"], "f32");
    assert_eq!(
        stats["graphs"],
        serde_json::json!({"encoder": encoder, "update": "f32"})
    );
    let ate = ate_percent(&String::from_utf8_lossy(&output.stdout));
    assert!(ate < 1.0, "{expected}: ATE {ate} % of the path");
}

#[test]
fn the_default_model_is_the_learned_one() {
    tracks_with_the_shipped_model(
        "default-model",
        Path::new(env!("CARGO_MANIFEST_DIR")),
        &[],
        "das128",
        "int8",
    );
}

#[test]
fn a_shipped_model_is_found_by_its_name() {
    // `--model lite64` from a working directory outside the repository: the light learned model is found
    // beside the executable, as the default is (0.28 % of the path here with `fast`).
    tracks_with_the_shipped_model(
        "light-model",
        &std::env::temp_dir(),
        &["--model", "lite64"],
        "lite64",
        "f32",
    );
}

#[test]
fn the_graphs_are_chosen_by_their_precision_settings() {
    // das128's float32 encoder on request beside its 8-bit update, stated in the statistics; `int8` for a model
    // without an 8-bit encoder is refused before any frame is read, with the way to make one.
    let seq = sequence();
    let out = scratch("encoder-precision");
    let output = run(dvo360()
        .arg("track")
        .arg(seq.join("frames"))
        .args(["--config", "fast", "--ba", "cpu", "--quiet"])
        .args(["--set", "encoder_precision=f32", "--set", "update_precision=auto"])
        .arg("--stats")
        .arg(out.join("stats.json"))
        .arg("--out")
        .arg(out.join("est.tum")));
    assert!(output.status.success());
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stats.json")).unwrap()).unwrap();
    assert_eq!(stats["config"]["encoder_precision"], "f32");
    assert_eq!(
        stats["graphs"],
        serde_json::json!({"encoder": "f32", "update": "int8"})
    );
    let output = run(dvo360()
        .arg("track")
        .arg(seq.join("frames"))
        .arg("--model")
        .arg(classic())
        .args(["--set", "encoder_precision=int8", "--ba", "cpu"])
        .arg("--out")
        .arg(out.join("refused.tum")));
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("encoder_precision = int8") && stderr.contains("python -m export.quantize"),
        "{stderr}"
    );
    assert!(!out.join("refused.tum").exists());
}

#[test]
fn an_unknown_model_name_is_refused_with_the_shipped_names() {
    // A bare name that is no folder here and no shipped model: the error lists the shipped ones, before any
    // frame is read. A path of no model folder still says which file is missing.
    let seq = sequence();
    let track = |model: &str| {
        run(dvo360()
            .current_dir(std::env::temp_dir())
            .arg("track")
            .arg(seq.join("frames"))
            .args(["--model", model, "--ba", "cpu"])
            .arg("--out")
            .arg(scratch("unknown-model").join("est.tum")))
    };
    let output = track("nosuch");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("finding the model (--model DIR|NAME)")
            && stderr.contains("model nosuch: no folder of that name")
            && stderr.contains("(shipped: classic, das128, lite64)"),
        "{stderr}"
    );
    let output = track("./nosuch");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("nosuch/model.json: cannot read"), "{stderr}");
}

#[test]
fn tracks_a_video() {
    let seq = sequence();
    let out = scratch("video");
    let output = run(dvo360()
        .arg("track")
        .arg(seq.join("walk.mp4"))
        .args(["--config", "fast", "--size", "512x256", "--ba", "cpu"])
        .arg("--model")
        .arg(classic())
        .arg("--gt")
        .arg(seq.join("groundtruth.tum"))
        .arg("--out")
        .arg(out.join("est.tum")));
    assert!(output.status.success());
    assert_eq!(read(&out.join("est.tum")).len(), 64);
    let ate = ate_percent(&String::from_utf8_lossy(&output.stdout));
    assert!(ate < 1.5, "ATE {ate} % of the path");
}

#[test]
fn a_frame_that_fails_mid_run_keeps_the_poses_so_far() {
    let seq = sequence();
    let out = scratch("partial");
    let frames = out.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for i in 0..40 {
        let name = format!("{i:06}.png");
        std::fs::copy(seq.join("frames").join(&name), frames.join(&name)).unwrap();
    }
    std::fs::write(frames.join("000040.png"), b"not a png").unwrap();
    let output = run(dvo360()
        .arg("track")
        .arg(&frames)
        .args(["--config", "fast", "--ba", "cpu"])
        .arg("--out")
        .arg(out.join("est.tum")));
    assert_eq!(output.status.code(), Some(3));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("000040.png"), "{stderr}");
    assert_eq!(read(&out.join("est.tum")).len(), 40);
}

#[test]
fn a_failed_evaluation_still_writes_the_trajectory_and_the_statistics() {
    // A camera that never moves (the first frame repeated) never initialises: its identity poses cannot be
    // aligned to the walk's ground truth.
    let seq = sequence();
    let out = scratch("unalignable");
    let frames = out.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for i in 0..24 {
        std::fs::copy(
            seq.join("frames").join("000000.png"),
            frames.join(format!("{i:06}.png")),
        )
        .unwrap();
    }
    let truth = std::fs::read_to_string(seq.join("groundtruth.tum")).unwrap();
    let first: String = truth
        .lines()
        .filter(|l| !l.starts_with('#'))
        .take(24)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(out.join("gt.tum"), first).unwrap();
    let output = run(dvo360()
        .arg("track")
        .arg(&frames)
        .args(["--config", "fast", "--ba", "cpu", "--quiet"])
        .arg("--gt")
        .arg(out.join("gt.tum"))
        .arg("--stats")
        .arg(out.join("stats.json"))
        .arg("--out")
        .arg(out.join("est.tum")));
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("evaluating against the ground truth"), "{stderr}");
    assert_eq!(read(&out.join("est.tum")).len(), 24);
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stats.json")).unwrap()).unwrap();
    assert!(stats["evaluation"].is_null());
    assert!(
        stats["evaluation_error"].as_str().unwrap().contains("align"),
        "{stats}"
    );
}

#[test]
fn grayscale_and_16_bit_images_are_rejected_unless_converted() {
    let seq = sequence();
    let out = scratch("formats");
    let frames = out.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for i in 1..16 {
        let name = format!("{i:06}.png");
        std::fs::copy(seq.join("frames").join(&name), frames.join(&name)).unwrap();
    }
    let first = frames.join("000000.png");
    image::open(seq.join("frames").join("000000.png"))
        .unwrap()
        .into_luma16()
        .save(&first)
        .unwrap();
    let track = |extra: &[&str]| {
        run(dvo360()
            .arg("track")
            .arg(&frames)
            .args(["--config", "fast", "--ba", "cpu", "--quiet"])
            .args(extra)
            .arg("--out")
            .arg(out.join("est.tum")))
    };

    let output = track(&[]);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    for needle in [
        first.display().to_string().as_str(),
        "16-bit grayscale",
        "expected 8-bit RGB or RGBA",
    ] {
        assert!(stderr.contains(needle), "`{needle}` missing: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.join("est.tum").exists());

    let output = track(&["--convert-images"]);
    assert!(output.status.success());
    assert_eq!(read(&out.join("est.tum")).len(), 16);
}

#[test]
fn bad_arguments_are_clear_errors() {
    let seq = sequence();
    let out = scratch("bad");
    let fails_with = |args: &[&str], needle: &str| {
        let output = run(dvo360()
            .arg("track")
            .args(args)
            .arg("--out")
            .arg(out.join("x.tum")));
        assert!(!output.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    };
    let frames = seq.join("frames");
    let frames = frames.to_str().unwrap();
    fails_with(&["/nonexistent/video.mp4"], "/nonexistent/video.mp4");
    fails_with(&[frames, "--config", "slow"], "slow");
    fails_with(&[frames, "--config", "missing.toml"], "missing.toml");
    fails_with(&[frames, "--set", "patches_per_frame=lots"], "patches_per_frame");
    fails_with(&[frames, "--set", "colour=red"], "colour");
    fails_with(&[frames, "--model", "/nonexistent/model"], "model.json");
    let config = out.join("bad.toml");
    std::fs::write(&config, "preset = \"fast\"\npatch_lifetime = \"long\"\n").unwrap();
    fails_with(&[frames, "--config", config.to_str().unwrap()], "patch_lifetime");
}

#[test]
fn a_toml_configuration_starts_from_a_preset() {
    let seq = sequence();
    let out = scratch("toml");
    let config = out.join("c.toml");
    std::fs::write(&config, "preset = \"fast\"\npatches_per_frame = 32\nseed = 3\n").unwrap();
    let output = run(dvo360()
        .arg("track")
        .arg(seq.join("frames"))
        .arg("--config")
        .arg(&config)
        .args(["--set", "patch_lifetime=9", "--ba", "cpu", "--quiet"])
        .arg("--out")
        .arg(out.join("est.tum"))
        .arg("--stats")
        .arg(out.join("stats.json")));
    assert!(output.status.success());
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stats.json")).unwrap()).unwrap();
    assert_eq!(stats["config"]["patches_per_frame"], "32");
    assert_eq!(stats["config"]["patch_lifetime"], "9");
    assert_eq!(stats["config"]["optimization_window"], "7");
    assert_eq!(stats["config"]["seed"], "3");
}

#[test]
fn ctrl_c_writes_the_trajectory_so_far() {
    let seq = sequence();
    let out = scratch("interrupt");
    let child = dvo360()
        .arg("track")
        .arg(seq.join("frames"))
        .args(["--config", "default", "--ba", "cpu", "--threads", "1", "--quiet"])
        .arg("--model")
        .arg(classic())
        .arg("--out")
        .arg(out.join("est.tum"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Long enough to load the model and track some frames, short of the whole sequence (~30 s on one thread).
    std::thread::sleep(std::time::Duration::from_secs(6));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let output = child.wait_with_output().unwrap();
    eprintln!("{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(output.status.code(), Some(130));
    let partial = read(&out.join("est.tum"));
    assert!(
        !partial.is_empty() && partial.len() < 64,
        "{} poses",
        partial.len()
    );
}

#[test]
fn the_working_size_is_capped_stated_and_overridable() {
    let out = scratch("max-size");
    let big = out.join("big");
    assert!(
        run(dvo360().arg("synth").arg(&big).args([
            "--scene", "room", "--frames", "3", "--seed", "2", "--size", "1024x512"
        ]))
        .status
        .success()
    );
    let track = |extra: &[&str]| {
        run(dvo360()
            .arg("track")
            .arg(big.join("frames"))
            .args(["--config", "fast", "--ba", "cpu"])
            .arg("--model")
            .arg(classic())
            .arg("--out")
            .arg(out.join("est.tum"))
            .args(extra))
    };
    // Images keep their size within the default cap (1024x512); a smaller cap shrinks them; --size wins.
    for (extra, size) in [
        (vec![], "1024x512"),
        (vec!["--max-size", "512x256"], "512x256"),
        (vec!["--max-size", "none"], "1024x512"),
        (vec!["--max-size", "512x256", "--size", "256x128"], "256x128"),
    ] {
        let output = track(&extra);
        assert!(output.status.success(), "{extra:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            stderr.contains(&format!("working size {size}")),
            "{extra:?}: {stderr}"
        );
    }
    let output = track(&["--max-size", "huge"]);
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("--max-size"));
}

fn scratch(label: &str) -> PathBuf {
    common::scratch("track", label)
}
