//! The odometry loop end to end on rendered sequences, driven by a small matching network written here:
//! normalised 7×7 intensity descriptors and a soft-argmax of the correlation window, the idea of the first
//! classic model (`python -m export.to_onnx.classic --matcher softargmax`), so the loop is tested without onnxruntime.
//! Its widths are a parameter: the reference's by default, or narrower ones as a model trained at another width
//! would have.

use dvo360_core::eval::{EvalOptions, evaluate};
use dvo360_core::lie::Se3;
use dvo360_core::net::{CORR_DIM, FeatureMaps, FrameRgb, ModelDims, Networks, UpdateInput, UpdateOutput};
use dvo360_core::track::correlation::{WINDOW, bf16_dot_kernel_available, corr_index};
use dvo360_core::track::{
    Cause, FeatureBuffer, FeaturePrecision, FlowThresholds, FrameOutcome, HealthState, PoseSource,
    RejectedFrames, TrackConfig, Tracker,
};
use dvo360_core::trajectory::Trajectory;
use dvo360_synth::render::{MotionKind, ProceduralMotion, RenderSettings, Renderer, Scene, SceneKind};

/// Descriptor side.
const SIDE: usize = 7;
const TEMPERATURE: f32 = 20.0;

#[derive(Default)]
struct MatchingNetwork {
    /// Frames encoded and update calls made.
    encoded: usize,
    updates: usize,
    /// Replace every frame from this index on by black (robustness tests).
    black_from: Option<(usize, usize)>,
    /// The widths reported by `dims()` and used by `encode`.
    dims: ModelDims,
    /// Channels `encode` actually writes to `fmap`, when it differs from `dims.fmap` (a broken model).
    encoded_fmap: Option<usize>,
    /// While frames `a..b` are encoded, the descriptors go to other channels: those frames match each other,
    /// but nothing else (a scene the map cannot explain).
    moved_channels: Option<(usize, usize)>,
}

impl Networks for MatchingNetwork {
    type Error = dvo360_core::Error;

    fn dims(&self) -> ModelDims {
        self.dims
    }

    fn encode(&mut self, image: &FrameRgb<'_>, out: &mut FeatureMaps) -> dvo360_core::Result<()> {
        let (h, w) = (image.height / 4, image.width / 4);
        let black = self
            .black_from
            .is_some_and(|(a, b)| (a..b).contains(&self.encoded));
        let moved = self
            .moved_channels
            .is_some_and(|(a, b)| (a..b).contains(&self.encoded));
        self.encoded += 1;
        let mut gray = vec![0.0f32; h * w];
        for y in 0..image.height {
            for x in 0..image.width {
                let i = (y * image.width + x) * 3;
                let v =
                    image.data[i..i + 3].iter().map(|&c| f32::from(c)).sum::<f32>() / (3.0 * 255.0 * 16.0);
                gray[(y / 4) * w + x / 4] += if black { 0.0 } else { v };
            }
        }
        out.height = h;
        out.width = w;
        out.fmap.clear();
        out.fmap
            .resize(self.encoded_fmap.unwrap_or(self.dims.fmap) * h * w, 0.0);
        out.imap.clear();
        out.imap.resize(self.dims.imap * h * w, 0.0);
        let mut d = [0.0f32; SIDE * SIDE];
        for y in 0..h {
            for x in 0..w {
                for (t, v) in d.iter_mut().enumerate() {
                    let yy = (y as i64 + (t / SIDE) as i64 - 3).clamp(0, h as i64 - 1) as usize;
                    let xx = (x as i64 + (t % SIDE) as i64 - 3).rem_euclid(w as i64) as usize;
                    *v = gray[yy * w + xx];
                }
                let mean = d.iter().sum::<f32>() / d.len() as f32;
                let norm = (d.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() + 1e-4).sqrt();
                for (t, v) in d.iter().enumerate() {
                    let c = if moved { t + 64 } else { t };
                    out.fmap[c * h * w + y * w + x] = (v - mean) / norm;
                }
            }
        }
        Ok(())
    }

    fn update(&mut self, inputs: &UpdateInput<'_>, out: &mut UpdateOutput) -> dvo360_core::Result<()> {
        self.updates += 1;
        let e = inputs.graph.edges();
        assert_eq!(inputs.corr.len(), e * CORR_DIM);
        assert_eq!(inputs.net.len(), e * self.dims.hidden);
        assert_eq!(inputs.inp.len(), e * self.dims.imap);
        out.net.clear();
        out.net.extend_from_slice(inputs.net);
        out.delta.clear();
        out.weight.clear();
        for corr in inputs.corr.chunks_exact(CORR_DIM) {
            let (delta, fine_peak) = soft_argmax(corr, 0);
            out.delta.extend(delta);
            let confidence = fine_peak.clamp(0.0, 1.0);
            out.weight.extend([confidence, confidence]);
        }
        Ok(())
    }
}

/// Soft-argmax offset of the centre pixel's window at `level`, and the window's peak.
fn soft_argmax(corr: &[f32], level: usize) -> ([f32; 2], f32) {
    let c = |a: usize, b: usize| corr[corr_index(a, b, 1, 1, level)];
    let peak = (0..WINDOW * WINDOW)
        .map(|t| c(t / WINDOW, t % WINDOW))
        .fold(f32::MIN, f32::max);
    let (mut total, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for a in 0..WINDOW {
        for b in 0..WINDOW {
            let p = (TEMPERATURE * (c(a, b) - peak)).exp();
            total += p;
            sx += p * (a as f32 - 3.0);
            sy += p * (b as f32 - 3.0);
        }
    }
    ([sx / total, sy / total], peak)
}

struct Sequence {
    frames: Vec<Vec<u8>>,
    ground_truth: Trajectory,
    size: (usize, usize),
}

fn render(scene: SceneKind, seed: u64, frames: usize, width: usize) -> Sequence {
    let renderer = Renderer::new(RenderSettings {
        width,
        height: width / 2,
        ..RenderSettings::default()
    })
    .unwrap();
    let scene = Scene::new(scene, seed);
    let motion = ProceduralMotion::new(&scene, MotionKind::Easy, seed);
    let rendered: Vec<_> = (0..frames)
        .map(|i| renderer.render_frame(&scene, &motion, i))
        .collect();
    let ground_truth = Trajectory::new(
        rendered.iter().map(|f| f.time).collect(),
        rendered.iter().map(|f| f.world_from_cam).collect(),
    )
    .unwrap();
    Sequence {
        frames: rendered.into_iter().map(|f| f.rgb).collect(),
        ground_truth,
        size: (width / 2, width),
    }
}

fn track(
    sequence: &Sequence,
    config: TrackConfig,
    network: MatchingNetwork,
) -> dvo360_core::track::TrackResult {
    track_with_outcomes(sequence, config, network).1
}

/// Tracks `sequence` frame by frame; returns what each frame became and the finished result.
fn track_with_outcomes(
    sequence: &Sequence,
    config: TrackConfig,
    network: MatchingNetwork,
) -> (Vec<FrameOutcome>, dvo360_core::track::TrackResult) {
    let mut tracker = Tracker::new(config, network).unwrap();
    let (h, w) = sequence.size;
    let mut outcomes = Vec::with_capacity(sequence.frames.len());
    for (i, rgb) in sequence.frames.iter().enumerate() {
        let image = FrameRgb {
            height: h,
            width: w,
            data: rgb,
        };
        outcomes.push(tracker.push(image, sequence.ground_truth.timestamps[i]).unwrap());
    }
    (outcomes, tracker.finish().unwrap())
}

fn path_length(t: &Trajectory) -> f64 {
    t.positions().windows(2).map(|p| (p[1] - p[0]).norm()).sum()
}

#[test]
fn tracks_rendered_walks_with_every_frame_posed() {
    // Two scenes at 512x256, where the scaled flow thresholds (the default) halve the reference's feature pixels.
    for (scene, seed) in [(SceneKind::Room, 11), (SceneKind::Street, 12)] {
        let sequence = render(scene, seed, 90, 512);
        let config = TrackConfig::preset("fast").unwrap();
        let result = track(&sequence, config, MatchingNetwork::default());
        assert_eq!(result.trajectory.len(), sequence.frames.len());
        assert!(all_finite(&result));
        assert!(result.stats.initialized);
        let eval = evaluate(
            &sequence.ground_truth,
            &result.trajectory,
            &EvalOptions::default(),
        )
        .unwrap();
        let length = path_length(&sequence.ground_truth);
        eprintln!(
            "{scene:?}: ATE {:.4} m over {:.2} m ({:.2} %), stats {:?}",
            eval.ate.rmse,
            length,
            100.0 * eval.ate.rmse / length,
            result.stats
        );
        assert!(
            eval.ate.rmse < 0.12 * length,
            "{scene:?}: ATE {} vs path {}",
            eval.ate.rmse,
            length
        );
        assert!(!result.points.is_empty());
    }
}

#[test]
fn flow_thresholds_in_the_reference_units_keep_fewer_keyframes_at_512x256() {
    // At 512x256 a feature pixel spans twice the angle it spans at 1024x512, so the reference's thresholds
    // (feature pixels at any size) reject more frames at start-up and cull more keyframes than scaled ones.
    let sequence = render(SceneKind::Room, 11, 90, 512);
    let mut config = TrackConfig::preset("fast").unwrap();
    let scaled = track(&sequence, config.clone(), MatchingNetwork::default());
    config.flow_thresholds = FlowThresholds::Reference;
    let reference = track(&sequence, config, MatchingNetwork::default());
    for r in [&scaled, &reference] {
        assert_eq!(r.trajectory.len(), 90);
        assert!(all_finite(r) && r.stats.initialized);
    }
    let (s, r) = (scaled.stats, reference.stats);
    assert!(
        r.frames_rejected > s.frames_rejected && r.keyframes < s.keyframes,
        "rejected {} vs {}, keyframes {} vs {} (reference vs scaled)",
        r.frames_rejected,
        s.frames_rejected,
        r.keyframes,
        s.keyframes
    );
}

#[test]
fn both_feature_buffers_track_and_memory_is_bounded() {
    let sequence = render(SceneKind::Street, 3, 40, 256);
    let mut config = TrackConfig::preset("fast").unwrap();
    config.feature_buffer = FeatureBuffer::Reference;
    let faithful = track(&sequence, config.clone(), MatchingNetwork::default());
    config.feature_buffer = FeatureBuffer::Exact;
    let exact = track(&sequence, config.clone(), MatchingNetwork::default());
    for r in [&faithful, &exact] {
        assert_eq!(r.trajectory.len(), 40);
        assert!(
            r.stats.edges <= config.removal_window * config.patch_lifetime * 2 * config.patches_per_frame
        );
    }
    // 32 slots versus removal_window + patch_lifetime = 27 slots of the same size.
    let per_slot = exact.stats.feature_bytes / 27;
    assert!(faithful.stats.feature_bytes <= 32 * per_slot + per_slot / 2);
}

#[test]
fn the_bfloat16_dot_products_track_the_walk_as_the_widening_kernel_does() {
    // `bf16_dot` rounds the patch features to bfloat16 for AVX-512's dot products where the CPU has them, and is
    // `bf16` itself elsewhere: every frame posed, the walk tracked within the bound of the rendered-walk test
    // (12 % of the path: this test network's own ATE is about 6 % here), and within half of `bf16`'s ATE of it
    // (measured: 0.159 m and 0.207 m).
    let sequence = render(SceneKind::Room, 11, 60, 512);
    let mut config = TrackConfig::preset("fast").unwrap();
    let widening = track(&sequence, config.clone(), MatchingNetwork::default());
    config.feature_precision = FeaturePrecision::Bf16Dot;
    let dot = track(&sequence, config, MatchingNetwork::default());
    assert_eq!(dot.trajectory.len(), 60);
    assert!(all_finite(&dot) && dot.stats.initialized);
    let ate = |r: &dvo360_core::track::TrackResult| {
        evaluate(&sequence.ground_truth, &r.trajectory, &EvalOptions::default())
            .unwrap()
            .ate
            .rmse
    };
    let (a, b, length) = (ate(&widening), ate(&dot), path_length(&sequence.ground_truth));
    eprintln!("ATE {a:.5} m (bf16) and {b:.5} m (bf16_dot) over {length:.2} m");
    assert!(
        b < 0.12 * length && (a - b).abs() < 0.5 * a,
        "ATE {a} against {b}"
    );
    if bf16_dot_kernel_available() {
        assert_ne!(dot.trajectory.poses, widening.trajectory.poses);
    } else {
        assert_eq!(dot.trajectory.poses, widening.trajectory.poses);
    }
}

#[test]
fn more_updates_per_keyframe_run_that_many_and_track_the_walk() {
    // `frame_iterations` updates after every keyframe of the initialised map: the count of updates grows by
    // that many per keyframe (the initial and final iterations are the same), and the walk stays tracked.
    let sequence = render(SceneKind::Room, 11, 60, 512);
    let mut config = TrackConfig::preset("fast").unwrap();
    let one = track(&sequence, config.clone(), MatchingNetwork::default());
    config.frame_iterations = 2;
    let two = track(&sequence, config.clone(), MatchingNetwork::default());
    assert_eq!(two.trajectory.len(), 60);
    assert!(all_finite(&two) && two.stats.initialized);
    let fixed = config.init_iterations + config.final_iterations;
    assert!(one.stats.updates > fixed, "{} updates", one.stats.updates);
    let (steady_one, steady_two) = (one.stats.updates - fixed, two.stats.updates - fixed);
    eprintln!("updates after initialisation: {steady_one} (one a keyframe) and {steady_two} (two)");
    // Keyframes may come and go differently once the estimates differ, so the counts are compared per run's
    // own keyframes: every steady update of run two comes in pairs.
    assert_eq!(steady_two % 2, 0, "{steady_two} updates");
    assert!(steady_two > steady_one, "{steady_two} against {steady_one}");
    assert_ne!(two.trajectory.poses, one.trajectory.poses);
    let eval = evaluate(&sequence.ground_truth, &two.trajectory, &EvalOptions::default()).unwrap();
    let length = path_length(&sequence.ground_truth);
    assert!(
        eval.ate.rmse < 0.12 * length,
        "ATE {} over {length}",
        eval.ate.rmse
    );
}

#[test]
fn the_loop_memory_holds_what_the_configuration_allows() {
    // Keyframes leaving the window are remembered for loop closure, about 0.9 MB each at 256×128; a budget
    // of 1 MiB keeps one of them (every second one forgotten when it is full), and tracking goes on.
    let sequence = render(SceneKind::Room, 5, 120, 256);
    let mut config = TrackConfig::preset("fast").unwrap();
    // A short window, so that keyframes leave it (and are remembered) within the walk.
    (
        config.removal_window,
        config.patch_lifetime,
        config.optimization_window,
    ) = (7, 5, 4);
    config.init_keyframes = config.init_keyframes.min(7);
    let unbounded = track(&sequence, config.clone(), MatchingNetwork::default());
    let (kept, bytes) = (unbounded.stats.loop_keyframes, unbounded.stats.loop_bytes);
    assert!(kept >= 3, "{kept} keyframes remembered: {:?}", unbounded.stats);
    let each = bytes / kept;
    assert!(each > (1 << 20) / 2 && each < 1 << 20, "{each} bytes a keyframe");
    let mut small = config;
    small.loop_memory_mb = 1;
    let bounded = track(&sequence, small, MatchingNetwork::default());
    assert!(
        bounded.stats.loop_keyframes == 1 && bounded.stats.loop_bytes <= 1 << 20,
        "{} keyframes, {} bytes",
        bounded.stats.loop_keyframes,
        bounded.stats.loop_bytes
    );
    assert_eq!(bounded.trajectory.len(), 120);
    assert_eq!(
        bounded.stats.loops_closed, unbounded.stats.loops_closed,
        "a walk that passes no place twice closes no loop with either memory"
    );
}

fn all_finite(result: &dvo360_core::track::TrackResult) -> bool {
    result
        .trajectory
        .poses
        .iter()
        .all(|p| p.to_array().iter().all(|v| v.is_finite()))
}

#[test]
fn a_stretch_of_black_frames_yields_finite_poses() {
    let sequence = render(SceneKind::Room, 11, 90, 512);
    let network = MatchingNetwork {
        black_from: Some((62, 72)),
        ..MatchingNetwork::default()
    };
    let result = track(&sequence, TrackConfig::preset("fast").unwrap(), network);
    assert_eq!(result.trajectory.len(), 90);
    assert!(result.stats.initialized, "{:?}", result.stats);
    assert!(all_finite(&result));
    assert!(result.stats.low_confidence_frames > 0, "{:?}", result.stats);
}

#[test]
fn black_pixels_are_skipped_lost_and_interpolated_without_bending_the_walk() {
    let clean = render(SceneKind::Room, 11, 90, 512);
    let mut sequence = render(SceneKind::Room, 11, 90, 512);
    for frame in &mut sequence.frames[50..62] {
        frame.fill(0);
    }
    let config = TrackConfig::preset("fast").unwrap();
    let (outcomes, result) = track_with_outcomes(&sequence, config.clone(), MatchingNetwork::default());
    assert!(
        outcomes[50..62].iter().all(|&o| o == FrameOutcome::Skipped),
        "{outcomes:?}"
    );
    assert!(!outcomes[..50].contains(&FrameOutcome::Skipped));
    assert!(!outcomes[62..].contains(&FrameOutcome::Skipped));
    assert_eq!(result.stats.frames_skipped, 12);
    assert_eq!(result.trajectory.len(), 90);
    assert!(all_finite(&result));
    let health = &result.health;
    assert_eq!(health.frames.len(), 90);
    let lost: Vec<_> = health
        .spans
        .iter()
        .filter(|s| s.state == HealthState::Lost)
        .collect();
    assert_eq!(lost.len(), 1, "{:?}", health.spans);
    assert_eq!(
        (lost[0].first, lost[0].last, lost[0].cause),
        (50, 61, Some(Cause::Black))
    );
    for f in 50..62 {
        assert_eq!(health.frames[f].pose, PoseSource::Interpolated, "frame {f}");
    }
    assert_eq!(
        health.frames[62].state,
        HealthState::Degraded,
        "the first frame after a loss"
    );
    // Over the frames outside the fault, the ATE stays within 1.5 times the clean run's (plus 2 mm).
    let kept: Vec<usize> = (0..90).filter(|f| !(50..62).contains(f)).collect();
    let clean_result = track(&clean, config, MatchingNetwork::default());
    let ate = |r: &dvo360_core::track::TrackResult| ate_over(&sequence, &r.trajectory, &kept);
    let (faulted, clean) = (ate(&result), ate(&clean_result));
    assert!(
        faulted <= 1.5 * clean + 0.002,
        "ATE {faulted} m against {clean} m clean"
    );
}

#[test]
fn frames_that_match_nothing_are_withdrawn_and_interpolated_without_bending_the_walk() {
    // Frames 62–65 encode to blank features: fine pixels, nothing to match (as noise frames are).
    let sequence = render(SceneKind::Room, 11, 90, 512);
    let blank = || MatchingNetwork {
        black_from: Some((62, 66)),
        ..MatchingNetwork::default()
    };
    let config = TrackConfig::preset("fast").unwrap();
    let (outcomes, result) = track_with_outcomes(&sequence, config.clone(), blank());
    assert!(
        outcomes[62..66].iter().all(|&o| o == FrameOutcome::Withdrawn),
        "{outcomes:?}"
    );
    assert!(!outcomes[..62].contains(&FrameOutcome::Withdrawn));
    assert!(!outcomes[66..].contains(&FrameOutcome::Withdrawn));
    assert_eq!(result.stats.frames_withdrawn, 4);
    assert!(all_finite(&result));
    for f in 62..66 {
        let health = &result.health.frames[f];
        assert_eq!(health.pose, PoseSource::Interpolated, "frame {f}");
        assert_eq!(health.state, HealthState::Degraded, "frame {f}");
        assert_eq!(health.cause, Some(Cause::LowConfidence), "frame {f}");
    }
    let kept: Vec<usize> = (0..90).filter(|f| !(62..66).contains(f)).collect();
    let ate = |r: &dvo360_core::track::TrackResult| ate_over(&sequence, &r.trajectory, &kept);
    let clean = ate(&track(&sequence, config.clone(), MatchingNetwork::default()));
    let faulted = ate(&result);
    assert!(
        faulted <= 1.5 * clean + 0.002,
        "ATE {faulted} m against {clean} m clean"
    );
    // The reference keeps them as keyframes.
    let mut off = config;
    off.set("recovery", "off").unwrap();
    let (outcomes, result) = track_with_outcomes(&sequence, off, blank());
    assert!(!outcomes.contains(&FrameOutcome::Withdrawn));
    assert_eq!(result.stats.frames_withdrawn, 0);
    assert_eq!(result.stats.headings_realigned, 0);
}

#[test]
fn a_sudden_exposure_jump_yields_finite_poses() {
    let mut sequence = render(SceneKind::Room, 11, 90, 512);
    for frame in &mut sequence.frames[60..] {
        for v in frame.iter_mut() {
            *v = (f32::from(*v) * 1.8).min(255.0) as u8;
        }
    }
    let result = track(
        &sequence,
        TrackConfig::preset("fast").unwrap(),
        MatchingNetwork::default(),
    );
    assert_eq!(result.trajectory.len(), 90);
    assert!(all_finite(&result));
    let eval = evaluate(
        &sequence.ground_truth,
        &result.trajectory,
        &EvalOptions::default(),
    )
    .unwrap();
    assert!(
        eval.ate.rmse < 0.15 * path_length(&sequence.ground_truth),
        "{:?}",
        eval.ate
    );
}

/// Tracks a 12-frame walk whose frames 1..5 show frame 0 again under one grey level of sensor noise (a camera
/// standing still, so the probe rejects them), posing the rejected frames as `mode` says (probe threshold 0.5
/// feature pixels); returns each frame's outcome and the result.
fn track_with_still_frames(mode: RejectedFrames) -> (Vec<FrameOutcome>, dvo360_core::track::TrackResult) {
    let mut sequence = render(SceneKind::Room, 2, 12, 256);
    for i in 1..5 {
        // A deterministic pattern of -1, 0, +1 that differs from frame to frame.
        sequence.frames[i] = sequence.frames[0]
            .iter()
            .enumerate()
            .map(|(k, &v)| v.saturating_add_signed(((k * 7 + i * 13) % 3) as i8 - 1))
            .collect();
    }
    let mut config = TrackConfig::preset("fast").unwrap();
    config.rejected_frames = mode;
    // Low enough that the moving frames after the still ones are accepted at this small size.
    config.motion_probe_threshold = 0.5;
    let (outcomes, result) = track_with_outcomes(&sequence, config, MatchingNetwork::default());
    assert_eq!(outcomes[0], FrameOutcome::Keyframe);
    assert!(
        outcomes[1..5].iter().all(|&o| o == FrameOutcome::Rejected),
        "{outcomes:?}"
    );
    assert_eq!(result.trajectory.len(), 12);
    (outcomes, result)
}

#[test]
fn still_frames_are_rejected_by_the_probe_and_chained() {
    let (_, result) = track_with_still_frames(RejectedFrames::Chain);
    // Rejected frames share the pose of the frame they hang off.
    let p = &result.trajectory.poses;
    assert!((p[1].translation - p[0].translation).norm() < 1e-12);
}

#[test]
fn still_frames_are_rejected_by_the_probe_and_interpolated() {
    let (outcomes, result) = track_with_still_frames(RejectedFrames::Interpolate);
    // The run of rejected frames ends at the next accepted keyframe, which is still a keyframe at the end.
    let end = (1..outcomes.len())
        .find(|&f| outcomes[f] == FrameOutcome::Keyframe)
        .unwrap();
    let cam_from_world: Vec<Se3> = result.trajectory.poses.iter().map(Se3::inverse).collect();
    let (a, b) = (cam_from_world[0], cam_from_world[end]);
    let step = (b * a.inverse()).log();
    assert!(step.norm() > 1e-3, "keyframe {end} did not move: {step:?}");
    // Every rejected frame between them is placed on the way from one to the other (centre on the line,
    // orientation on the short arc). The camera stood still over them and the probe saw next to no flow, so
    // they are placed by flow, near frame 0 (0.003 of the way here), not at their share of the time
    // (docs/pipeline.md §7.9).
    let centre = |pose: &Se3| pose.inverse().translation;
    let (ca, cb) = (centre(&a), centre(&b));
    let mut before = 0.0;
    for (f, pose) in cam_from_world.iter().enumerate().take(end).skip(1) {
        let share = (centre(pose) - ca).dot(&(cb - ca)) / (cb - ca).norm_squared();
        let expected = a.interpolate(&b, share);
        let error = (*pose * expected.inverse()).log().norm();
        assert!(error < 1e-9, "frame {f} of 0..{end}: {error}");
        assert!(
            share >= before - 1e-12 && share < 0.25,
            "frame {f} of 0..{end}: share {share}"
        );
        before = share;
    }
    assert!(
        (end - 1) as f64 / end as f64 - before > 0.25,
        "the last rejected frame at {before} of the way"
    );
}

#[test]
fn repeated_frames_are_skipped_as_frozen_and_posed_between_the_frames_around_them() {
    // Frames 21..26 repeat frame 20 exactly, as a stalled feed does while the camera walks on.
    let mut sequence = render(SceneKind::Room, 11, 40, 256);
    for i in 21..26 {
        sequence.frames[i] = sequence.frames[20].clone();
    }
    let (outcomes, result) = track_with_outcomes(
        &sequence,
        TrackConfig::preset("fast").unwrap(),
        MatchingNetwork::default(),
    );
    assert!(
        outcomes[21..26].iter().all(|&o| o == FrameOutcome::Skipped),
        "{outcomes:?}"
    );
    assert!(
        outcomes[..21]
            .iter()
            .chain(&outcomes[26..])
            .all(|&o| o != FrameOutcome::Skipped)
    );
    let lost: Vec<_> = result
        .health
        .spans
        .iter()
        .filter(|s| s.state == HealthState::Lost)
        .map(|s| (s.first, s.last, s.cause))
        .collect();
    assert_eq!(lost, [(21, 25, Some(Cause::Frozen))]);
    for f in 21..26 {
        assert_eq!(
            result.health.frames[f].pose,
            PoseSource::Interpolated,
            "frame {f}"
        );
    }
}

#[test]
fn bad_frames_are_errors() {
    let mut tracker = Tracker::new(TrackConfig::default(), MatchingNetwork::default()).unwrap();
    let data = vec![0u8; 64 * 32 * 3];
    let e = tracker
        .push(
            FrameRgb {
                height: 30,
                width: 64,
                data: &data,
            },
            0.0,
        )
        .unwrap_err();
    assert!(e.to_string().contains("multiples of 16"), "{e}");
    let e = tracker
        .push(
            FrameRgb {
                height: 32,
                width: 64,
                data: &data[1..],
            },
            0.0,
        )
        .unwrap_err();
    assert!(e.to_string().contains("bytes"), "{e}");
    tracker
        .push(
            FrameRgb {
                height: 32,
                width: 64,
                data: &data,
            },
            1.0,
        )
        .unwrap();
    let e = tracker
        .push(
            FrameRgb {
                height: 32,
                width: 64,
                data: &data,
            },
            1.0,
        )
        .unwrap_err();
    assert!(e.to_string().contains("timestamp"), "{e}");
    let big = vec![0u8; 128 * 64 * 3];
    assert!(
        tracker
            .push(
                FrameRgb {
                    height: 64,
                    width: 128,
                    data: &big
                },
                2.0
            )
            .is_err()
    );
}

/// Widths of a model trained at `dim` 96 with 64 matching channels.
const NARROW: ModelDims = ModelDims {
    fmap: 64,
    imap: 96,
    hidden: 96,
};

#[test]
fn networks_of_other_widths_track_like_the_reference() {
    let sequence = render(SceneKind::Room, 11, 30, 512);
    let mut config = TrackConfig::preset("fast").unwrap();
    config.motion_probe_threshold = 1.0;
    let reference = track(&sequence, config.clone(), MatchingNetwork::default());
    let network = MatchingNetwork {
        dims: NARROW,
        ..MatchingNetwork::default()
    };
    let tracker = Tracker::new(config.clone(), network).unwrap();
    assert_eq!(tracker.dims(), NARROW);
    let narrow = track(
        &sequence,
        config,
        MatchingNetwork {
            dims: NARROW,
            ..MatchingNetwork::default()
        },
    );
    assert!(
        narrow.stats.initialized && all_finite(&narrow),
        "{:?}",
        narrow.stats
    );
    // The descriptor fills 49 channels either way and the rest are zeros, which add nothing to a dot product:
    // the same correlations, so the same poses.
    assert_eq!(narrow.trajectory.poses, reference.trajectory.poses);
    assert_eq!(narrow.stats.updates, reference.stats.updates);
    assert!(narrow.stats.feature_bytes < reference.stats.feature_bytes);
}

#[test]
fn networks_whose_widths_cannot_run_are_refused() {
    let network = MatchingNetwork {
        dims: ModelDims { imap: 128, ..NARROW },
        ..MatchingNetwork::default()
    };
    let Err(e) = Tracker::new(TrackConfig::default(), network) else {
        panic!("imap 128 with hidden 96 was accepted");
    };
    let message = dvo360_core::ErrorChain(&e).to_string();
    assert!(message.contains("MatchingNetwork"), "{message}");
    assert!(
        message.contains("fmap 64, imap 128, hidden 96: imap must equal hidden"),
        "{message}"
    );
}

#[test]
fn an_encoder_that_breaks_its_widths_is_an_error() {
    let network = MatchingNetwork {
        dims: NARROW,
        encoded_fmap: Some(128),
        ..MatchingNetwork::default()
    };
    let mut tracker = Tracker::new(TrackConfig::default(), network).unwrap();
    // Textured, so that the frame is not skipped as unusable before the networks see it.
    let data: Vec<u8> = (0..64 * 32 * 3).map(|i| (i * 37 % 251) as u8).collect();
    let frame = FrameRgb {
        height: 32,
        width: 64,
        data: &data,
    };
    let message = tracker.push(frame, 0.0).unwrap_err().to_string();
    assert!(
        message.contains("encoder output fmap (dims.fmap · h · w): expected 8192 entries, found 16384"),
        "{message}"
    );
}

/// ATE of `trajectory` over `frames` against the ground truth, aligned by Sim(3) over those frames alone.
fn ate_over(sequence: &Sequence, trajectory: &Trajectory, frames: &[usize]) -> f64 {
    let pick = |t: &Trajectory| {
        Trajectory::new(
            frames.iter().map(|&f| t.timestamps[f]).collect(),
            frames.iter().map(|&f| t.poses[f]).collect(),
        )
        .unwrap()
    };
    evaluate(
        &pick(&sequence.ground_truth),
        &pick(trajectory),
        &EvalOptions::default(),
    )
    .unwrap()
    .ate
    .rmse
}

#[test]
fn a_scene_the_map_cannot_explain_starts_a_segment_of_its_own() {
    // From frame 40 on the pictures match each other but nothing the map holds.
    let sequence = render(SceneKind::Room, 11, 90, 512);
    let network = || MatchingNetwork {
        moved_channels: Some((40, 90)),
        ..MatchingNetwork::default()
    };
    let config = TrackConfig::preset("fast").unwrap();
    let (outcomes, result) = track_with_outcomes(&sequence, config.clone(), network());
    eprintln!("{outcomes:?}\n{:?}\n{:?}", result.segments, result.stats);
    assert!(all_finite(&result));
    assert_eq!(result.trajectory.len(), 90);
    let restart = outcomes
        .iter()
        .position(|&o| o == FrameOutcome::Restarted)
        .expect("a new segment");
    assert!(
        outcomes[40..restart]
            .iter()
            .all(|&o| o == FrameOutcome::Withdrawn),
        "{outcomes:?}"
    );
    assert_eq!(restart, 40 + dvo360_core::track::WITHDRAW_LIMIT);
    assert_eq!(result.segments.len(), 2);
    assert_eq!(result.segments[1].first_frame, restart);
    assert_eq!(result.segments[1].joined_to, None);
    assert_eq!(result.stats.segments_started, 1);
    assert_eq!(result.stats.segments_joined, 0);
    // Nothing it sees resembles the old map: no registration is even tried.
    assert_eq!(result.stats.join_attempts, 0);
    let pieces = result.pieces();
    assert_eq!(pieces.len(), 2);
    // Each segment on its own is tracked as well as the clean run over the same frames.
    let clean = track(&sequence, config, MatchingNetwork::default());
    let first: Vec<usize> = (0..40).collect();
    let second: Vec<usize> = (restart..90).collect();
    for frames in [&first, &second] {
        let (faulted, clean) = (
            ate_over(&sequence, &result.trajectory, frames),
            ate_over(&sequence, &clean.trajectory, frames),
        );
        eprintln!("frames {}..: ATE {faulted} m against {clean} m clean", frames[0]);
        assert!(
            faulted <= 1.5 * clean + 0.002,
            "frames {}..: ATE {faulted} m against {clean} m clean",
            frames[0]
        );
    }
}

/// `sequence`'s frames in the order `order`, one frame interval apart.
fn reorder(sequence: &Sequence, order: &[usize]) -> Sequence {
    let dt = sequence.ground_truth.timestamps[1] - sequence.ground_truth.timestamps[0];
    Sequence {
        frames: order.iter().map(|&f| sequence.frames[f].clone()).collect(),
        ground_truth: Trajectory::new(
            (0..order.len()).map(|i| i as f64 * dt).collect(),
            order.iter().map(|&f| sequence.ground_truth.poses[f]).collect(),
        )
        .unwrap(),
        size: sequence.size,
    }
}

#[test]
fn a_jump_starts_a_segment_that_is_joined_when_the_camera_comes_back() {
    // The walk to frame 39, then the camera is 40 frames further on and walks back past where it was. The
    // first twelve frames after the jump show something the map cannot explain: ten are withdrawn, the next
    // starts a new segment, whose map begins again on the first frame that matches what follows. Walking
    // back, one of its keyframes registers against the old map's last keyframes and the segment is joined.
    let walk = render(SceneKind::Room, 11, 80, 512);
    let order: Vec<usize> = (0..40).chain((10..80).rev()).collect();
    let sequence = reorder(&walk, &order);
    let network = || MatchingNetwork {
        moved_channels: Some((40, 52)),
        ..MatchingNetwork::default()
    };
    let config = TrackConfig::preset("fast").unwrap();
    let (outcomes, result) = track_with_outcomes(&sequence, config.clone(), network());
    eprintln!("{outcomes:?}\n{:?}\n{:?}", result.segments, result.stats);
    assert!(all_finite(&result));
    assert_eq!(result.trajectory.len(), order.len());
    assert!(outcomes.contains(&FrameOutcome::Restarted), "{outcomes:?}");
    assert_eq!(result.segments.len(), 2);
    assert_eq!(result.segments[1].joined_to, Some(0));
    assert_eq!(result.stats.segments_joined, 1);
    assert_eq!(result.pieces().len(), 1);
    let clean = track(&sequence, config, MatchingNetwork::default());
    let kept: Vec<usize> = (0..40).chain(result.segments[1].frames()).collect();
    let (faulted, clean) = (
        ate_over(&sequence, &result.trajectory, &kept),
        ate_over(&sequence, &clean.trajectory, &kept),
    );
    let own: Vec<usize> = result.segments[1].frames().collect();
    eprintln!(
        "ATE {faulted} m against {clean} m clean; the first 40 frames alone {} m, the new segment alone {} m",
        ate_over(&sequence, &result.trajectory, &kept[..40]),
        ate_over(&sequence, &result.trajectory, &own)
    );
    assert!(
        faulted <= 1.5 * clean + 0.002,
        "ATE {faulted} m against {clean} m clean"
    );
}

#[test]
fn frames_encoded_by_the_caller_track_as_the_tracker_encoding_them_does() {
    // A walk with maps that match nothing for the 48th-51st frames encoded (withdrawn, the map restored) and
    // black pictures at frames 60-63 (skipped before any encoder runs, so the maps handed in come back
    // unused). A second copy of the network encodes every frame, as a pipelined front end does.
    let mut sequence = render(SceneKind::Room, 11, 72, 512);
    for frame in &mut sequence.frames[60..64] {
        frame.fill(0);
    }
    let network = || MatchingNetwork {
        black_from: Some((48, 52)),
        ..MatchingNetwork::default()
    };
    let config = TrackConfig::preset("fast").unwrap();
    let serial = track(&sequence, config.clone(), network());

    // The tracker's own encoder would blank every frame: the trajectory can only match if it never runs.
    let never = MatchingNetwork {
        black_from: Some((0, usize::MAX)),
        ..MatchingNetwork::default()
    };
    let mut tracker = Tracker::new(config, never).unwrap();
    let mut encoder = network();
    let (h, w) = sequence.size;
    let mut maps = FeatureMaps::default();
    for (i, rgb) in sequence.frames.iter().enumerate() {
        let image = FrameRgb {
            height: h,
            width: w,
            data: rgb,
        };
        encoder.encode(&image, &mut maps).unwrap();
        tracker
            .push_encoded(image, sequence.ground_truth.timestamps[i], &mut maps)
            .unwrap();
    }
    let pipelined = tracker.finish().unwrap();
    assert_eq!(serial.stats.frames_skipped, 4);
    assert!(serial.stats.frames_withdrawn > 0, "{:?}", serial.stats);
    assert_eq!(pipelined.trajectory.poses, serial.trajectory.poses);
    assert_eq!(pipelined.stats.frames_skipped, 4);
    assert_eq!(pipelined.stats.frames_withdrawn, serial.stats.frames_withdrawn);
    assert_eq!(pipelined.stats.keyframes, serial.stats.keyframes);

    // Maps of the wrong size are refused like an encoder's output of the wrong size.
    let mut tracker = Tracker::new(TrackConfig::default(), MatchingNetwork::default()).unwrap();
    let image = FrameRgb {
        height: h,
        width: w,
        data: &sequence.frames[0],
    };
    let mut wrong = FeatureMaps {
        height: h / 4,
        width: w / 4,
        fmap: vec![0.0; 3],
        imap: vec![0.0; 3],
    };
    let message = tracker
        .push_encoded(image, 0.0, &mut wrong)
        .unwrap_err()
        .to_string();
    assert!(message.contains("encoder output fmap"), "{message}");
}
