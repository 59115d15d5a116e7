//! The keyframes: their poses, the frame each was taken from, their patches and colours; culling and the
//! retirement of old patches to world points (docs/pipeline.md §7.2, §7.6).
//!
//! Keyframes are numbered `0..n` as they live now (a culled keyframe's successors move down by one). During a
//! push, number `n` is the candidate: its pose and frame are present, it counts as a keyframe only once
//! [`Keyframes::accept`] runs. Patches are numbered `i · M + m` for keyframe `i`; only those of keyframes
//! `patch_base..` are kept, earlier ones were turned into world points.

use rand::RngExt;
use rand::rngs::StdRng;

use super::correlation::{PATCH, PATCH_PIXELS};
use crate::ba::Patch;
use crate::camera::{Intrinsics, RangeGuard};
use crate::lie::{Se3, Sim3};

/// A world point with its frame's colour.
pub type ColouredPoint = ([f64; 3], [u8; 3]);

/// The keyframe store.
#[derive(Clone, Debug, Default)]
pub(super) struct Keyframes {
    patches_per_frame: usize,
    /// `cam_from_world` of every keyframe; `poses[n]` is the candidate during a push.
    poses: Vec<Se3>,
    /// Frame number of each keyframe.
    frames: Vec<usize>,
    /// Patches of keyframes `patch_base..`, `M` per keyframe.
    patches: Vec<Patch>,
    /// Colours of those patches.
    colours: Vec<[u8; 3]>,
    patch_base: usize,
    /// Number of live keyframes `n`.
    n: usize,
    /// World points of retired patches, as they were at retirement (moved since only by similarities).
    points: Vec<ColouredPoint>,
    /// The keyframe each retired point belongs to (retired keyframes keep their numbers: culling only removes
    /// keyframes whose patches are kept).
    hosts: Vec<usize>,
}

impl Keyframes {
    pub(super) fn new(patches_per_frame: usize) -> Self {
        Self {
            patches_per_frame,
            ..Self::default()
        }
    }

    /// Number of live keyframes `n`.
    pub(super) fn len(&self) -> usize {
        self.n
    }

    /// Number of the first kept patch, `patch_base · M`.
    pub(super) fn patch_offset(&self) -> usize {
        self.patch_base * self.patches_per_frame
    }

    /// Number of the first keyframe whose patches are kept, `patch_base` (earlier ones are world points).
    pub(super) fn first_kept(&self) -> usize {
        self.patch_base
    }

    /// Pose `cam_from_world` of keyframe `kf` (`n` is the candidate).
    pub(super) fn pose(&self, kf: usize) -> Se3 {
        self.poses[kf]
    }

    /// The poses of the live keyframes.
    pub(super) fn poses(&self) -> &[Se3] {
        &self.poses[..self.n]
    }

    /// The frame number of each live keyframe.
    pub(super) fn frames(&self) -> &[usize] {
        &self.frames[..self.n]
    }

    /// Patch number `k` (global, `i · M + m`).
    pub(super) fn patch(&self, k: usize) -> Patch {
        self.patches[k - self.patch_offset()]
    }

    /// The kept patches, from keyframe `patch_base`.
    pub(super) fn patches(&self) -> &[Patch] {
        &self.patches
    }

    /// The poses of keyframes `base..n` and every kept patch, for the optimisation to move.
    pub(super) fn state_mut(&mut self, base: usize) -> (&mut [Se3], &mut [Patch]) {
        (&mut self.poses[base..self.n], &mut self.patches)
    }

    /// Opens keyframe `n` as the candidate for frame `frame` at pose `pose`.
    pub(super) fn open_candidate(&mut self, frame: usize, pose: Se3) {
        self.frames.truncate(self.n);
        self.frames.push(frame);
        self.poses.truncate(self.n);
        self.poses.push(pose);
    }

    /// The candidate becomes keyframe `n`.
    pub(super) fn accept(&mut self) {
        self.n += 1;
    }

    /// The candidate is dropped with its patches.
    pub(super) fn reject(&mut self) {
        self.poses.truncate(self.n);
        self.frames.truncate(self.n);
        self.drop_patches_from(self.n);
    }

    /// Takes the newest keyframe out again with its patches, as if it had been rejected; does nothing when
    /// there is no keyframe whose patches are still kept.
    pub(super) fn withdraw_newest(&mut self) {
        if self.n == 0 || self.n - 1 < self.patch_base {
            return;
        }
        self.n -= 1;
        self.reject();
    }

    /// Sets the patches of keyframe `kf` (the candidate): centres `(column, row)` on the feature grid with unit
    /// inverse range (see [`Keyframes::init_depths`]), coloured from `rgb` (`width` pixels a row) at each
    /// centre's image pixel.
    pub(super) fn set_patches(&mut self, kf: usize, centres: &[(usize, usize)], rgb: &[u8], width: usize) {
        self.drop_patches_from(kf);
        for &(x, y) in centres {
            self.patches.push(Patch {
                x: x as f64,
                y: y as f64,
                inverse_range: 1.0,
            });
            let i = ((4 * y + 2) * width + 4 * x + 2) * 3;
            self.colours.push([rgb[i], rgb[i + 1], rgb[i + 2]]);
        }
    }

    /// Truncates the patch store to keyframes `< kf`.
    fn drop_patches_from(&mut self, kf: usize) {
        let keep = (kf - self.patch_base) * self.patches_per_frame;
        self.patches.truncate(keep);
        self.colours.truncate(keep);
    }

    fn patch_range(&self, kf: usize) -> std::ops::Range<usize> {
        let m = self.patches_per_frame;
        (kf - self.patch_base) * m..(kf - self.patch_base + 1) * m
    }

    /// Initial inverse ranges of keyframe `kf`'s patches (docs/pipeline.md §4.4): before initialisation uniform in
    /// `[0, 1)` from `rng`, after it the median of the last three keyframes' patches.
    pub(super) fn init_depths(&mut self, kf: usize, initialized: bool, rng: &mut StdRng) {
        let range = self.patch_range(kf);
        if initialized {
            let first = kf.saturating_sub(3).max(self.patch_base);
            let mut depths: Vec<f64> = (first..kf)
                .flat_map(|i| self.patch_range(i))
                .map(|k| self.patches[k].inverse_range)
                .collect();
            let d = if depths.is_empty() {
                1.0
            } else {
                let mid = (depths.len() - 1) / 2;
                *depths.select_nth_unstable_by(mid, f64::total_cmp).1
            };
            for p in &mut self.patches[range] {
                p.inverse_range = d;
            }
        } else {
            for p in &mut self.patches[range] {
                p.inverse_range = rng.random_range(0.0..1.0);
            }
        }
    }

    /// Reprojections of the nine pixels of patch `k` (keyframe `i`) into keyframe `j` (the reference's `proj`
    /// guard).
    pub(super) fn reproject(
        &self,
        intrinsics: &Intrinsics,
        i: usize,
        j: usize,
        k: usize,
    ) -> [[f32; 2]; PATCH_PIXELS] {
        let g = self.poses[j] * self.poses[i].inverse();
        let patch = self.patch(k);
        let mut out = [[0.0f32; 2]; PATCH_PIXELS];
        for p in 0..PATCH {
            for q in 0..PATCH {
                let (x, y) = (patch.x + q as f64 - 1.0, patch.y + p as f64 - 1.0);
                let point = g.act(&intrinsics.backproject(x, y, patch.inverse_range));
                let pixel = intrinsics.project(&point, RangeGuard::REPROJECTION).pixel;
                out[p * PATCH + q] = [pixel[0] as f32, pixel[1] as f32];
            }
        }
        out
    }

    /// The patches of live keyframe `kf` (whose patches are kept) and their colours.
    pub(super) fn keyframe_patches(&self, kf: usize) -> (&[Patch], &[[u8; 3]]) {
        let range = self.patch_range(kf);
        (&self.patches[range.clone()], &self.colours[range])
    }

    /// A store of copies of the newest `count` keyframes, renumbered from 0, without retired points; `None`
    /// when fewer than `count` keyframes have their patches kept.
    pub(super) fn tail(&self, count: usize) -> Option<Self> {
        if count == 0 || self.n < count || self.n - count < self.patch_base {
            return None;
        }
        let mut tail = Self::new(self.patches_per_frame);
        for kf in self.n - count..self.n {
            let (patches, colours) = self.keyframe_patches(kf);
            tail.push_keyframe(self.frames[kf], self.poses[kf], patches, colours);
        }
        Some(tail)
    }

    /// Appends an accepted keyframe of frame `frame` at `pose` with `patches` (`M` of them) and their colours.
    pub(super) fn push_keyframe(&mut self, frame: usize, pose: Se3, patches: &[Patch], colours: &[[u8; 3]]) {
        self.open_candidate(frame, pose);
        self.drop_patches_from(self.n);
        self.patches.extend_from_slice(patches);
        self.colours.extend_from_slice(colours);
        self.accept();
    }

    /// Moves every keyframe, kept patch and retired point by the similarity `world_new_from_world`: poses
    /// compose with it, inverse ranges divide by its scale, points are mapped.
    pub(super) fn transform(&mut self, world_new_from_world: &Sim3) {
        self.correct(&vec![*world_new_from_world; self.poses.len()]);
    }

    /// Moves each keyframe `k` by its own similarity `world_new_from_world[k]` (a loop closure's correction,
    /// one per keyframe): its pose composes with it, its kept patches' inverse ranges divide by its scale, its
    /// retired points are mapped.
    pub(super) fn correct(&mut self, world_new_from_world: &[Sim3]) {
        for (pose, c) in self.poses.iter_mut().zip(world_new_from_world) {
            *pose = c.act_pose(&pose.inverse()).inverse();
        }
        let m = self.patches_per_frame.max(1);
        for (k, patch) in self.patches.iter_mut().enumerate() {
            if let Some(c) = world_new_from_world.get(self.patch_base + k / m) {
                patch.inverse_range /= c.scale;
            }
        }
        for ((point, _), &host) in self.points.iter_mut().zip(&self.hosts) {
            if let Some(c) = world_new_from_world.get(host) {
                let p = c.act(&nalgebra::Vector3::from(*point));
                *point = [p.x, p.y, p.z];
            }
        }
    }

    /// Whether keyframe `k` may be culled: its patches are still kept.
    pub(super) fn can_remove(&self, k: usize) -> bool {
        k > self.patch_base
    }

    /// Removes keyframe `k` (`patch_base < k < n`) with its patches. Returns the frame it was taken from, the
    /// frame of keyframe `k − 1` and `cam_k_from_cam_{k−1}`, so that the frame keeps a pose relative to it.
    pub(super) fn remove(&mut self, k: usize) -> (usize, usize, Se3) {
        let delta = self.poses[k] * self.poses[k - 1].inverse();
        let (frame, anchor) = (self.frames[k], self.frames[k - 1]);
        self.frames.remove(k);
        self.poses.remove(k);
        let range = self.patch_range(k);
        self.patches.drain(range.clone());
        self.colours.drain(range);
        self.n -= 1;
        (frame, anchor, delta)
    }

    /// Forgets the patches of keyframes before `first`, keeping their world points.
    pub(super) fn retire_patches(&mut self, first: usize, intrinsics: &Intrinsics) {
        if first <= self.patch_base {
            return;
        }
        let mut points = std::mem::take(&mut self.points);
        for kf in self.patch_base..first {
            let before = points.len();
            self.append_points(kf, intrinsics, &mut points);
            self.hosts.resize(self.hosts.len() + points.len() - before, kf);
        }
        self.points = points;
        let drop = (first - self.patch_base) * self.patches_per_frame;
        self.patches.drain(..drop);
        self.colours.drain(..drop);
        self.patch_base = first;
    }

    /// The world points of every patch: retired ones as they were at retirement, kept ones at their current
    /// estimate. Points that are not finite are left out.
    pub(super) fn points(&self, intrinsics: &Intrinsics) -> Vec<ColouredPoint> {
        let mut points = self.points.clone();
        for kf in self.patch_base..self.n {
            self.append_points(kf, intrinsics, &mut points);
        }
        points
    }

    fn append_points(&self, kf: usize, intrinsics: &Intrinsics, out: &mut Vec<ColouredPoint>) {
        let world_from_cam = self.poses[kf].inverse();
        for k in self.patch_range(kf) {
            let p = self.patches[k];
            let x = world_from_cam.act(&intrinsics.backproject(p.x, p.y, p.inverse_range));
            if x.iter().all(|v| v.is_finite()) {
                out.push(([x[0], x[1], x[2]], self.colours[k]));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;
    use rand::SeedableRng;

    fn shifted(x: f64) -> Se3 {
        Se3::exp(&Vector6::new(x, 0.0, 0.0, 0.0, 0.0, 0.0))
    }

    /// Four keyframes of two patches each, keyframe `i` at `x = i` taken from frame `10 + i`.
    fn four() -> (Keyframes, Intrinsics) {
        let mut keyframes = Keyframes::new(2);
        let rgb = vec![7u8; 64 * 32 * 3];
        let mut rng = StdRng::seed_from_u64(0);
        for i in 0..4 {
            keyframes.open_candidate(10 + i, shifted(i as f64));
            keyframes.set_patches(i, &[(1, 1), (3, 2)], &rgb, 64);
            keyframes.init_depths(i, false, &mut rng);
            keyframes.accept();
        }
        (keyframes, Intrinsics::feature_level(32, 64))
    }

    #[test]
    fn a_rejected_candidate_leaves_nothing_behind() {
        let (mut keyframes, _) = four();
        keyframes.open_candidate(20, shifted(9.0));
        keyframes.set_patches(4, &[(0, 0), (1, 0)], &[1u8; 64 * 32 * 3], 64);
        keyframes.reject();
        assert_eq!(keyframes.len(), 4);
        assert_eq!(keyframes.patches().len(), 8);
        assert_eq!(keyframes.frames(), &[10, 11, 12, 13]);
    }

    #[test]
    fn removal_links_to_the_keyframe_before_and_renumbers_patches() {
        let (mut keyframes, _) = four();
        let kept = keyframes.patch(6);
        assert!(keyframes.can_remove(2));
        let (frame, anchor, delta) = keyframes.remove(2);
        assert_eq!((frame, anchor), (12, 11));
        assert!((delta.translation.x - 1.0).abs() < 1e-12);
        assert_eq!(keyframes.frames(), &[10, 11, 13]);
        // Keyframe 3's patches are now numbers 4 and 5.
        assert_eq!(keyframes.patch(4), kept);
    }

    #[test]
    fn retired_patches_become_points_and_stay() {
        let (mut keyframes, intrinsics) = four();
        let all = keyframes.points(&intrinsics);
        assert_eq!(all.len(), 8);
        keyframes.retire_patches(2, &intrinsics);
        assert_eq!(keyframes.patch_offset(), 4);
        assert!(!keyframes.can_remove(2));
        assert_eq!(keyframes.patches().len(), 4);
        assert_eq!(keyframes.points(&intrinsics), all);
        assert!(all.iter().all(|(_, colour)| *colour == [7, 7, 7]));
    }

    #[test]
    fn a_tail_copies_the_newest_keyframes_and_a_similarity_moves_them_with_their_points() {
        let (mut keyframes, intrinsics) = four();
        let tail = keyframes.tail(2).unwrap();
        assert_eq!(tail.frames(), &[12, 13]);
        assert_eq!(tail.poses(), &keyframes.poses()[2..]);
        assert_eq!(tail.keyframe_patches(1), keyframes.keyframe_patches(3));
        assert_eq!(tail.points(&intrinsics), keyframes.points(&intrinsics)[4..]);
        assert!(keyframes.tail(5).is_none());
        keyframes.retire_patches(3, &intrinsics);
        assert!(keyframes.tail(2).is_none());
        assert!(keyframes.tail(1).is_some());

        let before = keyframes.points(&intrinsics);
        let sim = Sim3::new(
            2.5,
            nalgebra::UnitQuaternion::from_euler_angles(0.1, -0.4, 0.3),
            nalgebra::Vector3::new(1.0, -2.0, 0.5),
        );
        keyframes.transform(&sim);
        let after = keyframes.points(&intrinsics);
        assert_eq!(before.len(), after.len());
        for ((p, c), (q, d)) in before.iter().zip(&after) {
            let mapped = sim.act(&nalgebra::Vector3::from(*p));
            assert!(
                (mapped - nalgebra::Vector3::from(*q)).norm() < 1e-9,
                "{mapped:?} {q:?}"
            );
            assert_eq!(c, d);
        }
    }
    #[test]
    fn each_keyframe_moves_by_its_own_correction_with_its_patches_and_points() {
        let (mut keyframes, intrinsics) = four();
        keyframes.retire_patches(2, &intrinsics);
        let before = keyframes.points(&intrinsics);
        let corrections: Vec<Sim3> = (0..4)
            .map(|i| {
                Sim3::new(
                    1.0 + 0.1 * f64::from(i),
                    nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.05 * f64::from(i), 0.0),
                    nalgebra::Vector3::new(0.2 * f64::from(i), 0.0, -0.1),
                )
            })
            .collect();
        let poses = keyframes.poses().to_vec();
        keyframes.correct(&corrections);
        for (k, c) in corrections.iter().enumerate() {
            let expected = c.act_pose(&poses[k].inverse());
            let got = keyframes.pose(k).inverse();
            assert!(
                (got.translation - expected.translation).norm() < 1e-12,
                "keyframe {k}"
            );
            assert!(got.rotation.angle_to(&expected.rotation) < 1e-12, "keyframe {k}");
        }
        // Every point, retired (keyframes 0 and 1) or kept (2 and 3, recomputed from the moved pose and the
        // divided inverse range), is where its keyframe's correction maps it: two patches per keyframe.
        let after = keyframes.points(&intrinsics);
        assert_eq!(before.len(), after.len());
        for (i, ((p, _), (q, _))) in before.iter().zip(&after).enumerate() {
            let mapped = corrections[i / 2].act(&nalgebra::Vector3::from(*p));
            assert!(
                (mapped - nalgebra::Vector3::from(*q)).norm() < 1e-9,
                "point {i}: {mapped:?} {q:?}"
            );
        }
    }
}
