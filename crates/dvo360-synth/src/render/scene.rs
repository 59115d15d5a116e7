//! Scenes: primitives with their materials, the sky, a light, and the loop the camera walks along.

use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

use dvo360_core::{Error, Result};
use nalgebra::{Vector2, Vector3};

use super::geometry::{Shape, V3};
use super::texture::{Material, Sky};

/// The procedural scenes, in four families ([`SceneKind::family`]): indoor (room, corridor, hall), driving
/// (street, driving), open outdoor (forest, field) and random procedural worlds (random).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SceneKind {
    /// A box room with furniture-like boxes, pillars and lamps.
    Room,
    /// A long street: building façades on both sides, ground and sky, cars, lamp posts and trees.
    Street,
    /// A ground plane with many tree trunks at varied distances, rocks and a tree line around.
    Forest,
    /// A ring corridor around a building core: narrow (1.9–2.6 m), long, doors and boards on both walls,
    /// ceiling lights, a little clutter along the walls.
    Corridor,
    /// A large hall (up to 40 × 30 m, 6–12 m high): a grid of pillars, stands and crates, beams under the roof.
    Hall,
    /// City blocks for a car: a road loop around a block, façades 3–15 m from the lane, cross streets at
    /// intersections, parked cars at both curbs, poles with signs, lane markings.
    Driving,
    /// Open ground (grass, gravel or paving) with a paved path, sparse thin posts, fences, benches and trees,
    /// hills and a tree line far away under the sky.
    Field,
    /// A random world: boxes, cylinders, balls and slabs of random sizes (decimetres to tens of metres) and
    /// materials, standing or floating, on a ground or inside a hall.
    Random,
}

impl SceneKind {
    /// Every scene, in the order of their names in [`SceneKind::NAMES`].
    pub const ALL: [Self; 8] = [
        Self::Room,
        Self::Street,
        Self::Forest,
        Self::Corridor,
        Self::Hall,
        Self::Driving,
        Self::Field,
        Self::Random,
    ];
    /// The accepted names.
    pub const NAMES: &'static str = "room, street, forest, corridor, hall, driving, field, random";

    /// The scene's name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Room => "room",
            Self::Street => "street",
            Self::Forest => "forest",
            Self::Corridor => "corridor",
            Self::Hall => "hall",
            Self::Driving => "driving",
            Self::Field => "field",
            Self::Random => "random",
        }
    }

    /// The family of scenes it belongs to: `indoor`, `driving`, `outdoor` or `procedural`.
    #[must_use]
    pub fn family(self) -> &'static str {
        match self {
            Self::Room | Self::Corridor | Self::Hall => "indoor",
            Self::Street | Self::Driving => "driving",
            Self::Forest | Self::Field => "outdoor",
            Self::Random => "procedural",
        }
    }
}

impl fmt::Display for SceneKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SceneKind {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| Error::UnknownName {
                what: "scene",
                name: s.to_owned(),
                expected: Self::NAMES,
            })
    }
}

/// [`Scene::max_speed`] of scenes that do not set their own, m/s.
const DEFAULT_MAX_SPEED: f64 = 15.0;

/// A closed walkway on the ground, a "stadium": two straights parallel to the world `z` axis joined by half
/// circles. Points at distance `radius` from the segment `x = centre_x`, `z ∈ centre_z ± half_length`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WalkLoop {
    /// World `x` of the loop's axis.
    pub centre_x: f64,
    /// World `z` of the loop's middle.
    pub centre_z: f64,
    /// Half the length of each straight, metres.
    pub half_length: f64,
    /// Radius of the half circles (half the distance between the straights), metres.
    pub radius: f64,
}

impl WalkLoop {
    /// Length of one lap, metres.
    #[must_use]
    pub fn length(&self) -> f64 {
        4.0 * self.half_length + 2.0 * PI * self.radius
    }

    /// Ground position `(x, z)` and outward unit normal at arc length `s` (any real; one lap is
    /// [`WalkLoop::length`]). The loop runs up `+z` on the `+x` straight.
    #[must_use]
    pub fn at(&self, s: f64) -> (Vector2<f64>, Vector2<f64>) {
        let (l, r) = (2.0 * self.half_length, self.radius);
        let s = s.rem_euclid(self.length());
        let c = Vector2::new(self.centre_x, self.centre_z);
        let (start, end) = (-self.half_length, self.half_length);
        let arc = |centre: Vector2<f64>, angle: f64| {
            let n = Vector2::new(angle.cos(), angle.sin());
            (centre + n * r, n)
        };
        if s < l {
            (c + Vector2::new(r, start + s), Vector2::x())
        } else if s < l + PI * r {
            arc(c + Vector2::new(0.0, end), (s - l) / r)
        } else if s < 2.0 * l + PI * r {
            (c + Vector2::new(-r, end - (s - l - PI * r)), -Vector2::x())
        } else {
            arc(c + Vector2::new(0.0, start), PI + (s - 2.0 * l - PI * r) / r)
        }
    }

    /// Distance from the ground point `(x, z)` to the loop.
    #[must_use]
    pub fn distance(&self, x: f64, z: f64) -> f64 {
        (self.axis_distance(x, z) - self.radius).abs()
    }

    fn axis_distance(&self, x: f64, z: f64) -> f64 {
        let dz = (z - self.centre_z).abs() - self.half_length;
        Vector2::new(x - self.centre_x, dz.max(0.0)).norm()
    }

    /// Whether the ground rectangle `[x0, x1] × [z0, z1]` keeps at least `clearance` from the loop (wholly
    /// outside it or wholly inside it).
    pub(crate) fn clears_rect(&self, x0: f64, x1: f64, z0: f64, z1: f64, clearance: f64) -> bool {
        let dx = (x0 - self.centre_x).max(self.centre_x - x1).max(0.0);
        let (za, zb) = (self.centre_z - self.half_length, self.centre_z + self.half_length);
        let dz = (z0 - zb).max(za - z1).max(0.0);
        let nearest = dx.hypot(dz);
        // A convex shape is farthest from the axis segment at one of its corners.
        let farthest = [(x0, z0), (x0, z1), (x1, z0), (x1, z1)]
            .iter()
            .map(|&(x, z)| self.axis_distance(x, z))
            .fold(0.0, f64::max);
        nearest >= self.radius + clearance || farthest <= self.radius - clearance
    }

    /// Whether the ground disc of centre `(x, z)` and radius `r` keeps at least `clearance` from the loop.
    pub(crate) fn clears_disc(&self, x: f64, z: f64, r: f64, clearance: f64) -> bool {
        let d = self.axis_distance(x, z);
        d - r >= self.radius + clearance || d + r <= self.radius - clearance
    }
}

/// A primitive with its material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Object {
    pub shape: Shape,
    pub material: Material,
}

/// A bounding sphere of a culled object, in `f64` for the culling arithmetic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Bound {
    pub centre: Vector3<f64>,
    pub radius: f64,
    pub object: u32,
}

/// A renderable scene. World axes follow the camera's: `x` right, `y` **down**, `z` forward at identity, so
/// the ground is the plane `y = 0` and a point `h` metres above it has `y = −h`.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    kind: Option<SceneKind>,
    /// Shapes every ray tests (the ground, an enclosing room or wall).
    pub(crate) globals: Vec<Object>,
    /// Shapes found through culling.
    pub(crate) objects: Vec<Object>,
    pub(crate) bounds: Vec<Bound>,
    pub(crate) sky: Option<Sky>,
    /// Unit direction towards the light, world frame.
    pub(crate) light: V3,
    /// Distance over which far surfaces fade into the horizon colour; `None` indoors.
    pub(crate) haze: Option<(f32, V3)>,
    walk: WalkLoop,
    camera_height: f64,
    /// Height above the ground up to which nothing comes within the clearance of the walk loop, metres.
    pub(crate) headroom: f64,
    /// Fastest speed the procedural motions take in this scene, m/s.
    pub(crate) max_speed: f64,
}

impl Scene {
    /// The scene `kind`, laid out and textured from `seed`.
    #[must_use]
    pub fn new(kind: SceneKind, seed: u64) -> Self {
        super::layouts::build(kind, seed)
    }

    /// A scene with nothing in it: every ray sees black, its inverse range is 0. Add markers to it.
    #[must_use]
    pub fn empty() -> Self {
        Self::with_parts(
            None,
            WalkLoop {
                centre_x: 0.0,
                centre_z: 0.0,
                half_length: 0.0,
                radius: 1.0,
            },
            1.5,
        )
    }

    pub(crate) fn with_parts(kind: Option<SceneKind>, walk: WalkLoop, camera_height: f64) -> Self {
        Self {
            kind,
            globals: Vec::new(),
            objects: Vec::new(),
            bounds: Vec::new(),
            sky: None,
            light: V3::new(0.35, -0.8, 0.48).normalize(),
            haze: None,
            walk,
            camera_height,
            headroom: super::layouts::HEADROOM,
            max_speed: DEFAULT_MAX_SPEED,
        }
    }

    /// Which procedural scene this is; `None` for [`Scene::empty`].
    #[must_use]
    pub fn kind(&self) -> Option<SceneKind> {
        self.kind
    }

    /// The loop the procedural motions walk along, on the ground.
    #[must_use]
    pub fn walk(&self) -> WalkLoop {
        self.walk
    }

    /// Height of the camera above the ground for the procedural motions, metres.
    #[must_use]
    pub fn camera_height(&self) -> f64 {
        self.camera_height
    }

    /// Height above the ground up to which the space within the clearance of the walk loop is free, metres:
    /// how high a flying camera may go.
    #[must_use]
    pub fn headroom(&self) -> f64 {
        self.headroom
    }

    /// Fastest speed the procedural motions take in this scene, m/s (a car in a room is slowed to it).
    #[must_use]
    pub fn max_speed(&self) -> f64 {
        self.max_speed
    }

    /// Number of primitives.
    #[must_use]
    pub fn primitives(&self) -> usize {
        self.globals.len() + self.objects.len()
    }

    /// Adds a small, uniformly white, unlit sphere at `centre` (world frame) — a marker whose image position
    /// and range are known exactly.
    pub fn add_marker(&mut self, centre: &Vector3<f64>, radius: f64) {
        self.push(
            Shape::Sphere {
                centre: V3::new(centre.x as f32, centre.y as f32, centre.z as f32),
                radius: radius as f32,
            },
            Material::emissive(V3::new(1.0, 1.0, 1.0)),
        );
    }

    /// Adds a shape, registering its bounding spheres unless every ray tests it anyway.
    pub(crate) fn push(&mut self, shape: Shape, material: Material) {
        let object = Object { shape, material };
        if shape.is_global() {
            self.globals.push(object);
            return;
        }
        let index = self.objects.len() as u32;
        self.objects.push(object);
        self.bounds.extend(
            shape
                .bounding_spheres()
                .into_iter()
                .map(|(centre, radius)| Bound {
                    centre,
                    radius,
                    object: index,
                }),
        );
    }
}
