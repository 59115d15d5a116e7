//! A pose for every frame (docs/pipeline.md §7.9): keyframes carry their own, a culled keyframe hangs off the keyframe
//! before it, a frame rejected by the motion probe is chained to the frame before it or placed on the geodesic
//! between its neighbours ([`RejectedFrames`]).

use super::config::RejectedFrames;
use crate::Result;
use crate::lie::Se3;
use crate::trajectory::Trajectory;

/// How a frame that is not a keyframe is posed.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Link {
    /// Not linked (a keyframe, or the candidate of a push that failed).
    None,
    /// Rejected by the motion probe.
    Probe,
    /// A culled keyframe: `cam_self_from_cam_anchor` relative to frame `anchor`.
    Relative(usize, Se3),
}

/// The timestamp and link of every frame pushed.
#[derive(Clone, Debug, Default)]
pub(super) struct FramePoses {
    timestamps: Vec<f64>,
    links: Vec<Link>,
}

impl FramePoses {
    /// Frames recorded.
    pub(super) fn len(&self) -> usize {
        self.timestamps.len()
    }

    /// The timestamp of the last frame.
    pub(super) fn last_timestamp(&self) -> Option<f64> {
        self.timestamps.last().copied()
    }

    /// Records a new frame, unlinked, and returns its number.
    pub(super) fn push(&mut self, timestamp: f64) -> usize {
        self.timestamps.push(timestamp);
        self.links.push(Link::None);
        self.timestamps.len() - 1
    }

    /// Frame `frame` was rejected by the motion probe.
    pub(super) fn reject(&mut self, frame: usize) {
        self.links[frame] = Link::Probe;
    }

    /// Frame `frame` (a culled keyframe) is posed as `cam_frame_from_cam_anchor` · frame `anchor`.
    pub(super) fn link(&mut self, frame: usize, anchor: usize, cam_frame_from_cam_anchor: Se3) {
        self.links[frame] = Link::Relative(anchor, cam_frame_from_cam_anchor);
    }

    /// The trajectory of every frame, given the live keyframes' frame numbers and poses (`cam_from_world`).
    pub(super) fn trajectory(
        &self,
        keyframe_frames: &[usize],
        keyframe_poses: &[Se3],
        rejected: RejectedFrames,
    ) -> Result<Trajectory> {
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
                // Rejected by the probe (placed below), or the candidate of a failed push: the last pose.
                _ => cam_from_world.last().copied().unwrap_or_else(Se3::identity),
            };
            cam_from_world.push(pose);
        }
        if rejected == RejectedFrames::Interpolate {
            // Frames with a pose of their own: live keyframes and culled ones.
            let posed: Vec<bool> = keyframe_of
                .iter()
                .zip(&self.links)
                .map(|(kf, link)| kf.is_some() || matches!(link, Link::Relative(..)))
                .collect();
            self.interpolate_rejected(&posed, &mut cam_from_world);
        }
        let poses = cam_from_world.iter().map(Se3::inverse).collect();
        Trajectory::new(self.timestamps.clone(), poses)
    }

    /// Places each run of probe-rejected frames on the geodesic between the frames around it, by timestamp.
    /// A run that no posed frame follows (the stream ended, or the next push failed) keeps the last pose.
    fn interpolate_rejected(&self, posed: &[bool], cam_from_world: &mut [Se3]) {
        let frames = cam_from_world.len();
        let mut f = 0;
        while f < frames {
            if self.links[f] != Link::Probe || f == 0 {
                f += 1;
                continue;
            }
            let start = f - 1;
            let mut end = f;
            while end < frames && self.links[end] == Link::Probe {
                end += 1;
            }
            if end < frames && posed[end] {
                let (a, b) = (cam_from_world[start], cam_from_world[end]);
                let step = (b * a.inverse()).log();
                let (ta, tb) = (self.timestamps[start], self.timestamps[end]);
                for (pose, &t) in cam_from_world[start + 1..end]
                    .iter_mut()
                    .zip(&self.timestamps[start + 1..end])
                {
                    *pose = Se3::exp(&(step * ((t - ta) / (tb - ta)))) * a;
                }
            }
            f = end;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    #[test]
    fn rejected_frames_are_interpolated_or_chained() {
        let mut poses = FramePoses::default();
        for t in 0..4 {
            poses.push(f64::from(t));
        }
        poses.reject(1);
        poses.reject(2);
        let far = Se3::exp(&Vector6::new(3.0, 0.0, 0.0, 0.0, 0.0, 0.0));
        let keyframes = [Se3::identity(), far];
        let inverse_x = |t: &Trajectory, f: usize| t.poses[f].inverse().translation.x;

        let chained = poses
            .trajectory(&[0, 3], &keyframes, RejectedFrames::Chain)
            .unwrap();
        assert_eq!(inverse_x(&chained, 1), 0.0);
        assert_eq!(inverse_x(&chained, 2), 0.0);

        let interpolated = poses
            .trajectory(&[0, 3], &keyframes, RejectedFrames::Interpolate)
            .unwrap();
        assert!((inverse_x(&interpolated, 1) - 1.0).abs() < 1e-12);
        assert!((inverse_x(&interpolated, 2) - 2.0).abs() < 1e-12);
        assert!((inverse_x(&interpolated, 3) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_culled_keyframe_follows_its_anchor() {
        let mut poses = FramePoses::default();
        for t in 0..3 {
            poses.push(f64::from(t));
        }
        let step = Se3::exp(&Vector6::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.0));
        poses.link(1, 0, step);
        let keyframes = [step, Se3::identity()];
        let trajectory = poses
            .trajectory(&[0, 2], &keyframes, RejectedFrames::Interpolate)
            .unwrap();
        let y = trajectory.poses[1].inverse().translation.y;
        assert!((y - 2.0).abs() < 1e-12);
    }
}
