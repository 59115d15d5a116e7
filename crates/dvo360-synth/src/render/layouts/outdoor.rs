//! Outdoor layouts: a street, a forest, city blocks for a car, an open field.

use rand::RngExt;
use rand::rngs::StdRng;

use super::{Builder, CLEARANCE, Footprints};
use crate::render::geometry::Shape;
use crate::render::scene::{Scene, SceneKind, WalkLoop};
use crate::render::texture::Role;

pub(super) fn street(rng: &mut StdRng) -> Scene {
    let walk = WalkLoop {
        centre_x: 0.0,
        centre_z: 0.0,
        half_length: rng.random_range(35.0..55.0),
        radius: rng.random_range(4.0..5.0),
    };
    let mut b = Builder {
        scene: Scene::with_parts(Some(SceneKind::Street), walk, 1.6),
        rng,
    };
    b.open_sky(300.0);
    b.add(Shape::Ground { level: 0.0 }, Role::Road);
    let facade = walk.radius + b.range(2.5, 3.5);
    let reach = walk.half_length + 30.0;
    for side in [-1.0, 1.0] {
        // A raised sidewalk from just outside the loop to the façades.
        let (inner, outer) = (walk.radius + CLEARANCE, facade + 0.5);
        let (x0, x1) = if side > 0.0 {
            (inner, outer)
        } else {
            (-outer, -inner)
        };
        b.block(x0, x1, -reach, reach, 0.0, 0.15, Role::Floor);
        // Buildings with setbacks, varied heights and the odd alley.
        let mut z = -reach;
        while z < reach {
            let length = b.range(6.0, 16.0);
            if b.rng.random_bool(0.15) {
                z += b.range(2.0, 4.0);
            }
            let front = facade + b.range(0.0, 1.5);
            let back = front + b.range(8.0, 14.0);
            let top = b.range(6.0, 24.0);
            let (x0, x1) = if side > 0.0 {
                (front, back)
            } else {
                (-back, -front)
            };
            b.block(x0, x1, z, (z + length).min(reach), 0.0, top, Role::Facade);
            z += length;
        }
        // Taller blocks behind, seen through alleys and above the front row.
        let (x0, x1) = if side > 0.0 {
            (facade + 16.0, facade + 30.0)
        } else {
            (-facade - 30.0, -facade - 16.0)
        };
        let top = b.range(25.0, 40.0);
        b.block(x0, x1, -reach - 20.0, reach + 20.0, 0.0, top, Role::Facade);
        // Lamp posts and trees along the sidewalk.
        let mut z = -walk.half_length + b.range(0.0, 8.0);
        while z < walk.half_length {
            let x = side * (facade - 0.6);
            let top = b.range(4.5, 6.0);
            b.pillar(x, z, 0.08, 0.0, top, Role::Metal);
            b.ball(x, z, top + 0.2, 0.25, Role::Metal);
            let tree_z = z + b.range(4.0, 7.0);
            if b.rng.random_bool(0.6) {
                let trunk = b.range(2.6, 4.0);
                let r = b.range(0.12, 0.22);
                b.pillar(x, tree_z, r, 0.0, trunk, Role::Bark);
                let crown = b.range(1.0, 1.8);
                b.ball(x, tree_z, trunk + 0.7 * crown, crown, Role::Foliage);
            }
            z += b.range(10.0, 18.0);
        }
    }
    // Streets end in cross blocks far away.
    for end in [-1.0, 1.0] {
        let z = end * (reach + b.range(15.0, 40.0));
        let top = b.range(15.0, 40.0);
        b.block(-60.0, 60.0, z - 10.0, z + 10.0, 0.0, top, Role::Facade);
    }
    // Parked cars inside the loop: a body and a cabin.
    let mut taken = Footprints::default();
    b.scatter(22, |b| {
        let (length, width) = (b.range(3.6, 4.8), b.range(1.6, 1.9));
        let side = if b.rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let x = side * (walk.radius - CLEARANCE - 0.5 * width - b.range(0.05, 0.6));
        let z = b.range(-walk.half_length, walk.half_length);
        let (x0, x1, z0, z1) = (
            x - 0.5 * width,
            x + 0.5 * width,
            z - 0.5 * length,
            z + 0.5 * length,
        );
        if !(b.scene.walk().clears_rect(x0, x1, z0, z1, CLEARANCE) && taken.claim(x0, x1, z0, z1, 0.6)) {
            return false;
        }
        let body = b.range(0.9, 1.1);
        b.block(x0, x1, z0, z1, 0.25, body, Role::Vehicle);
        let cabin = b.range(0.45, 0.65) * length;
        let shift = b.range(-0.15, 0.1) * length;
        let roof = body + b.range(0.4, 0.55);
        b.block(
            x0 + 0.1,
            x1 - 0.1,
            z + shift - 0.5 * cabin,
            z + shift + 0.5 * cabin,
            body,
            roof,
            Role::Metal,
        )
    });
    b.scene
}

pub(super) fn forest(rng: &mut StdRng) -> Scene {
    let walk = WalkLoop {
        centre_x: 0.0,
        centre_z: 0.0,
        half_length: rng.random_range(4.0..8.0),
        radius: rng.random_range(5.0..8.0),
    };
    let mut b = Builder {
        scene: Scene::with_parts(Some(SceneKind::Forest), walk, 1.6),
        rng,
    };
    b.scene.max_speed = 8.0;
    b.open_sky(90.0);
    b.add(Shape::Ground { level: 0.0 }, Role::Soil);
    let edge = b.range(28.0, 36.0);
    let canopy = b.range(12.0, 20.0);
    b.add(
        Shape::Enclosure {
            x: 0.0,
            z: 0.0,
            radius: edge as f32,
            top: -canopy as f32,
            bottom: 0.0,
        },
        Role::Foliage,
    );
    let mut taken = Footprints::default();
    b.scatter(150, |b| {
        let (angle, dist) = (
            b.range(0.0, std::f64::consts::TAU),
            edge * b.range(0.0, 0.95_f64).sqrt(),
        );
        let (x, z) = (dist * angle.cos(), dist * angle.sin());
        let r = 0.1 * 4.5_f64.powf(b.range(0.0, 1.0));
        let top = b.range(6.0, 18.0);
        if !(b.scene.walk().clears_disc(x, z, r, CLEARANCE) && taken.claim(x - r, x + r, z - r, z + r, 0.8)) {
            return false;
        }
        b.pillar(x, z, r, 0.0, top, Role::Bark);
        if b.rng.random_bool(0.3) {
            let crown = b.range(1.5, 3.0);
            b.ball(x, z, top + 0.3 * crown, crown, Role::Foliage);
        }
        true
    });
    // Rocks and bushes, half sunk into the ground.
    b.scatter(24, |b| {
        let (angle, dist) = (
            b.range(0.0, std::f64::consts::TAU),
            edge * b.range(0.0, 0.9_f64).sqrt(),
        );
        let (x, z) = (dist * angle.cos(), dist * angle.sin());
        let r = b.range(0.2, 0.9);
        let role = if b.rng.random_bool(0.5) {
            Role::Rock
        } else {
            Role::Foliage
        };
        taken.claim(x - r, x + r, z - r, z + r, 0.2) && b.ball(x, z, -0.3 * r, r, role)
    });
    // Fallen logs.
    b.scatter(5, |b| {
        let (x, z, length) = (
            b.range(-edge * 0.7, edge * 0.7),
            b.range(-edge * 0.7, edge * 0.7),
            b.range(2.0, 5.0),
        );
        let t = b.range(0.25, 0.5);
        let (x0, x1, z0, z1) = if b.rng.random_bool(0.5) {
            (x - 0.5 * length, x + 0.5 * length, z - 0.5 * t, z + 0.5 * t)
        } else {
            (x - 0.5 * t, x + 0.5 * t, z - 0.5 * length, z + 0.5 * length)
        };
        taken.claim(x0, x1, z0, z1, 0.2) && b.block(x0, x1, z0, z1, 0.0, t, Role::Bark)
    });
    b.scene
}

/// City blocks for a car: the walk loop is the lane of a road around an inner block; cross streets meet it at
/// intersections on both straights, façades stand 3–15 m from the lane, cars are parked at both curbs.
pub(super) fn driving(rng: &mut StdRng) -> Scene {
    let walk = WalkLoop {
        centre_x: 0.0,
        centre_z: 0.0,
        half_length: rng.random_range(40.0..80.0),
        radius: rng.random_range(14.0..24.0),
    };
    let mut b = Builder {
        scene: Scene::with_parts(Some(SceneKind::Driving), walk, 1.8),
        rng,
    };
    // Nothing overhangs the road below the roofs: a flying camera may rise to the lowest of them.
    b.scene.headroom = 8.0;
    b.open_sky(400.0);
    b.add(Shape::Ground { level: 0.0 }, Role::Road);
    let (r, l) = (walk.radius, walk.half_length);
    // Half the road's width on either side of the lane; sidewalks beyond; façades behind the sidewalks.
    let road = b.range(3.0, 5.0);
    let walkway = b.range(1.5, 4.0);
    let inner = r - road - walkway;
    let outer = r + road + walkway;
    // Cross streets: intersections on both straights at the same places.
    let crossings: Vec<(f64, f64)> = {
        let mut z = -l + b.range(8.0, 20.0);
        let mut list = Vec::new();
        while z < l - 8.0 {
            let width = b.range(8.0, 14.0);
            list.push((z, width));
            z += width + b.range(25.0, 50.0);
        }
        list
    };
    let open = |z0: f64, z1: f64| {
        crossings
            .iter()
            .any(|&(c, w)| z1 > c - 0.5 * w && z0 < c + 0.5 * w)
    };
    // Sidewalks (raised 15 cm) and buildings, cut at the cross streets.
    let reach = l + r;
    for side in [-1.0, 1.0] {
        let mut z = -reach;
        while z < reach {
            let length = b.range(8.0, 25.0);
            let (z0, z1) = (z, (z + length).min(reach));
            z += length;
            if open(z0, z1) {
                continue;
            }
            let top = b.log_range(6.0, 40.0);
            // Outer row.
            let front = outer + b.range(0.0, 6.0);
            let back = front + b.range(8.0, 20.0);
            let (x0, x1) = if side > 0.0 {
                (front, back)
            } else {
                (-back, -front)
            };
            b.block(x0, x1, z0, z1, 0.0, top, Role::Facade);
            let (s0, s1) = if side > 0.0 {
                (r + road, outer)
            } else {
                (-outer, -r - road)
            };
            b.block(s0, s1, z0, z1, 0.0, 0.15, Role::Paving);
            // Inner row, inside the loop, up to the block's middle.
            if inner > 2.0 && z0 > -l && z1 < l {
                let top = b.log_range(6.0, 30.0);
                let (x0, x1) = if side > 0.0 {
                    (inner - b.range(0.0, 3.0), inner)
                } else {
                    (-inner, -inner + b.range(0.0, 3.0))
                };
                let depth_x = if side > 0.0 {
                    (0.0_f64.max(x0 - 12.0), x1)
                } else {
                    (x0, (x1 + 12.0).min(0.0))
                };
                b.block(
                    depth_x.0.min(x0),
                    depth_x.1.max(x1),
                    z0,
                    z1,
                    0.0,
                    top,
                    Role::Facade,
                );
                let (s0, s1) = if side > 0.0 {
                    (inner, r - road)
                } else {
                    (-r + road, -inner)
                };
                b.block(s0, s1, z0, z1, 0.0, 0.15, Role::Paving);
            }
        }
    }
    // Blocks beyond the loop's ends and down every cross street, seen through the intersections.
    for end in [-1.0, 1.0] {
        let z = end * (reach + b.range(10.0, 30.0));
        let top = b.log_range(10.0, 40.0);
        b.block(
            -outer - 40.0,
            outer + 40.0,
            z - 10.0,
            z + 10.0,
            0.0,
            top,
            Role::Facade,
        );
    }
    for &(c, w) in &crossings {
        for side in [-1.0, 1.0] {
            let x = side * (outer + b.range(30.0, 70.0));
            let top = b.log_range(8.0, 40.0);
            b.block(x - 10.0, x + 10.0, c - w, c + w, 0.0, top, Role::Facade);
        }
    }
    // Lane markings: dashes along the straights and stop lines at the intersections.
    for side in [-1.0, 1.0] {
        let x = side * (r - 0.5 * road);
        let mut z = -l;
        while z < l {
            b.marking(x - 0.07, x + 0.07, z, z + 3.0, 0.005, Role::Marking);
            z += 9.0;
        }
    }
    for &(c, w) in &crossings {
        for side in [-1.0, 1.0] {
            let x = side * r;
            b.marking(
                x - road,
                x + road,
                c - 0.5 * w - 0.6,
                c - 0.5 * w - 0.2,
                0.005,
                Role::Marking,
            );
        }
    }
    // Parked cars at both curbs, poles with signs at the corners.
    let mut taken = Footprints::default();
    b.scatter(40, |b| {
        let (length, width) = (b.range(3.6, 4.8), b.range(1.6, 1.9));
        let side = if b.rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let curb = if b.rng.random_bool(0.5) {
            road - 0.5 * width - 0.2
        } else {
            -(road - 0.5 * width - 0.2)
        };
        let x = side * (r + curb);
        let z = b.range(-l, l);
        let (x0, x1, z0, z1) = (
            x - 0.5 * width,
            x + 0.5 * width,
            z - 0.5 * length,
            z + 0.5 * length,
        );
        if open(z0, z1)
            || !(b.scene.walk().clears_rect(x0, x1, z0, z1, CLEARANCE) && taken.claim(x0, x1, z0, z1, 0.8))
        {
            return false;
        }
        let body = b.range(0.9, 1.2);
        b.block(x0, x1, z0, z1, 0.25, body, Role::Vehicle);
        let cabin = b.range(0.45, 0.65) * length;
        let roof = body + b.range(0.4, 0.6);
        b.block(
            x0 + 0.1,
            x1 - 0.1,
            z - 0.5 * cabin,
            z + 0.5 * cabin,
            body,
            roof,
            Role::Metal,
        )
    });
    for &(c, w) in &crossings {
        for side in [-1.0, 1.0] {
            for along in [-1.0, 1.0] {
                let (x, z) = (side * (r + road + 0.4), c + along * (0.5 * w + 0.5));
                let h = b.range(2.8, 4.5);
                b.sign_post(x, z, 0.06, h);
            }
        }
    }
    b.scene
}

/// Open ground: grass, gravel or paving, a paved path along the loop, posts and fences, benches, a few
/// trees, hills and a tree line far away.
pub(super) fn field(rng: &mut StdRng) -> Scene {
    let walk = WalkLoop {
        centre_x: 0.0,
        centre_z: 0.0,
        half_length: rng.random_range(10.0..25.0),
        radius: rng.random_range(6.0..15.0),
    };
    let mut b = Builder {
        scene: Scene::with_parts(Some(SceneKind::Field), walk, 1.6),
        rng,
    };
    b.scene.headroom = 12.0;
    b.open_sky(700.0);
    let ground = [Role::Grass, Role::Gravel, Role::Paving][b.rng.random_range(0..3)];
    b.add(Shape::Ground { level: 0.0 }, ground);
    let (r, l) = (walk.radius, walk.half_length);
    // A path along both straights.
    let path = b.range(0.8, 1.6);
    for side in [-1.0, 1.0] {
        let x = side * r;
        b.marking(x - path, x + path, -l, l, 0.01, Role::Paving);
    }
    // Fences: rows of thin posts with two rails, along lines outside the loop.
    for _ in 0..b.rng.random_range(1..4) {
        let x = (if b.rng.random_bool(0.5) { 1.0 } else { -1.0 }) * (r + b.range(2.0, 12.0));
        let (z0, z1) = (-l - b.range(0.0, 20.0), l + b.range(0.0, 20.0));
        let (gap, h) = (b.range(1.5, 3.0), b.range(0.9, 1.6));
        let mut z = z0;
        while z < z1 {
            b.pillar(x, z, 0.05, 0.0, h, Role::Bark);
            z += gap;
        }
        for rail in [0.45, 0.9] {
            b.block(
                x - 0.03,
                x + 0.03,
                z0,
                z1,
                rail * h - 0.05,
                rail * h + 0.05,
                Role::Bark,
            );
        }
    }
    // Sparse thin posts, lamp posts, bins and benches.
    let mut taken = Footprints::default();
    let extent = r + l + 30.0;
    b.scatter(30, |b| {
        let (x, z) = (b.range(-extent, extent), b.range(-extent, extent));
        let rad = b.log_range(0.03, 0.15);
        let h = b.log_range(0.8, 6.0);
        taken.claim(x - rad, x + rad, z - rad, z + rad, 1.0) && b.pillar(x, z, rad, 0.0, h, Role::Metal)
    });
    b.scatter(8, |b| {
        let (x, z) = (b.range(-extent, extent), b.range(-extent, extent));
        let (w, d) = (b.range(1.2, 2.0), b.range(0.4, 0.6));
        let (x0, x1, z0, z1) = (x - 0.5 * w, x + 0.5 * w, z - 0.5 * d, z + 0.5 * d);
        taken.claim(x0, x1, z0, z1, 0.5) && b.block(x0, x1, z0, z1, 0.4, 0.5, Role::Furniture)
    });
    b.scatter(6, |b| {
        let (x, z) = (b.range(-extent, extent), b.range(-extent, extent));
        let h = b.range(1.8, 3.0);
        b.sign_post(x, z, 0.05, h)
    });
    // A few trees.
    let trees = b.rng.random_range(3..12);
    b.scatter(trees, |b| {
        let (x, z) = (
            b.range(-extent - 30.0, extent + 30.0),
            b.range(-extent - 30.0, extent + 30.0),
        );
        let (rad, trunk, crown) = (b.range(0.15, 0.4), b.range(2.5, 5.0), b.range(1.5, 4.0));
        taken.claim(x - crown, x + crown, z - crown, z + crown, 0.5)
            && b.pillar(x, z, rad, 0.0, trunk, Role::Bark)
            && b.ball(x, z, trunk + 0.7 * crown, crown, Role::Foliage)
    });
    // Hills and a tree line far away: the backdrop that only rotation moves.
    b.scatter(10, |b| {
        let (angle, dist) = (b.range(0.0, std::f64::consts::TAU), b.range(150.0, 450.0));
        let rad = b.range(30.0, 120.0);
        let role = [Role::Grass, Role::Foliage, Role::Rock][b.rng.random_range(0..3)];
        b.ball(dist * angle.cos(), dist * angle.sin(), -0.6 * rad, rad, role)
    });
    let (radius, top) = (b.range(500.0, 650.0) as f32, -b.range(15.0, 40.0) as f32);
    b.add(
        Shape::Enclosure {
            x: 0.0,
            z: 0.0,
            radius,
            top,
            bottom: 0.0,
        },
        Role::Foliage,
    );
    b.scene
}
