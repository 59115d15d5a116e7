"""Export a training run's checkpoint as a runtime model folder, with its model card.

``python -m export.train.export RUN OUT`` reads ``RUN/checkpoint.pt`` and ``RUN/log.jsonl`` and writes
``OUT/{encoder.onnx, update.onnx, model.json, README.md}``. ``model.json``'s ``source`` records the run: its
settings, step, wall time, hardware and the checkpoint's sha256. The model card states the data, steps, wall
time, hardware and the final losses (means over the last ``--last`` logged steps); the validation table is
added by ``python -m export.train.validate --card OUT/README.md``.
"""

import argparse
import hashlib
import math
from pathlib import Path

import torch

from ..nets.arch import REFERENCE, architecture
from ..nets.checkpoint import VONet
from ..to_onnx.exporter import export_model
from .data import BROAD_EFFECTS, BROAD_SCENES, FAST_MOTIONS, MOTIONS, SCENES, SLOW_MOTIONS, TRAIN_SEED_BASE
from .loop import CHECKPOINT, LOG, read_log, read_run

VALIDATION_MARK = "## Validation"


def sha256(path: Path) -> str:
    """The SHA-256 of a file as hex, read in blocks."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def load_state(run: Path) -> dict:
    """The checkpoint state of ``run`` (on the CPU)."""
    path = run / CHECKPOINT
    if not path.is_file():
        raise SystemExit(f"{path}: no checkpoint (expected the output folder of python -m export.train)")
    return torch.load(path, map_location="cpu", weights_only=False)


def load_run(run: Path) -> tuple[VONet, dict]:
    """The model of ``run``'s checkpoint (eval mode) and the checkpoint state."""
    state = load_state(run)
    model = VONet(state["settings"]["dim"], state["settings"].get("arch", REFERENCE))
    model.load_state_dict(state["model"])
    return model.eval(), state


def final_losses(run: Path, last: int) -> dict:
    """Means of the last ``last`` logged records (pose-supervised steps only, when there are any) over the keys
    the stage logs."""
    records = read_log(run / LOG)
    if not records:
        raise SystemExit(f"{run / LOG}: no logged steps (train at least --log-every steps before exporting)")
    posed = [r for r in records if not r.get("structure_only", False)] or records
    tail = posed[-last:]
    logged = ("loss", "flow_px", "start_px", "translation", "rotation_deg", "seconds_per_step")
    keys = [k for k in logged if k in tail[0]]
    return {k: sum(r[k] for r in tail) / len(tail) for k in keys} | {"records": len(tail)}


def _losses_text(losses: dict) -> str:
    if "translation" in losses:
        detail = f"translation {losses['translation']:.4f}, rotation {losses['rotation_deg']:.3f} deg"
    else:
        detail = f"from {losses['start_px']:.2f} px before the first update"
    return (
        f"loss {losses['loss']:.3f}, flow {losses['flow_px']:.2f} px, {detail} (means of the last "
        f"{losses['records']} logged steps); {losses['seconds_per_step']:.1f} s per step"
    )


def _graph_text(s: dict) -> str:
    if s.get("stage", "graph") == "matching":
        return (
            f"matching pre-training (`export/train/matching.py`): {s['patches']} patches per frame, every patch to "
            f"every other frame, {s['update_steps']} update runs per clip, no bundle adjustment"
        )
    return (
        f"{s['patches']} patches per frame, {s['init_frames']} frames connected at the start, {s['update_steps']} "
        "update steps per clip, ODBA 2 iterations per step"
    )


def _structure_text(s: dict) -> str:
    if s.get("stage", "graph") != "graph" or not s["structure_only"]:
        return ""
    return f"; first {s['structure_only']} steps structure-only"


def earlier_stages(s: dict) -> list[tuple[Path, dict]]:
    """The runs whose weights this one started from, following ``--init-from`` back, oldest first: ``(run folder,
    record)``, the record read by ``loop.read_run`` (so a run that kept only its ``settings.json`` counts too)."""
    chain = []
    start = s.get("init_from", "")
    while start:
        run = Path(start).parent
        record = read_run(run)
        chain.append((run, record))
        start = record["settings"].get("init_from", "")
    return chain[::-1]


def _start_text(chain: list[tuple[Path, dict]]) -> str:
    """Where the weights started: a row of the card's table, or nothing for a run from scratch."""
    if not chain:
        return ""
    stages = ", then ".join(
        f"`{run}` ({b['settings'].get('stage', 'graph')} stage, step {b['step']} of {b['settings']['steps']}, "
        f"{b['wall_seconds'] / 3600:.2f} h)"
        for run, b in chain
    )
    return f"| started from | the weights of {stages} |\n"


def _arguments(s: dict) -> str:
    keys = (
        "stage",
        "init_from",
        "arch",
        "steps",
        "dim",
        "patches",
        "frames",
        "init_frames",
        "update_steps",
        "structure_only",
        "lr",
        "seed",
        "world",
        "fast_share",
    )
    defaults = {"stage": "graph", "init_from": "", "arch": REFERENCE, "world": "classic"}
    shown = [k for k in keys if k in s and s[k] is not None and not (k in defaults and s[k] == defaults[k])]
    if s.get("world", "classic") != "broad":
        shown = [k for k in shown if k != "fast_share"]
    return " ".join(f"--{k.replace('_', '-')} {s[k]}" for k in shown)


def _reproduce_text(s: dict, step: int, chain: list[tuple[Path, dict]], run: Path) -> str:
    """The commands that train ``run``'s stages again one by one, each under ``ROOT/<run name>`` and started from
    the stage before it there (as ``reproduce`` does), so that none writes into the original runs. Each stops at
    the step its run reached; the last one, exported at ``step``, only where that is short of its schedule."""
    last = f" --stop-at {step}" if step < s["steps"] else ""
    stages = [(stage.name, b["settings"], f" --stop-at {b['step']}") for stage, b in chain] + [(run.name, s, last)]
    lines, before = [], ""
    for name, settings, stop in stages:
        start = f"ROOT/{before}/{CHECKPOINT}" if before else ""
        lines.append(f"python -m export.train --out ROOT/{name} {_arguments(settings | {'init_from': start})}{stop}")
        before = name
    return "\n".join(lines)


def _networks_text(s: dict) -> str:
    arch = s.get("arch", REFERENCE)
    if arch == REFERENCE:
        return (
            f"A learned 360DVO model (DAS-Feat encoders and update operator of width {s['dim']}, matching features "
            "128 wide)"
        )
    spec = architecture(arch)
    return (
        f"A learned model of the `{arch}` architecture (`export/nets/arch.py`: one spherical trunk for both maps, "
        f"stem stride {spec.stem_stride}, {spec.blocks} {spec.block} blocks of width {spec.width}; update operator "
        f"of width {s['dim']} with {spec.update_layers} gated residual layer(s), matching features "
        f"{spec.fmap_dim} wide)"
    )


def _effects_text() -> str:
    """The camera effects of the broad world's clips, with the share of clips that get each."""
    p = BROAD_EFFECTS
    share = {**p, "exposure": (1 - p["auto_exposure"]) * p["exposure"]}
    names = (
        ("auto_exposure", "auto-exposure"),
        ("exposure", "exposure changes"),
        ("blur", "motion blur"),
        ("noise", "sensor noise"),
        ("vignetting", "vignetting"),
        ("seam", "a stitching seam"),
        ("jpeg", "JPEG"),
    )
    listed = ", ".join(f"{text} {round(100 * share[key])} %" for key, text in names)
    return f"{listed}, static starts for {round(100 * p['static_start'])} % of the stop-go and drone clips"


def _data_text(s: dict) -> str:
    """What the run trained on: the first world (three scenes, two motions) or the broad one."""
    clips = (
        f"render seeds from {TRAIN_SEED_BASE} on (validation uses seeds below 1000); {s['size'][0]}x{s['size'][1]}, "
        f"clips of {s['frames']} frames, frame step 1-2"
    )
    if s.get("world", "classic") == "broad":
        return (
            f"`dvo360_rs.synth.render`, the broad world: scenes {', '.join(BROAD_SCENES)}; motions "
            f"{', '.join(SLOW_MOTIONS)}, and with probability {s.get('fast_share', 0.4)} {', '.join(FAST_MOTIONS)} "
            f"(cars at 5-30 frames/s, the others at 15 or 30); {_effects_text()}; {clips}"
        )
    return (
        f"`dvo360_rs.synth.render`: scenes {', '.join(SCENES)}; motions {', '.join(MOTIONS)} (hard 35 %); exposure "
        f"changes 30 %, motion blur 20 %; {clips}"
    )


def model_card(name: str, run: Path, state: dict, losses: dict) -> str:
    s = state["settings"]
    hours = state["wall_seconds"] / 3600
    chain = earlier_stages(s)
    total = (state["wall_seconds"] + sum(b["wall_seconds"] for _, b in chain)) / 3600
    data = _data_text(s)
    optimiser = (
        f"AdamW, one-cycle schedule to {s['lr']} over {s['steps']} steps, weight decay {s['weight_decay']}, gradient "
        f"clip {s['clip_grad']}{_structure_text(s)}"
    )
    return f"""# {name}

{_networks_text(s)}
trained by `python -m export.train` on sequences from dvo360's own renderer only.

| | |
|---|---|
| data | {data} |
| graph | {_graph_text(s)} |
{_start_text(chain)}| optimiser | {optimiser} |
| steps done | {state["step"]} of {s["steps"]} |
| wall time | {hours:.2f} h{f" ({total:.2f} h with the stages it started from)" if chain else ""} |
| hardware | {state["hardware"]} |
| final losses | {_losses_text(losses)} |
| seed | {s["seed"]} |

Reproduce from random weights with one command, `python -m export.train.reproduce {run} ROOT` (resumable:
run it again to continue; it trains every stage again under `ROOT` and exports `ROOT/model`), or stage by stage
(each command resumable with the same `--out`), then `python -m export.train.export ROOT/{run.name} OUT` (and
`python -m export.quantize OUT` for the 8-bit encoder that `encoder_precision = auto` runs on the CPU):

```sh
{_reproduce_text(s, state["step"], chain, run)}
```

{VALIDATION_MARK}

Not yet validated: run `python -m export.train.validate --card {name}/README.md`.
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m export.train.export", description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="the training run folder (--out of python -m export.train)")
    parser.add_argument("out", type=Path, help="model folder to write")
    parser.add_argument("--last", type=int, default=20, help="logged steps averaged for the final losses")
    args = parser.parse_args(argv)
    model, state = load_run(args.run)
    source = {
        "trained": True,
        "trainer": "export/train",
        "run": str(args.run),
        "checkpoint_sha256": sha256(args.run / CHECKPOINT),
        "step": state["step"],
        "wall_seconds": round(state["wall_seconds"], 1),
        "hardware": state["hardware"],
        "settings": state["settings"],
    }
    export_model(model, args.out, source)
    losses = final_losses(args.run, args.last)
    if not all(math.isfinite(v) for v in losses.values()):
        raise SystemExit(f"{args.run}: the logged losses are not finite")
    (args.out / "README.md").write_text(model_card(args.out.resolve().name, args.run, state, losses))
    print(f"exported {args.run} (step {state['step']}) to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
