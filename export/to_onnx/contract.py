"""The ONNX contract shared by every dvo360 model (learned or classic): names, dtypes, symbolic shapes, metadata.

See ``export/README.md`` for the meaning of each tensor. ``describe_graph`` reads the declared inputs and outputs
back from a written file, so ``model.json`` states exactly what the graphs declare. A model's channel widths are its
own (``ModelDims``; the reference's are ``REFERENCE_DIMS``); only the correlation width is fixed.
"""

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import onnx

OPSET = 18
IR_VERSION = 8  # the IR version that introduced opset 18; onnxruntime 1.31 reads IR <= 13
MODEL_FORMAT = 1

# The reference model's widths; a model trained at another width states its own in model.json's ``dims``.
FMAP_DIM = 128
IMAP_DIM = 384
HIDDEN_DIM = 384
CORR_DIM = 882  # 2 levels x 7x7 window x 3x3 patch pixels: the same for every model


@dataclass(frozen=True)
class ModelDims:
    """Channel widths of a model: ``fmap`` ``N x fmap x h x w``, ``imap`` ``N x imap x h x w``, hidden state
    ``E x hidden``. ``imap`` must equal ``hidden``: the update adds ``inp`` to ``net``."""

    fmap: int
    imap: int
    hidden: int

    def check(self, what: str) -> None:
        """Raise ``ValueError`` naming ``what`` unless every width is a positive integer and imap == hidden."""
        widths = {"fmap": self.fmap, "imap": self.imap, "hidden": self.hidden}
        bad = {k: v for k, v in widths.items() if not isinstance(v, int) or isinstance(v, bool) or v < 1}
        if bad:
            raise ValueError(f"{what}: widths must be positive integers, got {bad}")
        if self.imap != self.hidden:
            raise ValueError(
                f"{what}: imap width {self.imap} differs from hidden width {self.hidden}; "
                "the update adds inp to net, so they must be equal"
            )

    def as_json(self) -> dict:
        """``model.json``'s ``dims``: the three widths and the correlation width."""
        return {"fmap": self.fmap, "imap": self.imap, "hidden": self.hidden, "corr": CORR_DIM}


REFERENCE_DIMS = ModelDims(FMAP_DIM, IMAP_DIM, HIDDEN_DIM)

# The width each graph tensor's channel axis (axis 1) must have: a ModelDims field, or "corr" for CORR_DIM.
CHANNEL_WIDTHS = {
    "encoder": {"fmap": "fmap", "imap": "imap"},
    "update": {"net": "hidden", "inp": "imap", "corr": "corr", "net_out": "hidden"},
}

ENCODER_INPUTS = ("image", "stem_index")
ENCODER_OUTPUTS = ("fmap", "imap")
# The update graph's integer and mask inputs, which ``reference.graph.update_inputs`` computes from the edges.
UPDATE_GRAPH_INPUTS = (
    "ix",
    "jx",
    "ix_mask",
    "jx_mask",
    "kk_group",
    "kk_members",
    "kk_member_mask",
    "ij_group",
    "ij_members",
    "ij_member_mask",
)
UPDATE_INPUTS = ("net", "inp", "corr", *UPDATE_GRAPH_INPUTS)
UPDATE_OUTPUTS = ("net_out", "delta", "weight")

# Symbolic dimensions: image N x 3 x H x W, stem table 49 x h1 x w1 with h1 = ceil(H/2), w1 = ceil(W/2),
# features at h = ceil(h1/2), w = ceil(w1/2); E edges.
ENCODER_DYNAMIC_AXES = {
    "image": {0: "N", 2: "H", 3: "W"},
    "stem_index": {1: "h1", 2: "w1"},
    "fmap": {0: "N", 2: "h", 3: "w"},
    "imap": {0: "N", 2: "h", 3: "w"},
}
UPDATE_DYNAMIC_AXES = {
    name: {0: "E"} for name in UPDATE_INPUTS + UPDATE_OUTPUTS if not name.startswith(("kk_m", "ij_m"))
} | {f"{g}_{t}": {0: f"G{g}", 1: f"L{g}"} for g in ("kk", "ij") for t in ("members", "member_mask")}

DIMENSIONS = {
    "N": "batch of frames (the runtime uses 1)",
    "H, W": "input height and width, multiples of 16 (the reference crops to them)",
    "h1, w1": "ceil(H/2), ceil(W/2): size of the stride-2 sphere-conv stem (its index table is 49 x h1 x w1)",
    "h, w": "feature size ceil(ceil(H/2)/2), ceil(ceil(W/2)/2) = H/4, W/4",
    "E": "number of edges, at least 1",
    "Gkk, Lkk": "number of distinct patches among the edges, most edges of one patch",
    "Gij, Lij": "number of distinct (source, target) frame pairs, most edges of one pair",
}


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _dtype_name(elem_type: int) -> str:
    return onnx.helper.tensor_dtype_to_np_dtype(elem_type).name


def _value_info(value: onnx.ValueInfoProto) -> dict:
    dims = value.type.tensor_type.shape.dim
    return {
        "name": value.name,
        "dtype": _dtype_name(value.type.tensor_type.elem_type),
        "shape": [d.dim_param if d.dim_param else d.dim_value for d in dims],
    }


def describe_graph(path: Path) -> dict:
    """File name, sha256, opset, IR version and the declared inputs and outputs of an ONNX file."""
    model = onnx.load(str(path), load_external_data=False)
    return {
        "file": Path(path).name,
        "sha256": sha256_file(path),
        "ir_version": model.ir_version,
        "opset": {o.domain or "ai.onnx": o.version for o in model.opset_import},
        "inputs": [_value_info(v) for v in model.graph.input],
        "outputs": [_value_info(v) for v in model.graph.output],
    }


def check_interface(path: Path, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> None:
    """Fail unless the ONNX file declares exactly these input and output names, in this order."""
    model = onnx.load(str(path), load_external_data=False)
    got_in = tuple(v.name for v in model.graph.input)
    got_out = tuple(v.name for v in model.graph.output)
    if got_in != inputs or got_out != outputs:
        raise RuntimeError(f"{path}: interface {got_in} -> {got_out}, expected {inputs} -> {outputs}")
    if model.ir_version > 13:
        raise RuntimeError(f"{path}: IR version {model.ir_version} is newer than onnxruntime 1.31 reads")


def check_dims(graphs: dict, dims: ModelDims, out_dir: Path) -> None:
    """Raise ``ValueError`` unless every channel axis the graphs declare (``describe_graph`` of ``encoder`` and
    ``update``) has the width ``dims`` gives it; the message names the file, the tensor, expected and found."""
    widths = dims.as_json()
    for graph, tensors in CHANNEL_WIDTHS.items():
        desc = graphs[graph]
        declared = {v["name"]: v["shape"] for v in desc["inputs"] + desc["outputs"]}
        for tensor, field in tensors.items():
            shape = declared.get(tensor)
            found = shape[1] if shape is not None and len(shape) > 1 else None
            if found != widths[field]:
                raise ValueError(
                    f"{Path(out_dir) / desc['file']}: {tensor} has {found} channels (shape {shape}), "
                    f"expected dims.{field} = {widths[field]}"
                )


def write_model_json(
    out_dir: Path,
    name: str,
    kind: str,
    description: str,
    source: dict,
    extra: dict,
    dims: ModelDims = REFERENCE_DIMS,
) -> dict:
    """Write ``out_dir/model.json`` describing ``encoder.onnx`` and ``update.onnx`` in ``out_dir``, a model of
    widths ``dims`` (checked against the graphs' declared shapes)."""
    dims.check(f"model {name!r}")
    graphs = {
        "encoder": describe_graph(out_dir / "encoder.onnx"),
        "update": describe_graph(out_dir / "update.onnx"),
    }
    check_dims(graphs, dims, out_dir)
    meta = {
        "format": "dvo360-model",
        "format_version": MODEL_FORMAT,
        "name": name,
        "kind": kind,
        "description": description,
        "source": source,
        "input": {
            "layout": "NCHW float32, channels in BGR order (OpenCV), no resize",
            "channel_order": "BGR",
            "normalisation": "2*I/255 - 0.5",
            "size_multiple": 16,
        },
        "feature_stride": 4,
        "dims": dims.as_json(),
        "patch_size": 3,
        "correlation": {
            "radius": 3,
            "levels": 2,
            "level_pooling": [1, 4],
            "layout": "corr[e, (((alpha*7 + beta)*3 + p)*3 + q)*2 + level], alpha: x offset, beta: y offset",
        },
        "stem": {
            "kernel": 7,
            "stride": 2,
            "index": "int32 [(r+3)*7 + (c+3), a, b] = rows*W + cols of the nearest sample of kernel tap (r, c), "
            "r, c in -3..3, for stem output (a, b); export.nets.sphereconv.flat_stem_index",
        },
        "onnx": {"opset": OPSET, "ir_version": IR_VERSION, "dimensions": DIMENSIONS},
        "graphs": graphs,
        **extra,
    }
    (out_dir / "model.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta
