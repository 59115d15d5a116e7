"""``python -m export.bench``: the architectures of ``nets/arch.py`` side by side, in one run, as a markdown table.

For each candidate (an architecture and a width, random weights) the networks are exported to ONNX in a temporary
folder and timed with onnxruntime on the CPU (``to_onnx/bench.py``: the encoder on a 512x256 frame, the update on
the most recent ``--edges`` edges of the reference's sliding-window graph), and a training step is timed in
PyTorch: one matching step (``train/matching.py``: encoders, correlation and ``--match-runs`` update runs forward
and backward, then the optimiser) on one rendered 512x256 clip of 3 frames. FLOPs are twice the multiply-adds of
every convolution and linear layer, counted by hooks on a PyTorch forward pass of the same input. Times are
medians (of wall time, and of the process's CPU time, which a loaded machine distorts less) over ``--repeats``
rounds, each of which times every candidate once in turn (after one warm-up run of
each), so that a machine whose load changes affects all candidates alike; torch and onnxruntime use
``--threads`` threads.
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
from torch import nn

from .nets.checkpoint import VONet
from .nets.sphereconv import flat_stem_index
from .to_onnx import bench as ort_bench
from .to_onnx.contract import UPDATE_INPUTS
from .to_onnx.exporter import export_model, random_model

# (label, architecture, width): the reference's architecture at das128's width first.
CANDIDATES = (
    ("das128", "das", 128),
    ("shared128", "shared", 128),
    ("s4-128", "s4", 128),
    ("s4dw-128", "s4dw", 128),
    ("lite96", "lite", 96),
    ("lite64", "lite", 64),
    ("lite48", "lite", 48),
    ("litedw64", "litedw", 64),
    ("micro64", "micro", 64),
)
HEIGHT, WIDTH = 256, 512
SEED = 0


def count_flops(module: nn.Module, *inputs) -> int:
    """Twice the multiply-adds of every ``Conv2d`` and ``Linear`` in ``module`` on one forward pass of ``inputs``."""
    macs = 0

    def conv(layer, _, out):
        nonlocal macs
        macs += out.numel() * layer.weight[0].numel()  # (in / groups) x kernel taps per output value

    def linear(layer, _, out):
        nonlocal macs
        macs += out.numel() * layer.in_features

    hooks = [
        m.register_forward_hook(conv if isinstance(m, nn.Conv2d) else linear)
        for m in module.modules()
        if isinstance(m, nn.Conv2d | nn.Linear)
    ]
    try:
        with torch.no_grad():
            module(*inputs)
    finally:
        for hook in hooks:
            hook.remove()
    return 2 * macs


def encoder_inputs() -> tuple[torch.Tensor, torch.Tensor]:
    image = torch.rand(1, 3, HEIGHT, WIDTH, generator=torch.Generator().manual_seed(SEED)) * 2 - 0.5
    return image, torch.from_numpy(flat_stem_index(HEIGHT, WIDTH))


def bench_clip():
    """One rendered 512x256 clip of 3 frames (room, easy motion), the same for every candidate."""
    from .train.data import ClipSource

    return ClipSource(seed=SEED, frames=3, size=(WIDTH, HEIGHT), pool=1, sequence_frames=6, max_stride=1).next()


class TrainStep:
    """A matching training step (forward, backward, AdamW step) of ``model`` on ``clip``, callable repeatedly."""

    def __init__(self, model: VONet, clip, patches: int, runs: int):
        from .train.matching import MatchSettings

        self.model, self.clip = model, clip
        self.settings = MatchSettings(patches=patches, steps=runs)
        self.optimiser = torch.optim.AdamW(model.parameters(), lr=1e-4)

    def __call__(self) -> None:
        from .train.matching import match_step

        self.model.train()
        loss, _ = match_step(self.model, self.clip, self.settings, torch.Generator().manual_seed(SEED))
        self.optimiser.zero_grad(set_to_none=True)
        loss.backward()
        self.optimiser.step()


def _timed(run) -> tuple[float, float]:
    """Wall and process CPU seconds of ``run()``."""
    start, cpu = time.perf_counter(), time.process_time()
    run()
    return time.perf_counter() - start, time.process_time() - cpu


class Candidate:
    """One candidate's exported graphs, onnxruntime sessions, inputs and training step, timed one round at a
    time so that the candidates share the machine's load alike."""

    def __init__(self, label: str, arch: str, dim: int, args, clip, folder: Path):
        model = random_model(SEED, dim, arch=arch)
        self.edges = args.edges
        update_feeds = ort_bench.update_feeds(args.edges, hidden=dim)
        update_args = tuple(torch.from_numpy(update_feeds[name]) for name in UPDATE_INPUTS)
        image, index = encoder_inputs()
        self.row = {
            "label": label,
            "arch": arch,
            "dim": dim,
            "fmap": model.patchify.fmap_dim,
            "params": sum(p.numel() for p in model.parameters()),
            "encoder_gflop": count_flops(model.patchify, image, index) / 1e9,
            "update_kflop_per_edge": count_flops(model.update, *update_args) / args.edges / 1e3,
        }
        out = folder / label
        export_model(model, out, {"random_init": f"random-init seed {SEED}", "seed": SEED})
        encoder = ort_bench.session(out / "encoder.onnx", args.threads)
        update = ort_bench.session(out / "update.onnx", args.threads)
        encoder_feeds = {"image": image.numpy(), "stem_index": index.numpy()}
        self.runs = {
            "encoder_ms": (lambda: encoder.run(None, encoder_feeds), 1e3),
            "update_us_per_edge": (lambda: update.run(None, update_feeds), 1e6 / args.edges),
        }
        if clip is not None:
            self.runs["train_s"] = (TrainStep(model, clip, args.patches, args.match_runs), 1.0)
        self.times: dict[str, list[float]] = {key: [] for key in self.runs}
        self.cpu: dict[str, list[float]] = {key: [] for key in self.runs}

    def warm_up(self) -> None:
        for run, _ in self.runs.values():
            run()

    def time_round(self) -> None:
        for key, (run, scale) in self.runs.items():
            wall, cpu = _timed(run)
            self.times[key].append(scale * wall)
            self.cpu[key].append(scale * cpu)

    def result(self) -> dict:
        """The candidate's row: counts, and the median wall and CPU time (``cpu_`` keys) of each timing."""
        wall = {key: float(np.median(t)) for key, t in self.times.items()}
        return self.row | wall | {f"cpu_{key}": float(np.median(t)) for key, t in self.cpu.items()}


def table(rows: list[dict], args, gemm: float) -> str:
    train = f"train step [s] ({args.patches} patches, {args.match_runs} runs)"
    head = (
        f"| candidate | arch | dim | fmap | parameters | encoder GFLOP | encoder [ms] | update kFLOP/edge "
        f"| update [µs/edge] | {train} |"
    )
    cell = "{:.1f} ({:.1f})"
    lines = [
        f"onnxruntime {ort.__version__} CPU EP and torch {torch.__version__}, {args.threads} threads; encoder on "
        f"{WIDTH}x{HEIGHT}, update at E = {args.edges:,}; medians of {args.repeats} rounds, each timing every "
        f"candidate once in turn; sgemm {gemm:.1f} GFLOP/s before the rounds",
        "",
        head,
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        step = cell.format(r["train_s"], r["cpu_train_s"]) if "train_s" in r else "-"
        encoder = cell.format(r["encoder_ms"], r["cpu_encoder_ms"])
        update = "{:.2f} ({:.2f})".format(r["update_us_per_edge"], r["cpu_update_us_per_edge"])
        lines.append(
            f"| {r['label']} | {r['arch']} | {r['dim']} | {r['fmap']} | {r['params']:,} | {r['encoder_gflop']:.3f} "
            f"| {encoder} | {r['update_kflop_per_edge']:.0f} | {update} | {step} |"
        )
    lines += ["", "Times: median wall time (median process CPU time, all threads, in brackets)."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m export.bench", description=__doc__.splitlines()[0])
    labels = [c[0] for c in CANDIDATES]
    parser.add_argument("--candidates", nargs="*", choices=labels, default=labels)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--edges", type=int, default=13500, help="edges of the update timing")
    parser.add_argument(
        "--patches", type=int, default=128, help="patches per frame of the training step (das128m's 128)"
    )
    parser.add_argument("--match-runs", type=int, default=3, help="update runs of the training step")
    parser.add_argument("--no-train", action="store_true", help="leave out the training step")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    gemm = ort_bench.gemm_rate(args.threads)
    clip = None if args.no_train else bench_clip()
    with tempfile.TemporaryDirectory() as tmp:
        chosen = [c for c in CANDIDATES if c[0] in args.candidates]
        candidates = [Candidate(*c, args, clip, Path(tmp)) for c in chosen]
        for candidate in candidates:
            candidate.warm_up()
        for round_ in range(args.repeats):
            for candidate in candidates:
                candidate.time_round()
            print(f"bench: round {round_ + 1} of {args.repeats} done", flush=True)
        rows = [c.result() for c in candidates]
    print(table(rows, args, gemm))


if __name__ == "__main__":
    main()
