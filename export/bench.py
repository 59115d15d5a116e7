"""``python -m export.bench MODEL_DIR``: onnxruntime CPU timings of a model's update and encoder graphs.

The update runs on the most recent ``E`` edges of the reference's sliding-window graph (96 patches per frame,
lifetime 13); the share of the SoftAgg segment operators (ScatterND and the Gathers that read groups back) comes
from onnxruntime's profiler.
"""

import argparse
import json
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import onnxruntime as ort

from .graph import sliding_window_edges, update_inputs
from .sphereconv import flat_stem_index

PATCHES = 96
LIFETIME = 13


def session(path: Path, threads: int, profile_dir: str | None = None) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    if profile_dir is not None:
        options.enable_profiling = True
        options.profile_file_prefix = str(Path(profile_dir) / "update")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def update_feeds(edges: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Random dense inputs on the last ``edges`` edges of a sliding-window graph."""
    frames = 1
    while len(sliding_window_edges(frames, PATCHES, LIFETIME)[0]) < edges:
        frames += 1
    ii, jj, kk = (a[-edges:] for a in sliding_window_edges(frames, PATCHES, LIFETIME))
    rng = np.random.default_rng(seed)
    dims = (("net", 384), ("inp", 384), ("corr", 882))
    dense = {name: rng.standard_normal((edges, dim), dtype=np.float32) for name, dim in dims}
    return dense | update_inputs(ii, jj, kk)


def _median_time(run, repeats: int) -> float:
    run()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def _op_shares(profile: str) -> dict[str, float]:
    totals: dict[str, float] = defaultdict(float)
    for event in json.loads(Path(profile).read_text()):
        if event.get("cat") == "Node" and event["name"].endswith("_kernel_time"):
            totals[event["args"]["op_name"]] += event["dur"]
    whole = sum(totals.values())
    return {op: round(t / whole, 4) for op, t in sorted(totals.items(), key=lambda kv: -kv[1])}


def bench_update(path: Path, edges: int, threads: int, repeats: int) -> dict:
    feeds = update_feeds(edges)
    sess = session(path, threads)
    seconds = _median_time(lambda: sess.run(None, feeds), repeats)
    with tempfile.TemporaryDirectory() as tmp:
        prof = session(path, threads, tmp)
        prof.run(None, feeds)
        shares = _op_shares(prof.end_profiling())
    groups = {"kk": int(feeds["kk_group"].max()) + 1, "ij": int(feeds["ij_group"].max()) + 1}
    return {"edges": edges, "groups": groups, "median_s": round(seconds, 5), "op_share": shares}


def bench_encoder(path: Path, height: int, width: int, threads: int, repeats: int) -> dict:
    rng = np.random.default_rng(0)
    feeds = {
        "image": rng.uniform(-0.5, 1.5, (1, 3, height, width)).astype(np.float32),
        "stem_index": flat_stem_index(height, width),
    }
    sess = session(path, threads)
    seconds = _median_time(lambda: sess.run(None, feeds), repeats)
    return {
        "height": height,
        "width": width,
        "median_s": round(seconds, 4),
        "stem_index_bytes": feeds["stem_index"].nbytes,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m export.bench", description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, help="folder with encoder.onnx and update.onnx")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--edges", type=int, nargs="*", default=[2400, 13500, 45000])
    parser.add_argument("--sizes", nargs="*", default=["512x1024"], help="encoder input sizes HxW")
    args = parser.parse_args(argv)
    for edges in args.edges:
        print(json.dumps(bench_update(args.model / "update.onnx", edges, args.threads, args.repeats)))
    for size in args.sizes:
        height, width = (int(v) for v in size.split("x"))
        print(json.dumps(bench_encoder(args.model / "encoder.onnx", height, width, args.threads, args.repeats)))


if __name__ == "__main__":
    main()
