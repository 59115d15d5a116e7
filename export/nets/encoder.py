"""DAS-Feat: the two SphereResNet encoders (docs/pipeline.md §3.2-§3.4).

Module and parameter names are the reference's.
"""

import torch
from torch import nn

from .onnx_ops import gather_stem
from .sphereconv import SphereConv2d

DIM = 32
FMAP_DIM = 128
IMAP_DIM = 384
OUTPUT_SCALE = 4.0


def _norm(norm_fn: str, channels: int) -> nn.Module:
    if norm_fn == "instance":
        return nn.InstanceNorm2d(channels)  # no affine, no running statistics, eps 1e-5
    if norm_fn == "none":
        return nn.Sequential()
    raise ValueError(f"unknown norm_fn {norm_fn!r}")


class ResidualBlock(nn.Module):
    """Two 3x3 convolutions with norm and ReLU, plus a 1x1 stride-2 projection when downsampling."""

    def __init__(self, in_planes: int, planes: int, norm_fn: str, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_planes, planes, kernel_size=3, padding=1, stride=stride)
        self.conv2 = nn.Conv2d(planes, planes, kernel_size=3, padding=1)
        self.relu = nn.ReLU()
        self.norm1 = _norm(norm_fn, planes)
        self.norm2 = _norm(norm_fn, planes)
        self.downsample = None
        if stride != 1:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_planes, planes, kernel_size=1, stride=stride), _norm(norm_fn, planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.norm1(self.conv1(x)))
        y = self.relu(self.norm2(self.conv2(y)))
        if self.downsample is not None:
            x = self.downsample(x)
        return self.relu(x + y)


class SphericalEncoder(nn.Module):
    """BasicEncoder4 with a spherical stem: 1/4-resolution features of ``output_dim`` channels.

    ``forward`` takes the gathered, tap-major stem samples ``(N, 3, 49, h1, w1)`` and returns the raw (unscaled)
    map.
    """

    def __init__(self, output_dim: int, norm_fn: str):
        super().__init__()
        self.conv1 = SphereConv2d(3, DIM)
        self.norm1 = _norm(norm_fn, DIM)
        self.relu1 = nn.ReLU()
        self.layer1 = nn.Sequential(ResidualBlock(DIM, DIM, norm_fn), ResidualBlock(DIM, DIM, norm_fn))
        self.layer2 = nn.Sequential(
            ResidualBlock(DIM, 2 * DIM, norm_fn, stride=2), ResidualBlock(2 * DIM, 2 * DIM, norm_fn)
        )
        self.conv2 = nn.Conv2d(2 * DIM, output_dim, kernel_size=1)

    def forward(self, stem: torch.Tensor) -> torch.Tensor:
        x = self.relu1(self.norm1(self.conv1(stem)))
        return self.conv2(self.layer2(self.layer1(x)))


class DasFeat(nn.Module):
    """The reference's ``patchify`` networks: matching ``fnet`` (instance norm) and context ``inet`` (no norm).

    ``forward(image, stem_index)`` is the encoder graph: ``image`` is the normalised BGR frame ``(N, 3, H, W)``,
    ``stem_index`` the ``int32`` table of ``sphereconv.flat_stem_index(H, W)``. Returns ``(fmap, imap)``, both
    already divided by 4.
    """

    def __init__(self, fmap_dim: int = FMAP_DIM, imap_dim: int = IMAP_DIM):
        super().__init__()
        self.fnet = SphericalEncoder(fmap_dim, "instance")
        self.inet = SphericalEncoder(imap_dim, "none")

    def forward_stem(self, stem: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both maps from already gathered stem samples ``(N, 3, 49, h1, w1)``."""
        return self.fnet(stem) / OUTPUT_SCALE, self.inet(stem) / OUTPUT_SCALE

    def forward(self, image: torch.Tensor, stem_index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_stem(gather_stem(image, stem_index))
