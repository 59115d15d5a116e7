"""Validation of models on rendered sequences that training never saw: ATE (Sim3), RPE and success per model and
configuration, through the runtime (``target/release/dvo360``).

``python -m export.train.validate --model models/das128 --model models/classic`` renders (once, cached in
``--work``) the held-out sequences, tracks each with every model and configuration, and prints a markdown table
per sequence, a table per motion regime and a summary. Two sets, below the training seeds (``--set``):

- ``history``: the first validation set, kept so that results stay comparable over time — the room, street
  and forest scenes with the easy and the hard motion, seeds 101-106, 200 frames;
- ``broad``: every scene family (indoor, driving, open outdoor, procedural) under every motion regime (walk,
  handheld, helmet, drone, car at 5-30 frames/s, fast spins, stops and starts with a static start), some
  with the consumer-camera effects (noise, vignetting, seam, nadir holder, auto-exposure, JPEG), seeds 201
  onwards, 120 frames.

Each sequence is tracked at the frame rate it was rendered at (``--fps``: an image folder's frames are timed by
it, and the ground truth is matched by time). Success: every frame gets a pose that matches a ground-truth pose and
the ATE is at most ``--success-ate`` percent of the path length.
``--card FILE`` replaces the validation section of a model card with the tables.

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
# The frame rate `dvo360 track` gives an image folder without `--fps`.
DEFAULT_FPS = 30.0

# The broad set: (scene, motion, frames per second, extra `dvo360 synth` options). Regimes group motions.
BROAD = [
    ("room", "handheld", 30, []),
    ("corridor", "helmet", 30, []),
    ("hall", "drone", 30, []),
    ("hall", "stopgo", 30, ["--static-start", "1.5"]),
    ("room", "spin", 30, []),
    ("corridor", "handheld", 30, ["--camera-effects"]),
    ("driving", "car", 10, []),
    ("driving", "car", 5, []),
    ("street", "car", 30, []),
    ("driving", "drone", 30, ["--camera-effects"]),
    ("street", "helmet", 30, []),
    ("field", "handheld", 30, []),
    ("field", "drone", 30, []),
    ("field", "car", 10, []),
    ("forest", "stopgo", 30, ["--static-start", "2"]),
    ("forest", "spin", 30, []),
    ("random", "easy", 30, []),
    ("random", "hard", 30, []),
    ("random", "drone", 30, ["--camera-effects"]),
    ("field", "helmet", 30, ["--camera-effects"]),
]
BROAD_SEED = 201
BROAD_FRAMES = 120
REGIMES = {
    "easy": "walk",
    "handheld": "walk",
    "hard": "hard",
    "helmet": "helmet",
    "drone": "drone",
    "car": "car",
    "spin": "spin",
    "stopgo": "stop-go",
}
FAMILIES = {
    "room": "indoor",
    "corridor": "indoor",
    "hall": "indoor",
    "street": "driving",
    "driving": "driving",
    "forest": "outdoor",
    "field": "outdoor",
    "random": "procedural",
}


def sequences(which: str, history_seed: int, frames: int) -> list[dict]:
    """The held-out sequences of a set (``history``, ``broad`` or ``all``), each with its ``synth`` options."""
    out = []
    if which in ("history", "all"):
        seed = history_seed
        for scene in SCENES:
            for motion in MOTIONS:
                out.append(
                    {
                        "set": "history",
                        "scene": scene,
                        "motion": motion,
                        "seed": seed,
                        "fps": 30,
                        "frames": frames,
                        "extra": [],
                    }
                )
                seed += 1
    if which in ("broad", "all"):
        for k, (scene, motion, fps, extra) in enumerate(BROAD):
            out.append(
                {
                    "set": "broad",
                    "scene": scene,
                    "motion": motion,
                    "seed": BROAD_SEED + k,
                    "fps": fps,
                    "frames": BROAD_FRAMES,
                    "extra": extra,
                }
            )
    return out


def sequence_name(s: dict, size: str) -> str:
    effects = "-camera" if "--camera-effects" in s["extra"] else ""
    return f"{s['scene']}-{s['motion']}-{s['seed']}-{s['fps']}fps{effects}-{size}-{s['frames']}"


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


def sequence_fps(seq: Path) -> float:
    """The frame rate a rendered sequence was made at (its ``settings.json``), 30 where it does not say."""
    try:
        return float(json.loads((seq / "settings.json").read_text())["fps"])
    except (OSError, ValueError, KeyError, TypeError):
        return DEFAULT_FPS


def read_result(seq: Path, est: Path, stats: Path) -> dict:
    gt = np.loadtxt(seq / "groundtruth.tum")
    s = json.loads(stats.read_text())
    e = s["evaluation"]
    posed = len(np.loadtxt(est, ndmin=2))
    return {
        "frames": len(gt),
        "path": path_length(gt),
        "ok": True,
        # Poses compared with the ground truth: a pose whose time matches no ground-truth pose is not one.
        "posed": min(posed, e.get("matched", posed)),
        "ate": e["ate"]["rmse"],
        "rpe_t": e["rpe"]["translation"]["rmse"],
        "rpe_r": e["rpe"]["rotation_deg"]["rmse"],
        "seconds": s.get("wall_s"),
    }


def run_sequence(
    binary: Path,
    seq: Path,
    model: Path,
    config: str,
    tag: str,
    *,
    reuse: bool = False,
    key: dict | None = None,
    fps: float | None = None,
) -> dict:
    """Tracks ``seq`` with ``model`` and ``config`` at the sequence's frame rate (``fps``, by default the one of
    its ``settings.json``), or, with ``reuse``, reads back an earlier track whose record equals ``key``, the
    :func:`fingerprint` of this one, and that frame rate."""
    label = f"{tag}-{Path(config).stem if Path(config).is_file() else config}"
    est, stats, record = seq / f"est-{label}.tum", seq / f"stats-{label}.json", seq / f"run-{label}.json"
    fps = sequence_fps(seq) if fps is None else float(fps)
    key = key if key is not None else fingerprint(binary, model, config)
    timed = key | {"fps": fps}
    if reuse and record.is_file() and est.is_file() and stats.is_file():
        try:
            held = json.loads(record.read_text())
            # A record without a frame rate is of a track timed at the binary's default.
            if held == timed or (fps == DEFAULT_FPS and held == key):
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
        "--fps",
        f"{fps:g}",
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
        record.write_text(json.dumps(timed, indent=1) + "\n")
        return out
    gt = np.loadtxt(seq / "groundtruth.tum")
    return {
        "frames": len(gt),
        "posed": 0,
        "path": path_length(gt),
        "ok": False,
        "error": (done.stderr or done.stdout).strip().splitlines()[-1:] or ["failed"],
    }


def regime_table(rows: list, success_ate: float) -> list[str]:
    """Markdown rows: mean ATE % of path and successes per motion regime (columns) for each model and
    configuration (rows), over the broad set; the history set's mean beside it."""
    regimes = list(dict.fromkeys(REGIMES[m] for _, m, *_ in BROAD))
    combos = list(dict.fromkeys((r[3], r[4]) for r in rows))
    head = "| model | config | history (6) | " + " | ".join(regimes) + " | broad mean | broad success |"
    lines = [head, "|---|---|" + "---|" * (len(regimes) + 3)]
    for model, config in combos:
        mine = [r for r in rows if (r[3], r[4]) == (model, config)]

        def cell(sel: list) -> str:
            if not sel:
                return "—"
            done = [r for r in sel if "ate" in r[5]]
            ates = [100 * r[5]["ate"] / r[5]["path"] for r in done]
            ok = sum(1 for r, a in zip(done, ates) if r[5]["posed"] == r[5]["frames"] and a <= success_ate)
            mean = f"{np.mean(ates):.2f}" if ates else "failed"
            return f"{mean} ({ok}/{len(sel)})"

        hist = [r for r in mine if r[6] == "history"]
        broad = [r for r in mine if r[6] == "broad"]
        cells = [cell([r for r in broad if REGIMES[r[1]] == g]) for g in regimes]
        done = [r for r in broad if "ate" in r[5]]
        ates = [100 * r[5]["ate"] / r[5]["path"] for r in done]
        ok = sum(1 for r, a in zip(done, ates) if r[5]["posed"] == r[5]["frames"] and a <= success_ate)
        mean = f"{np.mean(ates):.2f}" if ates else "—"
        lines.append(f"| {model} | {config} | {cell(hist)} | " + " | ".join(cells) + f" | {mean} | {ok}/{len(broad)} |")
    return lines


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
    p.add_argument("--set", choices=("history", "broad", "all"), default="all", help="which held-out sequences")
    p.add_argument("--seed", type=int, default=101, help="seed of the first sequence of the history set")
    p.add_argument("--frames", type=int, default=200, help="frames of each sequence of the history set")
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
    for spec in sequences(args.set, args.seed, args.frames):
        scene, motion, seed = spec["scene"], spec["motion"], spec["seed"]
        seq = args.work / sequence_name(spec, args.size)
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
                    str(spec["frames"]),
                    "--fps",
                    str(spec["fps"]),
                    "--size",
                    args.size,
                    "--seed",
                    str(seed),
                    *spec["extra"],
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
                    fps=spec["fps"],
                )
                results.setdefault((model.resolve().name, config), []).append(r)
                label = f"{motion}@{spec['fps']}" + ("+camera" if "--camera-effects" in spec["extra"] else "")
                rows.append((scene, motion, seed, model.resolve().name, config, r, spec["set"], label))
                outcome = (
                    f"{100 * r['ate'] / r['path']:.2f} %{' (reused)' if r.get('reused') else ''}"
                    if "ate" in r
                    else f"failed {r.get('error')}"
                )
                print(
                    f"{scene}/{label}/{seed} {model.resolve().name} {config}: {outcome}",
                    file=sys.stderr,
                    flush=True,
                )

    lines = [
        "| scene | motion | seed | model | config | frames posed | ATE [m] | ATE % of path | RPE [m/frame] | "
        "RPE [deg/frame] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scene, _, row_seed, model, config, r, _, label in rows:
        motion = label
        if "ate" in r:
            lines.append(
                f"| {scene} | {motion} | {row_seed} | {model} | {config} | {r['posed']}/{r['frames']} | "
                f"{r['ate']:.3f} | {100 * r['ate'] / r['path']:.2f} | {r['rpe_t']:.4f} | {r['rpe_r']:.3f} |"
            )
        else:
            lines.append(f"| {scene} | {motion} | {row_seed} | {model} | {config} | failed | | | | |")
    lines += ["", *summary(results, args.success_ate)]
    if args.set != "history":
        lines += [
            "",
            "Mean ATE % of path (successes) per motion regime, broad set:",
            "",
            *regime_table(rows, args.success_ate),
        ]
    table = "\n".join(lines)
    print(table)
    if args.card:
        text = args.card.read_text()
        head = text.split(VALIDATION_MARK)[0]
        sizes = f"{args.size}, set {args.set}"
        args.card.write_text(
            f"{head}{VALIDATION_MARK}\n\nHeld-out rendered sequences ({sizes}), "
            f"`python -m export.train.validate` with models {', '.join(str(m) for m in args.model)}:\n\n{table}\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
