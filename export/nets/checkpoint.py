"""The reference's network tree (``VONet``) and loading of official checkpoints into it (docs/pipeline.md §12)."""

from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from .arch import REFERENCE, architecture
from .encoder import IMAP_DIM, DasFeat, SharedFeat
from .update import Update

DROPPED_KEY = "update.lmbda"  # a training-only parameter the reference drops before loading
PREFIX = "module."  # DataParallel prefix, stripped by the reference


class VONet(nn.Module):
    """Module tree with the reference's names: ``patchify.{fnet,inet}.*`` and ``update.*`` (94 tensors).

    ``dim`` is the width of the context features and of the update operator (the reference's 384); the
    matching features keep 128 channels. ``arch`` names the architecture (``arch.ARCHITECTURES``): the
    reference's ``das`` has exactly the reference's module tree; the others a ``SharedFeat`` encoder with the
    architecture's matching width and an update with its number of gated residual layers.
    """

    def __init__(self, dim: int = IMAP_DIM, arch: str = REFERENCE):
        super().__init__()
        spec = architecture(arch)
        self.arch = arch
        if arch == REFERENCE:
            self.patchify = DasFeat(imap_dim=dim)
        else:
            self.patchify = SharedFeat(spec, spec.fmap_dim, dim)
        self.update = Update(dim, spec.update_layers)


class CheckpointError(ValueError):
    """A checkpoint that does not match the reference's state dict."""


def prepare_state_dict(raw: Mapping) -> dict[str, torch.Tensor]:
    """The reference's ``load_weights`` preparation: drop ``update.lmbda`` keys, remove ``module.``."""
    return {k.replace(PREFIX, ""): v for k, v in raw.items() if DROPPED_KEY not in k}


def check_state_dict(state: Mapping[str, torch.Tensor], expected: Mapping[str, torch.Tensor], source: str) -> None:
    """Raise ``CheckpointError`` naming ``source`` unless names and shapes match ``expected`` exactly."""
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    mismatched = sorted(
        f"{k}: checkpoint {list(getattr(state[k], 'shape', ()))}, expected {list(expected[k].shape)}"
        for k in set(state) & set(expected)
        if not isinstance(state[k], torch.Tensor) or state[k].shape != expected[k].shape
    )
    if missing or unexpected or mismatched:
        lines = [f"{source} does not match the 360DVO state dict:"]
        sections = (("missing keys", missing), ("unexpected keys", unexpected), ("shape mismatches", mismatched))
        for title, items in sections:
            if items:
                lines.append(f"  {title} ({len(items)}):")
                lines.extend(f"    {item}" for item in items)
        raise CheckpointError("\n".join(lines))


def load_checkpoint(path: Path) -> VONet:
    """Load an official checkpoint as the reference does, strictly, into a ``VONet`` in eval mode."""
    path = Path(path)
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise CheckpointError(f"{path} cannot be read as a PyTorch checkpoint: {err}") from err
    if not isinstance(raw, Mapping):
        raise CheckpointError(f"{path} holds a {type(raw).__name__}, not a state dict")
    model = VONet()
    state = prepare_state_dict(raw)
    check_state_dict(state, model.state_dict(), str(path))
    model.load_state_dict(state, strict=True)
    return model.eval()


def random_init(seed: int) -> VONet:
    """A ``VONet`` drawn under ``torch.manual_seed(seed)``, in eval mode, for tests.

    PyTorch's default initialisation, except that LayerNorm scales and offsets are perturbed away from 1 and 0 so
    that they take part in parity checks.
    """
    torch.manual_seed(seed)
    return perturb_layer_norms(VONet()).eval()


def perturb_layer_norms(model: nn.Module) -> nn.Module:
    """Adds ``0.1 * randn`` to every LayerNorm scale and offset of ``model`` (in place, drawn from torch's global
    generator in module order) and returns it."""
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, nn.LayerNorm):
                module.weight.add_(0.1 * torch.randn_like(module.weight))
                module.bias.add_(0.1 * torch.randn_like(module.bias))
    return model
