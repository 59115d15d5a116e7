//! Seeded synthetic bundle-adjustment problems with exact ground truth.
//!
//! Used by the tests and benchmarks; deterministic for a seed. The seeded generator and random Lie group
//! elements come from [`dvo360_core::synthetic`] and are re-exported here.

use std::f64::consts::PI;

use dvo360_core::ba::{Edge, Observations, Patch};
use dvo360_core::camera::{Intrinsics, RangeGuard};
use dvo360_core::lie::Se3;
use nalgebra::{Vector3, Vector6};
use rand::RngExt;
use rand::seq::SliceRandom;

pub use dvo360_core::synthetic::{random_se3, random_unit, random_vector6, rng};

/// How to build a synthetic bundle-adjustment problem.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaSpec {
    /// Keyframes.
    pub frames: usize,
    /// Patches per keyframe.
    pub patches_per_frame: usize,
    /// A patch of frame `i` is observed in every frame `j` with `|i − j| < lifetime`, itself included.
    pub lifetime: usize,
    /// Feature-grid height (`H/4`); the width is twice this.
    pub feature_height: usize,
    /// Yaw per frame, radians (makes reprojections move along the longitude, across the seam if close).
    pub yaw_per_frame: f64,
    /// Fraction of patches placed within a few pixels of the ±π seam, so that their reprojections cross it.
    pub seam_fraction: f64,
    /// Drop patches whose true reprojections come within this many pixels of the seam (0: keep all).
    pub seam_clearance_px: f64,
    /// Drop patches whose true reprojections come within this many rows of a pole (0: keep all). Near a pole the
    /// longitude Jacobian grows like `1/cos φ`, and single-precision backends lose digits there.
    pub pole_clearance_px: f64,
    /// Patch centres are drawn with `|latitude| ≤` this (radians). Near the poles a small motion swings the
    /// longitude of a point far, which makes Gauss–Newton from a noisy start needlessly nonlinear.
    pub max_abs_latitude: f64,
    /// Keep at most this many edges (a seeded random subset, in the original order); 0 keeps all.
    pub max_edges: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for BaSpec {
    fn default() -> Self {
        Self {
            frames: 12,
            patches_per_frame: 64,
            lifetime: 4,
            feature_height: 64,
            yaw_per_frame: 0.04,
            seam_fraction: 0.0,
            seam_clearance_px: 0.0,
            pole_clearance_px: 0.0,
            max_abs_latitude: PI / 3.0,
            max_edges: 0,
            seed: 0,
        }
    }
}

/// A bundle-adjustment problem with its exact solution.
#[derive(Clone, Debug)]
pub struct BaProblemData {
    /// Feature-grid intrinsics.
    pub intrinsics: Intrinsics,
    /// True poses, `cam_from_world`.
    pub poses_true: Vec<Se3>,
    /// True patches.
    pub patches_true: Vec<Patch>,
    /// Edges.
    pub edges: Vec<Edge>,
    /// Exact target of each edge: the true point projected into the target frame.
    pub targets: Vec<[f64; 2]>,
    /// Unit weights.
    pub weights: Vec<[f64; 2]>,
    /// Edges whose source pixel and target lie on opposite sides of the seam.
    pub seam_crossing_edges: usize,
}

impl BaProblemData {
    /// Builds the problem described by `spec`.
    #[must_use]
    pub fn generate(spec: &BaSpec) -> Self {
        let mut rng = rng(spec.seed);
        let (h, w) = (spec.feature_height, 2 * spec.feature_height);
        let intrinsics = Intrinsics::equirect(h, w);
        let width = intrinsics.width();

        // A smooth walk: forward and sideways motion, gentle bobbing, steady yaw.
        let poses_true: Vec<Se3> = (0..spec.frames)
            .map(|f| {
                let t = f as f64;
                let world_from_cam = Se3::exp(&Vector6::new(
                    0.12 * t,
                    0.02 * (0.7 * t).sin(),
                    0.2 * t,
                    0.01 * (0.5 * t).sin(),
                    spec.yaw_per_frame * t,
                    0.01 * (0.3 * t).cos(),
                ));
                world_from_cam.inverse()
            })
            .collect();

        let mut patches_true = Vec::new();
        let mut edges = Vec::new();
        let mut targets = Vec::new();
        let mut seam_crossing_edges = 0;
        for (i, cam_from_world_i) in poses_true.iter().enumerate() {
            let world_from_cam_i = cam_from_world_i.inverse();
            let lo = i.saturating_sub(spec.lifetime - 1);
            let hi = (i + spec.lifetime).min(spec.frames);
            let mut made = 0;
            let mut attempts = 0;
            while made < spec.patches_per_frame && attempts < 100 * spec.patches_per_frame {
                attempts += 1;
                let near_seam = rng.random_bool(spec.seam_fraction.clamp(0.0, 1.0));
                let x = if near_seam {
                    if rng.random_bool(0.5) {
                        rng.random_range(1.0..3.0)
                    } else {
                        rng.random_range(w as f64 - 3.0..w as f64 - 2.0)
                    }
                } else {
                    rng.random_range(1.0..(w - 2) as f64)
                };
                let y_margin = (intrinsics.cy + intrinsics.fy * spec.max_abs_latitude).max(1.0);
                let y = rng.random_range(y_margin..(h as f64 - 1.0 - y_margin).max(y_margin + 1.0));
                let inverse_range = 1.0 / rng.random_range(1.0..8.0);
                let world = world_from_cam_i.act(&intrinsics.backproject(x, y, inverse_range));
                let mut patch_targets = Vec::with_capacity(hi - lo);
                let mut keep = true;
                for cam_from_world_j in &poses_true[lo..hi] {
                    let p = intrinsics
                        .project(&cam_from_world_j.act(&world), RangeGuard::REPROJECTION)
                        .pixel;
                    let clearance = p[0].min(width - p[0]);
                    if spec.seam_clearance_px > 0.0 && clearance < spec.seam_clearance_px {
                        keep = false;
                    }
                    if p[1].min(h as f64 - p[1]) < spec.pole_clearance_px {
                        keep = false;
                    }
                    patch_targets.push(p);
                }
                if !keep {
                    continue;
                }
                let k = patches_true.len() as u32;
                patches_true.push(Patch { x, y, inverse_range });
                for (j, p) in (lo..hi).zip(patch_targets) {
                    if (p[0] - x).abs() > 0.5 * width {
                        seam_crossing_edges += 1;
                    }
                    edges.push(Edge {
                        source: i as u32,
                        target: j as u32,
                        patch: k,
                    });
                    targets.push(p);
                }
                made += 1;
            }
        }

        if spec.max_edges > 0 && edges.len() > spec.max_edges {
            let mut order: Vec<usize> = (0..edges.len()).collect();
            order.shuffle(&mut rng);
            order.truncate(spec.max_edges);
            order.sort_unstable();
            seam_crossing_edges = order
                .iter()
                .filter(|&&e| (targets[e][0] - patches_true[edges[e].patch as usize].x).abs() > 0.5 * width)
                .count();
            edges = order.iter().map(|&e| edges[e]).collect();
            targets = order.iter().map(|&e| targets[e]).collect();
        }
        let weights = vec![[1.0, 1.0]; edges.len()];
        Self {
            intrinsics,
            poses_true,
            patches_true,
            edges,
            targets,
            weights,
            seam_crossing_edges,
        }
    }

    /// The observations, borrowed.
    #[must_use]
    pub fn observations(&self) -> Observations<'_> {
        Observations {
            edges: &self.edges,
            targets: &self.targets,
            weights: &self.weights,
        }
    }

    /// A noisy starting point: poses from `free_from` on are perturbed by up to `rotation` radians and
    /// `translation` per axis; every inverse range is scaled by a factor in `[1/(1+depth), 1+depth]`.
    #[must_use]
    pub fn perturbed(
        &self,
        free_from: usize,
        rotation: f64,
        translation: f64,
        depth: f64,
        seed: u64,
    ) -> (Vec<Se3>, Vec<Patch>) {
        let mut rng = rng(seed);
        let poses = self
            .poses_true
            .iter()
            .enumerate()
            .map(|(f, pose)| {
                if f < free_from {
                    *pose
                } else {
                    let noise = random_unit(&mut rng) * (rotation * rng.random::<f64>());
                    let tau = Vector3::from_fn(|_, _| translation * (2.0 * rng.random::<f64>() - 1.0));
                    Se3::exp(&Vector6::new(tau.x, tau.y, tau.z, noise.x, noise.y, noise.z)) * *pose
                }
            })
            .collect();
        let patches = self
            .patches_true
            .iter()
            .map(|p| {
                let factor = (1.0 + depth).powf(rng.random_range(-1.0..1.0));
                Patch {
                    inverse_range: p.inverse_range * factor,
                    ..*p
                }
            })
            .collect();
        (poses, patches)
    }
}

/// Angle in radians between two rotations and distance between two translations of poses.
#[must_use]
pub fn pose_error(a: &Se3, b: &Se3) -> (f64, f64) {
    let delta = *a * b.inverse();
    (
        dvo360_core::lie::so3::log(&delta.rotation).norm(),
        (a.translation - b.translation).norm(),
    )
}

/// Longitude of a pixel column in radians, for tests that reason about the seam.
#[must_use]
pub fn longitude_of(intrinsics: &Intrinsics, x: f64) -> f64 {
    let lon = (x - intrinsics.cx) / intrinsics.fx;
    if lon > PI { lon - 2.0 * PI } else { lon }
}
