"""Training clips from dvo360's renderer (``dvo360_rs.synth.render``): frames, inverse range and poses.

A ``ClipSource`` keeps a small pool of rendered sequences and cuts clips of consecutive (or strided) frames out
of them, replacing one sequence of the pool every ``refresh`` clips, so that a long run sees many scenes without
holding them all. Everything is drawn from one ``numpy`` generator seeded by the caller: the same seed gives
the same clips. Scenes, motions, exposure changes and blur are drawn per sequence; seeds of rendered sequences
start at ``TRAIN_SEED_BASE`` so that validation (seeds below 1000) never sees a training scene.

Two worlds (``world``): ``classic``, the room, street and forest scenes under the easy and the hard walk (what
the first models were trained on), and ``broad``: every scene family and motion regime of the renderer at 5-30
frames/s, with camera effects (noise, vignetting, a stitching seam, auto-exposure swings, JPEG). The holder at
the nadir is left out of training: it moves with the camera, so the ground truth of its pixels is not the
scene's.
"""

from dataclasses import dataclass

import numpy as np
import torch

SCENES = ("room", "street", "forest")
MOTIONS = ("easy", "hard")
BROAD_SCENES = ("room", "corridor", "hall", "street", "driving", "forest", "field", "random")
# Motion regimes of the broad world with their weights; fast ones (car, spin, hard) join by ``fast_share``.
SLOW_MOTIONS = ("easy", "handheld", "helmet", "stopgo", "drone")
FAST_MOTIONS = ("hard", "car", "spin")
WORLDS = ("classic", "broad")
TRAIN_SEED_BASE = 100_000
# How often a clip of the broad world gets each camera effect: `exposure` of the clips without auto-exposure,
# `static_start` of the stop-go and drone clips.
BROAD_EFFECTS = {
    "auto_exposure": 0.2,
    "exposure": 0.3,
    "blur": 0.2,
    "noise": 0.35,
    "vignetting": 0.3,
    "seam": 0.2,
    "jpeg": 0.3,
    "static_start": 0.3,
}


def broad_options(rng: np.random.Generator, fast_share: float = 0.4) -> dict:
    """Keyword arguments of ``dvo360_rs.synth.render`` for one sequence of the broad world: a scene, a motion
    (a fast one with probability ``fast_share``, the curriculum's knob), a frame rate and camera effects."""
    scene = BROAD_SCENES[int(rng.integers(len(BROAD_SCENES)))]
    fast = rng.random() < fast_share
    pool = FAST_MOTIONS if fast else SLOW_MOTIONS
    motion = pool[int(rng.integers(len(pool)))]
    fps = float(rng.choice([5.0, 10.0, 15.0, 30.0])) if motion == "car" else float(rng.choice([15.0, 30.0]))
    out = {"scene": scene, "motion": motion, "fps": fps}
    p = BROAD_EFFECTS
    if rng.random() < p["auto_exposure"]:
        out["auto_exposure"] = True
    elif rng.random() < p["exposure"]:
        out["exposure"] = True
    if rng.random() < p["blur"]:
        out["blur"] = True
    if rng.random() < p["noise"]:
        out["noise"] = float(rng.uniform(0.5, 4.0))
    if rng.random() < p["vignetting"]:
        out["vignetting"] = float(rng.uniform(0.1, 0.5))
    if rng.random() < p["seam"]:
        out["seam"] = True
    if rng.random() < p["jpeg"]:
        out["jpeg"] = int(rng.integers(50, 96))
    if motion in ("stopgo", "drone") and rng.random() < p["static_start"]:
        out["static_start"] = float(rng.uniform(0.3, 1.5))
    return out


@dataclass
class Clip:
    """One training clip.

    ``images`` ``(n, 3, H, W)`` float32, BGR, ``2 I/255 - 0.5`` (the runtime's normalisation);
    ``inverse_range`` ``(n, H, W)`` float32 (0 where nothing was hit), scaled by ``1/scale``;
    ``rotation`` ``(n, 3, 3)`` and ``translation`` ``(n, 3)``: world-to-camera poses relative to the first frame,
    translations multiplied by ``scale``; ``name``: where it came from.
    """

    images: torch.Tensor
    inverse_range: torch.Tensor
    rotation: torch.Tensor
    translation: torch.Tensor
    name: str


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions ``(..., 4)`` ``(x, y, z, w)`` (normalised first)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    m = [
        1 - 2 * (y * y + z * z),
        2 * (x * y - z * w),
        2 * (x * z + y * w),
        2 * (x * y + z * w),
        1 - 2 * (x * x + z * z),
        2 * (y * z - x * w),
        2 * (x * z - y * w),
        2 * (y * z + x * w),
        1 - 2 * (x * x + y * y),
    ]
    return np.stack(m, axis=-1).reshape(q.shape[:-1] + (3, 3))


def world_to_camera(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``(R, t)`` of TUM-layout world-from-camera poses ``(n, 7)`` ``(t, q_xyzw)``."""
    r_wc = quaternion_matrix(poses[:, 3:])
    r_cw = np.swapaxes(r_wc, 1, 2)
    return r_cw, -(r_cw @ poses[:, :3, None])[..., 0]


def make_clip(frames: np.ndarray, inverse_range: np.ndarray, poses: np.ndarray, name: str) -> Clip:
    """A clip from rendered arrays: RGB ``(n, H, W, 3)`` uint8, ``(n, H, W)`` inverse range, ``(n, 7)`` poses.

    Poses become relative to the first frame; the scale is normalised as in the reference recipe:
    ``s = 0.7 * quantile_0.98(inverse range)`` over hit pixels, inverse range ``/ s``, translation ``* s``.
    """
    hit = inverse_range[inverse_range > 0]
    scale = 0.7 * float(np.quantile(hit, 0.98)) if hit.size else 1.0
    scale = scale if scale > 0 else 1.0
    rotation, translation = world_to_camera(poses.astype(np.float64))
    r0, t0 = rotation[0], translation[0]
    # T_i T_0^-1: (R_i R_0^T, t_i - R_i R_0^T t_0)
    rel_r = rotation @ r0.T
    rel_t = translation - (rel_r @ t0[:, None])[..., 0]
    images = frames[..., ::-1].astype(np.float32) * (2.0 / 255.0) - 0.5
    return Clip(
        images=torch.from_numpy(np.ascontiguousarray(images.transpose(0, 3, 1, 2))),
        inverse_range=torch.from_numpy((inverse_range / scale).astype(np.float32)),
        rotation=torch.from_numpy(rel_r.astype(np.float32)),
        translation=torch.from_numpy((rel_t * scale).astype(np.float32)),
        name=name,
    )


class ClipSource:
    """Clips of ``frames`` frames (frame step 1 to ``max_stride``) from a refreshed pool of rendered sequences."""

    def __init__(
        self,
        seed: int,
        frames: int,
        size: tuple[int, int],
        pool: int = 4,
        sequence_frames: int = 64,
        refresh: int = 8,
        max_stride: int = 2,
        scenes: tuple[str, ...] = SCENES,
        world: str = "classic",
        fast_share: float = 0.4,
    ):
        if world not in WORLDS:
            raise ValueError(f"world {world!r}: expected one of {', '.join(WORLDS)}")
        import dvo360_rs.synth  # the bindings are built into the project's environment by its set-up

        self._render = dvo360_rs.synth.render
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.frames = frames
        self.size = size
        self.sequence_frames = max(sequence_frames, frames * max_stride)
        self.refresh = refresh
        self.max_stride = max_stride
        self.scenes = scenes
        self.world = world
        self.fast_share = fast_share
        self.rendered = 0
        self.served = 0
        self.pool = [self._new_sequence() for _ in range(pool)]

    def _new_sequence(self):
        if self.world == "broad":
            return self._new_broad_sequence()
        scene = self.scenes[int(self.rng.integers(len(self.scenes)))]
        motion = MOTIONS[int(self.rng.random() < 0.35)]
        exposure = bool(self.rng.random() < 0.3)
        blur = bool(self.rng.random() < 0.2)
        seed = TRAIN_SEED_BASE + self.seed * 10_000 + self.rendered
        self.rendered += 1
        seq = self._render(
            frames=self.sequence_frames,
            scene=scene,
            motion=motion,
            size=self.size,
            seed=seed,
            exposure=exposure,
            blur=blur,
        )
        name = f"{scene}/{motion}/seed{seed}{'/exposure' if exposure else ''}{'/blur' if blur else ''}"
        return name, seq.frames, seq.inverse_range, seq.poses

    def _new_broad_sequence(self):
        options = broad_options(self.rng, self.fast_share)
        seed = TRAIN_SEED_BASE + self.seed * 10_000 + self.rendered
        self.rendered += 1
        seq = self._render(frames=self.sequence_frames, size=self.size, seed=seed, **options)
        extras = "".join(
            f"/{k}" if v is True else f"/{k}{v:g}" for k, v in options.items() if k not in ("scene", "motion", "fps")
        )
        name = f"{options['scene']}/{options['motion']}@{options['fps']:g}/seed{seed}{extras}"
        return name, seq.frames, seq.inverse_range, seq.poses

    def next(self) -> Clip:
        """The next clip; every ``refresh`` clips one pool sequence is replaced by a newly rendered one."""
        if self.served and self.served % self.refresh == 0:
            self.pool[int(self.rng.integers(len(self.pool)))] = self._new_sequence()
        self.served += 1
        name, frames, inverse_range, poses = self.pool[int(self.rng.integers(len(self.pool)))]
        stride = int(self.rng.integers(1, self.max_stride + 1))
        span = (self.frames - 1) * stride + 1
        start = int(self.rng.integers(0, len(frames) - span + 1))
        idx = np.arange(start, start + span, stride)
        return make_clip(frames[idx], inverse_range[idx], poses[idx], f"{name}/from{start}/step{stride}")
