"""Validation of models on rendered sequences that training never saw: ATE (Sim3), RPE and success per model and
configuration, through the runtime (``target/release/dvo360``).

``python -m export.train.validate --model models/das128 --model models/classic`` renders (once, cached in
``--work``) the held-out sequences — every scene with the easy and the hard motion, seeds ``--seed`` onwards
(below the training seeds), 512x256, 200 frames — tracks each with every model and configuration, and prints
a markdown table per sequence and a summary. Success: every frame gets a pose and the ATE is at most
``--success-ate`` percent of the path length. ``--card FILE`` replaces the validation section of a model card
with the tables.

Every successful track leaves a record beside its trajectory (``run-MODEL-CONFIG.json``: the hashes of the
binary, of the model's networks and settings and of a configuration file). With ``--reuse`` a track whose record
matches what would run now is read back instead of run again, so an interrupted validation goes on where it
stopped and a model renamed but otherwise unchanged keeps its results.
"""

import argparse
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from .data import MOTIONS, SCENES
from .export import VALIDATION_MARK, sha256

ROOT = Path(__file__).resolve().parents[2]


def path_length(gt: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(gt[:, 1:4], axis=0), axis=1).sum())


def fingerprint(binary: Path, model: Path, config: str) -> dict:
    """What decides the result of a track: the binary, the model's networks, its settings apart from its name,
    and the configuration (a preset name, or a TOML file and its contents)."""
    settings = json.loads((model / "model.json").read_text())
    settings.pop("name", None)
    out = {
        "binary": sha256(binary),
        "encoder": sha256(model / "encoder.onnx"),
        "update": sha256(model / "update.onnx"),
        "settings": hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest(),
        "config": config,
    }
    if Path(config).is_file():
        out["config_file"] = sha256(Path(config))
    return out


def read_result(seq: Path, est: Path, stats: Path) -> dict:
    gt = np.loadtxt(seq / "groundtruth.tum")
    s = json.loads(stats.read_text())
    e = s["evaluation"]
    return {
        "frames": len(gt),
        "path": path_length(gt),
        "ok": True,
        "posed": len(np.loadtxt(est, ndmin=2)),
        "ate": e["ate"]["rmse"],
        "rpe_t": e["rpe"]["translation"]["rmse"],
        "rpe_r": e["rpe"]["rotation_deg"]["rmse"],
        "seconds": s.get("wall_s"),
    }


def run_sequence(
    binary: Path, seq: Path, model: Path, config: str, tag: str, *, reuse: bool = False, key: dict | None = None
) -> dict:
    """Tracks ``seq`` with ``model`` and ``config`` (or, with ``reuse``, reads back an earlier track whose record
    equals ``key``, the :func:`fingerprint` of this one)."""
    label = f"{tag}-{Path(config).stem if Path(config).is_file() else config}"
    est, stats, record = seq / f"est-{label}.tum", seq / f"stats-{label}.json", seq / f"run-{label}.json"
    key = key if key is not None else fingerprint(binary, model, config)
    if reuse and record.is_file() and est.is_file() and stats.is_file():
        try:
            if json.loads(record.read_text()) == key:
                return read_result(seq, est, stats) | {"reused": True}
        except (ValueError, KeyError, TypeError):
            pass  # an unreadable record or stats file: track again
    record.unlink(missing_ok=True)
    cmd = [
        str(binary),
        "track",
        str(seq / "frames"),
        "--model",
        str(model),
        "--config",
        config,
        "--ba",
        "cpu",
        "--quiet",
        "--gt",
        str(seq / "groundtruth.tum"),
        "--out",
        str(est),
        "--stats",
        str(stats),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode == 0 and stats.is_file():
        out = read_result(seq, est, stats)
        record.write_text(json.dumps(key, indent=1) + "\n")
        return out
    gt = np.loadtxt(seq / "groundtruth.tum")
    return {
        "frames": len(gt),
        "posed": 0,
        "path": path_length(gt),
        "ok": False,
        "error": (done.stderr or done.stdout).strip().splitlines()[-1:] or ["failed"],
    }


def summary(results: dict, success_ate: float) -> list[str]:
    """Markdown rows of the per-model summary of ``results`` ``{(model, config): [run_sequence result, ...]}``.

    Means are over the runs that could be evaluated, with how many those were when some failed; a failed run
    is never a success.
    """
    lines = [
        "| model | config | mean ATE % of path | mean RPE [deg/frame] | "
        f"success (all posed, ATE ≤ {success_ate:g} %) |",
        "|---|---|---|---|---|",
    ]
    for (model, config), rs in results.items():
        done = [r for r in rs if "ate" in r]
        ates = [100 * r["ate"] / r["path"] for r in done]
        ok = sum(1 for r, a in zip(done, ates) if r["posed"] == r["frames"] and a <= success_ate)
        note = f" ({len(done)} of {len(rs)} evaluated)" if len(done) < len(rs) else ""
        ate = f"{np.mean(ates):.2f}{note}" if done else "— (none evaluated)"
        rot = f"{np.mean([r['rpe_r'] for r in done]):.3f}" if done else "—"
        lines.append(f"| {model} | {config} | {ate} | {rot} | {ok}/{len(rs)} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m export.train.validate", description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path, action="append", required=True, help="model folder (repeatable)")
    p.add_argument("--config", action="append", help="configuration (repeatable; default: default and fast)")
    p.add_argument("--seed", type=int, default=101, help="seed of the first held-out sequence")
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--size", default="512x256")
    p.add_argument("--success-ate", type=float, default=10.0, help="success: ATE at most this %% of the path")
    p.add_argument("--work", type=Path, default=Path("/tmp/dvo360-validation"))
    p.add_argument("--binary", type=Path, default=ROOT / "target" / "release" / "dvo360")
    p.add_argument("--card", type=Path, help="model card whose validation section is replaced by the tables")
    p.add_argument(
        "--reuse",
        action="store_true",
        help="read back tracks whose record matches the binary, model and configuration instead of running them again",
    )
    args = p.parse_args(argv)
    configs = args.config or ["default", "fast"]
    if not args.binary.is_file():
        raise SystemExit(f"{args.binary} is missing: build it with `make build`")
    for model in args.model:
        if not (model / "model.json").is_file():
            raise SystemExit(f"{model}: not a model folder (no model.json)")

    keys = {(model, config): fingerprint(args.binary, model, config) for model in args.model for config in configs}
    rows, results = [], {}
    seed = args.seed
    for scene in SCENES:
        for motion in MOTIONS:
            seq = args.work / f"{scene}-{motion}-{seed}-{args.size}-{args.frames}"
            if not (seq / "groundtruth.tum").is_file():
                subprocess.run(
                    [
                        str(args.binary),
                        "synth",
                        str(seq),
                        "--scene",
                        scene,
                        "--motion",
                        motion,
                        "--frames",
                        str(args.frames),
                        "--size",
                        args.size,
                        "--seed",
                        str(seed),
                    ],
                    check=True,
                    capture_output=True,
                )
            for model in args.model:
                for config in configs:
                    r = run_sequence(
                        args.binary,
                        seq,
                        model,
                        config,
                        model.resolve().name,
                        reuse=args.reuse,
                        key=keys[(model, config)],
                    )
                    results.setdefault((model.resolve().name, config), []).append(r)
                    rows.append((scene, motion, seed, model.resolve().name, config, r))
                    outcome = (
                        f"{100 * r['ate'] / r['path']:.2f} %{' (reused)' if r.get('reused') else ''}"
                        if "ate" in r
                        else f"failed {r.get('error')}"
                    )
                    print(
                        f"{scene}/{motion}/{seed} {model.resolve().name} {config}: {outcome}",
                        file=sys.stderr,
                        flush=True,
                    )
            seed += 1

    lines = [
        "| scene | motion | seed | model | config | frames posed | ATE [m] | ATE % of path | RPE [m/frame] | "
        "RPE [deg/frame] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scene, motion, row_seed, model, config, r in rows:
        if "ate" in r:
            lines.append(
                f"| {scene} | {motion} | {row_seed} | {model} | {config} | {r['posed']}/{r['frames']} | "
                f"{r['ate']:.3f} | {100 * r['ate'] / r['path']:.2f} | {r['rpe_t']:.4f} | {r['rpe_r']:.3f} |"
            )
        else:
            lines.append(f"| {scene} | {motion} | {row_seed} | {model} | {config} | failed | | | | |")
    lines += ["", *summary(results, args.success_ate)]
    table = "\n".join(lines)
    print(table)
    if args.card:
        text = args.card.read_text()
        head = text.split(VALIDATION_MARK)[0]
        sizes = f"{args.size}, {args.frames} frames, seeds {args.seed}-{seed - 1}"
        args.card.write_text(
            f"{head}{VALIDATION_MARK}\n\nHeld-out rendered sequences ({sizes}), "
            f"`python -m export.train.validate` with models {', '.join(str(m) for m in args.model)}:\n\n{table}\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
