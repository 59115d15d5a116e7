#!/usr/bin/env python3
"""Loop closure's numbers: the README's loop table and its check for false loops.

`walks` (the default) renders the rendered `loop` walks of the README's table (256x128), tracks each with and
without loop closure (`--no-loops`) and prints one markdown row per walk: path length, ATE of both runs, their
ratio, loops closed of those verified, and the loop step's time per frame with its share of the wall time.
`revisit-free` tracks sequences that never pass a place twice (every scene family and motion regime of the broad
validation set at 300 frames, seeds 301 on, and four `easy` walks) and prints, for each, the loops closed (there
should be none) and the candidates verified.

Usage: .venv/bin/python scripts/loop-table.py [walks|revisit-free] [--model models/das128] [--config fast]
           [--set KEY=VALUE ...] [--work DIR] [--only NAME]
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# (scene, frames, frames per second, seed) of the README's loop table.
WALKS = [
    ("room", 300, 10, 7),
    ("room", 200, 10, 7),
    ("room", 200, 10, 11),
    ("room", 200, 10, 12),
    ("room", 360, 15, 7),
    ("hall", 650, 10, 7),
    ("corridor", 650, 10, 5),
    ("corridor", 550, 10, 7),
]
# Walks that never pass a place twice: out along one side and back along the other, 4-5 m apart.
EASY_WALKS = [("corridor", 5), ("field", 5), ("hall", 5), ("random", 5)]


def render(binary: Path, out: Path, scene: str, motion: str, frames: int, fps: int, seed: int, extra=()) -> None:
    if (out / "groundtruth.tum").is_file():
        return
    command = [binary, "synth", out, "--scene", scene, "--motion", motion, "--frames", str(frames)]
    command += ["--fps", str(fps), "--seed", str(seed), "--size", "256x128", *extra]
    subprocess.run([str(c) for c in command], check=True, capture_output=True)


def track(binary: Path, seq: Path, fps: int, args, label: str, extra=()) -> dict:
    stats = seq / f"{label}.json"
    command = [binary, "track", seq / "frames", "--fps", str(fps), "--config", args.config, "--ba", "cpu"]
    command += ["--quiet", "--model", args.model, "--gt", seq / "groundtruth.tum", "--out", seq / f"{label}.tum"]
    command += ["--stats", stats, *extra]
    for setting in args.set:
        command += ["--set", setting]
    subprocess.run([str(c) for c in command], check=True, capture_output=True)
    return json.loads(stats.read_text())


def ate(stats: dict) -> float:
    return stats["evaluation"]["ate"]["rmse"]


def path(seq: Path) -> float:
    from export.train.validate import path_length

    return path_length(np.loadtxt(seq / "groundtruth.tum", ndmin=2))


def loop_counts(stats: dict) -> tuple[int, int]:
    """(closed, verified): candidates accepted, and those that reached the registration."""
    candidates = stats["loops"]["candidates"]
    verified = [c for c in candidates if c.get("confidence") is not None]
    return stats["loops"]["closed"], len(verified)


def walks(binary: Path, args) -> None:
    print(
        "| walk (`dvo360 synth --motion loop`) | path | ATE with `--no-loops` | ATE with loop closure | ratio | "
        "loops closed of verified | loop time per frame (share) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for scene, frames, fps, seed in WALKS:
        name = f"{scene}-{frames}-{fps}-{seed}"
        if args.only and args.only != name:
            continue
        seq = args.work / name
        render(binary, seq, scene, "loop", frames, fps, seed)
        odometry = track(binary, seq, fps, args, "odometry", ["--no-loops"])
        closed = track(binary, seq, fps, args, "closed")
        length = path(seq)
        before, after = ate(odometry), ate(closed)
        count, verified = loop_counts(closed)
        loops_ms = closed["timing_ms"]["loops"]
        per_frame = loops_ms / closed["frames"]
        share = 100 * loops_ms / (1000 * closed["wall_s"])
        print(
            f"| {scene}, {frames} frames at {fps} frames/s, seed {seed} | {length:.1f} m | "
            f"{before:.3f} m ({100 * before / length:.2f} %) | {after:.3f} m ({100 * after / length:.2f} %) | "
            f"{after / before:.2f} | {count} of {verified} | {per_frame:.1f} ms ({share:.1f} %) |",
            flush=True,
        )


def revisit_free(binary: Path, args) -> None:
    from export.train.validate import BROAD

    sequences = [(scene, motion, fps, extra, 301 + i) for i, (scene, motion, fps, extra) in enumerate(BROAD)]
    sequences += [(scene, "easy", 10, [], seed) for scene, seed in EASY_WALKS]
    print("| sequence | path | ATE | loops closed | candidates verified |")
    print("|---|---:|---:|---:|---:|")
    for scene, motion, fps, extra, seed in sequences:
        name = f"{scene}-{motion}-{fps}-{seed}" + ("-camera" if "--camera-effects" in extra else "")
        if args.only and args.only != name:
            continue
        seq = args.work / name
        render(binary, seq, scene, motion, 300, fps, seed, extra)
        stats = track(binary, seq, fps, args, "closed")
        count, verified = loop_counts(stats)
        print(f"| {name} | {path(seq):.1f} m | {ate(stats):.3f} m | {count} | {verified} |", flush=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("table", nargs="?", choices=("walks", "revisit-free"), default="walks")
    p.add_argument("--model", type=Path, default=ROOT / "models" / "das128")
    p.add_argument("--config", default="fast")
    p.add_argument("--set", action="append", default=[], help="a tracker setting, KEY=VALUE (repeatable)")
    p.add_argument("--work", type=Path, default=Path("/tmp/dvo360-loop-table"))
    p.add_argument("--only", help="one sequence, by the name of its folder under --work")
    args = p.parse_args()
    binary = ROOT / "target" / "release" / "dvo360"
    if not binary.is_file():
        subprocess.run(["cargo", "build", "--release", "-p", "dvo360-cli"], cwd=ROOT, check=True)
    args.work.mkdir(parents=True, exist_ok=True)
    (walks if args.table == "walks" else revisit_free)(binary, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
