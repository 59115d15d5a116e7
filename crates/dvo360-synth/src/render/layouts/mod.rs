//! Layouts of the procedural scenes, drawn from a seed.
//!
//! Every obstacle that reaches below the scene's headroom ([`HEADROOM`] unless the layout sets its own) keeps
//! [`CLEARANCE`] metres (horizontally) from the walk loop, so the procedural motions, whose sideways sway stays
//! well inside it, never pass through geometry; only flat markings (below [`MARKING_HEIGHT`]) lie on it.

mod indoor;
mod outdoor;
mod random;

use dvo360_core::synthetic::rng;
use rand::RngExt;
use rand::rngs::StdRng;

use super::geometry::{Shape, V3};
use super::scene::{Scene, SceneKind};
use super::texture::{Material, Role, Sky};

/// Horizontal distance every low obstacle keeps from the walk loop, metres.
pub(crate) const CLEARANCE: f64 = 0.9;

/// Obstacles entirely higher than this above the ground may overhang the walk loop, metres (the default of
/// [`Scene::headroom`]).
pub(crate) const HEADROOM: f64 = 2.3;

/// Boxes no higher than this above the ground (road markings, paths) may lie on the walk loop, metres.
const MARKING_HEIGHT: f64 = 0.02;

/// Builds scene `kind` from `seed`.
pub(crate) fn build(kind: SceneKind, seed: u64) -> Scene {
    // Scenes and motions draw from differently mixed streams of the same seed.
    let mut rng = rng(seed ^ 0x5ce9_e000 ^ (kind as u64) << 40);
    match kind {
        SceneKind::Room => indoor::room(&mut rng),
        SceneKind::Corridor => indoor::corridor(&mut rng),
        SceneKind::Hall => indoor::hall(&mut rng),
        SceneKind::Street => outdoor::street(&mut rng),
        SceneKind::Forest => outdoor::forest(&mut rng),
        SceneKind::Driving => outdoor::driving(&mut rng),
        SceneKind::Field => outdoor::field(&mut rng),
        SceneKind::Random => random::world(&mut rng),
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
        if h0 < self.scene.headroom && !walk.clears_rect(x0, x1, z0, z1, CLEARANCE) {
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
        if h0 < self.scene.headroom && !self.scene.walk().clears_disc(x, z, r, CLEARANCE) {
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
        if h - r < self.scene.headroom && !self.scene.walk().clears_disc(x, z, r, CLEARANCE) {
            return false;
        }
        let shape = Shape::Sphere {
            centre: V3::new(x as f32, -h as f32, z as f32),
            radius: r as f32,
        };
        self.add(shape, role);
        true
    }

    /// A flat box over `[x0, x1] × [z0, z1]` of height `h` ≤ [`MARKING_HEIGHT`] (a road marking, a path),
    /// which may lie on the walk loop: no camera comes that low.
    fn marking(&mut self, x0: f64, x1: f64, z0: f64, z1: f64, h: f64, role: Role) {
        let shape = Shape::Cuboid {
            min: V3::new(x0 as f32, -h.min(MARKING_HEIGHT) as f32, z0 as f32),
            max: V3::new(x1 as f32, 0.0, z1 as f32),
        };
        self.add(shape, role);
    }

    /// A thin post of radius `r` and height `h` at `(x, z)` topped by a flat board (a sign), if both clear
    /// the walk loop.
    fn sign_post(&mut self, x: f64, z: f64, r: f64, h: f64) -> bool {
        let (w, t) = (self.range(0.4, 0.9), self.range(0.3, 0.7));
        let board = self.block(x - 0.5 * w, x + 0.5 * w, z - 0.03, z + 0.03, h - t, h, Role::Sign);
        board && self.pillar(x, z, r, 0.0, h - t, Role::Metal)
    }

    /// A random sky over the scene, with far surfaces fading into its horizon colour over `haze` metres.
    fn open_sky(&mut self, haze: f32) {
        let sky = Sky::random(self.rng);
        self.scene.haze = Some((haze, sky.colour(V3::new(1.0, -0.03, 0.0).normalize(), 0.0)));
        self.scene.sky = Some(sky);
    }

    /// A box standing on the floor, footprint `w × d` centred at `(x, z)`, up to height `top`, if it clears
    /// the walk loop and keeps `gap` from the furniture in `taken`.
    #[allow(clippy::too_many_arguments)]
    fn furniture(
        &mut self,
        taken: &mut Footprints,
        x: f64,
        z: f64,
        w: f64,
        d: f64,
        top: f64,
        gap: f64,
    ) -> bool {
        let (x0, x1, z0, z1) = (x - 0.5 * w, x + 0.5 * w, z - 0.5 * d, z + 0.5 * d);
        self.scene.walk().clears_rect(x0, x1, z0, z1, CLEARANCE)
            && taken.claim(x0, x1, z0, z1, gap)
            && self.block(x0, x1, z0, z1, 0.0, top, Role::Furniture)
    }

    /// A round table of radius `r` at height `top` on a thin pedestal, with the checks of
    /// [`Builder::furniture`].
    #[allow(clippy::too_many_arguments)]
    fn table(&mut self, taken: &mut Footprints, x: f64, z: f64, r: f64, top: f64, gap: f64) -> bool {
        self.scene.walk().clears_disc(x, z, r, CLEARANCE)
            && taken.claim(x - r, x + r, z - r, z + r, gap)
            && self.pillar(x, z, r, top - 0.05, top, Role::Furniture)
            && self.pillar(x, z, 0.06, 0.0, top - 0.05, Role::Metal)
    }

    /// A random size between `lo` and `hi`, uniform in its logarithm (as many small as large).
    fn log_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo * (hi / lo).powf(self.rng.random_range(0.0..1.0))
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
