"""``python -m export.quantize MODEL``: 8-bit graphs for a learned model folder, next to its float32 ones.

The encoder's convolutions become ``QLinearConv`` (onnxruntime's static quantization, QOperator format):
weights ``int8`` with one scale per output channel, activations ``uint8`` with one scale and zero point per
tensor, fixed by calibration. On a CPU with AVX-512 VNNI (or AVX-VNNI) onnxruntime runs them with 8-bit dot
products, which is where most of a DAS-Feat frame goes (about 10 GFLOP at 512x256, near the float32 GEMM's peak
already). Instance normalisation, the residual additions and the output division stay in float32.

Calibration frames are rendered from the broad training world (``export.train.data.broad_options``) with seeds
of their own, at 512x256: never the validation set's sequences, never scikit-image's photos. The ranges are the
0.001/99.999 percentiles of each activation over those frames (plain min/max lets a few outliers of the
instance-normalised maps waste most of the 256 levels). ``--nets`` picks which encoders' convolutions are
quantized, and ``--keep-float`` the convolutions that stay in float32 among them. The context encoder (``inet``)
barely moves (about 1 % rms). The matching encoder (``fnet``) moves about 7 % when all of its convolutions are
quantized; every one of them adds 1.5-4.6 % on its own, most of all the stride-2 block's 1x1 downsample and the
spherical stem, which are also among the cheapest. Kept in float32 (the default), the matching map's error is
about 5 % at the same speed. The choice is validated on tracking before a model ships it.

The result is ``MODEL/encoder.int8.onnx`` and a ``graphs.encoder_int8`` entry in ``MODEL/model.json``: the file,
its hash and interface (the float32 encoder's), what was quantized, the calibration, and the output error
against the float32 encoder on held-out frames (rms of the difference over rms of the float32 output).

The update operator (``MODEL/update.int8.onnx``, ``graphs.update_int8``) is quantized dynamically: the weights of
its matrix products in ``int8`` (one scale per matrix), each product's input in ``uint8`` with a scale computed
from the values at run time (``DynamicQuantizeLinear`` + ``MatMulInteger``), so no calibration is needed; layer
norms, gates and the softmax aggregations stay in float32. Its error is measured on random inputs over the
reference's sliding-window edge graph. ``--graphs`` picks which graphs are written (both by default).

The runtime runs them with ``encoder_precision`` / ``update_precision`` = ``auto`` (on the CPU) or ``int8``
(docs/pipeline.md §3.3, §6.5).
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

from .nets.sphereconv import flat_stem_index
from .to_onnx import contract
from .train.data import TRAIN_SEED_BASE, broad_options

ENCODER_INT8_FILE = "encoder.int8.onnx"
ENCODER_GRAPH_KEY = "encoder_int8"
UPDATE_INT8_FILE = "update.int8.onnx"
UPDATE_GRAPH_KEY = "update_int8"
GRAPHS = ("encoder", "update")
# The edge graph of the update's error measure: the sliding window of `fast` (48 patches, lifetime 11) over 12
# keyframes.
UPDATE_ERROR_GRAPH = (12, 48, 11)
NETS = ("fnet", "inet")
# Node-name prefixes of the convolutions ``--keep-float`` leaves in float32 by default (see above).
KEEP_FLOAT = ("/fnet/conv1/", "/fnet/layer2/layer2.0/downsample/")
# Calibration sequences take seeds from here on: above every training run's range (TRAIN_SEED_BASE + run seed *
# 10 000 + sequence), far from the validation set's (below 1 000).
CALIBRATION_SEED_BASE = TRAIN_SEED_BASE + 9_000_000
CALIBRATION_SIZE = (512, 256)
PERCENTILE = 99.999


def normalise(rgb: np.ndarray) -> np.ndarray:
    """An ``(H, W, 3)`` uint8 RGB frame as the encoder's input: ``(1, 3, H, W)`` BGR, ``2 * I / 255 - 0.5``."""
    bgr = rgb[:, :, ::-1].astype(np.float32)
    return np.ascontiguousarray((2.0 * bgr / 255.0 - 0.5).transpose(2, 0, 1)[None])


def calibration_frames(sequences: int, per_sequence: int, seed: int) -> list[np.ndarray]:
    """``sequences`` rendered broad-world sequences, ``per_sequence`` frames of each spread over 30 frames, each
    normalised as the encoder's input."""
    import dvo360_rs.synth  # built into the project's environment by its set-up

    rng = np.random.default_rng(seed)
    span = 30
    out = []
    for s in range(sequences):
        options = broad_options(rng)
        sequence_seed = CALIBRATION_SEED_BASE + seed * 1_000 + s
        seq = dvo360_rs.synth.render(frames=span, size=CALIBRATION_SIZE, seed=sequence_seed, **options)
        for i in np.linspace(0, span - 1, per_sequence).round().astype(int):
            out.append(normalise(seq.frames[i]))
    return out


def conv_nodes(model: onnx.ModelProto, nets: tuple[str, ...]) -> list[str]:
    """Names of the ``Conv`` nodes of the encoders ``nets`` (node names start with ``/fnet/`` or ``/inet/``)."""
    prefixes = tuple(f"/{net}/" for net in nets)
    return [n.name for n in model.graph.node if n.op_type == "Conv" and n.name.startswith(prefixes)]


def run_encoder(path: Path, frames: list[np.ndarray], stem_index: np.ndarray) -> list[list[np.ndarray]]:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    return [session.run(None, {"image": f, "stem_index": stem_index}) for f in frames]


def relative_error(test: list[list[np.ndarray]], reference: list[list[np.ndarray]], k: int) -> float:
    """rms of ``test - reference`` over rms of ``reference``, output ``k``, over all frames."""
    num = sum(float(np.sum((t[k] - r[k]) ** 2)) for t, r in zip(test, reference))
    den = sum(float(np.sum(r[k] ** 2)) for r in reference)
    return float(np.sqrt(num / den))


def read_learned(model_dir: Path) -> dict:
    """``model_dir/model.json`` of a learned model."""
    meta_path = model_dir / "model.json"
    meta = json.loads(meta_path.read_text())
    if meta.get("kind") != "learned":
        raise SystemExit(f"{meta_path}: kind {meta.get('kind')!r}, expected a learned model")
    return meta


def finish_graph(path: Path, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> None:
    """The contract's IR version and producer for a written graph, checked, with the interface ``inputs`` ->
    ``outputs``."""
    graph = onnx.load(str(path))
    graph.ir_version = contract.IR_VERSION
    graph.producer_name = "dvo360-export"
    onnx.checker.check_model(graph, full_check=True)
    onnx.save(graph, str(path))
    contract.check_interface(path, inputs, outputs)


def quantize_update(model_dir: Path, meta: dict) -> dict:
    """Writes ``model_dir/update.int8.onnx``; returns its ``model.json`` entry."""
    from onnxruntime.quantization import QuantType, quantize_dynamic

    from .reference.graph import sliding_window_edges, update_inputs

    source = model_dir / meta["graphs"]["update"]["file"]
    out = model_dir / UPDATE_INT8_FILE
    quantize_dynamic(
        str(source), str(out), weight_type=QuantType.QInt8, per_channel=False, op_types_to_quantize=["MatMul", "Gemm"]
    )
    finish_graph(out, contract.UPDATE_INPUTS, contract.UPDATE_OUTPUTS)
    products = sum(n.op_type == "MatMulInteger" for n in onnx.load(str(out)).graph.node)

    ii, jj, kk = sliding_window_edges(*UPDATE_ERROR_GRAPH)
    rng = np.random.default_rng(0)
    edges, hidden, imap = len(kk), meta["dims"]["hidden"], meta["dims"]["imap"]
    feeds = {
        "net": 0.5 * rng.standard_normal((edges, hidden)),
        "inp": 0.5 * rng.standard_normal((edges, imap)),
        "corr": np.abs(rng.standard_normal((edges, contract.CORR_DIM))),
    }
    feeds = {k: v.astype(np.float32) for k, v in feeds.items()} | update_inputs(ii, jj, kk)
    feeds = {name: feeds[name] for name in contract.UPDATE_INPUTS}
    reference, test = (
        ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, feeds) for path in (source, out)
    )
    error = {name: round(relative_error([test], [reference], k), 5) for k, name in enumerate(contract.UPDATE_OUTPUTS)}
    return contract.describe_graph(out) | {
        "quantized": {
            "products": products,
            "format": "MatMulInteger after DynamicQuantizeLinear (onnxruntime dynamic quantization)",
            "weights": "int8, symmetric, one scale per matrix",
            "activations": "uint8, asymmetric, scale and zero point of each product's input computed at run time",
            "error": error
            | {
                "edges": edges,
                "measure": "rms of (int8 - float32 output) / rms of the float32 output; random net, inp "
                "(normal, sd 0.5) and corr (|normal|) on the sliding-window edge graph of 12 keyframes, 48 "
                "patches each, lifetime 11",
            },
        }
    }


def quantize_encoder(
    model_dir: Path,
    meta: dict,
    nets: tuple[str, ...],
    keep_float: tuple[str, ...],
    sequences: int,
    per_sequence: int,
    seed: int,
) -> dict:
    """Writes ``model_dir/encoder.int8.onnx``; returns its ``model.json`` entry."""
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    source = model_dir / meta["graphs"]["encoder"]["file"]
    frames = calibration_frames(sequences, per_sequence, seed)
    held_out = frames[3::4]
    calibration = [f for i, f in enumerate(frames) if i % 4 != 3]
    stem_index = flat_stem_index(CALIBRATION_SIZE[1], CALIBRATION_SIZE[0]).astype(np.int32)

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.frames = iter(calibration)

        def get_next(self):
            frame = next(self.frames, None)
            return None if frame is None else {"image": frame, "stem_index": stem_index}

    out = model_dir / ENCODER_INT8_FILE
    with tempfile.TemporaryDirectory() as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        # Shape inference only: the graph optimisations would add opset imports the contract does not have.
        quant_pre_process(str(source), str(prepared), skip_optimization=True, skip_symbolic_shape=True)
        every = conv_nodes(onnx.load(str(prepared)), nets)
        unmatched = [p for p in keep_float if not any(n.startswith(p) for n in every)]
        if unmatched:
            raise SystemExit(f"{source}: --keep-float {', '.join(unmatched)} names no convolution of {', '.join(nets)}")
        nodes = [n for n in every if not n.startswith(keep_float)]
        if not nodes:
            raise SystemExit(f"{source}: no convolutions of {', '.join(nets)} (is this a DAS-Feat encoder?)")
        quantize_static(
            str(prepared),
            str(out),
            Reader(),
            quant_format=QuantFormat.QOperator,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.Percentile,
            op_types_to_quantize=["Conv"],
            nodes_to_quantize=nodes,
            extra_options={"CalibPercentile": PERCENTILE},
        )
    finish_graph(out, contract.ENCODER_INPUTS, contract.ENCODER_OUTPUTS)

    reference = run_encoder(source, held_out, stem_index)
    test = run_encoder(out, held_out, stem_index)
    entry = contract.describe_graph(out) | {
        "quantized": {
            "nets": list(nets),
            "convolutions": len(nodes),
            "kept_float": [n for n in every if n not in nodes],
            "format": "QLinearConv (onnxruntime static quantization, QOperator)",
            "weights": "int8, symmetric, one scale per output channel",
            "activations": "uint8, asymmetric, one scale and zero point per tensor",
            "calibration": {
                "frames": len(calibration),
                "sequences": sequences,
                "world": "broad",
                "size": list(CALIBRATION_SIZE),
                "seeds": [CALIBRATION_SEED_BASE + seed * 1_000, CALIBRATION_SEED_BASE + seed * 1_000 + sequences - 1],
                "ranges": f"percentiles {100 - PERCENTILE:g} and {PERCENTILE:g} of each activation",
            },
            "error": {
                "frames": len(held_out),
                "fmap": round(relative_error(test, reference, 0), 5),
                "imap": round(relative_error(test, reference, 1), 5),
                "measure": "rms of (int8 - float32 output) / rms of the float32 output, held-out frames",
            },
        }
    }
    return entry


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m export.quantize", description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, help="a learned model folder (model.json, encoder.onnx, update.onnx)")
    parser.add_argument(
        "--graphs",
        default=",".join(GRAPHS),
        help=f"comma-separated graphs to quantize (default {','.join(GRAPHS)})",
    )
    parser.add_argument(
        "--nets",
        default=",".join(NETS),
        help=f"comma-separated encoders whose convolutions are quantized (default {','.join(NETS)})",
    )
    parser.add_argument(
        "--keep-float",
        help="comma-separated node-name prefixes of convolutions left in float32 "
        f"(default: those of {','.join(KEEP_FLOAT)} in the encoders --nets names; empty: none)",
    )
    parser.add_argument("--sequences", type=int, default=12, help="calibration sequences (default 12)")
    parser.add_argument("--per-sequence", type=int, default=4, help="frames of each (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the calibration sequences (default 0)")
    args = parser.parse_args(argv)
    graphs = tuple(g for g in args.graphs.split(",") if g)
    if not graphs or any(g not in GRAPHS for g in graphs):
        parser.error(f"--graphs {args.graphs!r}: expected a comma-separated subset of {', '.join(GRAPHS)}")
    nets = tuple(n for n in args.nets.split(",") if n)
    unknown = [n for n in nets if n not in NETS]
    if unknown or not nets:
        parser.error(f"--nets {args.nets!r}: expected a comma-separated subset of {', '.join(NETS)}")
    if args.sequences < 1 or args.per_sequence < 1 or args.sequences * args.per_sequence < 4:
        parser.error("--sequences and --per-sequence: at least 4 frames in all (one in four is held out)")
    if args.keep_float is None:
        keep_float = tuple(p for p in KEEP_FLOAT if p.split("/")[1] in nets)
    else:
        keep_float = tuple(p for p in args.keep_float.split(",") if p)
    meta = read_learned(args.model)
    if "encoder" in graphs:
        entry = quantize_encoder(args.model, meta, nets, keep_float, args.sequences, args.per_sequence, args.seed)
        meta["graphs"][ENCODER_GRAPH_KEY] = entry
        error = entry["quantized"]["error"]
        print(
            f"{args.model / ENCODER_INT8_FILE}: {entry['quantized']['convolutions']} convolutions of "
            f"{', '.join(nets)} in int8; output error fmap {error['fmap']:.4f}, imap {error['imap']:.4f} (rms "
            f"relative, {error['frames']} frames)"
        )
    if "update" in graphs:
        entry = quantize_update(args.model, meta)
        meta["graphs"][UPDATE_GRAPH_KEY] = entry
        error = entry["quantized"]["error"]
        print(
            f"{args.model / UPDATE_INT8_FILE}: {entry['quantized']['products']} matrix products in int8; output "
            f"error net_out {error['net_out']:.4f}, delta {error['delta']:.4f}, weight {error['weight']:.4f} (rms "
            f"relative, {error['edges']} edges of random inputs)"
        )
    (args.model / "model.json").write_text(json.dumps(meta, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
