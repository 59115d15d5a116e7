//! The motion regimes: names and families, car speed and heading, spins, stops and starts, static starts, the
//! stop-and-go gate's integral, drone heights.

use super::*;

/// Per-frame angular (rad) and linear (m) steps of a motion at `fps` over `frames` frames.
fn steps(m: &dyn Motion, fps: f64, frames: usize) -> Vec<(f64, f64)> {
    let poses: Vec<Se3> = (0..frames).map(|i| m.world_from_cam(i as f64 / fps)).collect();
    poses
        .windows(2)
        .map(|p| {
            let delta = p[0].rotation.inverse() * p[1].rotation;
            (delta.angle(), (p[1].translation - p[0].translation).norm())
        })
        .collect()
}

#[test]
fn scene_names_and_families_round_trip() {
    for kind in SceneKind::ALL {
        assert_eq!(kind.name().parse::<SceneKind>().unwrap(), kind);
        assert!(["indoor", "driving", "outdoor", "procedural"].contains(&kind.family()));
        assert!(SceneKind::NAMES.contains(kind.name()));
    }
    for kind in MotionKind::ALL {
        assert_eq!(kind.name().parse::<MotionKind>().unwrap(), kind);
        assert!(MotionKind::NAMES.contains(kind.name()));
    }
    assert!("parking".parse::<SceneKind>().is_err());
}

#[test]
fn a_car_drives_at_road_speed_facing_along_the_road() {
    for (kind, seed) in [
        (SceneKind::Driving, 3),
        (SceneKind::Street, 4),
        (SceneKind::Field, 5),
    ] {
        let scene = Scene::new(kind, seed);
        let m = ProceduralMotion::new(&scene, MotionKind::Car, seed);
        let fps = 10.0;
        let s = steps(&m, fps, 200);
        let mean = s.iter().map(|p| p.1).sum::<f64>() / s.len() as f64 * fps;
        assert!((4.0..=15.0).contains(&mean), "{kind}: mean speed {mean} m/s");
        // The camera is fixed to the vehicle: the direction of travel in the camera frame barely changes.
        let dirs: Vec<Vector3<f64>> = (0..199)
            .map(|i| {
                let (a, b) = (
                    m.world_from_cam(i as f64 / fps),
                    m.world_from_cam((i as f64 + 0.01) / fps),
                );
                (a.rotation.inverse() * (b.translation - a.translation)).normalize()
            })
            .collect();
        let worst = dirs.iter().map(|d| d.dot(&dirs[0]).acos()).fold(0.0, f64::max);
        assert!(
            worst < 0.2,
            "{kind}: travel direction in the camera turns by {worst} rad"
        );
    }
    // A room slows a car down to its own limit.
    let room = Scene::new(SceneKind::Room, 1);
    let m = ProceduralMotion::new(&room, MotionKind::Car, 1);
    let fastest = steps(&m, 30.0, 300).iter().map(|p| p.1).fold(0.0, f64::max) * 30.0;
    assert!(fastest <= 1.4 * room.max_speed(), "{fastest} m/s in a room");
}

#[test]
fn spins_turn_up_to_twenty_degrees_a_frame() {
    for seed in 0..4 {
        let scene = Scene::new(SceneKind::Room, seed);
        let m = ProceduralMotion::new(&scene, MotionKind::Spin, seed);
        let s = steps(&m, 30.0, 600);
        let fastest = s.iter().map(|p| p.0).fold(0.0, f64::max).to_degrees();
        let travelled: f64 = s.iter().map(|p| p.1).sum();
        assert!(
            (8.0..=20.0).contains(&fastest),
            "seed {seed}: {fastest}° per frame"
        );
        assert!(travelled < 0.6 * 20.0, "seed {seed}: {travelled} m in 20 s");
    }
}

#[test]
fn stop_and_go_stands_still_then_walks() {
    let scene = Scene::new(SceneKind::Hall, 2);
    let m = ProceduralMotion::new(&scene, MotionKind::StopGo, 2);
    let s = steps(&m, 30.0, 900);
    // Runs of at least 15 frames (0.5 s) below 1 mm per frame, and frames faster than 0.8 m/s.
    let mut still_runs = 0;
    let mut run = 0;
    for p in &s {
        if p.1 < 1e-3 {
            run += 1;
        } else {
            if run >= 15 {
                still_runs += 1;
            }
            run = 0;
        }
    }
    let fast = s.iter().filter(|p| p.1 * 30.0 > 0.8).count();
    assert!(
        still_runs >= 3 && fast > 200,
        "{still_runs} stops, {fast} fast frames"
    );
    assert!(s[0].1 < 1e-9, "stop-and-go starts standing");
}

#[test]
fn a_static_start_holds_the_position_then_moves() {
    let scene = Scene::new(SceneKind::Street, 6);
    for kind in [MotionKind::Easy, MotionKind::Car, MotionKind::StopGo] {
        let m = ProceduralMotion::new(&scene, kind, 6).with_static_start(2.0);
        let start = m.world_from_cam(0.0).translation;
        for i in 0..=20 {
            let t = 2.0 * f64::from(i) / 20.0;
            assert!(
                (m.world_from_cam(t).translation - start).norm() < 1e-12,
                "{kind} t {t}"
            );
        }
        assert!(
            (m.world_from_cam(6.0).translation - start).norm() > 1.0,
            "{kind} never starts"
        );
    }
    // Without the option nothing changes.
    let plain = ProceduralMotion::new(&scene, MotionKind::Easy, 6);
    assert_eq!(plain.clone().with_static_start(0.0), plain);
}

#[test]
fn the_stop_and_go_progress_is_the_integral_of_its_gate() {
    let scene = Scene::new(SceneKind::Room, 3);
    let m = ProceduralMotion::new(&scene, MotionKind::StopGo, 3);
    // Midpoint sums at 1 ms against the closed form: the error of the rule is O(dt²) per second.
    let gate = m.gate.as_ref().unwrap();
    let mut sum = 0.0;
    let dt = 1e-3;
    for k in 0..30_000 {
        sum += gate.value((f64::from(k) + 0.5) * dt) * dt;
        if (k + 1) % 5000 == 0 {
            let t = f64::from(k + 1) * dt;
            assert!(
                (gate.integral(t) - sum).abs() < 1e-5,
                "t {t}: {} against {sum}",
                gate.integral(t)
            );
        }
    }
}

#[test]
fn drones_fly_between_the_camera_height_and_the_headroom() {
    for (kind, seed) in [
        (SceneKind::Field, 1),
        (SceneKind::Driving, 2),
        (SceneKind::Hall, 3),
    ] {
        let scene = Scene::new(kind, seed);
        let m = ProceduralMotion::new(&scene, MotionKind::Drone, seed);
        let heights: Vec<f64> = (0..600)
            .map(|i| -m.world_from_cam(f64::from(i) / 10.0).translation.y)
            .collect();
        let (lo, hi) = heights
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &h| (a.min(h), b.max(h)));
        assert!(
            lo >= scene.camera_height() - 1e-9 && hi <= scene.headroom() - 0.5 + 1e-9,
            "{kind}: {lo}..{hi}"
        );
        assert!(
            hi - lo > 0.3 * (scene.headroom() - 0.5 - scene.camera_height()),
            "{kind}: {lo}..{hi}"
        );
    }
}

#[test]
fn a_loop_comes_back_to_its_start_at_another_heading() {
    for (kind, seed) in [(SceneKind::Room, 1), (SceneKind::Hall, 2), (SceneKind::Street, 3)] {
        let scene = Scene::new(kind, seed);
        let m = ProceduralMotion::new(&scene, MotionKind::Loop, seed);
        let start = m.world_from_cam(0.0);
        // The steady pace with its small wave averages out over a lap: search the closest pass near one lap's
        // time.
        let fps = 30.0;
        let s = steps(&m, fps, 60);
        let pace = s.iter().map(|p| p.1).sum::<f64>() / s.len() as f64 * fps;
        let lap = scene.walk().length() / pace;
        let (mut best, mut at) = (f64::INFINITY, 0.0);
        for i in 0..=600 {
            let t = lap * (0.8 + 0.4 * f64::from(i) / 600.0);
            let d = (m.world_from_cam(t).translation - start.translation).norm();
            if d < best {
                (best, at) = (d, t);
            }
        }
        assert!(best < 0.35, "{kind}: closest return {best} m");
        let turn = (start.rotation.inverse() * m.world_from_cam(at).rotation)
            .angle()
            .to_degrees();
        assert!(
            (45.0..=180.0).contains(&turn),
            "{kind}: heading at the return differs by {turn}°"
        );
        // Steady, never a stop, and no quick turn.
        let s = steps(&m, fps, 600);
        assert!(s.iter().all(|p| p.1 > 0.01 && p.0.to_degrees() < 3.0));
    }
}
