from typing import Literal, final

import numpy as np
import numpy.typing as npt

__all__ = ["SynthSequence", "render"]

@final
class SynthSequence:
    @property
    def frames(self) -> npt.NDArray[np.uint8]: ...
    @property
    def inverse_range(self) -> npt.NDArray[np.float32]: ...
    @property
    def timestamps(self) -> npt.NDArray[np.float64]: ...
    @property
    def poses(self) -> npt.NDArray[np.float64]: ...
    @property
    def gains(self) -> npt.NDArray[np.float64]: ...
    def __len__(self) -> int: ...

def render(
    *,
    frames: int = 150,
    scene: Literal["room", "corridor", "hall", "street", "driving", "forest", "field", "random"] = "room",
    motion: Literal["easy", "hard", "handheld", "helmet", "drone", "car", "spin", "stopgo"] = "easy",
    size: tuple[int, int] = ...,
    seed: int = 0,
    fps: float = 30.0,
    exposure: bool = False,
    blur: bool = False,
    auto_exposure: bool = False,
    noise: float | None = None,
    vignetting: float | None = None,
    seam: bool = False,
    nadir: float | None = None,
    jpeg: int | None = None,
    camera_effects: bool = False,
    static_start: float = 0.0,
) -> SynthSequence: ...
