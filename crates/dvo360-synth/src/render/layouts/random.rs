//! Random worlds: primitives of random kinds, sizes, places and materials, with nothing to tell the network
//! the scale or the kind of place.

use rand::RngExt;
use rand::rngs::StdRng;

use super::{Builder, CLEARANCE};
use crate::render::geometry::{Shape, V3};
use crate::render::scene::{Scene, SceneKind, WalkLoop};
use crate::render::texture::Role;

/// Every role a random primitive may take.
const ROLES: [Role; 16] = [
    Role::Wall,
    Role::Floor,
    Role::Furniture,
    Role::Facade,
    Role::Road,
    Role::Vehicle,
    Role::Bark,
    Role::Foliage,
    Role::Soil,
    Role::Rock,
    Role::Metal,
    Role::Grass,
    Role::Gravel,
    Role::Paving,
    Role::Marking,
    Role::Sign,
];

pub(super) fn world(rng: &mut StdRng) -> Scene {
    let walk = WalkLoop {
        centre_x: 0.0,
        centre_z: 0.0,
        half_length: 2.0 * 15.0_f64.powf(rng.random_range(0.0..1.0)),
        radius: 2.0 * 6.0_f64.powf(rng.random_range(0.0..1.0)),
    };
    let mut b = Builder {
        scene: Scene::with_parts(Some(SceneKind::Random), walk, rng.random_range(1.0..1.6)),
        rng,
    };
    let role = |b: &mut Builder<'_>| ROLES[b.rng.random_range(0..ROLES.len())];
    let (r, l) = (walk.radius, walk.half_length);
    let margin = b.log_range(3.0, 40.0);
    let (ex, ez) = (r + margin, l + r + margin);
    let ground = role(&mut b);
    b.add(Shape::Ground { level: 0.0 }, ground);
    if b.rng.random_bool(0.3) {
        // Inside a box: walls and a ceiling at the region's edge.
        let h = b.range(3.0, 15.0);
        let ceiling = role(&mut b);
        b.add(Shape::Ceiling { level: -h as f32 }, ceiling);
        let walls = role(&mut b);
        b.add(
            Shape::Room {
                min: V3::new(-ex as f32, -h as f32 - 0.01, -ez as f32),
                max: V3::new(ex as f32, 0.01, ez as f32),
            },
            walls,
        );
        b.scene.max_speed = 5.0;
    } else {
        let haze = b.log_range(60.0, 800.0) as f32;
        b.open_sky(haze);
    }
    let count = b.rng.random_range(20..120);
    b.scatter(count, |b| {
        let (x, z) = (b.range(-ex, ex), b.range(-ez, ez));
        let size = b.log_range(0.1, 0.3 * margin.max(3.0));
        let lift = if b.rng.random_bool(0.25) {
            b.log_range(0.3, 10.0)
        } else {
            0.0
        };
        let role = role(b);
        match b.rng.random_range(0..4) {
            0 => {
                let (w, d, h) = (size, size * b.log_range(0.2, 5.0), size * b.log_range(0.2, 5.0));
                b.block(
                    x - 0.5 * w,
                    x + 0.5 * w,
                    z - 0.5 * d,
                    z + 0.5 * d,
                    lift,
                    lift + h,
                    role,
                )
            }
            1 => {
                let rad = 0.5 * size;
                let h = size * b.log_range(0.5, 20.0);
                b.pillar(x, z, rad, lift, lift + h, role)
            }
            2 => {
                let rad = 0.5 * size;
                let h = lift + rad * b.range(-0.5, 1.0);
                b.ball(x, z, h, rad, role)
            }
            _ => {
                // A slab: a thin wall standing on edge, or a plate floating flat.
                let (a, c) = (size * b.log_range(1.0, 10.0), b.range(0.02, 0.2));
                if b.rng.random_bool(0.5) {
                    let h = size * b.log_range(0.5, 3.0);
                    if b.rng.random_bool(0.5) {
                        b.block(x - 0.5 * a, x + 0.5 * a, z - c, z + c, lift, lift + h, role)
                    } else {
                        b.block(x - c, x + c, z - 0.5 * a, z + 0.5 * a, lift, lift + h, role)
                    }
                } else {
                    let h = lift.max(b.range(0.5, 8.0));
                    let d = size * b.log_range(1.0, 10.0);
                    b.block(x - 0.5 * a, x + 0.5 * a, z - 0.5 * d, z + 0.5 * d, h, h + c, role)
                }
            }
        }
    });
    // Posts close to the loop so that near structure is never missing.
    b.scatter(8, |b| {
        let t = b.range(0.0, walk.length());
        let (p, n) = walk.at(t);
        let off = (CLEARANCE + b.range(0.1, 2.0)) * if b.rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let role = role(b);
        let h = b.range(1.0, 4.0);
        let rad = b.range(0.05, 0.3);
        b.pillar(p.x + off * n.x, p.y + off * n.y, rad, 0.0, h, role)
    });
    b.scene
}
