#!/usr/bin/env python3
"""Items per hour of a batch: ITEMS rendered walks (scenes in turn, seeds 61 on), tracked by `dvo360 batch
--jobs 1`, `dvo360 batch --jobs 2`, and `dvo360_rs.batch` on a local Ray instance with CPUS CPUs (one CPU per
task), each from an empty output folder, RUNS times. Prints a markdown table of the medians.

Usage: .venv/bin/python scripts/bench-batch.py [--items 8] [--frames 48] [--size 512x256] [--runs 3]
           [--model models/classic] [--config fast] [--cpus 2]
"""

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENES = ["room", "street", "forest", "corridor", "driving", "field", "hall", "random"]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--items", type=int, default=8)
    p.add_argument("--frames", type=int, default=48)
    p.add_argument("--size", default="512x256")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--model", default=str(ROOT / "models" / "classic"))
    p.add_argument("--config", default="fast")
    p.add_argument("--cpus", type=int, default=2)
    args = p.parse_args()
    binary = ROOT / "target" / "release" / "dvo360"
    if not binary.is_file():
        subprocess.run(["cargo", "build", "--release", "-p", "dvo360-cli"], cwd=ROOT, check=True)
    work = Path(tempfile.mkdtemp(prefix="dvo360-bench-batch-"))
    inputs = work / "inputs"
    for i in range(args.items):
        command = [binary, "synth", inputs / f"walk{i}", "--scene", SCENES[i % len(SCENES)]]
        command += ["--frames", str(args.frames), "--size", args.size, "--seed", str(61 + i)]
        subprocess.run(command, check=True, capture_output=True)
    width, height = (int(v) for v in args.size.split("x"))
    common = ["--model", args.model, "--config", args.config, "--ba", "cpu", "--max-size", args.size, "--quiet"]

    def cli(jobs: int) -> float:
        out = work / "out"
        shutil.rmtree(out, ignore_errors=True)
        started = time.perf_counter()
        subprocess.run([binary, "batch", inputs, "--out", out, "--jobs", str(jobs), *common], check=True)
        return time.perf_counter() - started

    def on_ray() -> float:
        import ray

        from dvo360_rs import batch

        out = work / "out"
        shutil.rmtree(out, ignore_errors=True)
        started = time.perf_counter()
        summary = batch.run(
            inputs,
            out,
            use_ray=True,
            num_cpus=1,
            model=args.model,
            config=args.config,
            ba="cpu",
            max_size=(width, height),
        )
        seconds = time.perf_counter() - started
        assert summary["counts"]["completed"] == args.items, summary["counts"]
        assert ray.is_initialized()
        return seconds

    import ray

    ray.init(num_cpus=args.cpus, include_dashboard=False, log_to_driver=False)
    try:
        variants = {"dvo360 batch --jobs 1": lambda: cli(1), "dvo360 batch --jobs 2": lambda: cli(2)}
        variants[f"dvo360_rs.batch --ray ({args.cpus} CPUs, 1 per task)"] = on_ray
        times: dict[str, list[float]] = {name: [] for name in variants}
        for _ in range(args.runs):
            for name, variant in variants.items():
                times[name].append(variant())
    finally:
        ray.shutdown()
        shutil.rmtree(work, ignore_errors=True)
    cpus = os.cpu_count()
    print(f"{args.items} items of {args.frames} frames at {args.size}, {args.config}, {Path(args.model).name}, ")
    print(f"{cpus} cores, median of {args.runs} runs (Ray started once, outside the timings)\n")
    print("| runner | seconds | items/hour | frames/s overall |")
    print("|---|---:|---:|---:|")
    for name, values in times.items():
        seconds = statistics.median(values)
        items_per_hour = args.items * 3600 / seconds
        print(f"| {name} | {seconds:.1f} | {items_per_hour:.0f} | {args.items * args.frames / seconds:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
