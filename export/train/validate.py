"""Validation of models on rendered sequences that training never saw: ATE (Sim3), RPE and success per model and
configuration, through the runtime (``target/release/dvo360``).

``python -m export.train.validate --model models/das128 --model models/classic`` renders (once, cached in
``--work``) the held-out sequences — every scene with the easy and the hard motion, seeds ``--seed`` onwards
(below the training seeds), 512x256, 200 frames — tracks each with every model and configuration, and prints
a markdown table per sequence and a summary. Success: every frame gets a pose and the ATE is at most
``--success-ate`` percent of the path length. ``--card FILE`` replaces the validation section of a model card
with the tables.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from .data import MOTIONS, SCENES
from .export import VALIDATION_MARK

ROOT = Path(__file__).resolve().parents[2]


def path_length(gt: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(gt[:, 1:4], axis=0), axis=1).sum())


def run_sequence(binary: Path, seq: Path, model: Path, config: str, tag: str) -> dict:
    est, stats = seq / f"est-{tag}-{config}.tum", seq / f"stats-{tag}-{config}.json"
    cmd = [str(binary), "track", str(seq / "frames"), "--model", str(model), "--config", config, "--ba", "cpu",
           "--quiet", "--gt", str(seq / "groundtruth.tum"), "--out", str(est), "--stats", str(stats)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    gt = np.loadtxt(seq / "groundtruth.tum")
    out = {"frames": len(gt), "posed": 0, "path": path_length(gt), "ok": done.returncode == 0}
    if done.returncode == 0 and stats.is_file():
        e = json.loads(stats.read_text())["evaluation"]
        out |= {
            "posed": len(np.loadtxt(est, ndmin=2)),
            "ate": e["ate_rmse_m"],
            "rpe_t": e["rpe_translation_rmse_m"],
            "rpe_r": e["rpe_rotation_rmse_deg"],
            "seconds": json.loads(stats.read_text()).get("wall_s"),
        }
    else:
        out["error"] = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["failed"]
    return out


def summary(results: dict, success_ate: float) -> list[str]:
    """Markdown rows of the per-model summary of ``results`` ``{(model, config): [run_sequence result, ...]}``.

    Means are over the runs that could be evaluated, with how many those were when some failed; a failed run
    is never a success.
    """
    lines = [f"| model | config | mean ATE % of path | mean RPE [deg/frame] | success (all posed, ATE ≤ {success_ate:g} %) |",
             "|---|---|---|---|---|"]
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
    args = p.parse_args(argv)
    configs = args.config or ["default", "fast"]
    if not args.binary.is_file():
        raise SystemExit(f"{args.binary} is missing: build it with `make build`")
    for model in args.model:
        if not (model / "model.json").is_file():
            raise SystemExit(f"{model}: not a model folder (no model.json)")

    rows, results = [], {}
    seed = args.seed
    for scene in SCENES:
        for motion in MOTIONS:
            seq = args.work / f"{scene}-{motion}-{seed}-{args.size}-{args.frames}"
            if not (seq / "groundtruth.tum").is_file():
                subprocess.run([str(args.binary), "synth", str(seq), "--scene", scene, "--motion", motion,
                                "--frames", str(args.frames), "--size", args.size, "--seed", str(seed)],
                               check=True, capture_output=True)
            for model in args.model:
                for config in configs:
                    r = run_sequence(args.binary, seq, model, config, model.resolve().name)
                    results.setdefault((model.resolve().name, config), []).append(r)
                    rows.append((scene, motion, seed, model.resolve().name, config, r))
                    print(f"{scene}/{motion}/{seed} {model.resolve().name} {config}: "
                          f"{100 * r['ate'] / r['path']:.2f} %" if "ate" in r else f"... failed {r.get('error')}",
                          file=sys.stderr, flush=True)
            seed += 1

    lines = ["| scene | motion | seed | model | config | frames posed | ATE [m] | ATE % of path | RPE [m/frame] | RPE [deg/frame] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for scene, motion, row_seed, model, config, r in rows:
        if "ate" in r:
            lines.append(f"| {scene} | {motion} | {row_seed} | {model} | {config} | {r['posed']}/{r['frames']} | "
                         f"{r['ate']:.3f} | {100 * r['ate'] / r['path']:.2f} | {r['rpe_t']:.4f} | {r['rpe_r']:.3f} |")
        else:
            lines.append(f"| {scene} | {motion} | {row_seed} | {model} | {config} | failed | | | | |")
    lines += ["", *summary(results, args.success_ate)]
    table = "\n".join(lines)
    print(table)
    if args.card:
        text = args.card.read_text()
        head = text.split(VALIDATION_MARK)[0]
        sizes = f"{args.size}, {args.frames} frames, seeds {args.seed}-{seed - 1}"
        args.card.write_text(f"{head}{VALIDATION_MARK}\n\nHeld-out rendered sequences ({sizes}), "
                             f"`python -m export.train.validate` with models {', '.join(str(m) for m in args.model)}:\n\n{table}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
