//! Tests of the renderer: the pixel convention against the camera model, determinism, scene content and
//! motions.
//!
//! Tolerances:
//! - Marker position: the pixel with the largest inverse range, and the brightness centroid of the marker,
//!   lie within 1 pixel (per axis, the longitude difference wrapped across the seam) of `project(X) − (½, ½)`.
//!   The nearest pixel centre is within half a pixel of the marker's axis by construction, so 1 pixel also
//!   absorbs the equirectangular stretch of a marker a few pixels wide.
//! - Inverse range: the `f32` tracer against an `f64` ray–sphere (or ray–plane) intersection along the
//!   `f64` pixel-centre bearing, relative error ≤ 1e-4. The tracer's bearings and arithmetic are `f32`
//!   (relative rounding ~1e-7 per operation); the sphere's quadratic loses a few more digits where the ray
//!   grazes it, which the pixel nearest the axis never does.

use std::f64::consts::{FRAC_PI_2, PI};

use dvo360_core::camera::{Intrinsics, RangeGuard, wrap_longitude_px};
use dvo360_core::lie::Se3;
use nalgebra::{UnitQuaternion, Vector3};

use super::geometry::{Shape, V3};
use super::texture::Material;
use super::*;

mod effects;
mod regimes;

const UNGUARDED: RangeGuard = RangeGuard::Clamp { min_range: 0.0 };

fn renderer(width: usize) -> Renderer {
    let settings = RenderSettings {
        width,
        height: width / 2,
        ..RenderSettings::default()
    };
    Renderer::new(settings).unwrap()
}

fn pose(yaw: f64, pitch: f64, roll: f64, position: Vector3<f64>) -> Se3 {
    let r = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    Se3::new(r, position)
}

/// Distance along the unit `dir` from the origin to a sphere, `f64`.
fn ray_sphere(dir: &Vector3<f64>, centre: &Vector3<f64>, radius: f64) -> Option<f64> {
    let b = dir.dot(centre);
    let disc = b * b - (centre.norm_squared() - radius * radius);
    (disc >= 0.0).then(|| b - disc.sqrt())
}

#[test]
fn a_marker_lands_where_the_camera_model_projects_it() {
    let r = renderer(256);
    let k = r.intrinsics();
    let w = 256;
    let point = Vector3::new(0.7, -1.1, 4.0);
    let radius = 0.15;
    let mut scene = Scene::empty();
    scene.add_marker(&point, radius);
    let eye = Vector3::new(0.2, -0.9, -0.6);
    // Yaw puts the marker in front, at the sides, behind (on the seam, from both sides) and near the poles.
    let toward = (point.x - eye.x).atan2(point.z - eye.z);
    let poses = [
        pose(0.0, 0.0, 0.0, eye),
        pose(toward, 0.0, 0.0, eye),
        pose(toward + PI, 0.0, 0.0, eye),
        pose(toward + PI - 0.004, 0.0, 0.0, eye),
        pose(toward - PI + 0.004, 0.0, 0.0, eye),
        pose(toward + PI + 0.02, 0.1, 0.0, eye),
        pose(toward + 1.3, 0.4, -0.3, eye),
        pose(toward - 2.0, -0.9, 0.5, Vector3::new(-1.0, -2.0, 1.0)),
        pose(toward, 1.1, 0.0, eye),
        pose(toward, -1.2, 0.0, eye),
    ];
    for (case, world_from_cam) in poses.iter().enumerate() {
        let frame = r.render_pose(&scene, world_from_cam);
        let x_cam = world_from_cam.inverse().act(&point);
        let p = k.project(&x_cam, UNGUARDED).pixel;
        let expected = [p[0] - 0.5, p[1] - 0.5];
        let (best, &inverse) = frame
            .inverse_range
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap();
        let (bx, by) = (best % w, best / w);
        let dx = wrap_longitude_px(bx as f64 - expected[0], w as f64);
        let dy = by as f64 - expected[1];
        assert!(
            dx.abs() <= 1.0 && dy.abs() <= 1.0,
            "case {case}: nearest pixel ({bx}, {by}), projection {p:?}"
        );

        // The inverse range there is that of the marker along the pixel-centre bearing.
        let bearing = k.pixel_to_bearing(bx as f64 + 0.5, by as f64 + 0.5);
        let range = ray_sphere(&bearing, &x_cam, radius).unwrap();
        let err = (f64::from(inverse) - 1.0 / range).abs() * range;
        assert!(
            err <= 1e-4,
            "case {case}: inverse range {inverse} vs 1/{range} (relative error {err:e})"
        );
        assert!(
            range >= x_cam.norm() - radius && range <= x_cam.norm(),
            "case {case}"
        );

        // The brightness centroid, longitudes taken relative to the nearest pixel across the seam.
        let (mut sum, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for (i, px) in frame.rgb.chunks(3).enumerate() {
            let v = f64::from(px[0]);
            if v > 0.0 {
                let off = wrap_longitude_px((i % w) as f64 - bx as f64, w as f64);
                sum += v;
                sx += v * off;
                sy += v * (i / w) as f64;
            }
        }
        let cx = wrap_longitude_px(bx as f64 + sx / sum - expected[0], w as f64);
        let cy = sy / sum - expected[1];
        assert!(
            cx.abs() <= 1.0 && cy.abs() <= 1.0,
            "case {case}: centroid off by ({cx}, {cy})"
        );
        assert!(frame.inverse_range.iter().any(|&v| v > 0.0));
    }
}

#[test]
fn the_inverse_range_of_a_plane_matches_the_pixel_centre_bearings() {
    let r = renderer(128);
    let k = r.intrinsics();
    let mut scene = Scene::empty();
    scene.push(
        Shape::Ground { level: 0.0 },
        Material::emissive(V3::new(0.5, 0.5, 0.5)),
    );
    let height = 1.7;
    for world_from_cam in [
        pose(0.3, 0.0, 0.0, Vector3::new(0.0, -height, 0.0)),
        pose(-2.9, 0.5, -0.4, Vector3::new(3.0, -height, -1.0)),
    ] {
        let frame = r.render_pose(&scene, &world_from_cam);
        let (mut hits, mut sky) = (0, 0);
        for (i, &inverse) in frame.inverse_range.iter().enumerate() {
            let b = k.pixel_to_bearing((i % 128) as f64 + 0.5, (i / 128) as f64 + 0.5);
            let down = (world_from_cam.rotation * b).y;
            if down.abs() < 1e-2 {
                continue;
            }
            if down < 0.0 {
                assert_eq!(inverse, 0.0, "pixel {i} looks up");
                sky += 1;
            } else {
                let expected = down / height;
                let err = (f64::from(inverse) - expected).abs() / expected;
                assert!(err <= 1e-4, "pixel {i}: {inverse} vs {expected}");
                hits += 1;
            }
        }
        assert!(hits > 3000 && sky > 3000, "{hits} {sky}");
    }
}

/// Brute force: the nearest hit over every shape along the pixel-centre ray, built as the tracer builds it
/// (so the two must agree exactly).
fn brute_inverse_range(scene: &Scene, k: &Intrinsics, world_from_cam: &Se3, x: usize, y: usize) -> f32 {
    let (lon, lat) = k.pixel_to_angles(x as f64 + 0.5, y as f64 + 0.5);
    let ((sl, cl), (sp, cp)) = (lon.sin_cos(), lat.sin_cos());
    let (sl, cl, sp, cp) = (sl as f32, cl as f32, sp as f32, cp as f32);
    let rotation = super::geometry::to_f32(&world_from_cam.rotation_matrix());
    let o = world_from_cam.translation.map(|v| v as f32);
    let ray = super::geometry::Ray::new(o, rotation * V3::new(cp * sl, -sp, cp * cl));
    let t = scene
        .globals
        .iter()
        .chain(&scene.objects)
        .filter_map(|o| o.shape.intersect(&ray, f32::INFINITY))
        .fold(f32::INFINITY, f32::min);
    if t.is_finite() { 1.0 / t } else { 0.0 }
}

#[test]
fn culling_misses_nothing() {
    let r = renderer(128);
    let k = r.intrinsics();
    for kind in SceneKind::ALL {
        let scene = Scene::new(kind, 3);
        let motion = ProceduralMotion::new(&scene, MotionKind::Hard, 3);
        for index in [0, 17, 40] {
            let world_from_cam = motion.world_from_cam(index as f64 * 0.37);
            let frame = r.render_pose(&scene, &world_from_cam);
            for (i, &inverse) in frame.inverse_range.iter().enumerate() {
                let brute = brute_inverse_range(&scene, &k, &world_from_cam, i % 128, i / 128);
                let err = (inverse - brute).abs();
                assert!(
                    err <= 1e-4 * brute,
                    "{kind} pose {index} pixel {i}: {inverse} vs {brute}"
                );
            }
        }
    }
}

#[test]
fn frames_are_deterministic_for_any_thread_count() {
    let render = |seed: u64, threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let settings = RenderSettings {
                width: 128,
                height: 64,
                exposure: Some(Exposure::default()),
                seed,
                ..RenderSettings::default()
            };
            let r = Renderer::new(settings).unwrap();
            let scene = Scene::new(SceneKind::Street, seed);
            let motion = ProceduralMotion::new(&scene, MotionKind::Hard, seed);
            r.render_frame(&scene, &motion, 5)
        })
    };
    let a = render(11, 1);
    assert_eq!(a, render(11, 1));
    assert_eq!(a, render(11, 3));
    let b = render(12, 2);
    assert_ne!(a.rgb, b.rgb);
    assert_ne!(a.world_from_cam, b.world_from_cam);
}

/// The `q`-quantile of sorted values.
fn quantile(sorted: &[f32], q: f64) -> f32 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Mean gradient magnitude of the luma (forward differences, wrapping in longitude), grey levels per pixel.
fn gradient_energy(frame: &Frame) -> f64 {
    let (w, h) = (frame.width, frame.height);
    let luma: Vec<f64> = frame
        .rgb
        .chunks(3)
        .map(|p| 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]))
        .collect();
    let mut sum = 0.0;
    for y in 0..h - 1 {
        for x in 0..w {
            let v = luma[y * w + x];
            let gx = luma[y * w + (x + 1) % w] - v;
            let gy = luma[(y + 1) * w + x] - v;
            sum += (gx * gx + gy * gy).sqrt();
        }
    }
    sum / ((h - 1) * w) as f64
}

/// Side of the blocks over which texture is measured, pixels: about a tracking patch at 512×256.
const BLOCK: usize = 16;

/// The share of `BLOCK × BLOCK` blocks that show a surface in at least half their pixels and whose mean luma
/// gradient (central differences, wrapping in longitude) is below `flat` grey levels per pixel, and the mean
/// gradient over the whole frame.
fn flatness(frame: &Frame, flat: f64) -> (f64, f64) {
    let (w, h) = (frame.width, frame.height);
    let luma: Vec<f64> = frame
        .rgb
        .chunks(3)
        .map(|p| 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]))
        .collect();
    let gradient = |x: usize, y: usize| {
        let gx = luma[y * w + (x + 1) % w] - luma[y * w + (x + w - 1) % w];
        let gy = luma[(y + 1).min(h - 1) * w + x] - luma[y.saturating_sub(1) * w + x];
        0.5 * (gx * gx + gy * gy).sqrt()
    };
    let (mut blocks, mut flat_blocks, mut total) = (0, 0, 0.0);
    for by in (0..h).step_by(BLOCK) {
        for bx in (0..w).step_by(BLOCK) {
            let (mut sum, mut surface) = (0.0, 0);
            for y in by..by + BLOCK {
                for x in bx..bx + BLOCK {
                    sum += gradient(x, y);
                    surface += usize::from(frame.inverse_range[y * w + x] > 0.0);
                }
            }
            total += sum;
            if 2 * surface >= BLOCK * BLOCK {
                blocks += 1;
                flat_blocks += usize::from(sum / ((BLOCK * BLOCK) as f64) < flat);
            }
        }
    }
    (flat_blocks as f64 / blocks.max(1) as f64, total / (w * h) as f64)
}

#[test]
fn every_scene_has_depth_variety() {
    let r = renderer(256);
    for (kind, seed) in SceneKind::ALL
        .into_iter()
        .flat_map(|k| (0..12).map(move |s| (k, s)))
    {
        let scene = Scene::new(kind, seed);
        let motion = ProceduralMotion::new(&scene, MotionKind::Easy, seed);
        for index in [0, 30] {
            let frame = r.render_frame(&scene, &motion, index);
            let mut ranges: Vec<f32> = frame
                .inverse_range
                .iter()
                .filter(|&&d| d > 0.0)
                .map(|d| 1.0 / d)
                .collect();
            ranges.sort_by(f32::total_cmp);
            let (near, far) = (quantile(&ranges, 0.1), quantile(&ranges, 0.9));
            // A corridor's walls are all near: only the view along it reaches far.
            let spread = match kind {
                SceneKind::Corridor => 1.8,
                _ if kind.family() == "indoor" => 2.2,
                _ => 5.0,
            };
            assert!(
                far > spread * near,
                "{kind} seed {seed} frame {index}: ranges p10 {near} p90 {far}"
            );
        }
    }
}

/// At 512×256, gradients are everywhere: few patch-sized blocks of surface are flat.
#[test]
fn every_scene_is_textured_at_512x256() {
    let r = renderer(512);
    for (kind, seed) in SceneKind::ALL
        .into_iter()
        .flat_map(|k| (0..4).map(move |s| (k, s)))
    {
        let scene = Scene::new(kind, seed);
        let motion = ProceduralMotion::new(&scene, MotionKind::Easy, seed);
        let frame = r.render_frame(&scene, &motion, 15);
        let (flat, mean) = flatness(&frame, 2.0);
        // Open scenes show more sky and far, hazy surfaces: their mean gradient is lower.
        let least = if matches!(kind, SceneKind::Driving | SceneKind::Field) {
            3.0
        } else {
            5.0
        };
        assert!(
            flat <= 0.15 && mean >= least,
            "{kind} seed {seed}: {flat:.3} of the surface blocks are flat, mean gradient {mean:.2}"
        );
    }
}

#[test]
fn motions_have_the_advertised_angular_speeds() {
    let fps = 30.0;
    for kind in SceneKind::ALL {
        let scene = Scene::new(kind, 9);
        let speeds = |motion: MotionKind| {
            let m = ProceduralMotion::new(&scene, motion, 9);
            let poses: Vec<Se3> = (0..600).map(|i| m.world_from_cam(i as f64 / fps)).collect();
            let (mut angular, mut linear) = (0.0_f64, 0.0_f64);
            for pair in poses.windows(2) {
                let delta = pair[0].rotation.inverse() * pair[1].rotation;
                angular = angular.max(delta.angle() * fps);
                linear = linear.max((pair[1].translation - pair[0].translation).norm() * fps);
            }
            (angular, linear)
        };
        let (easy_w, easy_v) = speeds(MotionKind::Easy);
        let (hard_w, hard_v) = speeds(MotionKind::Hard);
        assert!(easy_w < 1.0, "{kind}: easy reaches {easy_w} rad/s");
        assert!(hard_w > 3.0, "{kind}: hard reaches only {hard_w} rad/s");
        assert!(
            easy_v < 1.8 && hard_v > easy_v,
            "{kind}: speeds {easy_v} {hard_v}"
        );
    }
}

#[test]
fn frames_carry_their_time_and_pose() {
    let settings = RenderSettings {
        width: 64,
        height: 32,
        fps: 24.0,
        ..RenderSettings::default()
    };
    let r = Renderer::new(settings).unwrap();
    let scene = Scene::new(SceneKind::Room, 1);
    let motion = ProceduralMotion::new(&scene, MotionKind::Easy, 1);
    let frames: Vec<Frame> = (0..12).map(|i| r.render_frame(&scene, &motion, i)).collect();
    for (i, frame) in frames.iter().enumerate() {
        assert_eq!(frame.time, i as f64 / 24.0);
        assert_eq!(frame.world_from_cam, motion.world_from_cam(frame.time));
        assert_eq!((frame.width, frame.height), (64, 32));
        assert_eq!(frame.rgb.len(), 3 * 64 * 32);
        assert_eq!(frame.inverse_range.len(), 64 * 32);
        assert_eq!(frame.gain, 1.0);
    }
}

#[test]
fn procedural_motions_keep_clear_of_the_geometry() {
    let settings = RenderSettings {
        width: 64,
        height: 32,
        supersampling: Supersampling::Off,
        ..RenderSettings::default()
    };
    let r = Renderer::new(settings).unwrap();
    for kind in SceneKind::ALL {
        for seed in [0, 1] {
            let scene = Scene::new(kind, seed);
            for motion in MotionKind::ALL {
                let m = ProceduralMotion::new(&scene, motion, seed);
                assert!(m.max_sway() < super::layouts::CLEARANCE - 0.4);
                for i in 0..120 {
                    let frame = r.render_pose(&scene, &m.world_from_cam(i as f64 * 0.5));
                    let nearest = frame.inverse_range.iter().fold(0.0_f32, |a, &b| a.max(b));
                    assert!(
                        nearest < 1.0 / 0.35,
                        "{kind} {motion} seed {seed} t {}: range {}",
                        i as f64 * 0.5,
                        1.0 / nearest
                    );
                }
            }
        }
    }
}

#[test]
fn adaptive_supersampling_matches_full_supersampling() {
    let scene = Scene::new(SceneKind::Forest, 2);
    let motion = ProceduralMotion::new(&scene, MotionKind::Easy, 2);
    let world_from_cam = motion.world_from_cam(1.0);
    let frames: Vec<Frame> = [true, false]
        .iter()
        .map(|&adaptive| {
            let settings = RenderSettings {
                width: 256,
                height: 128,
                adaptive,
                ..RenderSettings::default()
            };
            Renderer::new(settings)
                .unwrap()
                .render_pose(&scene, &world_from_cam)
        })
        .collect();
    assert_eq!(frames[0].inverse_range, frames[1].inverse_range);
    let diff: f64 = frames[0]
        .rgb
        .iter()
        .zip(&frames[1].rgb)
        .map(|(a, b)| f64::from(a.abs_diff(*b)))
        .sum::<f64>()
        / frames[0].rgb.len() as f64;
    assert!(diff < 0.5, "mean difference {diff}");
    // Without supersampling silhouettes are jagged: more differs.
    let off = Renderer::new(RenderSettings {
        width: 256,
        height: 128,
        supersampling: Supersampling::Off,
        ..RenderSettings::default()
    })
    .unwrap()
    .render_pose(&scene, &world_from_cam);
    let diff_off: f64 = off
        .rgb
        .iter()
        .zip(&frames[1].rgb)
        .map(|(a, b)| f64::from(a.abs_diff(*b)))
        .sum::<f64>()
        / off.rgb.len() as f64;
    assert!(diff_off > diff, "{diff_off} vs {diff}");
}

#[test]
fn exposure_drifts_smoothly_within_its_bound() {
    let settings = RenderSettings {
        width: 64,
        height: 32,
        exposure: Some(Exposure::default()),
        seed: 4,
        ..RenderSettings::default()
    };
    let r = Renderer::new(settings).unwrap();
    let gains: Vec<f64> = (0..300).map(|i| r.gain(r.time(i))).collect();
    let bound = Exposure::default().max_log_gain;
    assert!(gains.iter().all(|g| g.ln().abs() <= bound + 1e-12));
    let spread = gains.iter().fold(0.0_f64, |a, g| a.max(g.ln().abs()));
    assert!(spread > 0.3 * bound, "{spread}");
    assert!(gains.windows(2).all(|p| (p[1] / p[0]).ln().abs() < 0.05));
    let scene = Scene::new(SceneKind::Room, 4);
    let motion = ProceduralMotion::new(&scene, MotionKind::Easy, 4);
    let frame = r.render_frame(&scene, &motion, 10);
    assert_eq!(frame.gain, r.gain(r.time(10)));
}

#[test]
fn motion_blur_averages_sub_frames_and_keeps_the_central_range() {
    let base = RenderSettings {
        width: 128,
        height: 64,
        ..RenderSettings::default()
    };
    let scene = Scene::new(SceneKind::Street, 6);
    let motion = ProceduralMotion::new(&scene, MotionKind::Hard, 6);
    let sharp = Renderer::new(base).unwrap().render_frame(&scene, &motion, 20);
    for samples in [4, 5] {
        let blurred = Renderer::new(RenderSettings {
            motion_blur: Some(MotionBlur {
                samples,
                shutter: 0.8,
            }),
            ..base
        })
        .unwrap()
        .render_frame(&scene, &motion, 20);
        assert_eq!(blurred.world_from_cam, sharp.world_from_cam);
        assert_eq!(blurred.inverse_range, sharp.inverse_range);
        assert_ne!(blurred.rgb, sharp.rgb);
        // Blur removes detail.
        assert!(gradient_energy(&blurred) < gradient_energy(&sharp));
    }
}

#[test]
fn sampled_motion_interpolates_and_holds_its_ends() {
    let a = Se3::new(UnitQuaternion::identity(), Vector3::new(0.0, -1.0, 0.0));
    let b = Se3::new(
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2),
        Vector3::new(2.0, -1.0, 4.0),
    );
    let m = SampledMotion::new(vec![1.0, 3.0], vec![a, b]).unwrap();
    assert_eq!((m.start_time(), m.end_time(), m.len()), (1.0, 3.0, 2));
    let mid = m.world_from_cam(2.0);
    assert!((mid.translation - Vector3::new(1.0, -1.0, 2.0)).norm() < 1e-12);
    assert!((mid.rotation.angle() - FRAC_PI_2 / 2.0).abs() < 1e-12);
    assert_eq!(m.world_from_cam(0.0), a);
    assert_eq!(m.world_from_cam(1.0), a);
    assert_eq!(m.world_from_cam(3.0), b);
    assert_eq!(m.world_from_cam(9.0), b);

    assert!(SampledMotion::new(vec![], vec![]).is_err());
    assert!(SampledMotion::new(vec![1.0], vec![a, b]).is_err());
    assert!(SampledMotion::new(vec![1.0, 1.0], vec![a, b]).is_err());
    assert!(SampledMotion::new(vec![f64::NAN, 1.0], vec![a, b]).is_err());
}

#[test]
fn settings_are_checked() {
    let bad = |width, height| {
        Renderer::new(RenderSettings {
            width,
            height,
            ..RenderSettings::default()
        })
        .is_err()
    };
    assert!(bad(0, 0));
    assert!(bad(512, 512));
    assert!(bad(520, 260));
    assert!(!bad(96, 48));
    assert!(bad(48, 24));
    let err = Renderer::new(RenderSettings {
        fps: 0.0,
        ..RenderSettings::default()
    })
    .unwrap_err();
    assert!(err.to_string().contains("fps"), "{err}");
    let blur = |samples, shutter| RenderSettings {
        motion_blur: Some(MotionBlur { samples, shutter }),
        ..RenderSettings::default()
    };
    assert!(Renderer::new(blur(0, 0.5)).is_err());
    assert!(Renderer::new(blur(3, 1.5)).is_err());
    assert_eq!("forest".parse::<SceneKind>().unwrap(), SceneKind::Forest);
    assert_eq!("hard".parse::<MotionKind>().unwrap(), MotionKind::Hard);
    let err = "moon".parse::<SceneKind>().unwrap_err();
    assert!(err.to_string().contains("room, street, forest"), "{err}");
}

#[test]
fn the_walk_loop_is_continuous_and_closed() {
    let walk = WalkLoop {
        centre_x: 1.0,
        centre_z: -2.0,
        half_length: 3.0,
        radius: 1.5,
    };
    let n = 1000;
    let step = walk.length() / n as f64;
    for i in 0..=n {
        let (p, normal) = walk.at(i as f64 * step);
        let (q, _) = walk.at((i + 1) as f64 * step);
        assert!((q - p).norm() <= step * (1.0 + 1e-9));
        assert!(walk.distance(p.x, p.y) < 1e-9);
        assert!((normal.norm() - 1.0).abs() < 1e-12);
        // The normal points away from the loop's axis.
        let outside = p + normal * 0.1;
        assert!(walk.distance(outside.x, outside.y) > 0.099);
    }
    assert!((walk.at(0.0).0 - walk.at(walk.length()).0).norm() < 1e-9);
}
