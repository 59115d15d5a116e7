//! Per-pose culling. Every ray of a frame leaves the same point, so each bounding sphere covers a spherical
//! cap of directions; its longitude–latitude bounding box tells which 16×16-pixel tiles can see it. Each tile
//! keeps its objects sorted by a lower bound of their distance, so a ray stops at the first bound beyond its
//! nearest hit.

use std::f64::consts::FRAC_PI_2;

use dvo360_core::camera::{Intrinsics, bearing_to_angles};
use nalgebra::{Matrix3, Vector3};

use super::scene::Scene;

/// Side of a culling tile in pixels; image sizes are multiples of it.
pub(crate) const TILE: usize = 16;

/// Slack on every cap, radians and pixels: far more than the `f32` rounding of a traced direction.
const ANGLE_SLACK: f64 = 1e-4;
const PIXEL_SLACK: f64 = 1.0;

/// Objects each tile can see, nearest bound first.
#[derive(Clone, Debug, Default)]
pub(crate) struct TileLists {
    tiles_x: usize,
    /// Start of each tile's run in `entries`, plus one past the end.
    starts: Vec<u32>,
    /// `(lower bound of the distance, object index)`.
    entries: Vec<(f32, u32)>,
}

impl TileLists {
    /// Lists for a camera at `origin` (world) with rotation `cam_from_world`, image `width × height`.
    pub fn build(
        scene: &Scene,
        intrinsics: &Intrinsics,
        (width, height): (usize, usize),
        origin: &Vector3<f64>,
        cam_from_world: &Matrix3<f64>,
    ) -> Self {
        let (tiles_x, tiles_y) = (width / TILE, height / TILE);
        let mut lists: Vec<Vec<(f32, u32)>> = vec![Vec::new(); tiles_x * tiles_y];
        let tile = TILE as f64;
        for bound in &scene.bounds {
            let v = cam_from_world * (bound.centre - origin);
            let dist = v.norm();
            let radius = bound.radius * (1.0 + 1e-6) + 1e-4;
            if dist <= radius {
                for list in &mut lists {
                    list.push((0.0, bound.object));
                }
                continue;
            }
            let near = ((dist - radius) * (1.0 - 1e-5)) as f32;
            let alpha = (radius / dist).asin() + ANGLE_SLACK;
            let (lon, lat) = bearing_to_angles(&v);
            let (top, bottom) = (lat + alpha, lat - alpha);
            // f_y < 0: the higher latitude has the smaller row.
            let y0 = intrinsics.cy + intrinsics.fy * top.min(FRAC_PI_2) - PIXEL_SLACK;
            let y1 = intrinsics.cy + intrinsics.fy * bottom.max(-FRAC_PI_2) + PIXEL_SLACK;
            let row = |y: f64| ((y / tile).floor().max(0.0) as usize).min(tiles_y - 1);
            let rows = row(y0)..=row(y1);
            let spread = alpha.sin() / lat.cos();
            let columns: Vec<usize> = if top >= FRAC_PI_2 || bottom <= -FRAC_PI_2 || spread >= 1.0 {
                (0..tiles_x).collect()
            } else {
                let half = spread.asin();
                let x0 = intrinsics.cx + intrinsics.fx * (lon - half) - PIXEL_SLACK;
                let x1 = intrinsics.cx + intrinsics.fx * (lon + half) + PIXEL_SLACK;
                let (c0, c1) = ((x0 / tile).floor() as i64, (x1 / tile).floor() as i64);
                if c1 - c0 + 1 >= tiles_x as i64 {
                    (0..tiles_x).collect()
                } else {
                    (c0..=c1).map(|c| c.rem_euclid(tiles_x as i64) as usize).collect()
                }
            };
            for r in rows {
                for &c in &columns {
                    lists[r * tiles_x + c].push((near, bound.object));
                }
            }
        }
        let mut starts = Vec::with_capacity(lists.len() + 1);
        let mut entries = Vec::new();
        for mut list in lists {
            // One entry per object, at its nearest bound; then nearest first, ties by index, so that the
            // order (and so the image) does not depend on anything but the scene and the pose.
            list.sort_unstable_by(|a, b| a.1.cmp(&b.1).then(a.0.total_cmp(&b.0)));
            list.dedup_by_key(|e| e.1);
            list.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            starts.push(entries.len() as u32);
            entries.extend(list);
        }
        starts.push(entries.len() as u32);
        Self {
            tiles_x,
            starts,
            entries,
        }
    }

    /// The objects that the tile holding pixel `(x, y)` can see.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> &[(f32, u32)] {
        let t = (y / TILE) * self.tiles_x + x / TILE;
        &self.entries[self.starts[t] as usize..self.starts[t + 1] as usize]
    }
}
