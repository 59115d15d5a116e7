//! Indoor layouts: a furnished room, a ring corridor, a large hall.

use rand::RngExt;
use rand::rngs::StdRng;

use super::{Builder, CLEARANCE, Footprints};
use crate::render::geometry::{Shape, V3};
use crate::render::scene::{Scene, SceneKind, WalkLoop};
use crate::render::texture::Role;

pub(super) fn room(rng: &mut StdRng) -> Scene {
    let (half_x, half_z) = (rng.random_range(3.2..4.2), rng.random_range(4.0..5.2));
    let height = rng.random_range(2.6..3.1);
    let walk = WalkLoop {
        centre_x: 0.0,
        centre_z: 0.0,
        half_length: rng.random_range(1.0..1.8),
        radius: rng.random_range(1.3..1.6),
    };
    let mut b = Builder {
        scene: Scene::with_parts(Some(SceneKind::Room), walk, 1.4),
        rng,
    };
    b.scene.max_speed = 3.0;
    let (hx, hz, h) = (half_x as f32, half_z as f32, height as f32);
    b.add(Shape::Ground { level: 0.0 }, Role::Floor);
    b.add(Shape::Ceiling { level: -h }, Role::Wall);
    // The box's floor and ceiling lie just beyond the planes above, which are therefore always seen first.
    b.add(
        Shape::Room {
            min: V3::new(-hx, -h - 0.01, -hz),
            max: V3::new(hx, 0.01, hz),
        },
        Role::Wall,
    );
    let mut taken = Footprints::default();
    // Pictures, doors and boards flat on the walls.
    b.scatter(8, |b| {
        let (w, top) = (b.range(0.5, 1.6), b.range(1.2, height - 0.2));
        let bottom = (top - b.range(0.4, 1.4)).max(0.0);
        let t = 0.03;
        if b.rng.random_bool(0.5) {
            let side = if b.rng.random_bool(0.5) {
                half_x - t
            } else {
                -half_x
            };
            let z = b.range(-half_z + w, half_z - w);
            b.block(
                side,
                side + t,
                z - 0.5 * w,
                z + 0.5 * w,
                bottom,
                top,
                Role::Furniture,
            )
        } else {
            let side = if b.rng.random_bool(0.5) {
                half_z - t
            } else {
                -half_z
            };
            let x = b.range(-half_x + w, half_x - w);
            b.block(
                x - 0.5 * w,
                x + 0.5 * w,
                side,
                side + t,
                bottom,
                top,
                Role::Furniture,
            )
        }
    });
    // Cabinets, shelves and crates.
    b.scatter(9, |b| {
        let (w, d) = (b.range(0.4, 1.8), b.range(0.3, 0.9));
        let (x, z) = (
            b.range(-half_x + 0.5 * w, half_x - 0.5 * w),
            b.range(-half_z + 0.5 * d, half_z - 0.5 * d),
        );
        let top = b.range(0.4, 2.2);
        b.furniture(&mut taken, x, z, w, d, top, 0.1)
    });
    // Round tables: a top on a pedestal.
    b.scatter(3, |b| {
        let (x, z, r) = (
            b.range(-half_x + 1.0, half_x - 1.0),
            b.range(-half_z + 1.0, half_z - 1.0),
            b.range(0.35, 0.7),
        );
        let top = b.range(0.7, 1.0);
        b.table(&mut taken, x, z, r, top, 0.1)
    });
    // Pillars floor to ceiling, one of them inside the loop when it is wide enough.
    let inner = walk.radius - CLEARANCE;
    if inner > 0.2 {
        let z = b.range(-walk.half_length, walk.half_length);
        b.pillar(0.0, z, 0.5 * inner, 0.0, height, Role::Wall);
    }
    b.scatter(2, |b| {
        let (x, z, r) = (
            b.range(-half_x + 0.4, half_x - 0.4),
            b.range(-half_z + 0.4, half_z - 0.4),
            b.range(0.12, 0.3),
        );
        b.scene.walk().clears_disc(x, z, r, CLEARANCE)
            && taken.claim(x - r, x + r, z - r, z + r, 0.1)
            && b.pillar(x, z, r, 0.0, height, Role::Wall)
    });
    // Hanging lamps and balls on the floor.
    b.scatter(4, |b| {
        let (x, z, r) = (
            b.range(-half_x + 0.5, half_x - 0.5),
            b.range(-half_z + 0.5, half_z - 0.5),
            b.range(0.12, 0.3),
        );
        let h = if b.rng.random_bool(0.5) { height - 0.4 } else { r };
        b.ball(x, z, h, r, Role::Furniture)
    });
    b.scene
}

/// A ring corridor around a closed core: the walk loop runs down its middle, the core's faces and the outer
/// walls are half the corridor's width away on either side.
pub(super) fn corridor(rng: &mut StdRng) -> Scene {
    let width = rng.random_range(1.9..2.6);
    let walk = WalkLoop {
        centre_x: 0.0,
        centre_z: 0.0,
        half_length: rng.random_range(6.0..14.0),
        radius: rng.random_range(2.2..3.5),
    };
    let height = rng.random_range(2.4..3.0);
    let mut b = Builder {
        scene: Scene::with_parts(Some(SceneKind::Corridor), walk, 1.5),
        rng,
    };
    b.scene.max_speed = 3.0;
    let (r, l, half) = (walk.radius, walk.half_length, 0.5 * width);
    let (ox, oz, h) = ((r + half) as f32, (l + r + half) as f32, height as f32);
    b.add(Shape::Ground { level: 0.0 }, Role::Floor);
    b.add(Shape::Ceiling { level: -h }, Role::Wall);
    b.add(
        Shape::Room {
            min: V3::new(-ox, -h - 0.01, -oz),
            max: V3::new(ox, 0.01, oz),
        },
        Role::Wall,
    );
    // The core: a closed block inside the loop, as tall as the ceiling.
    let (cx, cz) = (r - half, l);
    b.block(-cx, cx, -cz, cz, 0.0, height, Role::Wall);
    // Doors, boards and pictures flat on both walls of the straights (3 cm deep).
    let t = 0.03;
    b.scatter((4.0 * l) as usize, |b| {
        let (w, top) = (b.range(0.4, 1.2), b.range(1.0, height - 0.1));
        let bottom = (top - b.range(0.3, 2.1)).max(0.0);
        let z = b.range(-l + 0.5 * w, l - 0.5 * w);
        let x = match b.rng.random_range(0..4) {
            0 => cx,
            1 => -cx - t,
            2 => r + half - t,
            _ => -r - half,
        };
        b.block(x, x + t, z - 0.5 * w, z + 0.5 * w, bottom, top, Role::Furniture)
    });
    // Ceiling lights along the loop: emissive panels flush with the ceiling.
    let mut z = -l + b.range(0.5, 2.0);
    while z < l {
        for x in [-r, r] {
            let shape = Shape::Cuboid {
                min: V3::new((x - 0.3) as f32, -h, (z - 0.6) as f32),
                max: V3::new((x + 0.3) as f32, -h + 0.02, (z + 0.6) as f32),
            };
            b.scene.push(
                shape,
                crate::render::texture::Material::emissive(V3::new(1.0, 0.97, 0.9)),
            );
        }
        z += b.range(2.5, 4.0);
    }
    // Bins, radiators and boxes against the walls: shallow enough to clear the loop or dropped.
    b.scatter(10, |b| {
        let (w, d, top) = (b.range(0.3, 1.2), b.range(0.04, 0.25), b.range(0.3, 1.2));
        let z = b.range(-l, l);
        let (x0, x1) = if b.rng.random_bool(0.5) {
            (r + half - d, r + half)
        } else {
            (-r - half, -r - half + d)
        };
        b.block(x0, x1, z - 0.5 * w, z + 0.5 * w, 0.0, top, Role::Furniture)
    });
    b.scene
}

/// A large hall: a grid of pillars, stands, crates and tables around the walk loop, beams under a high roof.
pub(super) fn hall(rng: &mut StdRng) -> Scene {
    let (half_x, half_z) = (rng.random_range(10.0..15.0), rng.random_range(14.0..20.0));
    let height = rng.random_range(6.0..12.0);
    let walk = WalkLoop {
        centre_x: 0.0,
        centre_z: 0.0,
        half_length: rng.random_range(4.0..9.0),
        radius: rng.random_range(3.0..6.0),
    };
    let mut b = Builder {
        scene: Scene::with_parts(Some(SceneKind::Hall), walk, 1.5),
        rng,
    };
    b.scene.max_speed = 4.0;
    // Beams hang down 0.6 m from the roof; everything lower keeps clear of the loop.
    b.scene.headroom = height - 1.0;
    let (hx, hz, h) = (half_x as f32, half_z as f32, height as f32);
    b.add(Shape::Ground { level: 0.0 }, Role::Floor);
    b.add(Shape::Ceiling { level: -h }, Role::Wall);
    b.add(
        Shape::Room {
            min: V3::new(-hx, -h - 0.01, -hz),
            max: V3::new(hx, 0.01, hz),
        },
        Role::Wall,
    );
    // Pillars on a grid; those in the way of the loop are left out.
    let pitch = b.range(5.0, 8.0);
    let side = b.range(0.3, 0.7);
    let mut z = -half_z + 0.5 * pitch;
    while z < half_z {
        let mut x = -half_x + 0.5 * pitch;
        while x < half_x {
            let s = 0.5 * side;
            b.block(x - s, x + s, z - s, z + s, 0.0, height, Role::Wall);
            x += pitch;
        }
        z += pitch;
    }
    // Beams across the hall under the roof.
    let mut z = -half_z + b.range(1.0, 3.0);
    while z < half_z {
        b.block(
            -half_x,
            half_x,
            z - 0.2,
            z + 0.2,
            height - 0.6,
            height,
            Role::Metal,
        );
        z += b.range(3.0, 6.0);
    }
    let mut taken = Footprints::default();
    // Stands, crates and shelves of all sizes.
    b.scatter(40, |b| {
        let (w, d) = (b.log_range(0.4, 5.0), b.log_range(0.4, 3.0));
        let (x, z) = (
            b.range(-half_x + 0.5 * w, half_x - 0.5 * w),
            b.range(-half_z + 0.5 * d, half_z - 0.5 * d),
        );
        let top = b.log_range(0.5, 4.0);
        b.furniture(&mut taken, x, z, w, d, top, 0.3)
    });
    // Round tables and hanging lamps.
    b.scatter(8, |b| {
        let (x, z, r) = (
            b.range(-half_x + 1.0, half_x - 1.0),
            b.range(-half_z + 1.0, half_z - 1.0),
            b.range(0.4, 0.8),
        );
        let top = b.range(0.7, 1.1);
        b.table(&mut taken, x, z, r, top, 0.3)
    });
    b.scatter(10, |b| {
        let (x, z, r) = (
            b.range(-half_x, half_x),
            b.range(-half_z, half_z),
            b.range(0.2, 0.5),
        );
        b.ball(x, z, height - 1.5, r, Role::Metal)
    });
    b.scene
}
