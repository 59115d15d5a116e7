"""`dvo360 eval` agrees with evo.

Seeded smooth ground-truth trajectories, and ground truth rendered by `dvo360 synth`, with perturbed, scaled
and rotated estimates (with dropped frames and timestamp jitter) are written as TUM files; `dvo360 eval --json`
must match what evo's Python API computes for `evo_ape tum GT EST -as` and `evo_rpe tum GT EST -as --delta N
--delta_unit f` (with `-r trans_part` and `-r angle_deg`), and their SE(3) (`-a`) and unaligned variants, to 1e-6
relative.
"""

import copy
import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from evo.core import metrics, sync
from evo.main_ape import ape
from evo.main_rpe import rpe
from evo.tools import file_interface
from scipy.spatial.transform import Rotation

RTOL = 1e-6
STATS = ("rmse", "mean", "median", "std", "min", "max")
FRAME_DT = 0.05


@dataclass
class Poses:
    timestamps: np.ndarray  # (n,)
    positions: np.ndarray  # (n, 3)
    rotations: Rotation  # n rotations, world_from_cam


def smooth_ground_truth(rng: np.random.Generator, n: int) -> Poses:
    """A few random low-frequency sinusoids per axis for the position and the rotation vector."""
    s = np.arange(n) * FRAME_DT

    def waves(amplitude: float) -> np.ndarray:
        out = np.zeros((n, 3))
        for _ in range(3):
            a = rng.uniform(-amplitude, amplitude, 3)
            w = rng.uniform(0.05, 0.4, 3)
            phase = rng.uniform(0, 2 * np.pi, 3)
            out += a * np.sin(np.outer(s, w) + phase)
        return out

    positions = waves(4.0) + np.outer(s, rng.uniform(-0.5, 0.5, 3))
    rotations = Rotation.from_rotvec(waves(0.8))
    return Poses(1_305_031_102.0 + s, positions, rotations)


def perturbed_estimate(
    rng: np.random.Generator,
    gt: Poses,
    *,
    scale: float,
    drop: float,
    jitter: float,
    gap: int = 15,
) -> Poses:
    """gt mapped by a random similarity, with position noise, a slow rotation drift, dropped frames, a gap of
    `gap` frames and timestamp jitter."""
    n = len(gt.timestamps)
    rotation = Rotation.from_rotvec(rng.normal(size=3) * 0.8)
    translation = rng.uniform(-5, 5, 3)
    noisy_positions = gt.positions + rng.normal(scale=0.02, size=(n, 3))
    drift = Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.004, size=(n, 3)), axis=0))
    positions = scale * rotation.apply(noisy_positions) + translation
    rotations = rotation * gt.rotations * drift
    keep = rng.uniform(size=n) >= drop
    keep[n // 3 : n // 3 + gap] = False
    timestamps = gt.timestamps + rng.uniform(-jitter, jitter, n)
    return Poses(timestamps[keep], positions[keep], rotations[keep])


def write_tum(path: Path, poses: Poses) -> Path:
    quats = poses.rotations.as_quat()  # x y z w
    rows = np.column_stack([poses.timestamps, poses.positions, quats])
    np.savetxt(path, rows, fmt="%.17g", header="timestamp tx ty tz qx qy qz qw")
    return path


def write_euroc(path: Path, poses: Poses) -> Path:
    quats = poses.rotations.as_quat(scalar_first=True)
    with path.open("w") as f:
        f.write("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n")
        for t, p, q in zip(poses.timestamps, poses.positions, quats):
            values = ",".join(f"{v:.17g}" for v in (*p, *q))
            f.write(f"{round(t * 1e9)},{values}\n")
    return path


def dvo360_eval(binary: Path, gt: Path, est: Path, align: str, delta: int, tmp_path: Path) -> dict:
    out = tmp_path / f"eval-{align}-{delta}.json"
    args = [str(binary), "eval", str(gt), str(est), "--align", align, "--delta", str(delta), "--json", str(out)]
    proc = subprocess.run(args, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "ATE [m]" in proc.stdout
    return json.loads(out.read_text())


def evo_eval(gt: Path, est: Path, align: str, delta: int) -> dict:
    read = file_interface.read_euroc_csv_trajectory if gt.suffix == ".csv" else file_interface.read_tum_trajectory_file
    ref = read(str(gt))
    est_traj = file_interface.read_tum_trajectory_file(str(est))
    ref, est_traj = sync.associate_trajectories(ref, est_traj, max_diff=0.01)
    flags = {"align": align != "none", "correct_scale": align == "sim3"}

    def run_rpe(relation):
        return rpe(
            copy.deepcopy(ref),
            copy.deepcopy(est_traj),
            relation,
            delta=delta,
            delta_unit=metrics.Unit.frames,
            **flags,
        )

    ape_result = ape(copy.deepcopy(ref), copy.deepcopy(est_traj), metrics.PoseRelation.translation_part, **flags)
    rpe_translation = run_rpe(metrics.PoseRelation.translation_part)
    return {
        "matched": ref.num_poses,
        "ate": ape_result.stats,
        "rpe_translation": rpe_translation.stats,
        "rpe_rotation_deg": run_rpe(metrics.PoseRelation.rotation_angle_deg).stats,
        "rpe_pairs": len(rpe_translation.np_arrays["error_array"]),
    }


def assert_agrees(ours: dict, evo: dict):
    assert ours["matched"] == evo["matched"]
    compared = {
        "ate": ours["ate"],
        "rpe_translation": ours["rpe"]["translation"],
        "rpe_rotation_deg": ours["rpe"]["rotation_deg"],
    }
    assert ours["rpe"]["translation"]["count"] == evo["rpe_pairs"]
    for metric, stats in compared.items():
        for key in STATS:
            assert stats[key] == pytest.approx(evo[metric][key], rel=RTOL, abs=0.0), (metric, key)


@pytest.fixture(scope="module")
def sparse_estimate(tmp_path_factory) -> tuple[Path, Path, int]:
    """300 ground-truth poses; the estimate at scale 0.37 misses ~10% of them plus a gap, jittered by 4 ms."""
    rng = np.random.default_rng(1234)
    gt = smooth_ground_truth(rng, 300)
    est = perturbed_estimate(rng, gt, scale=0.37, drop=0.1, jitter=0.004)
    d = tmp_path_factory.mktemp("sparse")
    return write_tum(d / "gt.txt", gt), write_tum(d / "est.txt", est), len(gt.timestamps)


@pytest.fixture(scope="module")
def dense_estimate(tmp_path_factory) -> tuple[Path, Path, int]:
    """The estimate has more poses than the ground truth, which then drives the association."""
    rng = np.random.default_rng(99)
    full = smooth_ground_truth(rng, 400)
    est = perturbed_estimate(rng, full, scale=2.5, drop=0.0, jitter=0.003, gap=0)
    keep = rng.uniform(size=400) >= 0.2
    gt = Poses(full.timestamps[keep], full.positions[keep], full.rotations[keep])
    d = tmp_path_factory.mktemp("dense")
    return write_tum(d / "gt.txt", gt), write_tum(d / "est.txt", est), int(keep.sum())


@pytest.mark.parametrize("align", ["sim3", "se3", "none"])
@pytest.mark.parametrize("delta", [1, 5, 20])
def test_sparse_estimate_matches_evo(dvo360_bin, sparse_estimate, tmp_path, align, delta):
    gt, est, gt_poses = sparse_estimate
    ours = dvo360_eval(dvo360_bin, gt, est, align, delta, tmp_path)
    assert_agrees(ours, evo_eval(gt, est, align, delta))
    assert ours["alignment"] == align
    assert ours["coverage"] == pytest.approx(ours["matched"] / gt_poses, rel=1e-15)
    assert 0.7 < ours["coverage"] < 0.95
    if align == "sim3":
        assert ours["transform"]["scale"] == pytest.approx(1 / 0.37, rel=0.01)
    else:
        assert ours["transform"]["scale"] == 1.0


@pytest.mark.parametrize("align", ["sim3", "se3"])
@pytest.mark.parametrize("delta", [1, 7])
def test_dense_estimate_matches_evo(dvo360_bin, dense_estimate, tmp_path, align, delta):
    gt, est, gt_poses = dense_estimate
    ours = dvo360_eval(dvo360_bin, gt, est, align, delta, tmp_path)
    assert_agrees(ours, evo_eval(gt, est, align, delta))
    assert ours["matched"] == gt_poses, "every ground-truth pose finds an estimate"
    assert ours["coverage"] == 1.0


def test_euroc_ground_truth_matches_evo(dvo360_bin, tmp_path):
    rng = np.random.default_rng(7)
    gt = smooth_ground_truth(rng, 250)
    est = perturbed_estimate(rng, gt, scale=0.8, drop=0.05, jitter=0.004)
    gt_path = write_euroc(tmp_path / "data.csv", gt)
    est_path = write_tum(tmp_path / "est.txt", est)
    ours = dvo360_eval(dvo360_bin, gt_path, est_path, "sim3", 3, tmp_path)
    assert_agrees(ours, evo_eval(gt_path, est_path, "sim3", 3))


def read_tum(path: Path) -> Poses:
    rows = np.loadtxt(path, comments="#", ndmin=2)
    return Poses(rows[:, 0], rows[:, 1:4], Rotation.from_quat(rows[:, 4:8]))


@pytest.mark.parametrize("motion", ["easy", "hard"])
def test_rendered_sequence_matches_evo(dvo360_bin, tmp_path, motion):
    """Ground truth from `dvo360 synth` (easy and hard motions), estimates perturbed and scaled from it."""
    seq = tmp_path / "seq"
    proc = subprocess.run(
        [str(dvo360_bin), "synth", str(seq), "--size", "128x64", "--frames", "40", "--motion", motion, "--seed", "4"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    gt = read_tum(seq / "groundtruth.tum")
    rng = np.random.default_rng(17)
    est = perturbed_estimate(rng, gt, scale=3.1, drop=0.1, jitter=0.002, gap=4)
    est_path = write_tum(tmp_path / "est.txt", est)
    gt_path = seq / "groundtruth.tum"
    for align, delta in [("sim3", 1), ("se3", 1), ("sim3", 5)]:
        ours = dvo360_eval(dvo360_bin, gt_path, est_path, align, delta, tmp_path)
        assert_agrees(ours, evo_eval(gt_path, est_path, align, delta))
