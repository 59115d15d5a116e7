"""A collection of videos tracked item by item, on this machine or as one Ray task per item on a cluster.

The items, their folders, the per-item record and the summary are those of ``dvo360 batch`` (the same Rust
code writes them): ``OUT/<name>/`` holds ``trajectory.tum``, ``stats.json``, ``plot.png``, ``points.ply``,
``frames.csv`` and, written last and atomically, ``item.json``; ``OUT/summary.csv`` and ``OUT/summary.json``
list every item. An item with a record is done and skipped when the batch runs again (a failed one too,
unless ``retry_failed``), so a killed batch resumes where it stopped.

From the shell::

    python -m dvo360_rs.batch INPUTS --out DIR [--jobs N]          # on this machine
    python -m dvo360_rs.batch INPUTS --out DIR --ray [ADDRESS]     # on Ray: a local instance, or ADDRESS
                                                                   # ("auto": the cluster this node is in)

Ray is an optional dependency (``pip install dvo360-rs[ray]``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["main", "plan", "run"]

_native: Any = importlib.import_module("dvo360_rs._native")

_PathLike = str | os.PathLike[str]
Record = dict[str, Any]

#: How often Ray runs a task again after its worker died (a killed process, a lost node).
RAY_TASK_RETRIES = 3


def plan(inputs: _PathLike) -> list[dict[str, Any]]:
    """The items of a folder of inputs or of a manifest (``.csv`` with a ``path`` column, or ``.jsonl``)."""
    items: list[dict[str, Any]] = json.loads(_native.batch_plan(os.fspath(inputs)))
    return items


def _options(
    model: _PathLike | None,
    config: str,
    overrides: Sequence[str],
    max_size: tuple[int, int] | None,
    ba: str,
    provider: str,
    fps: float,
) -> dict[str, Any]:
    return {
        "model": None if model is None else os.fspath(model),
        "config": config,
        "set": list(overrides),
        "max_size": max_size,
        "ba": ba,
        "provider": provider,
        "fps": fps,
    }


def _kill_when_started(folder: Path, marker: Path) -> None:
    """Test hook: kills this process (SIGKILL) once the item's folder exists, the first time only."""
    try:
        marker.open("x").close()
    except FileExistsError:
        return

    def kill() -> None:
        while not folder.is_dir():
            time.sleep(0.01)
        time.sleep(0.2)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=kill, daemon=True).start()


def _track_item(item: str, out: str, options: dict[str, Any], threads: int, kill: tuple[str, str] | None) -> str:
    """One item: the body of a Ray task (returns the record as JSON)."""
    if kill is not None and json.loads(item)["name"] == kill[0]:
        _kill_when_started(Path(out) / kill[0], Path(kill[1]))
    native: Any = importlib.import_module("dvo360_rs._native")
    record: str = native.batch_run_item(item, out, json.dumps(options), threads)
    return record


def _line(record: Record) -> str:
    line = f"{record['name']} {record['status']}"
    if record["frames"]:
        line += f", {record['frames']} frames at {record['frames_per_second']:.1f} frames/s"
    if record["lost_frames"]:
        line += f", {record['lost_frames']} lost in {len(record['lost_spans'])} spans"
    if record.get("ate_percent") is not None:
        line += f", ATE {record['ate_percent']:.2f} % of the path"
    if record.get("error"):
        line += f": {record['error']}"
    return line


def run(
    inputs: _PathLike | Sequence[dict[str, Any]],
    out: _PathLike,
    *,
    ray_address: str | None = None,
    use_ray: bool | None = None,
    num_cpus: int = 1,
    jobs: int = 1,
    retry_failed: bool = False,
    model: _PathLike | None = None,
    config: str = "default",
    overrides: Sequence[str] = (),
    max_size: tuple[int, int] | None = (1024, 512),
    ba: str = "auto",
    provider: str = "auto",
    fps: float = 30.0,
    on_done: Callable[[Record], None] | None = None,
    _kill_once: tuple[str, _PathLike] | None = None,
) -> dict[str, Any]:
    """Tracks every item of ``inputs`` that is not done yet into ``out`` and returns the summary.

    ``inputs`` is a folder, a manifest or a list of items from :func:`plan`. Without Ray (``use_ray`` false
    and no ``ray_address``) the items run on this machine, ``jobs`` at a time, as ``dvo360 batch`` runs
    them. With Ray each item is a task with ``num_cpus`` CPUs (and as many onnxruntime threads): on the
    cluster at ``ray_address`` (``"auto"``: the one this node belongs to), or on a local instance when
    ``ray_address`` is ``None``; a Ray that is already initialised is used as it is. A task whose worker
    dies is run again (up to ``RAY_TASK_RETRIES`` times). ``on_done`` sees each record as its item finishes;
    ``overrides`` are ``FIELD=VALUE`` configuration settings for every item.
    """
    items = plan(inputs) if isinstance(inputs, (str, os.PathLike)) else [dict(i) for i in inputs]
    out_dir = os.fspath(out)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    options = _options(model, config, overrides, max_size, ba, provider, fps)
    items_json = json.dumps(items)
    use_ray = bool(use_ray) or ray_address is not None
    if not use_ray:

        def done(text: str) -> None:
            if on_done is not None:
                on_done(json.loads(text))

        summary: dict[str, Any] = json.loads(
            _native.batch_run_local(
                items_json, out_dir, json.dumps(options), jobs=jobs, retry_failed=retry_failed, on_done=done
            )
        )
        return summary
    return _run_ray(items, out_dir, options, ray_address, num_cpus, retry_failed, on_done, _kill_once)


def _run_ray(
    items: list[dict[str, Any]],
    out: str,
    options: dict[str, Any],
    address: str | None,
    num_cpus: int,
    retry_failed: bool,
    on_done: Callable[[Record], None] | None,
    kill_once: tuple[str, _PathLike] | None,
) -> dict[str, Any]:
    try:
        import ray
    except ImportError as error:
        raise ImportError("dvo360_rs.batch with Ray needs the ray package: pip install 'dvo360-rs[ray]'") from error
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=num_cpus, max_retries=RAY_TASK_RETRIES)(_track_item)
        kill = None if kill_once is None else (kill_once[0], os.fspath(kill_once[1]))
        todo = [json.dumps(i) for i in items if _native.batch_needs_run(json.dumps(i), out, retry_failed)]
        pending = [task.remote(i, out, options, num_cpus, kill) for i in todo]
        items_json = json.dumps(items)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                record: Record = json.loads(ray.get(ref))
                if on_done is not None:
                    on_done(record)
            # Current after every item, so that a killed batch leaves a summary of what it did.
            _native.batch_summary(items_json, out)
        summary: dict[str, Any] = json.loads(_native.batch_summary(items_json, out))
        return summary
    finally:
        if started_here:
            ray.shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dvo360_rs.batch``: exit 0 when every item completed, 4 when some failed, 130 when stopped."""
    parser = argparse.ArgumentParser(prog="python -m dvo360_rs.batch", description=__doc__.split("\n")[0])
    parser.add_argument("inputs", help="a folder of inputs or a manifest (.csv, .jsonl)")
    parser.add_argument("--out", required=True, help="the output folder")
    parser.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="one Ray task per item: on a local instance, or on the cluster at ADDRESS ('auto': this node's)",
    )
    parser.add_argument("--num-cpus", type=int, default=1, help="CPUs (and onnxruntime threads) per Ray task")
    parser.add_argument("--jobs", type=int, default=1, help="items at a time without Ray")
    parser.add_argument("--retry-failed", action="store_true", help="run failed items again")
    parser.add_argument("--model", default=None, help="the model folder (default: the shipped default)")
    parser.add_argument("--config", default="default", help="a preset (default, fast) or a TOML file")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a configuration field")
    parser.add_argument("--max-size", default="1024x512", help="largest working size, WxH, or none")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate of inputs without timestamps")
    parser.add_argument("--quiet", action="store_true", help="no line per finished item")
    args = parser.parse_args(argv)
    if args.jobs < 1 or args.num_cpus < 1:
        parser.error("--jobs and --num-cpus must be at least 1")
    max_size: tuple[int, int] | None = None
    if args.max_size.lower() != "none":
        try:
            width, height = (int(v) for v in args.max_size.lower().split("x"))
        except ValueError:
            parser.error(f"--max-size {args.max_size}: expected WxH or none")
        max_size = (width, height)
    count = [0]

    def done(record: Record) -> None:
        count[0] += 1
        if not args.quiet:
            print(f"dvo360: [{count[0]}] {_line(record)}", file=sys.stderr, flush=True)

    try:
        summary = run(
            args.inputs,
            args.out,
            ray_address=args.ray or None,
            use_ray=args.ray is not None,
            num_cpus=args.num_cpus,
            jobs=args.jobs,
            retry_failed=args.retry_failed,
            model=args.model,
            config=args.config,
            overrides=args.set,
            max_size=max_size,
            fps=args.fps,
            on_done=done,
        )
    except KeyboardInterrupt:
        print("dvo360: batch stopped; run it again to resume", file=sys.stderr)
        return 130
    except (ValueError, OSError, ImportError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    c = summary["counts"]
    print(
        f"batch: {c['completed']} completed, {c['partial']} partial, {c['failed']} failed, {c['pending']} pending;"
        f" summary: {Path(args.out) / 'summary.csv'}"
    )
    for record in summary["items"]:
        if record["status"] in ("failed", "partial"):
            print(f"  {_line(record)}")
    if c["pending"]:
        return 130
    return 4 if c["failed"] + c["partial"] else 0


if __name__ == "__main__":
    sys.exit(main())
