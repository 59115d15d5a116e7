"""The bundle-adjustment parity fixture: a seeded problem and this module's solution of it, as text.

``python -m export.train.ba_fixture`` writes ``tests/data/ba_parity/{seam_aware,reference}.txt``. The Rust test
``crates/dvo360-core/tests/ba_torch_parity.rs`` runs the runtime's bundle adjustment on the same inputs and
compares with the expected state written here; ``tests/python/test_train.py`` checks that this module still
reproduces the committed files.

Format (whitespace separated, ``#`` comments): ``intrinsics fx fy cx cy``, ``window t0 t1 iterations``,
``mode seam_aware|reference``, ``poses N`` then N lines ``tx ty tz qx qy qz qw`` (world-to-camera),
``patches K`` then ``x y inverse_range``, ``edges E`` then ``source target patch target_x target_y weight_x
weight_y``, ``expected_poses N`` then ``r00 r01 r02 r10 r11 r12 r20 r21 r22 tx ty tz``, ``expected_patches K``
then ``inverse_range``.
"""

import argparse
import math
from pathlib import Path

import numpy as np
import torch

from . import geometry
from .ba import BaSettings, bundle_adjust
from .data import quaternion_matrix as quaternion_to_matrix
from .geometry import Intrinsics

FIXTURE_DIR = Path(__file__).resolve().parents[2] / "tests" / "data" / "ba_parity"
MODES = {"seam_aware": True, "reference": False}


def problem(seed: int = 5, height: int = 80, width: int = 160):
    """A seeded problem: 6 poses along a short curved walk, 60 patches, edges to every frame within 3 (self-edges
    included), targets = true reprojections plus noise, a few outliers, patches on both sides of the seam."""
    rng = np.random.default_rng(seed)
    k = Intrinsics.equirect(height, width)
    poses = 6
    quats = []
    trans = []
    for n in range(poses):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = 0.04 * n + 0.01 * rng.normal()
        q = np.concatenate([axis * math.sin(angle / 2), [math.cos(angle / 2)]])
        quats.append(q)
        trans.append([0.15 * n + 0.02 * rng.normal(), 0.02 * rng.normal(), 0.05 * n])
    quats = np.array(quats)
    trans = np.array(trans)
    count = 60
    source = rng.integers(0, poses, size=count)
    xs = rng.uniform(1, width - 2, size=count)
    xs[:8] = rng.choice([0.3, 0.8, width - 1.2, width - 0.6], size=8)  # next to the seam
    ys = rng.uniform(2, height - 3, size=count)
    true_d = rng.uniform(0.25, 1.5, size=count)
    edges = [(s, t, m) for m, s in enumerate(source) for t in range(poses) if abs(int(t) - int(s)) <= 3]
    ii = torch.tensor([e[0] for e in edges])
    jj = torch.tensor([e[1] for e in edges])
    kk = torch.tensor([e[2] for e in edges])
    rot = torch.tensor(quaternion_to_matrix(quats))
    tra = torch.tensor(trans)
    centres = torch.tensor(np.stack([xs, ys], axis=-1))
    pixels = geometry.reproject(rot, tra, centres[kk][:, None, :], torch.tensor(true_d)[kk][:, None], ii, jj, k)[:, 0]
    target = pixels.numpy() + rng.normal(scale=0.3, size=pixels.shape)
    target[::17] += rng.uniform(-6, 6, size=target[::17].shape)  # outliers, some beyond the residual limit
    target[:, 0] = np.mod(target[:, 0], width)
    weight = rng.uniform(0.05, 1.0, size=target.shape)
    weight[::11] = 0.0
    # The state to refine: perturbed poses (pose 0 exact and fixed) and inverse ranges.
    start_quats = quats.copy()
    start_trans = trans + np.vstack([np.zeros(3), rng.normal(scale=0.03, size=(poses - 1, 3))])
    start_d = true_d * rng.uniform(0.7, 1.3, size=count)
    return {
        "intrinsics": k,
        "quats": start_quats,
        "trans": start_trans,
        "centres": np.stack([xs, ys], axis=-1),
        "inverse_range": start_d,
        "edges": np.array(edges),
        "target": target,
        "weight": weight,
        "window": (1, poses),
    }


def solve(p: dict, seam_aware: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """This module's bundle adjustment of problem ``p`` in float64: rotations, translations, inverse ranges."""
    settings = BaSettings(seam_aware=seam_aware)
    edges = torch.tensor(p["edges"])
    rot, tra, d = bundle_adjust(
        torch.tensor(quaternion_to_matrix(p["quats"])),
        torch.tensor(p["trans"]),
        torch.tensor(p["centres"]),
        torch.tensor(p["inverse_range"]),
        edges[:, 0],
        edges[:, 1],
        edges[:, 2],
        torch.tensor(p["target"]),
        torch.tensor(p["weight"]),
        p["window"][0],
        p["window"][1],
        p["intrinsics"],
        settings,
    )
    return rot.numpy(), tra.numpy(), d.numpy()


def render(p: dict, mode: str) -> str:
    """The fixture text of problem ``p`` solved in ``mode``."""
    rot, tra, d = solve(p, MODES[mode])
    k = p["intrinsics"]
    f = lambda v: repr(float(v))  # noqa: E731 - shortest round-trip float text
    lines = [
        "# dvo360 bundle-adjustment parity fixture, written by python -m export.train.ba_fixture",
        "intrinsics " + " ".join(f(v) for v in k),
        f"window {p['window'][0]} {p['window'][1]} {BaSettings().iterations}",
        f"mode {mode}",
        f"poses {len(p['quats'])}",
    ]
    lines += [" ".join(f(v) for v in np.concatenate([t, q])) for t, q in zip(p["trans"], p["quats"])]
    lines.append(f"patches {len(p['centres'])}")
    lines += [" ".join(f(v) for v in (c[0], c[1], dd)) for c, dd in zip(p["centres"], p["inverse_range"])]
    lines.append(f"edges {len(p['edges'])}")
    lines += [
        " ".join([str(int(v)) for v in e] + [f(v) for v in np.concatenate([t, w])])
        for e, t, w in zip(p["edges"], p["target"], p["weight"])
    ]
    lines.append(f"expected_poses {len(rot)}")
    lines += [" ".join(f(v) for v in np.concatenate([r.reshape(-1), t])) for r, t in zip(rot, tra)]
    lines.append(f"expected_patches {len(d)}")
    lines += [f(v) for v in d]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m export.train.ba_fixture", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=FIXTURE_DIR, help="folder for the fixture files")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    p = problem()
    for mode in MODES:
        (args.out / f"{mode}.txt").write_text(render(p, mode))
        print(f"wrote {args.out / f'{mode}.txt'}")


if __name__ == "__main__":
    main()
