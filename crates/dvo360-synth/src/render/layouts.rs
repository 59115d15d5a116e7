//! Layouts of the procedural scenes, drawn from a seed.
//!
//! Every obstacle that reaches below [`HEADROOM`] keeps [`CLEARANCE`] metres (horizontally) from the walk
//! loop, so the procedural motions, whose sideways sway stays well inside it, never pass through geometry.

use dvo360_core::synthetic::rng;
use rand::RngExt;
use rand::rngs::StdRng;

use super::geometry::{Shape, V3};
use super::scene::{Scene, SceneKind, WalkLoop};
use super::texture::{Material, Role, Sky};

/// Horizontal distance every low obstacle keeps from the walk loop, metres.
pub(crate) const CLEARANCE: f64 = 0.9;

/// Obstacles entirely higher than this above the ground may overhang the walk loop, metres.
const HEADROOM: f64 = 2.3;

/// Builds scene `kind` from `seed`.
pub(crate) fn build(kind: SceneKind, seed: u64) -> Scene {
    // Scenes and motions draw from differently mixed streams of the same seed.
    let mut rng = rng(seed ^ 0x5ce9_e000 ^ (kind as u64) << 40);
    match kind {
        SceneKind::Room => room(&mut rng),
        SceneKind::Street => street(&mut rng),
        SceneKind::Forest => forest(&mut rng),
    }
}

/// Placement helper: shapes in ground coordinates (heights above the ground) with clearance checks.
struct Builder<'a> {
    scene: Scene,
    rng: &'a mut StdRng,
}

impl Builder<'_> {
    fn material(&mut self, role: Role) -> Material {
        Material::random(self.rng, role)
    }

    fn add(&mut self, shape: Shape, role: Role) {
        let material = self.material(role);
        self.scene.push(shape, material);
    }

    /// A box over `[x0, x1] × [z0, z1]` from height `h0` to `h1`, if it clears the walk loop.
    #[allow(clippy::too_many_arguments)]
    fn block(&mut self, x0: f64, x1: f64, z0: f64, z1: f64, h0: f64, h1: f64, role: Role) -> bool {
        let walk = self.scene.walk();
        if h0 < HEADROOM && !walk.clears_rect(x0, x1, z0, z1, CLEARANCE) {
            return false;
        }
        let shape = Shape::Cuboid {
            min: V3::new(x0 as f32, -h1 as f32, z0 as f32),
            max: V3::new(x1 as f32, -h0 as f32, z1 as f32),
        };
        self.add(shape, role);
        true
    }

    /// A vertical cylinder of radius `r` at `(x, z)` from height `h0` to `h1`, if it clears the walk loop.
    #[allow(clippy::too_many_arguments)]
    fn pillar(&mut self, x: f64, z: f64, r: f64, h0: f64, h1: f64, role: Role) -> bool {
        if h0 < HEADROOM && !self.scene.walk().clears_disc(x, z, r, CLEARANCE) {
            return false;
        }
        let shape = Shape::Cylinder {
            x: x as f32,
            z: z as f32,
            radius: r as f32,
            top: -h1 as f32,
            bottom: -h0 as f32,
        };
        self.add(shape, role);
        true
    }

    /// A ball of radius `r` centred at height `h` over `(x, z)`, if it clears the walk loop.
    fn ball(&mut self, x: f64, z: f64, h: f64, r: f64, role: Role) -> bool {
        if h - r < HEADROOM && !self.scene.walk().clears_disc(x, z, r, CLEARANCE) {
            return false;
        }
        let shape = Shape::Sphere {
            centre: V3::new(x as f32, -h as f32, z as f32),
            radius: r as f32,
        };
        self.add(shape, role);
        true
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        self.rng.random_range(lo..hi)
    }

    /// Retries `place` with fresh random draws until it succeeds `count` times (or gives up).
    fn scatter(&mut self, count: usize, mut place: impl FnMut(&mut Self) -> bool) {
        let mut made = 0;
        for _ in 0..count * 40 {
            if made == count {
                break;
            }
            if place(self) {
                made += 1;
            }
        }
    }
}

/// Ground-plane footprints placed so far, to keep furniture and trunks from interpenetrating.
#[derive(Default)]
struct Footprints(Vec<[f64; 4]>);

impl Footprints {
    /// Reserves `[x0, x1] × [z0, z1]` grown by `gap` unless it overlaps a reserved one.
    fn claim(&mut self, x0: f64, x1: f64, z0: f64, z1: f64, gap: f64) -> bool {
        let free = self
            .0
            .iter()
            .all(|f| x1 + gap <= f[0] || x0 - gap >= f[1] || z1 + gap <= f[2] || z0 - gap >= f[3]);
        if free {
            self.0.push([x0, x1, z0, z1]);
        }
        free
    }
}

fn room(rng: &mut StdRng) -> Scene {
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
        let (x0, x1, z0, z1) = (x - 0.5 * w, x + 0.5 * w, z - 0.5 * d, z + 0.5 * d);
        b.scene.walk().clears_rect(x0, x1, z0, z1, CLEARANCE)
            && taken.claim(x0, x1, z0, z1, 0.1)
            && b.block(x0, x1, z0, z1, 0.0, top, Role::Furniture)
    });
    // Round tables: a top on a pedestal.
    b.scatter(3, |b| {
        let (x, z, r) = (
            b.range(-half_x + 1.0, half_x - 1.0),
            b.range(-half_z + 1.0, half_z - 1.0),
            b.range(0.35, 0.7),
        );
        let top = b.range(0.7, 1.0);
        b.scene.walk().clears_disc(x, z, r, CLEARANCE)
            && taken.claim(x - r, x + r, z - r, z + r, 0.1)
            && b.pillar(x, z, r, top - 0.05, top, Role::Furniture)
            && b.pillar(x, z, 0.06, 0.0, top - 0.05, Role::Metal)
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

fn street(rng: &mut StdRng) -> Scene {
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
    let sky = Sky::random(b.rng);
    b.scene.haze = Some((300.0, sky.colour(V3::new(1.0, -0.03, 0.0).normalize(), 0.0)));
    b.scene.sky = Some(sky);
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

fn forest(rng: &mut StdRng) -> Scene {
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
    let sky = Sky::random(b.rng);
    b.scene.haze = Some((90.0, sky.colour(V3::new(1.0, -0.03, 0.0).normalize(), 0.0)));
    b.scene.sky = Some(sky);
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
