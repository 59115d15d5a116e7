"""``python -m export.to_onnx.bench MODEL_DIR``: onnxruntime CPU timings of a model's update and encoder graphs.

The update runs on the most recent ``E`` edges of the reference's sliding-window graph (96 patches per frame,
lifetime 13); the share of each operator type comes from onnxruntime's profiler. For the learned networks the
achieved rate is the multiply-adds of the convolutions and linear layers (x2) over the median time, next to the
machine's float32 GEMM rate measured with onnxruntime's own ``MatMul`` on 2048 x 2048 matrices with the same
thread count. ``--markdown`` prints the table instead of one JSON line per measurement.
"""

import argparse
import json
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import onnxruntime as ort

from ..nets.sphereconv import flat_stem_index
from ..reference.graph import sliding_window_edges, update_inputs

PATCHES = 96
LIFETIME = 13
GEMM_SIZE = 2048
DIM, CORR, HID = 32, 882, 384


def encoder_flops(height: int, width: int) -> int:
    """Multiply-adds x2 of both DAS-Feat encoders' convolutions on an ``height x width`` frame."""
    h1, w1 = -(-height // 2), -(-width // 2)
    h, w = -(-h1 // 2), -(-w1 // 2)
    macs = 0
    for out in (128, 384):
        macs += h1 * w1 * (DIM * 3 * 49 + 4 * DIM * DIM * 9)  # stem and layer1
        macs += h * w * (2 * DIM * DIM * 9 + 2 * DIM * DIM + 3 * (2 * DIM) ** 2 * 9 + out * 2 * DIM)  # layer2, head
    return 2 * macs


def update_flops(edges: int, groups: dict[str, int], hid: int = HID) -> int:
    """Multiply-adds x2 of the reference update's linear layers at width ``hid``: 17 square ones per edge plus corr
    and heads, ``h`` per group."""
    per_edge = CORR * hid + 2 * hid * hid + 4 * hid * hid + 4 * hid * hid + 6 * hid * hid + 4 * hid
    return 2 * (edges * per_edge + (groups["kk"] + groups["ij"]) * hid * hid)


def gemm_rate(threads: int) -> float:
    """float32 GFLOP/s of onnxruntime's CPU MatMul on ``GEMM_SIZE``-square matrices."""
    from onnx import TensorProto, helper

    value = [helper.make_tensor_value_info(n, TensorProto.FLOAT, [GEMM_SIZE, GEMM_SIZE]) for n in "abc"]
    graph = helper.make_graph([helper.make_node("MatMul", ["a", "b"], ["c"])], "gemm", value[:2], value[2:])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], ir_version=8)
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    sess = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    feeds = {n: rng.standard_normal((GEMM_SIZE, GEMM_SIZE), dtype=np.float32) for n in "ab"}
    seconds = _median_time(lambda: sess.run(None, feeds), 5)
    return 2 * GEMM_SIZE**3 / seconds / 1e9


def session(path: Path, threads: int, profile_dir: str | None = None) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    if profile_dir is not None:
        options.enable_profiling = True
        options.profile_file_prefix = str(Path(profile_dir) / "update")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def update_feeds(edges: int, seed: int = 0, hidden: int = HID) -> dict[str, np.ndarray]:
    """Random dense inputs on the last ``edges`` edges of a sliding-window graph, for an update of width
    ``hidden``."""
    frames = 1
    while len(sliding_window_edges(frames, PATCHES, LIFETIME)[0]) < edges:
        frames += 1
    ii, jj, kk = (a[-edges:] for a in sliding_window_edges(frames, PATCHES, LIFETIME))
    rng = np.random.default_rng(seed)
    dims = (("net", hidden), ("inp", hidden), ("corr", CORR))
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


def model_hidden(path: Path) -> int:
    """The update width ``dims.hidden`` from the ``model.json`` beside the graph ``path``."""
    return json.loads((Path(path).parent / "model.json").read_text())["dims"]["hidden"]


def bench_update(path: Path, edges: int, threads: int, repeats: int) -> dict:
    hidden = model_hidden(path)
    feeds = update_feeds(edges, hidden=hidden)
    sess = session(path, threads)
    seconds = _median_time(lambda: sess.run(None, feeds), repeats)
    with tempfile.TemporaryDirectory() as tmp:
        prof = session(path, threads, tmp)
        prof.run(None, feeds)
        shares = _op_shares(prof.end_profiling())
    groups = {"kk": int(feeds["kk_group"].max()) + 1, "ij": int(feeds["ij_group"].max()) + 1}
    flops = update_flops(edges, groups, hidden)
    return {
        "edges": edges,
        "groups": groups,
        "median_s": round(seconds, 5),
        "gflops": round(flops / seconds / 1e9, 1),
        "op_share": shares,
    }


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
        "gflops": round(encoder_flops(height, width) / seconds / 1e9, 1),
        "stem_index_bytes": feeds["stem_index"].nbytes,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m export.to_onnx.bench", description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, help="folder with encoder.onnx and update.onnx")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--edges", type=int, nargs="*", default=[2400, 13500, 45000])
    parser.add_argument(
        "--sizes", nargs="*", default=["256x512", "480x960", "960x1920"], help="encoder input sizes HxW"
    )
    parser.add_argument("--markdown", action="store_true", help="print a table")
    args = parser.parse_args(argv)
    gemm = gemm_rate(args.threads)
    learned = json.loads((args.model / "model.json").read_text()).get("kind") == "learned"
    rows = [bench_update(args.model / "update.onnx", edges, args.threads, args.repeats) for edges in args.edges]
    for size in args.sizes:
        height, width = (int(v) for v in size.split("x"))
        rows.append(bench_encoder(args.model / "encoder.onnx", height, width, args.threads, args.repeats))
    if not args.markdown:
        print(json.dumps({"gemm_gflops": round(gemm, 1), "threads": args.threads}))
        for row in rows:
            print(json.dumps(row))
        return
    print(f"onnxruntime {ort.__version__} CPU EP, {args.threads} intra-op threads; sgemm {gemm:.1f} GFLOP/s\n")
    print("| graph | size | median | GFLOP/s | % of sgemm |")
    print("|---|---|---|---|---|")
    for row in rows:
        size = f"E = {row['edges']:,}" if "edges" in row else f"{row['width']}x{row['height']}"
        graph = "update" if "edges" in row else "encoder"
        # The FLOP counts are those of the learned networks; other models report time only.
        rate, share = (f"{row['gflops']}", f"{100 * row['gflops'] / gemm:.0f} %") if learned else ("-", "-")
        print(f"| {graph} | {size} | {row['median_s']:.3f} s | {rate} | {share} |")


if __name__ == "__main__":
    main()
