"""``python -m export``: export 360DVO networks to ONNX.

python -m export --checkpoint 360dvo.pth --out models/360dvo
python -m export --random-init 0 --out /tmp/random0
python -m export --random-init 0 --dim 128 --fmap-dim 64 --out /tmp/random0-128
python -m export --random-init 0 --arch lite --dim 64 --out /tmp/random0-lite64
"""

import argparse
import sys
from pathlib import Path

from .nets.arch import ARCHITECTURES, REFERENCE
from .nets.checkpoint import CheckpointError, load_checkpoint
from .to_onnx import contract
from .to_onnx.contract import sha256_file
from .to_onnx.exporter import export_model, random_init_source, random_model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m export", description=__doc__.splitlines()[0])
    weights = parser.add_mutually_exclusive_group(required=True)
    weights.add_argument("--checkpoint", type=Path, help="official 360DVO state dict (e.g. 360dvo.pth)")
    weights.add_argument("--random-init", type=int, metavar="SEED", help="random weights, for tests")
    parser.add_argument(
        "--dim",
        type=int,
        metavar="D",
        help=f"with --random-init: context (imap) and update width (default {contract.HIDDEN_DIM})",
    )
    parser.add_argument(
        "--fmap-dim",
        type=int,
        metavar="F",
        help=f"with --random-init: matching-feature (fmap) width (default {contract.FMAP_DIM})",
    )
    parser.add_argument(
        "--arch",
        choices=tuple(ARCHITECTURES),
        help=f"with --random-init: architecture (export/nets/arch.py; default {REFERENCE}, which --fmap-dim widens)",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder, e.g. models/NAME")
    parser.add_argument("--name", help="model name in model.json (default: the output folder's name)")
    args = parser.parse_args(argv)

    if args.checkpoint is not None:
        if args.dim is not None or args.fmap_dim is not None or args.arch is not None:
            parser.error(
                "--dim, --fmap-dim and --arch apply to --random-init only (a checkpoint has the reference's widths)"
            )
        try:
            model = load_checkpoint(args.checkpoint)
        except CheckpointError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        source = {"checkpoint": str(args.checkpoint), "sha256": sha256_file(args.checkpoint)}
    else:
        dim = contract.HIDDEN_DIM if args.dim is None else args.dim
        fmap_dim = contract.FMAP_DIM if args.fmap_dim is None else args.fmap_dim
        for flag, value in (("--dim", dim), ("--fmap-dim", fmap_dim)):
            if value < 1:
                parser.error(f"{flag} {value}: expected a positive width")
        arch = args.arch or REFERENCE
        if arch != REFERENCE:
            if args.fmap_dim is not None:
                parser.error(f"--fmap-dim: architecture {arch} has its own matching width")
            fmap_dim = ARCHITECTURES[arch].fmap_dim
        model = random_model(args.random_init, dim, contract.FMAP_DIM if arch != REFERENCE else fmap_dim, arch)
        source = random_init_source(args.random_init, contract.ModelDims(fmap_dim, dim, dim))
        if arch != REFERENCE:
            source |= {"arch": arch}

    meta = export_model(model, args.out, source, name=args.name)
    for graph in meta["graphs"].values():
        print(f"wrote {args.out / graph['file']}  sha256 {graph['sha256']}")
    dims = meta["dims"]
    print(f"wrote {args.out / 'model.json'}  dims fmap {dims['fmap']}, imap {dims['imap']}, hidden {dims['hidden']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
