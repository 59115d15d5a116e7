import os
from collections.abc import Mapping
from types import TracebackType
from typing import Any, Literal, final

import numpy as np
import numpy.typing as npt

from . import batch as batch
from . import synth as synth

__all__ = ["Odometry", "TrackResult", "__version__", "batch", "evaluate", "synth", "track"]

__version__: str

_Path = str | os.PathLike[str]
_Override = str | int | float | bool
_Trajectory = _Path | "TrackResult" | tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]

@final
class TrackResult:
    @property
    def timestamps(self) -> npt.NDArray[np.float64]: ...
    @property
    def poses(self) -> npt.NDArray[np.float64]: ...
    @property
    def points(self) -> npt.NDArray[np.float64]: ...
    @property
    def colors(self) -> npt.NDArray[np.uint8]: ...
    @property
    def stats(self) -> dict[str, Any]: ...
    def save_tum(self, path: _Path) -> None: ...
    def __len__(self) -> int: ...

def track(
    path: _Path,
    *,
    model: _Path | None = None,
    config: _Path = "default",
    overrides: Mapping[str, _Override] | None = None,
    size: str | tuple[int, int] | None = None,
    max_size: tuple[int, int] | None = (1024, 512),
    ba: Literal["auto", "cpu", "gpu"] = "auto",
    provider: Literal["auto", "cpu", "cuda"] = "auto",
    threads: int = 0,
    fps: float = 30.0,
    allow_aspect: bool = False,
    loop_store: _Path | None = None,
) -> TrackResult: ...

@final
class Odometry:
    def __new__(
        cls,
        *,
        model: _Path | None = None,
        config: _Path = "default",
        overrides: Mapping[str, _Override] | None = None,
        ba: Literal["auto", "cpu", "gpu"] = "auto",
        provider: Literal["auto", "cpu", "cuda"] = "auto",
        threads: int = 0,
        loop_store: _Path | None = None,
    ) -> Odometry: ...
    def push(self, image: npt.NDArray[np.uint8], timestamp: float) -> bool: ...
    def trajectory(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def points(self) -> npt.NDArray[np.float64]: ...
    @property
    def frames(self) -> int: ...
    @property
    def closed(self) -> bool: ...
    def finish(self) -> TrackResult: ...
    def close(self) -> None: ...
    def __enter__(self) -> Odometry: ...
    def __exit__(
        self,
        *_exc: type[BaseException] | BaseException | TracebackType | None,
    ) -> bool: ...

def evaluate(
    gt: _Trajectory,
    est: _Trajectory,
    *,
    align: Literal["sim3", "se3", "none"] = "sim3",
    delta: int = 1,
    max_dt: float = ...,
) -> dict[str, Any]: ...
