//! Analytic ray–primitive intersection: spheres, axis-aligned boxes, vertical cylinders, the ground plane and
//! the two enclosures a camera can stand inside (a box room, a cylindrical wall).
//!
//! Tracing runs in `f32`: scene coordinates stay within a few hundred metres, where `f32` resolves well below
//! a millimetre, and halving the width of every operand is most of the renderer's speed.

use nalgebra::{Matrix3, Vector3};

/// Single-precision vector of the tracer.
pub(crate) type V3 = Vector3<f32>;

/// Hits closer than this are taken as the surface the ray starts on.
const T_MIN: f32 = 1e-4;

/// A ray with its direction's reciprocal, which every box test needs.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Ray {
    pub origin: V3,
    pub dir: V3,
    inv: V3,
}

impl Ray {
    /// A ray from `origin` along the unit vector `dir`.
    #[inline]
    pub fn new(origin: V3, dir: V3) -> Self {
        Self {
            origin,
            dir,
            inv: V3::new(1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z),
        }
    }

    /// The point at distance `t`.
    #[inline]
    pub fn at(&self, t: f32) -> V3 {
        self.origin + self.dir * t
    }
}

/// A primitive surface. World `y` points down (as the camera's does), so "above" means a smaller `y` and
/// heights above the ground plane `y = 0` are negative `y`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Shape {
    /// A ball.
    Sphere { centre: V3, radius: f32 },
    /// A solid axis-aligned box seen from outside.
    Cuboid { min: V3, max: V3 },
    /// A solid vertical cylinder with caps, `y ∈ [top, bottom]`.
    Cylinder {
        x: f32,
        z: f32,
        radius: f32,
        top: f32,
        bottom: f32,
    },
    /// The plane `y = level`, hit from above.
    Ground { level: f32 },
    /// The plane `y = level`, hit from below.
    Ceiling { level: f32 },
    /// The inside of an axis-aligned box: walls, floor and ceiling of a room around the camera.
    Room { min: V3, max: V3 },
    /// The inside of a vertical cylindrical wall without caps, `y ∈ [top, bottom]`, around the camera.
    Enclosure {
        x: f32,
        z: f32,
        radius: f32,
        top: f32,
        bottom: f32,
    },
}

/// Where a ray met a surface: the outward normal (towards the viewer for enclosures) and 2-D surface
/// coordinates in metres for texturing.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Surface {
    pub normal: V3,
    pub uv: [f32; 2],
}

impl Shape {
    /// Whether every ray must test this shape: the camera stands inside it or it is unbounded.
    pub fn is_global(&self) -> bool {
        matches!(
            self,
            Self::Ground { .. } | Self::Ceiling { .. } | Self::Room { .. } | Self::Enclosure { .. }
        )
    }

    /// Distance to the first hit in `(T_MIN, t_max)`, if any.
    #[inline]
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<f32> {
        let t = match *self {
            Self::Sphere { centre, radius } => sphere(ray, centre, radius),
            Self::Cuboid { min, max } => cuboid(ray, min, max),
            Self::Cylinder {
                x,
                z,
                radius,
                top,
                bottom,
            } => cylinder(ray, x, z, radius, top, bottom),
            Self::Ground { level } => {
                let t = (level - ray.origin.y) * ray.inv.y;
                (ray.dir.y > 0.0).then_some(t)
            }
            Self::Ceiling { level } => {
                let t = (level - ray.origin.y) * ray.inv.y;
                (ray.dir.y < 0.0).then_some(t)
            }
            Self::Room { min, max } => {
                let exit = |o: f32, d: f32, inv: f32, lo: f32, hi: f32| {
                    (if d > 0.0 { hi - o } else { lo - o }) * inv
                };
                let (o, d, i) = (ray.origin, ray.dir, ray.inv);
                let tx = exit(o.x, d.x, i.x, min.x, max.x);
                let ty = exit(o.y, d.y, i.y, min.y, max.y);
                let tz = exit(o.z, d.z, i.z, min.z, max.z);
                Some(tx.min(ty).min(tz))
            }
            Self::Enclosure {
                x,
                z,
                radius,
                top,
                bottom,
            } => {
                let (ox, oz) = (ray.origin.x - x, ray.origin.z - z);
                let a = ray.dir.x * ray.dir.x + ray.dir.z * ray.dir.z;
                let b = ox * ray.dir.x + oz * ray.dir.z;
                let c = ox * ox + oz * oz - radius * radius;
                let disc = b * b - a * c;
                if a <= 1e-12 || disc < 0.0 {
                    return None;
                }
                let t = (-b + disc.sqrt()) / a;
                let y = ray.origin.y + t * ray.dir.y;
                (y >= top && y <= bottom).then_some(t)
            }
        }?;
        (t > T_MIN && t < t_max).then_some(t)
    }

    /// Whether the surface has creases (box edges, cylinder rims) across which the normal jumps.
    #[inline]
    pub fn is_faceted(&self) -> bool {
        matches!(
            self,
            Self::Cuboid { .. } | Self::Room { .. } | Self::Cylinder { .. }
        )
    }

    /// Which face of the shape the hit point `p` lies on (0 for smooth shapes): pixels whose samples meet
    /// different faces of one box straddle a crease and need supersampling like silhouettes do.
    pub fn face(&self, p: V3) -> u32 {
        if !self.is_faceted() {
            return 0;
        }
        let n = self.surface(p).normal;
        let class = |v: f32| u32::from(v > 0.5) | u32::from(v < -0.5) << 1;
        match self {
            Self::Cylinder { .. } => class(n.y),
            _ => class(n.x) | class(n.y) << 2 | class(n.z) << 4,
        }
    }

    /// Normal and texture coordinates at the hit point `p`.
    pub fn surface(&self, p: V3) -> Surface {
        match *self {
            Self::Sphere { centre, radius } => {
                let n = (p - centre) / radius;
                Surface {
                    normal: n,
                    uv: [radius * fast_atan2(n.x, n.z), radius * n.y],
                }
            }
            Self::Cuboid { min, max } => box_face(p, min, max, false),
            Self::Room { min, max } => box_face(p, min, max, true),
            Self::Cylinder {
                x,
                z,
                radius,
                top,
                bottom,
            } => {
                let (nx, nz) = ((p.x - x) / radius, (p.z - z) / radius);
                let side = [radius * fast_atan2(nx, nz), p.y];
                let cap_eps = 1e-3 * (bottom - top).abs().max(1.0);
                if (p.y - top).abs() < cap_eps && nx * nx + nz * nz < 0.999 {
                    Surface {
                        normal: -V3::y(),
                        uv: [p.x, p.z],
                    }
                } else if (p.y - bottom).abs() < cap_eps && nx * nx + nz * nz < 0.999 {
                    Surface {
                        normal: V3::y(),
                        uv: [p.x, p.z],
                    }
                } else {
                    Surface {
                        normal: V3::new(nx, 0.0, nz),
                        uv: side,
                    }
                }
            }
            Self::Ground { .. } => Surface {
                normal: -V3::y(),
                uv: [p.x, p.z],
            },
            Self::Ceiling { .. } => Surface {
                normal: V3::y(),
                uv: [p.x, p.z],
            },
            Self::Enclosure { x, z, radius, .. } => {
                let (nx, nz) = ((p.x - x) / radius, (p.z - z) / radius);
                Surface {
                    normal: V3::new(-nx, 0.0, -nz),
                    uv: [radius * fast_atan2(nx, nz), p.y],
                }
            }
        }
    }

    /// Spheres that together contain the shape, `(centre, radius)`, for culling; empty for global shapes.
    ///
    /// Long boxes and tall cylinders are cut into near-cubic pieces so that each sphere hugs its piece.
    pub fn bounding_spheres(&self) -> Vec<(Vector3<f64>, f64)> {
        let v = |a: V3| Vector3::new(f64::from(a.x), f64::from(a.y), f64::from(a.z));
        match *self {
            Self::Sphere { centre, radius } => vec![(v(centre), f64::from(radius))],
            Self::Cuboid { min, max } => split_box(v(min), v(max)),
            Self::Cylinder {
                x,
                z,
                radius,
                top,
                bottom,
            } => {
                let r = f64::from(radius);
                let (x, z) = (f64::from(x), f64::from(z));
                split_box(
                    Vector3::new(x - r, f64::from(top), z - r),
                    Vector3::new(x + r, f64::from(bottom), z + r),
                )
            }
            Self::Ground { .. } | Self::Ceiling { .. } | Self::Room { .. } | Self::Enclosure { .. } => {
                Vec::new()
            }
        }
    }
}

/// Cuts a box into near-cubic cells (at most 16 along an axis) and bounds each by its circumscribed sphere.
fn split_box(min: Vector3<f64>, max: Vector3<f64>) -> Vec<(Vector3<f64>, f64)> {
    let size = max - min;
    let cell = (1.5 * size.min()).max(size.max() / 16.0).max(1e-3);
    let cells = size.map(|s| ((s / cell).ceil() as usize).clamp(1, 16));
    let mut spheres = Vec::new();
    let step = Vector3::new(
        size.x / cells.x as f64,
        size.y / cells.y as f64,
        size.z / cells.z as f64,
    );
    let radius = 0.5 * step.norm();
    for i in 0..cells.x {
        for j in 0..cells.y {
            for k in 0..cells.z {
                let centre = min
                    + Vector3::new(
                        (i as f64 + 0.5) * step.x,
                        (j as f64 + 0.5) * step.y,
                        (k as f64 + 0.5) * step.z,
                    );
                spheres.push((centre, radius));
            }
        }
    }
    spheres
}

#[inline]
fn sphere(ray: &Ray, centre: V3, radius: f32) -> Option<f32> {
    let oc = ray.origin - centre;
    let b = oc.dot(&ray.dir);
    let c = oc.dot(&oc) - radius * radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let root = disc.sqrt();
    // From inside (c < 0) the far root is the visible one.
    Some(if c > 0.0 { -b - root } else { -b + root })
}

#[inline]
fn cuboid(ray: &Ray, min: V3, max: V3) -> Option<f32> {
    let (o, inv) = (ray.origin, ray.inv);
    let (ax, bx) = ((min.x - o.x) * inv.x, (max.x - o.x) * inv.x);
    let (ay, by) = ((min.y - o.y) * inv.y, (max.y - o.y) * inv.y);
    let (az, bz) = ((min.z - o.z) * inv.z, (max.z - o.z) * inv.z);
    let near = ax.min(bx).max(ay.min(by)).max(az.min(bz));
    let far = ax.max(bx).min(ay.max(by)).min(az.max(bz));
    (near <= far && far > T_MIN).then_some(near)
}

#[inline]
fn cylinder(ray: &Ray, x: f32, z: f32, radius: f32, top: f32, bottom: f32) -> Option<f32> {
    let (o, d) = (ray.origin, ray.dir);
    let (ox, oz) = (o.x - x, o.z - z);
    let a = d.x * d.x + d.z * d.z;
    let b = ox * d.x + oz * d.z;
    let c = ox * ox + oz * oz - radius * radius;
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    if a > 1e-12 {
        let t = (-b - disc.sqrt()) / a;
        let y = o.y + t * d.y;
        if (top..=bottom).contains(&y) {
            return Some(t);
        }
    }
    // Missing the side within its height, the ray can only enter through the cap facing it.
    let level = if o.y < top && d.y > 0.0 {
        top
    } else if o.y > bottom && d.y < 0.0 {
        bottom
    } else {
        return None;
    };
    let t = (level - o.y) * ray.inv.y;
    let (px, pz) = (ox + t * d.x, oz + t * d.z);
    (px * px + pz * pz <= radius * radius).then_some(t)
}

/// The face of a box nearest to `p`; `inside` turns the normal towards the box's interior.
fn box_face(p: V3, min: V3, max: V3, inside: bool) -> Surface {
    let mut best = (f32::INFINITY, 0, 1.0_f32);
    for axis in 0..3 {
        for (bound, sign) in [(min[axis], -1.0), (max[axis], 1.0)] {
            let gap = (p[axis] - bound).abs();
            if gap < best.0 {
                best = (gap, axis, sign);
            }
        }
    }
    let (_, axis, sign) = best;
    let mut normal = V3::zeros();
    normal[axis] = if inside { -sign } else { sign };
    let uv = match axis {
        0 => [p.z, p.y],
        1 => [p.x, p.z],
        _ => [p.x, p.y],
    };
    Surface { normal, uv }
}

/// `atan2(y, x)` to within 1e-4 rad: texture coordinates need continuity, not accuracy.
#[inline]
pub(crate) fn fast_atan2(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = (ax.min(ay), ax.max(ay));
    if hi == 0.0 {
        return 0.0;
    }
    let a = lo / hi;
    let s = a * a;
    let mut r = ((-0.046_496_473 * s + 0.159_314_22) * s - 0.327_622_77) * s * a + a;
    if ay > ax {
        r = std::f32::consts::FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = std::f32::consts::PI - r;
    }
    if y < 0.0 { -r } else { r }
}

/// A rotation in the tracer's precision.
pub(crate) fn to_f32(m: &Matrix3<f64>) -> Matrix3<f32> {
    m.map(|v| v as f32)
}
