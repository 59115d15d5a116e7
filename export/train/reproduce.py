"""``python -m export.train.reproduce RUN ROOT``: trains a model's whole recipe again, from random weights.

A shipped model comes from a chain of runs, each started from the weights of the one before (``--init-from``). The
chain is read from the runs themselves: ``RUN``'s and those its ``--init-from`` leads back to, each from its
``settings.json`` (or its checkpoint, for a run saved before ``settings.json`` existed). Each stage is run again
under ``ROOT/<run name>`` with the settings it was trained with, stopped at the step it had reached, and started
from the stage before it under ``ROOT``; the last stage is then exported to ``ROOT/model`` with its card. Every
stage is a resumable ``python -m export.train`` run, so the same command continues where a previous one stopped
(``--max-minutes`` bounds one invocation). The recipe is the same; the weights match the original bit for bit only
where the original ran without interruptions, since a continued run draws its clip stream from the step it continued
at (see ``export.train.loop``).
"""

import argparse
import sys
import time
from pathlib import Path

from . import export, loop

# Settings that are not arguments of ``python -m export.train``.
_NOT_ARGUMENTS = {"init_from"}


def stages(run: Path) -> list[tuple[Path, dict]]:
    """``(run folder, record)`` of every stage behind ``run``, oldest first, ``run`` last; each record is read by
    ``loop.read_run`` (``settings.json``, or the checkpoint of a run without one), so no stage needs its weights."""
    record = loop.read_run(run)
    return export.earlier_stages(record["settings"]) + [(run, record)]


def _value(value) -> str:
    if isinstance(value, (list, tuple)):
        return "x".join(str(v) for v in value)
    return str(value)


def commands(run: Path, root: Path) -> list[list[str]]:
    """The ``python -m export.train`` arguments that train each stage of ``run`` again under ``root``."""
    chain = stages(run)
    names = [stage.name for stage, _ in chain]
    if len(set(names)) != len(names):
        raise SystemExit(f"{run}: two stages share a folder name ({', '.join(names)}); they would share ROOT/<name>")
    known = {action.dest for action in loop.build_parser()._actions}
    argvs = []
    for i, (stage, state) in enumerate(chain):
        settings = state["settings"]
        unknown = sorted(set(settings) - known - _NOT_ARGUMENTS)
        if unknown:
            raise SystemExit(f"{stage}: settings this trainer does not know: {', '.join(unknown)}")
        argv = ["--out", str(root / stage.name)]
        for key, value in settings.items():
            if key not in _NOT_ARGUMENTS:
                argv += [f"--{key.replace('_', '-')}", _value(value)]
        if i:
            argv += ["--init-from", str(root / names[i - 1] / loop.CHECKPOINT)]
        argv += ["--stop-at", str(state["step"])]
        argvs.append(argv)
    return argvs


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m export.train.reproduce", description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, help="the last stage's run folder, e.g. export/runs/das128o")
    p.add_argument("root", type=Path, help="folder for the new runs (one per stage) and the exported model")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--threads", type=int, default=0, help="CPU threads for torch (0: torch's default)")
    p.add_argument("--max-minutes", type=float, default=0.0, help="stop (with a checkpoint) after this wall time")
    p.add_argument("--checkpoint-minutes", type=float, default=8.0)
    p.add_argument("--log-every", type=int, default=5)
    p.add_argument("--dry-run", action="store_true", help="print the commands without running them")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    argvs = commands(args.run, args.root)
    if args.dry_run:
        for stage in argvs:
            print("python -m export.train " + " ".join(stage))
        print(f"python -m export.train.export {args.root / args.run.name} {args.root / 'model'}")
        return 0
    started = time.monotonic()
    for stage in argvs:
        budget = 0.0
        if args.max_minutes:
            budget = args.max_minutes - (time.monotonic() - started) / 60
            if budget <= 0:
                break
        options = [
            "--device",
            args.device,
            "--threads",
            str(args.threads),
            "--checkpoint-minutes",
            str(args.checkpoint_minutes),
            "--log-every",
            str(args.log_every),
            "--max-minutes",
            str(budget),
        ]
        parsed = loop.build_parser().parse_args(stage + options)
        state = loop.train(parsed)
        if state["step"] < parsed.stop_at:
            break
    else:
        out = args.root / "model"
        export.main([str(args.root / args.run.name), str(out)])
        print(f"reproduce: every stage of {args.run} trained again under {args.root}; the model is {out}")
        return 0
    print(f"reproduce: stopped after {args.max_minutes} min; run the same command again to continue", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
