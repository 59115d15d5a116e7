"""``python -m export``: export 360DVO networks to ONNX.

    python -m export --checkpoint 360dvo.pth --out models/360dvo
    python -m export --random-init 0 --out /tmp/random0
"""

import argparse
import sys
from pathlib import Path

from .checkpoint import CheckpointError, load_checkpoint, random_init
from .contract import sha256_file
from .onnx_export import export_model, random_init_source


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m export", description=__doc__.splitlines()[0])
    weights = parser.add_mutually_exclusive_group(required=True)
    weights.add_argument("--checkpoint", type=Path, help="official 360DVO state dict (e.g. 360dvo.pth)")
    weights.add_argument("--random-init", type=int, metavar="SEED", help="random weights, for tests")
    parser.add_argument("--out", type=Path, required=True, help="output folder, e.g. models/NAME")
    parser.add_argument("--name", help="model name in model.json (default: the output folder's name)")
    args = parser.parse_args(argv)

    if args.checkpoint is not None:
        try:
            model = load_checkpoint(args.checkpoint)
        except CheckpointError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        source = {"checkpoint": str(args.checkpoint), "sha256": sha256_file(args.checkpoint)}
    else:
        model = random_init(args.random_init)
        source = random_init_source(args.random_init)

    meta = export_model(model, args.out, args.name or args.out.resolve().name, source)
    for graph in meta["graphs"].values():
        print(f"wrote {args.out / graph['file']}  sha256 {graph['sha256']}")
    print(f"wrote {args.out / 'model.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
