//! A pose for every frame (docs/pipeline.md §7.9): keyframes carry their own, a culled keyframe hangs off the keyframe
//! before it, a frame rejected by the motion probe is chained to the frame before it or placed between its
//! neighbours ([`RejectedFrames`]); a frame skipped as unusable (§7.10) is placed between the posed frames around
//! it, or extrapolated by the motion model when none follows. Placing between two poses moves the camera centre
//! on the line between theirs and turns along the shortest arc ([`crate::lie::Se3::interpolate`]).

use super::config::{MotionModel, RejectedFrames, TrackConfig};
use super::health::PoseSource;
use crate::Result;
use crate::lie::Se3;
use crate::trajectory::Trajectory;

/// A run of probe-rejected frames is placed by the probe's flows instead of by timestamp when a frame's share
/// of the flow and its share of the time differ by more than this ([`FramePoses::shares`]).
const FLOW_SHARE_GAP: f64 = 0.25;

/// How a frame that is not a keyframe is posed.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Link {
    /// Not linked (a keyframe, or the candidate of a push that failed).
    None,
    /// Rejected by the motion probe.
    Probe,
    /// Skipped as unusable from its pixels.
    Skipped,
    /// A culled keyframe: `cam_self_from_cam_anchor` relative to frame `anchor`.
    Relative(usize, Se3),
    /// A frame of an ended segment (§7.12): `cam_from_world` as it was resolved when the segment ended, and
    /// where that pose came from.
    Fixed(Se3, PoseSource),
}

/// The timestamp and link of every frame pushed.
#[derive(Clone, Debug, Default)]
pub(super) struct FramePoses {
    timestamps: Vec<f64>,
    links: Vec<Link>,
    /// The motion probe's flow of each frame it measured (§7.3 step 6), against the keyframe before it.
    flows: Vec<Option<f64>>,
}

impl FramePoses {
    /// Frames recorded.
    pub(super) fn len(&self) -> usize {
        self.timestamps.len()
    }

    /// The timestamp of frame `frame`.
    pub(super) fn timestamp(&self, frame: usize) -> f64 {
        self.timestamps[frame]
    }

    /// The timestamp of the last frame.
    pub(super) fn last_timestamp(&self) -> Option<f64> {
        self.timestamps.last().copied()
    }

    /// Records a new frame, unlinked, and returns its number.
    pub(super) fn push(&mut self, timestamp: f64) -> usize {
        self.timestamps.push(timestamp);
        self.links.push(Link::None);
        self.flows.push(None);
        self.timestamps.len() - 1
    }

    /// The motion probe measured `flow` for frame `frame`, against the keyframe before it.
    pub(super) fn probed(&mut self, frame: usize, flow: f64) {
        self.flows[frame] = Some(flow).filter(|f| f.is_finite());
    }

    /// Frame `frame` was rejected by the motion probe.
    pub(super) fn reject(&mut self, frame: usize) {
        self.links[frame] = Link::Probe;
    }

    /// Frame `frame` was skipped as unusable.
    pub(super) fn skip(&mut self, frame: usize) {
        self.links[frame] = Link::Skipped;
    }

    /// Frame `frame` (a culled keyframe) is posed as `cam_frame_from_cam_anchor` · frame `anchor`.
    pub(super) fn link(&mut self, frame: usize, anchor: usize, cam_frame_from_cam_anchor: Se3) {
        self.links[frame] = Link::Relative(anchor, cam_frame_from_cam_anchor);
    }

    /// The frames before `end` keep the poses they resolve to now, `cam_from_world`, with their sources: their
    /// segment ended.
    pub(super) fn freeze(&mut self, end: usize, cam_from_world: &[Se3], sources: &[PoseSource]) {
        for ((link, &pose), &source) in self.links[..end].iter_mut().zip(cam_from_world).zip(sources) {
            *link = Link::Fixed(pose, source);
        }
    }

    /// The culled keyframes from frame `first` on, whose map was scaled by `scale`, keep their relative poses
    /// at that scale.
    pub(super) fn scale_links_from(&mut self, first: usize, scale: f64) {
        for link in self.links.iter_mut().skip(first) {
            if let Link::Relative(_, delta) = link {
                delta.translation *= scale;
            }
        }
    }

    /// Every culled keyframe keeps its relative pose at the scale `scale_of(frame)` of the correction that moved
    /// the keyframes around it (a loop closure, §7.13).
    pub(super) fn scale_links(&mut self, scale_of: impl Fn(usize) -> f64) {
        for (frame, link) in self.links.iter_mut().enumerate() {
            if let Link::Relative(_, delta) = link {
                delta.translation *= scale_of(frame);
            }
        }
    }

    /// The trajectory of every frame, given the live keyframes' frame numbers and poses (`cam_from_world`),
    /// and where each frame's pose came from.
    pub(super) fn trajectory(
        &self,
        keyframe_frames: &[usize],
        keyframe_poses: &[Se3],
        config: &TrackConfig,
    ) -> Result<(Trajectory, Vec<PoseSource>)> {
        let (cam_from_world, sources) = self.resolve(keyframe_frames, keyframe_poses, config);
        let poses = cam_from_world.iter().map(Se3::inverse).collect();
        Ok((Trajectory::new(self.timestamps.clone(), poses)?, sources))
    }

    /// `cam_from_world` of every frame and where it came from (see [`FramePoses::trajectory`]).
    pub(super) fn resolve(
        &self,
        keyframe_frames: &[usize],
        keyframe_poses: &[Se3],
        config: &TrackConfig,
    ) -> (Vec<Se3>, Vec<PoseSource>) {
        let rejected = config.rejected_frames;
        let frames = self.timestamps.len();
        let mut keyframe_of = vec![None; frames];
        for (kf, &f) in keyframe_frames.iter().enumerate() {
            keyframe_of[f] = Some(kf);
        }
        let mut cam_from_world: Vec<Se3> = Vec::with_capacity(frames);
        for (f, (&keyframe, &link)) in keyframe_of.iter().zip(&self.links).enumerate() {
            let pose = match (keyframe, link) {
                (Some(kf), _) => keyframe_poses[kf],
                (None, Link::Relative(anchor, delta)) if anchor < f => delta * cam_from_world[anchor],
                (None, Link::Fixed(pose, _)) => pose,
                // Rejected by the probe (placed below), or the candidate of a failed push: the last pose.
                _ => cam_from_world.last().copied().unwrap_or_else(Se3::identity),
            };
            cam_from_world.push(pose);
        }
        // Frames with a pose of their own: live keyframes and culled ones, and with `chain` the probe-rejected
        // frames, which keep the pose of the frame before.
        let posed: Vec<bool> = keyframe_of
            .iter()
            .zip(&self.links)
            .map(|(kf, link)| match link {
                _ if kf.is_some() => true,
                Link::Relative(..) | Link::Fixed(..) => true,
                Link::Probe => rejected == RejectedFrames::Chain,
                Link::None | Link::Skipped => false,
            })
            .collect();
        let mut sources: Vec<PoseSource> = posed
            .iter()
            .zip(&self.links)
            .map(|(&posed, link)| match link {
                Link::Probe if !posed => PoseSource::Interpolated,
                Link::Skipped => PoseSource::Interpolated,
                Link::Fixed(_, source) => *source,
                _ => PoseSource::Tracked,
            })
            .collect();
        self.place_unposed(&posed, config, &mut cam_from_world, &mut sources);
        (cam_from_world, sources)
    }

    /// Places each run of frames without a pose of their own (probe-rejected with `interpolate`, skipped)
    /// between the posed frames around it, by timestamp ([`Se3::interpolate`]: the centre on the line, the
    /// orientation on the short arc). A run that no posed frame follows keeps the
    /// last pose (probe-rejected frames, or the candidate of a failed push) or, from its first skipped frame
    /// on, is extrapolated by the motion model; a run before the first posed frame takes that frame's pose.
    fn place_unposed(
        &self,
        posed: &[bool],
        config: &TrackConfig,
        cam_from_world: &mut [Se3],
        sources: &mut [PoseSource],
    ) {
        let frames = cam_from_world.len();
        let unposed = |f: usize| matches!(self.links[f], Link::Probe | Link::Skipped) && !posed[f];
        let mut f = 0;
        while f < frames {
            if !unposed(f) {
                f += 1;
                continue;
            }
            let mut end = f;
            while end < frames && unposed(end) {
                end += 1;
            }
            let follows = end < frames && posed[end];
            match (f.checked_sub(1), follows) {
                (Some(start), true) => {
                    let (a, b) = (cam_from_world[start], cam_from_world[end]);
                    let shares = self.shares(start, f..end);
                    for (pose, share) in cam_from_world[f..end].iter_mut().zip(shares) {
                        *pose = a.interpolate(&b, share);
                    }
                }
                (None, true) => {
                    let first = cam_from_world[end];
                    cam_from_world[f..end].fill(first);
                    sources[f..end].fill(PoseSource::Extrapolated);
                }
                (Some(start), false) => {
                    let skipped = (f..end).find(|&g| self.links[g] == Link::Skipped);
                    if let Some(from) = skipped {
                        self.extrapolate(start, from..end, config, cam_from_world);
                        sources[from..end].fill(PoseSource::Extrapolated);
                    }
                    sources[f..skipped.unwrap_or(end)].fill(PoseSource::Tracked);
                }
                // Nothing posed at all: the identity poses stay.
                (None, false) => sources[f..end].fill(PoseSource::Extrapolated),
            }
            f = end;
        }
    }

    /// Where each frame of `run` lies between the posed frames `start` and `run.end`, from 0 to 1: by timestamp,
    /// unless the motion probe says the image moved otherwise. For a run of probe-rejected frames whose flows,
    /// and that of the frame after it, the probe measured (all against the keyframe `start`), each frame's flow
    /// over the last one's (never decreasing) is its share of the image motion; where that differs from its
    /// share of the time by more than [`FLOW_SHARE_GAP`] for some frame of the run, the flow shares are taken.
    /// Frames dropped from a video or a folder of images keep their spacing in time, and the frames before the
    /// gap would be spread over the jump.
    fn shares(&self, start: usize, run: std::ops::Range<usize>) -> Vec<f64> {
        let end = run.end;
        let (ta, tb) = (self.timestamps[start], self.timestamps[end]);
        let by_time: Vec<f64> = self.timestamps[run.clone()]
            .iter()
            .map(|&t| (t - ta) / (tb - ta))
            .collect();
        let flows: Option<Vec<f64>> = run
            .map(|g| match self.links[g] {
                Link::Probe => self.flows[g],
                _ => None,
            })
            .collect();
        let (Some(flows), Some(last)) = (flows, self.flows[end].filter(|&f| f > 0.0)) else {
            return by_time;
        };
        let mut share = 0.0f64;
        let by_flow: Vec<f64> = flows
            .iter()
            .map(|&f| {
                share = share.max((f / last).clamp(0.0, 1.0));
                share
            })
            .collect();
        let uneven = by_flow
            .iter()
            .zip(&by_time)
            .any(|(f, t)| (f - t).abs() > FLOW_SHARE_GAP);
        if uneven { by_flow } else { by_time }
    }

    /// Poses of the frames `run` after the last posed frame `last` by the motion model: with
    /// [`MotionModel::DampedLinear`] the motion from the posed frame before `last` to `last`, damped, continued
    /// in proportion to the time since `last`; with [`MotionModel::Constant`] the pose of `last`.
    fn extrapolate(
        &self,
        last: usize,
        run: std::ops::Range<usize>,
        config: &TrackConfig,
        cam_from_world: &mut [Se3],
    ) {
        let p1 = cam_from_world[last];
        let before = (0..last).rev().find(|&g| !matches!(self.links[g], Link::Skipped));
        let velocity = match (config.motion_model, before) {
            (MotionModel::DampedLinear, Some(b)) if self.timestamps[last] > self.timestamps[b] => {
                let step = (p1 * cam_from_world[b].inverse()).log();
                Some(step * (config.motion_damping / (self.timestamps[last] - self.timestamps[b])))
            }
            _ => None,
        };
        for g in run {
            cam_from_world[g] = match velocity {
                Some(v) => {
                    let pose = Se3::exp(&(v * (self.timestamps[g] - self.timestamps[last]))) * p1;
                    if pose.to_array().iter().all(|x| x.is_finite()) {
                        pose
                    } else {
                        p1
                    }
                }
                None => p1,
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    fn config(rejected: RejectedFrames) -> TrackConfig {
        TrackConfig {
            rejected_frames: rejected,
            ..TrackConfig::default()
        }
    }

    fn shifted(x: f64) -> Se3 {
        Se3::exp(&Vector6::new(x, 0.0, 0.0, 0.0, 0.0, 0.0))
    }

    /// The x translation of frame `f`'s `cam_from_world`.
    fn inverse_x(t: &Trajectory, f: usize) -> f64 {
        t.poses[f].inverse().translation.x
    }

    fn frames(n: u32) -> FramePoses {
        let mut poses = FramePoses::default();
        for t in 0..n {
            poses.push(f64::from(t));
        }
        poses
    }

    #[test]
    fn rejected_frames_are_interpolated_or_chained() {
        let mut poses = frames(4);
        poses.reject(1);
        poses.reject(2);
        let keyframes = [Se3::identity(), shifted(3.0)];

        let (chained, sources) = poses
            .trajectory(&[0, 3], &keyframes, &config(RejectedFrames::Chain))
            .unwrap();
        assert_eq!(inverse_x(&chained, 1), 0.0);
        assert_eq!(inverse_x(&chained, 2), 0.0);
        assert_eq!(sources, [PoseSource::Tracked; 4]);

        let (interpolated, sources) = poses
            .trajectory(&[0, 3], &keyframes, &config(RejectedFrames::Interpolate))
            .unwrap();
        assert!((inverse_x(&interpolated, 1) - 1.0).abs() < 1e-12);
        assert!((inverse_x(&interpolated, 2) - 2.0).abs() < 1e-12);
        assert!((inverse_x(&interpolated, 3) - 3.0).abs() < 1e-12);
        assert_eq!(sources[1..3], [PoseSource::Interpolated; 2]);
        assert_eq!(
            (sources[0], sources[3]),
            (PoseSource::Tracked, PoseSource::Tracked)
        );
    }

    /// Frames 0–4, keyframes 0 and 4 nine apart in x, frames 1–3 rejected by the probe with `flows` (frame
    /// 4's flow 2.7) or skipped where `None`; their x placed as `interpolate` places them.
    fn placed(flows: [Option<f64>; 3]) -> Vec<f64> {
        let mut poses = frames(5);
        for (f, flow) in (1..4).zip(flows) {
            match flow {
                Some(flow) => {
                    poses.probed(f, flow);
                    poses.reject(f);
                }
                None => poses.skip(f),
            }
        }
        poses.probed(4, 2.7);
        let keyframes = [Se3::identity(), shifted(9.0)];
        let (trajectory, sources) = poses
            .trajectory(&[0, 4], &keyframes, &config(RejectedFrames::Interpolate))
            .unwrap();
        assert_eq!(sources[1..4], [PoseSource::Interpolated; 3]);
        (1..4).map(|f| inverse_x(&trajectory, f)).collect()
    }

    fn assert_placed(got: &[f64], want: [f64; 3]) {
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{got:?}, not {want:?}");
        }
    }

    #[test]
    fn rejected_frames_go_where_the_probe_saw_the_image_move_when_it_moved_unevenly() {
        // The image moved a ninth and two ninths of the way, then jumped (frames dropped): by the flows, never
        // back (the third flow, below the second, stays at its share).
        assert_placed(&placed([Some(0.3), Some(0.6), Some(0.45)]), [1.0, 2.0, 2.0]);
        // Flows within 0.25 of the time shares (0.25, 0.46, 0.75 against 0.25, 0.5, 0.75): by timestamp.
        assert_placed(&placed([Some(0.7), Some(1.3), Some(2.1)]), [2.25, 4.5, 6.75]);
        // A flow unknown (not finite), or a skipped frame in the run: by timestamp.
        assert_placed(
            &placed([Some(0.3), Some(f64::NAN), Some(0.45)]),
            [2.25, 4.5, 6.75],
        );
        assert_placed(&placed([Some(0.3), None, Some(0.45)]), [2.25, 4.5, 6.75]);
    }

    #[test]
    fn a_culled_keyframe_follows_its_anchor() {
        let mut poses = frames(3);
        let step = Se3::exp(&Vector6::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.0));
        poses.link(1, 0, step);
        let keyframes = [step, Se3::identity()];
        let (trajectory, _) = poses
            .trajectory(&[0, 2], &keyframes, &config(RejectedFrames::Interpolate))
            .unwrap();
        let y = trajectory.poses[1].inverse().translation.y;
        assert!((y - 2.0).abs() < 1e-12);
    }

    #[test]
    fn skipped_frames_are_interpolated_even_when_rejected_frames_chain() {
        // Keyframes at frames 0, 1 and 5 (x = 0, 1, 5); frames 2–4 skipped.
        let mut poses = frames(6);
        for f in 2..5 {
            poses.skip(f);
        }
        let keyframes = [shifted(0.0), shifted(1.0), shifted(5.0)];
        for rejected in [RejectedFrames::Chain, RejectedFrames::Interpolate] {
            let (t, sources) = poses
                .trajectory(&[0, 1, 5], &keyframes, &config(rejected))
                .unwrap();
            for (f, source) in sources.iter().enumerate().take(5).skip(2) {
                assert!(
                    (inverse_x(&t, f) - f as f64).abs() < 1e-12,
                    "{rejected:?} frame {f}"
                );
                assert_eq!(*source, PoseSource::Interpolated);
            }
            assert_eq!(sources[5], PoseSource::Tracked);
        }
    }

    #[test]
    fn trailing_skipped_frames_are_extrapolated_and_leading_ones_copy_the_first_pose() {
        // Frames 0 and 5 skipped, keyframes at 1, 2, 3 moving +1 in x a frame, frame 4 probe-rejected (chained).
        let mut poses = frames(6);
        poses.skip(0);
        poses.reject(4);
        poses.skip(5);
        let keyframes = [shifted(1.0), shifted(2.0), shifted(3.0)];
        let mut c = config(RejectedFrames::Chain);
        let (t, sources) = poses.trajectory(&[1, 2, 3], &keyframes, &c).unwrap();
        assert!((inverse_x(&t, 0) - 1.0).abs() < 1e-12);
        assert!((inverse_x(&t, 4) - 3.0).abs() < 1e-12, "chained to frame 3");
        // The damped motion of 3 → 4 (no motion: frame 4 is chained) continues: x stays 3.
        assert!((inverse_x(&t, 5) - 3.0).abs() < 1e-12);
        assert_eq!(
            sources,
            [
                PoseSource::Extrapolated,
                PoseSource::Tracked,
                PoseSource::Tracked,
                PoseSource::Tracked,
                PoseSource::Tracked,
                PoseSource::Extrapolated
            ]
        );
        // With the frames after keyframe 3 all skipped, the damped velocity (0.5 a second) carries them on.
        let mut poses = frames(6);
        poses.skip(0);
        poses.skip(4);
        poses.skip(5);
        c.motion_damping = 0.5;
        let (t, sources) = poses.trajectory(&[1, 2, 3], &keyframes, &c).unwrap();
        assert!((inverse_x(&t, 4) - 3.5).abs() < 1e-9, "{}", inverse_x(&t, 4));
        assert!((inverse_x(&t, 5) - 4.0).abs() < 1e-9, "{}", inverse_x(&t, 5));
        assert_eq!(sources[4..], [PoseSource::Extrapolated; 2]);
        c.motion_model = MotionModel::Constant;
        let (t, _) = poses.trajectory(&[1, 2, 3], &keyframes, &c).unwrap();
        assert!((inverse_x(&t, 5) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn frozen_frames_keep_their_poses_and_a_scaled_map_scales_its_relative_links() {
        // Frames 0–2 end a segment; frame 3 starts the next, frame 4 is culled relative to it, frame 5 skipped.
        let mut poses = frames(7);
        let config = config(RejectedFrames::Interpolate);
        let ended = [Se3::identity(), shifted(1.0), shifted(2.0)];
        let sources = [PoseSource::Tracked, PoseSource::Tracked, PoseSource::Extrapolated];
        poses.freeze(3, &ended, &sources);
        poses.link(4, 3, shifted(0.5));
        poses.skip(5);
        let live = [shifted(10.0), shifted(12.0)];
        let (trajectory, got) = poses.trajectory(&[3, 6], &live, &config).unwrap();
        for (f, x) in [(0, 0.0), (1, 1.0), (2, 2.0), (3, 10.0), (4, 10.5), (6, 12.0)] {
            assert!((inverse_x(&trajectory, f) - x).abs() < 1e-12, "frame {f}");
        }
        assert!((inverse_x(&trajectory, 5) - 11.25).abs() < 1e-12);
        assert_eq!(got[2], PoseSource::Extrapolated);
        assert_eq!(got[5], PoseSource::Interpolated);
        // The live map moved into another scale: the culled frame's offset scales with it, frozen ones stay.
        poses.scale_links_from(3, 2.0);
        let (trajectory, _) = poses.trajectory(&[3, 6], &live, &config).unwrap();
        assert!((inverse_x(&trajectory, 4) - 11.0).abs() < 1e-12);
        assert!((inverse_x(&trajectory, 1) - 1.0).abs() < 1e-12);
    }
}
