"""Rendered 360° sequences with ground truth (frames, inverse-range maps, poses) as numpy arrays."""

from ._native import SynthSequence, render

__all__ = ["SynthSequence", "render"]
