"""Export of a ``VONet`` to ``encoder.onnx``, ``update.onnx`` and ``model.json`` (the contract of ``contract.py``)."""

import warnings
from pathlib import Path

import numpy as np
import onnx
import torch

from . import contract
from .checkpoint import VONet
from .graph import sliding_window_edges, update_inputs
from .sphereconv import flat_stem_index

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


def trace_update_inputs() -> tuple[torch.Tensor, ...]:
    """A small random edge graph in the update graph's input order (used for tracing)."""
    ii, jj, kk = sliding_window_edges(TRACE_FRAMES, 4, 13)
    rng = np.random.default_rng(0)
    edges = len(kk)
    dense = {
        "net": rng.standard_normal((edges, contract.HIDDEN_DIM)),
        "inp": rng.standard_normal((edges, contract.HIDDEN_DIM)),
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
        trace_update_inputs(),
        path,
        contract.UPDATE_INPUTS,
        contract.UPDATE_OUTPUTS,
        contract.UPDATE_DYNAMIC_AXES,
    )


def random_init_source(seed: int) -> dict:
    """``model.json`` source of a ``--random-init`` export."""
    return {"random_init": f"random-init seed {seed}", "seed": seed}


def export_model(model: VONet, out_dir: Path, name: str, source: dict) -> dict:
    """Export both graphs of ``model`` into ``out_dir`` and write its ``model.json``; returns the metadata."""
    out_dir.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    with torch.no_grad():
        export_encoder(model, out_dir / "encoder.onnx")
        export_update(model, out_dir / "update.onnx")
    description = (
        "360DVO networks: DAS-Feat (SphereResNet fnet/inet) and the update operator, exported in float32. "
        "The reference runs them under fp16 autocast; expect differences at the 1e-3 relative level."
    )
    extra = {
        "training_free": False,
        "parameters": {
            "fnet": _count(model.patchify.fnet),
            "inet": _count(model.patchify.inet),
            "update": _count(model.update),
        },
    }
    return contract.write_model_json(out_dir, name, "learned", description, source, extra)


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
