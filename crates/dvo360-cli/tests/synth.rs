//! End-to-end tests of `dvo360 synth`: what it writes, that a seed fixes it, every option, the video path
//! through dvo360-io, and that bad options fail with a message naming them.
//!
//! Sequences are small (256×128, at most 24 frames). Tolerances:
//! - Ground truth read back from `groundtruth.tum` (written with 17 significant digits): 1e-9.
//! - Reprojection of the inverse-range maps with the ground-truth poses: at least 85 % of the tested pixels
//!   land on a pixel whose range agrees within 5 % (the rest see occlusions or silhouettes); a wrong axis,
//!   sign, or pose direction leaves about 15 % (chance agreement in a room).
//! - Video against PNG: mean absolute error ≤ 5 grey levels per channel (about 3 with H.264 at CRF 18,
//!   yuv420p, on these textures), and under half the error against the frame 0.4 s away (about 10).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dvo360_core::camera::{Intrinsics, RangeGuard};
use dvo360_core::trajectory::{Trajectory, tum};
use dvo360_io::{FrameSource, SourceOptions, VideoSource, WorkingSize};

const W: usize = 256;
const H: usize = 128;
const SIZE: &str = "256x128";

fn dvo360() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dvo360"))
}

/// A fresh scratch folder, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(label: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("dvo360-cli-synth-{}-{label}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Runs `dvo360 synth OUT --size 256x128 ARGS…` and asserts success.
fn synth(out: &Path, args: &[&str]) -> Output {
    let output = dvo360()
        .arg("synth")
        .arg(out)
        .args(["--size", SIZE])
        .args(args)
        .output()
        .unwrap();
    assert!(output.status.success(), "synth {args:?}: {}", text(&output));
    output
}

/// Runs `dvo360 synth OUT ARGS…`, asserts exit status 1 without a panic, and returns the message.
fn synth_fails(out: &Path, args: &[&str]) -> String {
    let output = dvo360().arg("synth").arg(out).args(args).output().unwrap();
    let message = text(&output);
    assert_eq!(output.status.code(), Some(1), "synth {args:?}: {message}");
    assert!(!message.contains("panicked"), "synth {args:?}: {message}");
    assert!(message.starts_with("error: "), "synth {args:?}: {message}");
    message
}

fn png(dir: &Path, index: usize) -> image::RgbImage {
    let path = dir.join(format!("frames/{index:06}.png"));
    match image::open(&path).unwrap() {
        image::DynamicImage::ImageRgb8(rgb) => rgb,
        other => panic!("{}: {:?}, expected 8-bit RGB", path.display(), other.color()),
    }
}

/// The `(rows, columns)` and values of an `inverse_range/NNNNNN.npy` file, checking its header.
fn npy(dir: &Path, index: usize) -> (usize, usize, Vec<f32>) {
    let path = dir.join(format!("inverse_range/{index:06}.npy"));
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00", "{}", path.display());
    let header_len = usize::from(u16::from_le_bytes([bytes[8], bytes[9]]));
    let start = 10 + header_len;
    assert_eq!(start % 64, 0, "data is 64-byte aligned");
    let header = std::str::from_utf8(&bytes[10..start]).unwrap();
    assert!(
        header.contains("'descr': '<f4'") && header.contains("'fortran_order': False"),
        "{header}"
    );
    let shape = header
        .split("'shape': (")
        .nth(1)
        .unwrap()
        .split(')')
        .next()
        .unwrap();
    let dims: Vec<usize> = shape.split(',').map(|s| s.trim().parse().unwrap()).collect();
    let values: Vec<f32> = bytes[start..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    assert_eq!(values.len(), dims[0] * dims[1], "{}", path.display());
    (dims[0], dims[1], values)
}

fn ground_truth(dir: &Path) -> Trajectory {
    let path = dir.join("groundtruth.tum");
    tum::parse(&std::fs::read_to_string(&path).unwrap(), "groundtruth.tum").unwrap()
}

fn settings(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("settings.json")).unwrap()).unwrap()
}

fn mean_abs_diff(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x.abs_diff(y)))
        .sum::<f64>()
        / a.len() as f64
}

/// Every file under `dir`, relative, sorted, with its bytes.
fn tree(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                files.push((path.strip_prefix(dir).unwrap().to_path_buf(), bytes));
            }
        }
    }
    files.sort();
    files
}

#[test]
fn synth_writes_frames_inverse_ranges_ground_truth_and_settings() {
    let scratch = Scratch::new("layout");
    let out = scratch.join("seq");
    let report = text(&synth(&out, &["--frames", "12", "--seed", "3"]));
    assert!(
        report.contains("wrote 12 frames of 256x128 (room, easy)"),
        "{report}"
    );

    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["frames", "groundtruth.tum", "inverse_range", "settings.json"]
    );
    assert_eq!(std::fs::read_dir(out.join("frames")).unwrap().count(), 12);
    assert_eq!(std::fs::read_dir(out.join("inverse_range")).unwrap().count(), 12);

    for index in [0, 11] {
        let frame = png(&out, index);
        assert_eq!(frame.dimensions(), (W as u32, H as u32));
        let (rows, columns, inverse) = npy(&out, index);
        assert_eq!((rows, columns), (H, W));
        // A room is closed: every ray meets a surface, between 0.2 m and 20 m away.
        assert!(
            inverse.iter().all(|&d| (0.05..=5.0).contains(&d)),
            "frame {index}: inverse range outside [0.05, 5]"
        );
    }

    let gt = ground_truth(&out);
    assert_eq!(gt.len(), 12);
    for (i, t) in gt.timestamps.iter().enumerate() {
        assert!((t - i as f64 / 30.0).abs() < 1e-12, "timestamp {i}: {t}");
    }
    // The camera walks: it moves between frames, at about walking speed.
    let p = gt.positions();
    let step = (p[11] - p[0]).norm() / 11.0;
    assert!((0.005..0.2).contains(&step), "{step} m per frame");

    let json = settings(&out);
    assert_eq!(json["scene"], "room", "{json}");
    assert_eq!(json["motion"], serde_json::json!({"kind": "easy"}), "{json}");
    assert_eq!(json["seed"], 3, "{json}");
    assert_eq!(json["frames"], 12, "{json}");
    assert_eq!(json["fps"], 30.0, "{json}");
    assert_eq!(
        (json["width"].clone(), json["height"].clone()),
        (256.into(), 128.into())
    );
    assert_eq!(json["intrinsics"]["cx"], 128.0, "{json}");
    assert_eq!(json["intrinsics"]["cy"], 64.0, "{json}");
    for field in ["exposure", "motion_blur", "video"] {
        assert!(
            json[field].is_null(),
            "settings.json: `{field}` should be null:\n{json}"
        );
    }
    let fx = W as f64 / std::f64::consts::TAU;
    assert_eq!(json["intrinsics"]["fx"], fx, "{json}");
    assert_eq!(
        json["intrinsics"]["fy"],
        -(H as f64) / std::f64::consts::PI,
        "{json}"
    );
}

#[test]
fn a_seed_fixes_every_output_byte_and_another_seed_changes_them() {
    let scratch = Scratch::new("seed");
    let (a, b, c) = (scratch.join("a"), scratch.join("b"), scratch.join("c"));
    for dir in [&a, &b] {
        synth(
            &dir.clone(),
            &["--scene", "street", "--frames", "4", "--seed", "7", "--exposure"],
        );
    }
    synth(
        &c,
        &["--scene", "street", "--frames", "4", "--seed", "8", "--exposure"],
    );
    let (ta, tb, tc) = (tree(&a), tree(&b), tree(&c));
    assert_eq!(ta.len(), 2 * 4 + 2);
    assert!(ta == tb, "two runs with seed 7 differ");
    for ((name, bytes_a), (_, bytes_c)) in ta.iter().zip(&tc) {
        if name.starts_with("frames")
            || name.starts_with("inverse_range")
            || name.ends_with("groundtruth.tum")
        {
            assert_ne!(
                bytes_a,
                bytes_c,
                "{} is the same for seeds 7 and 8",
                name.display()
            );
        }
    }
}

#[test]
fn every_scene_and_motion_renders_its_own_sequence() {
    let scratch = Scratch::new("kinds");
    let mut frames = Vec::new();
    let mut step_angles = Vec::new();
    for scene in ["room", "street", "forest"] {
        for motion in ["easy", "hard"] {
            let out = scratch.join(&format!("{scene}-{motion}"));
            let report = text(&synth(
                &out,
                &["--scene", scene, "--motion", motion, "--frames", "6"],
            ));
            assert!(report.contains(&format!("({scene}, {motion})")), "{report}");
            let json = settings(&out);
            assert_eq!(json["scene"], scene, "{json}");
            assert_eq!(json["motion"]["kind"], motion, "{json}");
            let (_, _, inverse) = npy(&out, 0);
            let sky = inverse.iter().filter(|&&d| d == 0.0).count() as f64 / inverse.len() as f64;
            // Outdoor scenes show sky above the horizon; a room shows none.
            if scene == "room" {
                assert_eq!(sky, 0.0, "{scene}");
            } else {
                assert!((0.05..0.5).contains(&sky), "{scene}: sky fraction {sky}");
            }
            let gt = ground_truth(&out);
            let angle = (0..5)
                .map(|i| {
                    let relative = gt.poses[i].inverse() * gt.poses[i + 1];
                    relative.rotation.angle()
                })
                .fold(0.0_f64, f64::max);
            step_angles.push((scene, motion, angle));
            frames.push(png(&out, 0).into_raw());
        }
    }
    for i in 0..frames.len() {
        for j in i + 1..frames.len() {
            assert_ne!(
                frames[i], frames[j],
                "sequences {i} and {j} start with the same frame"
            );
        }
    }
    // Hard motion turns much faster than easy motion in the same scene.
    for pair in step_angles.chunks(2) {
        let [(scene, _, easy), (_, _, hard)] = [pair[0], pair[1]];
        assert!(
            hard > 2.0 * easy,
            "{scene}: hard turns {hard} rad/frame, easy {easy}"
        );
    }
}

#[test]
fn a_motion_file_is_followed_from_its_first_timestamp_and_bounds_the_frame_count() {
    let scratch = Scratch::new("motionfile");
    let original = scratch.join("original");
    synth(&original, &["--scene", "forest", "--frames", "10", "--seed", "5"]);
    // The same poses 100 s later: synth starts the sequence at the file's first timestamp.
    let mut shifted = ground_truth(&original);
    for t in &mut shifted.timestamps {
        *t += 100.0;
    }
    let motion = scratch.join("motion.tum");
    std::fs::write(&motion, tum::format(&shifted)).unwrap();
    let motion_arg = motion.to_str().unwrap();

    let replay = scratch.join("replay");
    let report = text(&synth(
        &replay,
        &["--scene", "forest", "--seed", "5", "--motion", motion_arg],
    ));
    assert!(
        report.contains("wrote 10 frames") && report.contains(motion_arg),
        "{report}"
    );
    let gt = ground_truth(&replay);
    let want = ground_truth(&original);
    assert_eq!(gt.len(), 10);
    for i in 0..10 {
        assert!((gt.timestamps[i] - want.timestamps[i]).abs() < 1e-9);
        let diff = want.poses[i].inverse() * gt.poses[i];
        assert!(
            diff.translation.norm() < 1e-9 && diff.rotation.angle() < 1e-9,
            "pose {i} differs from the motion file"
        );
    }
    // The same scene seen from the same poses is the same picture.
    for index in [0, 9] {
        let d = mean_abs_diff(png(&original, index).as_raw(), png(&replay, index).as_raw());
        assert!(d < 0.01, "frame {index}: mean abs difference {d}");
    }
    let json = settings(&replay);
    assert!(json["motion"]["file"].is_string(), "{json}");

    let short = synth(&scratch.join("short"), &["--motion", motion_arg, "--frames", "4"]);
    assert!(text(&short).contains("wrote 4 frames"), "{}", text(&short));
    let message = synth_fails(
        &scratch.join("long"),
        &["--motion", motion_arg, "--frames", "11", "--size", SIZE],
    );
    assert!(
        message.contains("--frames 11") && message.contains("at most 10 frames"),
        "{message}"
    );
}

#[test]
fn exposure_and_blur_change_the_pictures_but_not_the_geometry() {
    let scratch = Scratch::new("effects");
    let args = [
        "--scene", "street", "--motion", "hard", "--frames", "6", "--seed", "2",
    ];
    let plain = scratch.join("plain");
    synth(&plain, &args);
    let mut variants = Vec::new();
    for (flag, field) in [
        ("--exposure", ("exposure", "max_log_gain")),
        ("--blur", ("motion_blur", "samples")),
    ] {
        let out = scratch.join(flag.trim_start_matches('-'));
        let mut with = args.to_vec();
        with.push(flag);
        synth(&out, &with);
        let json = settings(&out);
        assert!(json[field.0][field.1].is_number(), "{json}");
        assert_eq!(
            tree(&out.join("inverse_range")),
            tree(&plain.join("inverse_range")),
            "{flag}"
        );
        assert!(
            std::fs::read(out.join("groundtruth.tum")).unwrap()
                == std::fs::read(plain.join("groundtruth.tum")).unwrap(),
            "{flag}"
        );
        variants.push((flag, out));
    }

    // Exposure scales brightness: the mean luma of frames drifts away from the plain frames' by a
    // frame-dependent factor.
    let luma = |img: &image::RgbImage| img.as_raw().iter().map(|&v| f64::from(v)).sum::<f64>();
    let (_, exposed) = &variants[0];
    let ratios: Vec<f64> = (0..6)
        .map(|i| luma(&png(exposed, i)) / luma(&png(&plain, i)))
        .collect();
    let spread =
        ratios.iter().fold(f64::MIN, |a, &b| a.max(b)) - ratios.iter().fold(f64::MAX, |a, &b| a.min(b));
    assert!(ratios.iter().any(|r| (r - 1.0).abs() > 0.02), "{ratios:?}");
    assert!(spread > 0.001, "the gain does not drift: {ratios:?}");

    // Blur under hard motion smooths the picture: fewer large gradients than the sharp frame.
    let (_, blurred) = &variants[1];
    let gradient = |img: &image::RgbImage| {
        let g = img.as_raw();
        (3..g.len()).filter(|&i| g[i].abs_diff(g[i - 3]) > 24).count()
    };
    let (sharp, soft) = (gradient(&png(&plain, 3)), gradient(&png(blurred, 3)));
    assert!(
        soft < sharp * 9 / 10,
        "blurred {soft} vs sharp {sharp} strong gradients"
    );
    assert!(mean_abs_diff(png(&plain, 3).as_raw(), png(blurred, 3).as_raw()) > 0.5);
}

#[test]
fn size_and_fps_set_the_image_and_the_timestamps() {
    let scratch = Scratch::new("size");
    let out = scratch.join("small");
    let output = dvo360()
        .arg("synth")
        .arg(&out)
        .args(["--size", "128x64", "--frames", "3", "--fps", "10"])
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", text(&output));
    assert_eq!(png(&out, 2).dimensions(), (128, 64));
    let (rows, columns, _) = npy(&out, 2);
    assert_eq!((rows, columns), (64, 128));
    let gt = ground_truth(&out);
    assert!((gt.timestamps[2] - 0.2).abs() < 1e-12, "{:?}", gt.timestamps);
    let json = settings(&out);
    assert_eq!(
        (json["width"].clone(), json["height"].clone(), json["fps"].clone()),
        (128.into(), 64.into(), 10.0.into()),
        "{json}"
    );
}

/// The inverse-range maps, the ground-truth poses and dvo360-core's camera model agree: a pixel of frame 0
/// back-projected with its inverse range and carried by the poses into frame 5 lands, by
/// `Intrinsics::project`, on a pixel whose own inverse range gives the same distance.
#[test]
fn inverse_range_maps_reproject_consistently_with_the_ground_truth_and_the_camera_model() {
    let scratch = Scratch::new("reproject");
    let out = scratch.join("seq");
    synth(
        &out,
        &[
            "--scene", "room", "--motion", "hard", "--frames", "6", "--seed", "1",
        ],
    );
    let gt = ground_truth(&out);
    let k = Intrinsics::equirect(H, W);
    let (_, _, d0) = npy(&out, 0);
    let (_, _, d5) = npy(&out, 5);
    let cam5_from_cam0 = gt.poses[5].inverse() * gt.poses[0];
    // The motion must be large enough for the test to mean something.
    let moved = cam5_from_cam0.translation.norm();
    assert!(moved > 0.02 || cam5_from_cam0.rotation.angle() > 0.05, "{moved}");

    let (mut tested, mut agree, mut largest_shift) = (0, 0, 0.0_f64);
    for y in (4..H - 4).step_by(5) {
        for x in (0..W).step_by(5) {
            let inverse = f64::from(d0[y * W + x]);
            // Pixel (x, y) shows the bearing of its centre (x + ½, y + ½).
            let point0 = k.pixel_to_bearing(x as f64 + 0.5, y as f64 + 0.5) / inverse;
            let point5 = cam5_from_cam0.act(&point0);
            let p = k.project(&point5, RangeGuard::Clamp { min_range: 0.0 }).pixel;
            let (u, v) = (p[0].floor().rem_euclid(W as f64) as usize, p[1].floor() as usize);
            if v >= H {
                continue;
            }
            tested += 1;
            largest_shift = largest_shift.max((p[1] - 0.5 - y as f64).abs());
            let range5 = 1.0 / f64::from(d5[v * W + u]);
            if (range5 - point5.norm()).abs() < 0.05 * point5.norm() {
                agree += 1;
            }
        }
    }
    assert!(tested > 1000, "{tested}");
    assert!(largest_shift > 2.0, "the points barely move ({largest_shift} px)");
    let share = f64::from(agree) / f64::from(tested);
    assert!(share > 0.85, "{agree} of {tested} reprojected pixels agree");
}

/// `--video` encodes the frames; dvo360-io reads back the same count, size, times and pictures.
#[test]
fn the_video_holds_the_same_frames_as_the_pngs() {
    let scratch = Scratch::new("video");
    let out = scratch.join("seq");
    let video = scratch.join("clips/seq.mp4");
    let report = text(&synth(
        &out,
        &[
            "--scene",
            "street",
            "--frames",
            "24",
            "--video",
            video.to_str().unwrap(),
        ],
    ));
    assert!(
        report.contains(&format!("wrote the video {}", video.display())),
        "{report}"
    );
    assert_eq!(settings(&out)["video"], video.display().to_string());

    let native = SourceOptions {
        size: WorkingSize::Native,
        ..SourceOptions::default()
    };
    let mut source = VideoSource::open(&video, &native).unwrap();
    let gt = ground_truth(&out);
    let mut count = 0;
    while let Some(frame) = source.next_frame().unwrap() {
        let i = frame.index;
        assert_eq!(i, count);
        assert_eq!((frame.width, frame.height), (W, H));
        assert!(
            (frame.timestamp_secs - gt.timestamps[i]).abs() < 1e-6,
            "frame {i}: {}",
            frame.timestamp_secs
        );
        let error = mean_abs_diff(&frame.rgb, png(&out, i).as_raw());
        assert!(error <= 5.0, "frame {i}: mean abs error {error} against its PNG");
        let other = mean_abs_diff(&frame.rgb, png(&out, (i + 12) % 24).as_raw());
        assert!(
            other > 2.0 * error,
            "frame {i} is as close to frame {} ({other})",
            (i + 12) % 24
        );
        count += 1;
    }
    assert_eq!(count, 24);

    let listed = dvo360()
        .arg("frames")
        .arg(&video)
        .args(["--size", SIZE])
        .output()
        .unwrap();
    let listed = text(&listed);
    for line in [
        "frames: 24",
        "size: 256x128",
        "first: 0.000000 s",
        "last: 0.766667 s",
    ] {
        assert!(listed.contains(line), "missing `{line}` in {listed}");
    }
}

#[test]
fn bad_options_are_clear_errors_naming_the_value() {
    let scratch = Scratch::new("bad");
    let out = scratch.join("seq");
    let run = |args: &[&str]| {
        let mut all = args.to_vec();
        for (flag, default) in [("--frames", "2"), ("--size", SIZE)] {
            if !args.contains(&flag) {
                all.extend_from_slice(&[flag, default]);
            }
        }
        synth_fails(&out, &all)
    };
    for (args, needles) in [
        (
            &["--scene", "castle"][..],
            &["castle", "room, street, forest"][..],
        ),
        (&["--motion", "sideways"], &["sideways", "easy, hard", "TUM file"]),
        (&["--size", "300x150"], &["300x150", "multiples of 16"]),
        (&["--size", "256x256"], &["256x256", "2:1"]),
        (&["--size", "wide"], &["wide", "WxH"]),
        (&["--size", "0x0"], &["0x0", "positive"]),
        (&["--frames", "0"], &["--frames", "at least 1"]),
        (&["--fps", "0"], &["--fps", "positive"]),
        (&["--fps", "NaN"], &["--fps", "positive"]),
    ] {
        let message = run(args);
        for needle in needles {
            assert!(
                message.contains(needle),
                "{args:?}: `{needle}` missing from {message}"
            );
        }
    }

    let missing = scratch.join("nothing.tum");
    let message = run(&["--motion", missing.to_str().unwrap()]);
    assert!(message.contains(&missing.display().to_string()), "{message}");

    let malformed = scratch.join("malformed.tum");
    std::fs::write(&malformed, "# poses\n0.0 0 0 0 0 0 0 1\n0.1 0 0 zero 0 0 0 1\n").unwrap();
    let message = run(&["--motion", malformed.to_str().unwrap()]);
    assert!(
        message.contains(&format!("{}:3", malformed.display())),
        "{message}"
    );

    let empty = scratch.join("empty.tum");
    std::fs::write(&empty, "# no poses\n").unwrap();
    let message = run(&["--motion", empty.to_str().unwrap()]);
    assert!(message.contains(&empty.display().to_string()), "{message}");

    let video = scratch.join("seq.not-a-container");
    let message = run(&["--video", video.to_str().unwrap()]);
    assert!(
        message.contains(&video.display().to_string()) && message.contains(".mp4"),
        "{message}"
    );

    // An output path that is a file cannot hold the sequence's folders.
    let file = scratch.join("a-file");
    std::fs::write(&file, "taken").unwrap();
    let message = synth_fails(&file, &["--frames", "1", "--size", SIZE]);
    assert!(message.contains(&file.display().to_string()), "{message}");

    // Unknown flags are usage errors (status 2), as clap reports them.
    let output = dvo360().arg("synth").arg(&out).arg("--colour").output().unwrap();
    assert_eq!(output.status.code(), Some(2), "{}", text(&output));
}

#[test]
fn camera_effects_and_new_worlds_are_written_and_recorded() {
    let scratch = Scratch::new("camera");
    let args = [
        "--scene", "driving", "--motion", "car", "--fps", "10", "--frames", "4", "--seed", "3",
    ];
    let plain = scratch.join("plain");
    synth(&plain, &args);
    let json = settings(&plain);
    assert_eq!(json["family"], "driving");
    assert!(
        json["effects"]["noise"].is_null() && json["jpeg_quality"].is_null(),
        "{json}"
    );
    let effects = scratch.join("effects");
    let mut with = args.to_vec();
    with.extend(["--camera-effects", "--jpeg", "70", "--nadir", "30"]);
    synth(&effects, &with);
    let json = settings(&effects);
    assert_eq!(json["jpeg_quality"], 70);
    assert_eq!(json["effects"]["nadir"]["radius_deg"], 30.0);
    assert!(json["effects"]["seam"]["mismatch"].is_number() && json["effects"]["vignetting"].is_number());
    assert!(json["exposure"]["max_log_gain"].as_f64().unwrap() > 0.5, "{json}");
    // Same poses, other pixels; the holder's range at the bottom of every frame.
    assert_eq!(
        std::fs::read(effects.join("groundtruth.tum")).unwrap(),
        std::fs::read(plain.join("groundtruth.tum")).unwrap()
    );
    assert_ne!(png(&effects, 1).as_raw(), png(&plain, 1).as_raw());
    // A car at 10 frames/s moves 0.5-1.5 m a frame.
    for pair in ground_truth(&plain).poses.windows(2) {
        let step = (pair[1].translation - pair[0].translation).norm();
        assert!((0.4..1.6).contains(&step), "{step} m per frame");
    }
    let static_start = scratch.join("still");
    synth(
        &static_start,
        &[
            "--scene",
            "hall",
            "--motion",
            "stopgo",
            "--frames",
            "3",
            "--static-start",
            "1",
        ],
    );
    assert_eq!(settings(&static_start)["static_start_s"], 1.0);
    for (bad, named) in [
        (vec!["--jpeg", "0"], "--jpeg"),
        (vec!["--vignetting", "3"], "vignetting"),
        (vec!["--static-start=-2"], "--static-start"),
        (vec!["--exposure", "--auto-exposure"], "--auto-exposure"),
    ] {
        let mut cmd = dvo360();
        cmd.arg("synth")
            .arg(scratch.join("bad"))
            .args(["--size", SIZE, "--frames", "1"])
            .args(&bad);
        let out = cmd.output().unwrap();
        assert!(
            !out.status.success() && text(&out).contains(named),
            "{bad:?}: {}",
            text(&out)
        );
    }
}
