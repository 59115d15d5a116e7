"""Export of a ``VONet`` of any width to ``encoder.onnx``, ``update.onnx`` and ``model.json`` (the contract of
``contract.py``).

``export_model(model, out, source)`` is the entry point for code that has a model in hand (a training script
exporting its checkpoints); ``python -m export`` calls it for official checkpoints and random models.
"""

import warnings
from pathlib import Path

import numpy as np
import onnx
import torch

from ..nets.arch import REFERENCE, architecture
from ..nets.checkpoint import VONet, perturb_layer_norms, random_init
from ..nets.encoder import DasFeat
from ..nets.sphereconv import flat_stem_index
from ..reference.graph import sliding_window_edges, update_inputs
from . import contract

# Shapes used only to trace the graphs; every size is dynamic in the exported files.
TRACE_IMAGE = (1, 3, 32, 64)
TRACE_FRAMES = 3


def _save(torch_module: torch.nn.Module, args: tuple, path: Path, inputs, outputs, dynamic_axes) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript-based exporter announces its deprecation
        torch.onnx.export(
            torch_module,
            args,
            str(path),
            dynamo=False,
            opset_version=contract.OPSET,
            input_names=list(inputs),
            output_names=list(outputs),
            dynamic_axes=dynamic_axes,
            do_constant_folding=True,
        )
    model = onnx.load(str(path))
    model.ir_version = contract.IR_VERSION
    model.producer_name = "dvo360-export"
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))
    contract.check_interface(path, tuple(inputs), tuple(outputs))


def model_dims(model: VONet) -> contract.ModelDims:
    """The widths of ``model``: ``fmap`` and ``imap`` are the encoder's output channels, ``hidden`` the update's
    state width. Raises ``ValueError`` if they cannot run (imap != hidden, or an update whose correlation input is
    not 882 wide)."""
    dims = contract.ModelDims(
        fmap=model.patchify.fmap_dim,
        imap=model.patchify.imap_dim,
        hidden=model.update.norm.normalized_shape[0],
    )
    dims.check("VONet")
    corr_width = model.update.corr[0].in_features
    if corr_width != contract.CORR_DIM:
        raise ValueError(f"VONet: the update reads {corr_width} correlation features, expected {contract.CORR_DIM}")
    return dims


def trace_update_inputs(dims: contract.ModelDims = contract.REFERENCE_DIMS) -> tuple[torch.Tensor, ...]:
    """A small random edge graph in the update graph's input order for a model of widths ``dims`` (used for
    tracing)."""
    ii, jj, kk = sliding_window_edges(TRACE_FRAMES, 4, 13)
    rng = np.random.default_rng(0)
    edges = len(kk)
    dense = {
        "net": rng.standard_normal((edges, dims.hidden)),
        "inp": rng.standard_normal((edges, dims.imap)),
        "corr": rng.standard_normal((edges, contract.CORR_DIM)),
    }
    feeds = {k: v.astype(np.float32) for k, v in dense.items()} | update_inputs(ii, jj, kk)
    return tuple(torch.from_numpy(feeds[name]) for name in contract.UPDATE_INPUTS)


def export_encoder(model: VONet, path: Path) -> None:
    """Write the encoder graph: ``(image, stem_index) -> (fmap, imap)``."""
    image = torch.zeros(TRACE_IMAGE)
    index = torch.from_numpy(flat_stem_index(*TRACE_IMAGE[2:]))
    _save(
        model.patchify,
        (image, index),
        path,
        contract.ENCODER_INPUTS,
        contract.ENCODER_OUTPUTS,
        contract.ENCODER_DYNAMIC_AXES,
    )


def export_update(model: VONet, path: Path) -> None:
    """Write the update graph over a dynamic number of edges."""
    _save(
        model.update,
        trace_update_inputs(model_dims(model)),
        path,
        contract.UPDATE_INPUTS,
        contract.UPDATE_OUTPUTS,
        contract.UPDATE_DYNAMIC_AXES,
    )


def random_init_source(seed: int, dims: contract.ModelDims = contract.REFERENCE_DIMS) -> dict:
    """``model.json`` source of a ``--random-init`` export; the widths are added when they are not the reference's."""
    source = {"random_init": f"random-init seed {seed}", "seed": seed}
    if dims != contract.REFERENCE_DIMS:
        source |= {"dim": dims.hidden, "fmap_dim": dims.fmap}
    return source


def random_model(
    seed: int, dim: int = contract.HIDDEN_DIM, fmap_dim: int = contract.FMAP_DIM, arch: str = REFERENCE
) -> VONet:
    """A random ``VONet`` of context/update width ``dim`` and matching width ``fmap_dim``, in eval mode.

    At the reference widths this is ``checkpoint.random_init(seed)``; at others the same recipe: the modules drawn
    under ``torch.manual_seed(seed)`` (``VONet(dim)``, then ``DasFeat(fmap_dim, dim)`` in place of its encoders
    when ``fmap_dim`` is not 128), LayerNorm scales and offsets perturbed away from 1 and 0. Another ``arch``
    (``nets.arch``) is ``VONet(dim, arch)`` drawn the same way; its matching width is the architecture's, so
    ``fmap_dim`` must be left at 128 there.
    """
    contract.ModelDims(fmap_dim, dim, dim).check("random model")
    if arch != REFERENCE:
        if fmap_dim != contract.FMAP_DIM:
            raise ValueError(f"random model: architecture {arch!r} sets its own matching width")
        torch.manual_seed(seed)
        return perturb_layer_norms(VONet(dim, arch)).eval()
    if (dim, fmap_dim) == (contract.HIDDEN_DIM, contract.FMAP_DIM):
        return random_init(seed)
    torch.manual_seed(seed)
    model = VONet(dim)
    if fmap_dim != contract.FMAP_DIM:
        model.patchify = DasFeat(fmap_dim, dim)
    return perturb_layer_norms(model).eval()


DESCRIPTION = (
    "360DVO networks: DAS-Feat (SphereResNet fnet/inet) and the update operator, exported in float32. "
    "The reference runs them under fp16 autocast; expect differences at the 1e-3 relative level."
)
LIGHT_DESCRIPTION = (
    "dvo360 networks of a lighter architecture than 360DVO's (one spherical encoder trunk for both maps), "
    "with the 360DVO interface and update operator structure, exported in float32."
)


def export_model(model: VONet, out: Path, source: dict, *, name: str | None = None) -> dict:
    """Export ``model`` (a ``VONet`` of any width) into the folder ``out`` as ``encoder.onnx``, ``update.onnx`` and
    ``model.json``, and return the ``model.json`` metadata.

    ``source`` is stored as ``model.json``'s ``source`` (JSON values only), e.g. ``{"checkpoint": path, "sha256":
    hex}`` or a training run's description; ``name`` defaults to the folder's name. ``dims`` is read from the model
    (``model_dims``) and checked against the exported graphs. The model is put in eval mode; its weights are not
    changed. Raises ``ValueError`` for widths the runtime cannot run (imap != hidden).
    """
    out = Path(out)
    dims = model_dims(model)
    out.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    with torch.no_grad():
        export_encoder(model, out / "encoder.onnx")
        export_update(model, out / "update.onnx")
    arch = getattr(model, "arch", REFERENCE)
    if arch == REFERENCE:
        parameters = {"fnet": _count(model.patchify.fnet), "inet": _count(model.patchify.inet)}
        extra, description = {}, DESCRIPTION
    else:
        # Only the lighter architectures state theirs, so that reference models export exactly as before.
        parameters = {"encoder": _count(model.patchify)}
        extra, description = {"architecture": architecture(arch).as_json(arch)}, LIGHT_DESCRIPTION
    extra = {"training_free": False, "parameters": parameters | {"update": _count(model.update)}} | extra
    name = name or out.resolve().name
    return contract.write_model_json(out, name, "learned", description, source, extra, dims)


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
