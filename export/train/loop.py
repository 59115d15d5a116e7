"""The training loop: optimiser, schedule, checkpoints, logging and the command line (``python -m export.train``).

Checkpoints (``OUT/checkpoint.pt``, written atomically every ``--checkpoint-minutes`` and at the end) hold the
model, optimiser and schedule state, the step, the settings and the wall time so far; a run started again with the
same ``--out`` continues from it. Beside each checkpoint, ``OUT/settings.json`` holds the same record without the
weights (settings, ``init_from`` among them, step, wall time, hardware): a run whose weights nothing needs any more
can drop its checkpoint and still be reproduced and named in model cards (``read_run``). Randomness is seeded: the
patch choice and initial inverse ranges of step ``s`` come from a generator seeded by ``(seed, s)``, and the clip
stream from a generator seeded by ``(seed, first step of the run)``, so a run is reproducible for a given sequence
of resumptions. Works on CPU and CUDA (``--device``) with the same code.

``--stage`` picks what a step trains: ``graph`` (the default) the unrolled graph with the bundle adjustment
(``model.unroll``), ``matching`` the cheaper matching pre-training (``matching.match_step``; ``--patches``,
``--frames`` and ``--update-steps`` size it too). ``--init-from`` starts a new run from the model weights of
another run's checkpoint (not its optimiser or schedule), so that a graph run can continue a matching one.
"""

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import torch

from ..nets.arch import ARCHITECTURES, REFERENCE, architecture
from ..nets.checkpoint import VONet
from .ba import BaSettings
from .data import WORLDS, ClipSource
from .matching import MatchSettings, match_step
from .model import GraphSettings, unroll

CHECKPOINT = "checkpoint.pt"
SETTINGS = "settings.json"
LOG = "log.jsonl"
WEIGHTS = ("model", "optimiser", "schedule")  # the parts of a checkpoint that settings.json leaves out
STAGES = ("graph", "matching")


def read_log(path: Path) -> list[dict]:
    """The records of a run's ``log.jsonl``, in order (none when it does not exist)."""
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _replace(path: Path, write) -> None:
    """Writes ``path`` atomically: ``write`` fills a temporary file beside it, which then replaces it."""
    tmp = path.with_suffix(".tmp")
    write(tmp)
    os.replace(tmp, path)


def _trim_log(path: Path, step: int) -> int:
    """Drops the log records of steps after ``step``: a run stopped between checkpoints logged steps that its
    checkpoint does not hold, and continuing it runs those steps again. Returns how many were dropped."""
    records = read_log(path)
    kept = [r for r in records if r.get("step", 0) <= step]
    if len(kept) != len(records):
        _replace(path, lambda tmp: tmp.write_text("".join(json.dumps(r) + "\n" for r in kept)))
    return len(records) - len(kept)


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WIDTHxHEIGHT, e.g. 512x256") from None
    if w <= 0 or h <= 0 or w % 16 or h % 16:
        raise argparse.ArgumentTypeError(f"size {text!r}: width and height must be positive multiples of 16")
    return w, h


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m export.train", description="Train DAS-Feat and the update operator")
    p.add_argument("--out", type=Path, required=True, help="run folder: checkpoint, log, exported model")
    p.add_argument("--steps", type=int, default=20000, help="total optimiser steps of the schedule")
    p.add_argument("--dim", type=int, default=128, help="width of the context features and update operator")
    p.add_argument(
        "--arch", choices=tuple(ARCHITECTURES), default=REFERENCE, help="network architecture (export/nets/arch.py)"
    )
    p.add_argument("--patches", type=int, default=48, help="patches per frame")
    p.add_argument("--frames", type=int, default=8, help="frames per clip")
    p.add_argument("--init-frames", type=int, default=5, help="frames connected from the first step")
    p.add_argument("--update-steps", type=int, default=8, help="update-operator steps per clip")
    p.add_argument("--size", type=parse_size, default=(512, 256), help="render size WIDTHxHEIGHT")
    p.add_argument("--lr", type=float, default=3e-4, help="peak learning rate (one-cycle, linear)")
    p.add_argument("--weight-decay", type=float, default=1e-6)
    p.add_argument("--clip-grad", type=float, default=10.0)
    p.add_argument("--structure-only", type=int, default=300, help="first steps with ground-truth poses")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--world",
        choices=WORLDS,
        default="classic",
        help="training sequences: classic (room, street, forest; easy and hard walks) or broad (every scene family, "
        "motion regime and camera effect of the renderer)",
    )
    p.add_argument(
        "--fast-share",
        type=float,
        default=0.4,
        help="broad world: share of fast motions (car, spin, hard), reached linearly over the first half of the "
        "steps (a curriculum from slow to fast motion)",
    )
    p.add_argument("--stage", choices=STAGES, default="graph", help="what a step trains (see the module doc)")
    p.add_argument("--init-from", default="", help="start from the model weights of this checkpoint.pt")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--threads", type=int, default=0, help="CPU threads for torch (0: torch's default)")
    p.add_argument("--max-minutes", type=float, default=0.0, help="stop (with a checkpoint) after this wall time")
    p.add_argument("--checkpoint-minutes", type=float, default=10.0)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--stop-at", type=int, default=None, help="stop at this step (default: --steps)")
    return p


def curriculum(fast_share: float, step: int, steps: int) -> float:
    """Share of fast motions at ``step``: from 0 up to ``fast_share`` over the first half of ``steps``."""
    return fast_share * min(1.0, step / max(1.0, 0.5 * steps))


def _settings(args) -> dict:
    return {
        key: (list(value) if isinstance(value, tuple) else value)
        for key, value in vars(args).items()
        if key not in {"out", "device", "threads", "max_minutes", "checkpoint_minutes", "log_every", "stop_at"}
    }


def _settings_changes(saved: dict, given: dict) -> dict:
    """Settings that differ between a saved run and the command line; a setting the saved run predates counts
    as its default."""
    defaults = _settings(build_parser().parse_args(["--out", "-"]))
    return {k: (saved.get(k, defaults[k]), v) for k, v in given.items() if saved.get(k, defaults[k]) != v}


def run_record(state: dict) -> dict:
    """A checkpoint state without its weights: what ``settings.json`` holds."""
    return {k: v for k, v in state.items() if k not in WEIGHTS}


def save_settings(run: Path, state: dict) -> None:
    """Writes ``run/settings.json`` atomically from the checkpoint state ``state``."""
    text = json.dumps(run_record(state), indent=2) + "\n"
    _replace(run / SETTINGS, lambda tmp: tmp.write_text(text))


def save_checkpoint(path: Path, state: dict) -> None:
    """Writes the checkpoint ``path`` and the ``settings.json`` beside it, each atomically."""
    _replace(path, lambda tmp: torch.save(state, tmp))
    save_settings(path.parent, state)


def read_run(run: Path) -> dict:
    """The record of ``run`` without its weights (settings, step, wall time, hardware): its ``settings.json``, or
    the checkpoint's for a run saved before ``settings.json`` existed."""
    settings, checkpoint = run / SETTINGS, run / CHECKPOINT
    if settings.is_file():
        return json.loads(settings.read_text())
    if checkpoint.is_file():
        return run_record(torch.load(checkpoint, map_location="cpu", weights_only=False))
    raise SystemExit(f"{run}: no {SETTINGS} and no checkpoint (expected the output folder of python -m export.train)")


def train(args) -> dict:
    """Runs (or continues) the training described by ``args``; returns the final checkpoint state."""
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / CHECKPOINT
    torch.manual_seed(args.seed)
    model = VONet(args.dim, args.arch).to(device)
    optimiser = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser,
        max_lr=args.lr,
        total_steps=args.steps,
        pct_start=0.01,
        anneal_strategy="linear",
        cycle_momentum=False,
    )
    step, wall = 0, 0.0
    if path.exists():
        state = torch.load(path, map_location=device, weights_only=False)
        changed = _settings_changes(state["settings"], _settings(args))
        if changed:
            raise SystemExit(f"{path}: the run was started with other settings (saved, given): {changed}")
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        schedule.load_state_dict(state["schedule"])
        step, wall = state["step"], state["wall_seconds"]
        dropped = _trim_log(args.out / LOG, step)
        note = f"; {dropped} log records after it dropped (their steps were not saved)" if dropped else ""
        print(f"train: continuing {path} at step {step} ({wall / 60:.1f} min so far){note}", flush=True)
    elif args.init_from:
        start = Path(args.init_from)
        if not start.is_file():
            raise SystemExit(f"--init-from {start}: no such checkpoint (expected a run's checkpoint.pt)")
        source = torch.load(start, map_location=device, weights_only=False)
        width = source.get("settings", {}).get("dim")
        if width != args.dim:
            raise SystemExit(f"--init-from {start}: width {width}, expected --dim {args.dim}")
        arch = source.get("settings", {}).get("arch", REFERENCE)
        if arch != args.arch:
            raise SystemExit(f"--init-from {start}: architecture {arch}, expected --arch {args.arch}")
        model.load_state_dict(source["model"])
        print(f"train: starting from the weights of {start} (step {source.get('step')})", flush=True)
    graph = GraphSettings(patches=args.patches, init_frames=args.init_frames, steps=args.update_steps)
    matching = MatchSettings(patches=args.patches, steps=args.update_steps)
    ba = BaSettings()
    stop_at = args.steps if args.stop_at is None else min(args.stop_at, args.steps)
    clips = ClipSource(seed=args.seed * 1_000_003 + step, frames=args.frames, size=tuple(args.size), world=args.world)
    model.train()
    started = time.monotonic()
    last_save = started
    log = (args.out / LOG).open("a")

    def snapshot() -> dict:
        return {
            "model": model.state_dict(),
            "optimiser": optimiser.state_dict(),
            "schedule": schedule.state_dict(),
            "step": step,
            "wall_seconds": wall + time.monotonic() - started,
            "settings": _settings(args),
            "graph": asdict(graph) if args.stage == "graph" else asdict(matching),
            "hardware": f"{device.type}, {torch.get_num_threads()} threads",
        } | ({} if args.arch == REFERENCE else {"architecture": architecture(args.arch).as_json(args.arch)})

    window: list[float] = []
    while step < stop_at:
        t = time.monotonic()
        clips.fast_share = curriculum(args.fast_share, step, args.steps)
        clip = clips.next()
        generator = torch.Generator().manual_seed(args.seed * 1_000_003 + step)
        structure_only = step < args.structure_only
        if args.stage == "graph":
            loss, logs = unroll(model, clip, graph, generator, structure_only, ba)
        else:
            loss, match = match_step(model, clip, matching, generator)
        optimiser.zero_grad(set_to_none=True)
        if torch.isfinite(loss):
            loss.backward()
            norm = torch.nn.utils.clip_grad_norm_(model.parameters(), args.clip_grad)
            if torch.isfinite(norm):
                optimiser.step()
        schedule.step()
        step += 1
        window.append(time.monotonic() - t)
        if step % args.log_every == 0 or step == stop_at:
            record = {"step": step, "loss": float(loss.detach())}
            if args.stage == "graph":
                last = logs[-1]
                record |= {
                    "flow_px": last.flow,
                    "translation": last.translation,
                    "rotation_deg": math.degrees(last.rotation),
                    "edges": last.edges,
                    "structure_only": structure_only,
                }
                detail = f"t {last.translation:.4f}  r {record['rotation_deg']:.3f} deg"
            else:
                record |= {
                    "flow_px": match.flow,
                    "start_px": match.start,
                    "weight_near": match.weight_near,
                    "weight_far": match.weight_far,
                    "edges": match.edges,
                }
                detail = f"from {match.start:6.2f} px  w {match.weight_near:.2f} near, {match.weight_far:.2f} far"
            record |= {
                "lr": schedule.get_last_lr()[0],
                "seconds_per_step": sum(window) / len(window),
                "clip": clip.name,
            }
            window.clear()
            log.write(json.dumps(record) + "\n")
            log.flush()
            print(
                f"step {step:6d}  loss {record['loss']:8.3f}  flow {record['flow_px']:6.2f} px  {detail}  "
                f"{record['seconds_per_step']:.2f} s/step",
                flush=True,
            )
        now = time.monotonic()
        if now - last_save >= 60 * args.checkpoint_minutes:
            save_checkpoint(path, snapshot())
            last_save = now
        if args.max_minutes and now - started >= 60 * args.max_minutes:
            print(f"train: stopping after {args.max_minutes} min at step {step}", flush=True)
            break
    state = snapshot()
    save_checkpoint(path, state)
    log.close()
    return state


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    train(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
