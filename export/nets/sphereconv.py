"""SphereConv2d: the spherical 7x7 stride-2 stem of both DAS-Feat encoders (docs/pipeline.md §3.1).

The reference samples the image on a per-resolution grid with ``F.grid_sample(mode='nearest',
align_corners=True)`` and convolves the sampled tensor with stride 7. Nearest sampling is a gather, so the grid
reduces to an integer index table into the ``H x W`` plane. ``stem_index`` computes that table exactly as the
reference's grid and ``grid_sample`` do, quirks included:

- the grid is built in float64 and cast to float32 before the source index is computed in float32;
- longitudes use plain ``arctan`` (not ``atan2``) and wrap with a floating modulo ``W``;
- the grid is normalised by ``W`` but un-normalised by ``W - 1`` (align corners), which pulls columns left by up
  to one pixel; rows likewise;
- the stride-2 centres are the even rows and columns; the layer's ``padding=3`` is ignored.

The table only depends on ``(H, W)``: the runtime computes it once per resolution and feeds it to the encoder
graph, which gathers the stem input itself (see ``export/README.md``). The graph takes it **tap-major**,
``(49, h1, w1)`` (kernel tap ``(r+3)*7 + (c+3)`` first), so that the stride-7 convolution becomes a 1x1
convolution over 147 channels and needs no im2col buffer.
"""

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

KERNEL = 7
HALF = KERNEL // 2


def stem_size(height: int, width: int) -> tuple[int, int]:
    """Output size ``(h1, w1)`` of the stride-2 stem for an ``height x width`` input."""
    return -(-height // 2), -(-width // 2)


def sphere_grid(height: int, width: int) -> np.ndarray:
    """The reference ``grid_sample`` grid, shape ``(1, 7*h1, 7*w1, 2)``, float32, channels ``(g_x, g_y)``.

    Element ``[0, a*7 + r + 3, b*7 + c + 3]`` is the kernel tap ``(r, c)`` of output pixel ``(a, b)``.
    """
    h1, w1 = stem_size(height, width)
    offsets = np.arange(-HALF, HALF + 1, dtype=np.float64)
    d_lat = np.pi / height
    d_lon = 2 * np.pi / width
    # Tangent-plane offsets; the cos of the row term uses the longitude step, as in SphereNet.
    ker_x, ker_y = np.meshgrid(np.tan(offsets * d_lon), np.tan(offsets * d_lat) / np.cos(offsets * d_lon))
    rho = np.sqrt(ker_x**2 + ker_y**2)
    rho[HALF, HALF] = 1e-8
    nu = np.arctan(rho)
    cos_nu, sin_nu = np.cos(nu), np.sin(nu)

    lat_c = ((np.arange(0, height, 2) / height) - 0.5) * np.pi  # (h1,)
    lon_c = ((np.arange(0, width, 2) / width) - 0.5) * (2 * np.pi)  # (w1,)
    sin_c = np.sin(lat_c)[:, None, None]
    cos_c = np.cos(lat_c)[:, None, None]
    lat = np.arcsin(cos_nu * sin_c + ker_y * sin_nu * cos_c / rho)  # (h1, 7, 7)
    lon_off = np.arctan(ker_x * sin_nu / (rho * cos_c * cos_nu - ker_y * sin_c * sin_nu))  # (h1, 7, 7)
    lon = lon_off[:, None, :, :] + lon_c[None, :, None, None]  # (h1, w1, 7, 7)

    p_y = (lat / np.pi + 0.5) * height
    p_x = ((lon / (2 * np.pi) + 0.5) * width) % width
    g_x = 2 * p_x / width - 1  # (h1, w1, r, c)
    g_y = np.broadcast_to((2 * p_y / height - 1)[:, None], g_x.shape)
    grid = np.stack([g_x, g_y], axis=-1).transpose(0, 2, 1, 3, 4)  # (h1, r, w1, c, 2)
    return grid.reshape(1, h1 * KERNEL, w1 * KERNEL, 2).astype(np.float32)


def _source_index(g: np.ndarray, size: int) -> np.ndarray:
    """``grid_sample``'s nearest source index with align corners: float32 arithmetic, round half to even."""
    return np.rint((g + np.float32(1)) * np.float32((size - 1) / 2)).astype(np.int64)


def stem_index(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Source ``(rows, cols)`` of every stem sample, each ``int64`` of shape ``(7*h1, 7*w1)``."""
    grid = sphere_grid(height, width)[0]
    return _source_index(grid[..., 1], height), _source_index(grid[..., 0], width)


def to_taps(grid_layout):
    """Rearrange ``(..., 7*h1, 7*w1)`` (element ``[a*7 + r, b*7 + c]``) to tap-major ``(..., 49, h1, w1)``.

    Works on ``numpy`` arrays and ``torch`` tensors alike.
    """
    *lead, rows, cols = grid_layout.shape
    h1, w1 = rows // KERNEL, cols // KERNEL
    split = grid_layout.reshape(*lead, h1, KERNEL, w1, KERNEL)
    n = len(lead)
    order = (*range(n), n + 1, n + 3, n, n + 2)
    moved = split.transpose(order) if isinstance(split, np.ndarray) else split.permute(order)
    return moved.reshape(*lead, KERNEL * KERNEL, h1, w1)


def flat_stem_index(height: int, width: int) -> np.ndarray:
    """The encoder's ``stem_index`` input: ``rows * W + cols``, tap-major, ``int32`` of shape ``(49, h1, w1)``."""
    rows, cols = stem_index(height, width)
    return np.ascontiguousarray(to_taps(rows * width + cols)).astype(np.int32)


def reference_stem(image: torch.Tensor) -> torch.Tensor:
    """The stem input computed the reference's way, ``grid_sample`` on the float32 grid, tap-major.

    Returns ``(N, 3, 49, h1, w1)``.
    """
    n, _, height, width = image.shape
    grid = torch.from_numpy(sphere_grid(height, width)).expand(n, -1, -1, -1)
    return to_taps(F.grid_sample(image, grid, mode="nearest", align_corners=True, padding_mode="zeros"))


class SphereConv2d(nn.Conv2d):
    """7x7 stride-2 spherical convolution over the gathered, tap-major stem input.

    Parameters are those of ``nn.Conv2d(3, 32, 7, stride=2, padding=3)`` (same state-dict entries). ``forward``
    takes the samples ``(N, 3, 49, h1, w1)`` (from ``onnx_ops.gather_stem`` or ``reference_stem``); weighting
    them is the reference's stride-7 convolution of the sampled image, written as a 1x1 convolution.
    """

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__(in_channels, out_channels, kernel_size=KERNEL, stride=2, padding=HALF)

    def forward(self, taps: torch.Tensor) -> torch.Tensor:
        return F.conv2d(taps.flatten(1, 2), self.weight.flatten(1)[:, :, None, None], self.bias)
