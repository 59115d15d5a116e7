#!/usr/bin/env python3
"""Tracking through faults, per seed: the table of benches/README.md ("Faults, per seed").

For each seed, renders the 64-frame room walk of the robustness tests (512x256) clean and with each fault of
those tests (`dvo360 synth --fault`), tracks every sequence with one model and configuration (`--ba cpu`), and
prints one markdown row per fault: for each seed, the ATE outside the fault (Sim(3), the faulted frames left
out) over the clean run's ATE over the same frames. A run that ends in several segments that were not joined
is marked with its exit status, and its ratio is its worst segment's (each aligned on its own, against the
clean run over the same frames). A last column says, per fault, how many seeds
keep the robustness tests' bound (1.5 times the clean run's ATE plus 2 mm; in every segment).

Usage: .venv/bin/python scripts/fault-table.py [--model models/das128] [--config default] [--seeds 21-26]
           [--work DIR] [--fault KIND:START:FRAMES ...] [--reuse]
           [--binary target/release/dvo360] [--tag TEXT]
"""

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BINARY = ROOT / "target" / "release" / "dvo360"

# The faults of crates/dvo360-cli/tests/robust.rs, as `dvo360 synth --fault` takes them.
FAULTS = [
    "black:22:15",
    "saturated:30:8",
    "drop:30:6",
    "frozen:30:6",
    "noise:30:3",
    "spin:30:3",
    "cover:24:16",
]
# The tests' bound: the ATE outside the fault at most 1.5 times the clean run's plus 2 mm (metres).
BOUND, ALLOWANCE = 1.5, 0.002


def render(binary: Path, out: Path, seed: int, fault: str | None) -> None:
    if (out / "groundtruth.tum").is_file():
        return
    command = [binary, "synth", out, "--scene", "room", "--frames", "64", "--seed", str(seed), "--size", "512x256"]
    if fault:
        command += ["--fault", fault]
    subprocess.run([str(c) for c in command], check=True, capture_output=True)


def track(binary: Path, seq: Path, args) -> tuple[np.ndarray, int, list]:
    """The estimated positions, one row per written frame, the exit status and the segments (`--stats`)."""
    label = f"{Path(args.model).name}-{args.config}{args.tag}"
    out, status, stats = seq / f"{label}.tum", seq / f"{label}.exit", seq / f"{label}.json"

    def result():
        segments = json.loads(stats.read_text())["segments"]
        return np.loadtxt(out, ndmin=2)[:, 1:4], int(status.read_text()), segments

    if args.reuse and out.is_file() and status.is_file() and stats.is_file():
        return result()
    command = [binary, "track", seq / "frames", "--config", args.config, "--ba", "cpu", "--quiet"]
    command += ["--model", args.model, "--out", out, "--stats", stats]
    done = subprocess.run([str(c) for c in command], capture_output=True)
    if not out.is_file():
        raise SystemExit(f"{seq}: no trajectory (exit {done.returncode}): {done.stderr.decode()[-2000:]}")
    status.write_text(str(done.returncode))
    return result()


def ate(truth: np.ndarray, estimate: np.ndarray) -> float:
    """ATE rmse after the Sim(3) alignment (Umeyama) of `estimate` onto `truth`, row for row."""
    mt, me = truth.mean(0), estimate.mean(0)
    t, e = truth - mt, estimate - me
    u, d, vt = np.linalg.svd(t.T @ e / len(t))
    w = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        w[2, 2] = -1
    rotation = u @ w @ vt
    scale = np.trace(np.diag(d) @ w) / e.var(0).sum()
    aligned = scale * estimate @ rotation.T + (mt - scale * rotation @ me)
    return float(np.sqrt(((aligned - truth) ** 2).sum(1).mean()))


def ratio(binary: Path, work: Path, seed: int, fault: str, clean: tuple, args) -> tuple[float, bool, int]:
    clean_truth, clean_estimate = clean
    seq = work / f"{seed}-{fault.replace(':', '-')}"
    render(binary, seq, seed, fault)
    truth = np.loadtxt(seq / "groundtruth.tum", ndmin=2)
    faulted = json.loads((seq / "faults.json").read_text())["faulted_frames"]
    estimate, code, segments = track(binary, seq, args)
    # Frames are compared by number (an image folder is timed by --fps), the clean run over the same frames.
    # A trajectory of segments not joined: each segment on its own, the worst of them (the bound applies to
    # each); segments of fewer than three frames outside the fault are left out.
    clean_rows = {round(t, 6): i for i, t in enumerate(clean_truth[:, 0])}
    spans = [(0, len(truth))] if len(segments) < 2 else [(s["first_frame"], s["end_frame"]) for s in segments]
    worst, within = 0.0, True
    for first, end in spans:
        keep = [i for i in range(first, end) if i not in faulted]
        if len(keep) < 3:
            continue
        clean_keep = [clean_rows[round(truth[i, 0], 6)] for i in keep]
        faulted_ate = ate(truth[keep, 1:4], estimate[keep])
        clean_ate = ate(clean_truth[clean_keep, 1:4], clean_estimate[clean_keep])
        worst = max(worst, faulted_ate / clean_ate)
        within &= faulted_ate <= BOUND * clean_ate + ALLOWANCE
    return worst, within, code


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", default=str(ROOT / "models" / "das128"))
    p.add_argument("--config", default="default")
    p.add_argument("--seeds", default="21-26", help="FIRST-LAST")
    p.add_argument("--work", type=Path, default=Path("/tmp/dvo360-fault-table"))
    p.add_argument("--fault", action="append", help="a fault (repeatable); the tests' seven by default")
    p.add_argument("--binary", type=Path, default=DEFAULT_BINARY, help="the dvo360 to run (built when missing)")
    p.add_argument("--tag", default="", help="appended to the names of the outputs (to compare builds in one --work)")
    p.add_argument("--reuse", action="store_true", help="keep the trajectories a run before left in --work")
    args = p.parse_args()
    first, last = (int(s) for s in args.seeds.split("-"))
    seeds = list(range(first, last + 1))
    binary = args.binary
    if binary == DEFAULT_BINARY and not binary.is_file():
        subprocess.run(["cargo", "build", "--release", "-p", "dvo360-cli"], cwd=ROOT, check=True)
    args.work.mkdir(parents=True, exist_ok=True)
    cleans = {}
    for seed in seeds:
        seq = args.work / f"{seed}-clean"
        render(binary, seq, seed, None)
        cleans[seed] = (np.loadtxt(seq / "groundtruth.tum", ndmin=2), track(binary, seq, args)[0])
    header = " | ".join(f"seed {s}" for s in seeds)
    print(f"| fault ({Path(args.model).name} `{args.config}`{args.tag}) | {header} | within |")
    print("|---|" + "---:|" * (len(seeds) + 1))
    for fault in args.fault or FAULTS:
        cells, within = [], 0
        for seed in seeds:
            value, kept, code = ratio(binary, args.work, seed, fault, cleans[seed], args)
            within += kept
            cells.append(f"{value:.2f}" + (f" (exit {code})" if code else ""))
        print(f"| `{fault}` | " + " | ".join(cells) + f" | {within} of {len(seeds)} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
