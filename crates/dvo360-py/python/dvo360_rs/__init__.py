"""dvo360_rs: monocular 360° visual odometry from Python (bindings to the dvo360 Rust crates)."""

from . import batch, synth
from ._native import Odometry, TrackResult, __version__, evaluate, track

__all__ = ["Odometry", "TrackResult", "__version__", "batch", "evaluate", "synth", "track"]
