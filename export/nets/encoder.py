"""DAS-Feat: the two SphereResNet encoders (docs/pipeline.md §3.2-§3.4).

Module and parameter names are the reference's.
"""

import torch
import torch.nn.functional as F
from torch import nn

from .onnx_ops import gather_pixels, gather_stem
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


class SeamConv2d(nn.Conv2d):
    """A 3x3 convolution padded across the seam: columns wrap around (longitude), rows are zero-padded (poles).

    Same parameters as ``nn.Conv2d(in, out, 3, stride, padding=1, groups=groups)``.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1, groups: int = 1):
        super().__init__(in_channels, out_channels, kernel_size=3, stride=stride, padding=(1, 0), groups=groups)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(torch.cat([x[..., -1:], x, x[..., :1]], dim=-1))


def _conv3x3(in_planes: int, planes: int, stride: int = 1, seam: bool = False, groups: int = 1) -> nn.Conv2d:
    if seam:
        return SeamConv2d(in_planes, planes, stride=stride, groups=groups)
    return nn.Conv2d(in_planes, planes, kernel_size=3, padding=1, stride=stride, groups=groups)


class ResidualBlock(nn.Module):
    """Two 3x3 convolutions with norm and ReLU, plus a 1x1 stride-2 projection when downsampling.

    ``seam=True`` pads the 3x3 convolutions across the seam (``SeamConv2d``) instead of with zeros (the
    reference's); the parameters are the same.
    """

    def __init__(self, in_planes: int, planes: int, norm_fn: str, stride: int = 1, seam: bool = False):
        super().__init__()
        self.conv1 = _conv3x3(in_planes, planes, stride, seam)
        self.conv2 = _conv3x3(planes, planes, 1, seam)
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


class SeparableBlock(nn.Module):
    """Residual block of two depthwise-separable 3x3 convolutions (3x3 depthwise across the seam, then 1x1
    pointwise), each followed by instance norm, ReLU after the first and after the sum; a 1x1 stride-2
    projection when downsampling."""

    def __init__(self, in_planes: int, planes: int, stride: int = 1):
        super().__init__()
        self.dw1 = SeamConv2d(in_planes, in_planes, stride=stride, groups=in_planes)
        self.pw1 = nn.Conv2d(in_planes, planes, kernel_size=1)
        self.dw2 = SeamConv2d(planes, planes, groups=planes)
        self.pw2 = nn.Conv2d(planes, planes, kernel_size=1)
        self.norm1 = nn.InstanceNorm2d(planes)
        self.norm2 = nn.InstanceNorm2d(planes)
        self.relu = nn.ReLU()
        self.downsample = None
        if stride != 1 or in_planes != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_planes, planes, kernel_size=1, stride=stride), nn.InstanceNorm2d(planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.norm1(self.pw1(self.dw1(x))))
        y = self.norm2(self.pw2(self.dw2(y)))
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
        self.fmap_dim, self.imap_dim = fmap_dim, imap_dim
        self.fnet = SphericalEncoder(fmap_dim, "instance")
        self.inet = SphericalEncoder(imap_dim, "none")

    def forward_stem(self, stem: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both maps from already gathered stem samples ``(N, 3, 49, h1, w1)``."""
        return self.fnet(stem) / OUTPUT_SCALE, self.inet(stem) / OUTPUT_SCALE

    def forward(self, image: torch.Tensor, stem_index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_stem(gather_stem(image, stem_index))


class SharedFeat(nn.Module):
    """One spherical trunk (instance norm, seam-padded blocks) for both maps, with a 1x1 head each.

    The stem is the reference's sphere-sampled 7x7 convolution (the same samples and the same parameters as
    ``SphereConv2d``). With ``stem_stride == 4`` it is evaluated at every other centre of the stride-2 sample
    table (``stem_index[:, ::2, ::2]``: the same sphere samples around the image pixels ``(4a, 4b)``), so every
    block runs at 1/4 resolution; with 2, the blocks follow the reference's layout (half at 1/2 resolution, then
    a stride-2 block to twice the width). Same interface as ``DasFeat``: ``forward(image, stem_index) -> (fmap,
    imap)``, both already divided by 4 (the division is folded into the heads' weights).

    In the graph the stem gathers whole pixels, channels last (``gather_pixels`` with the table transposed to
    ``(h1, w1, 49)``), and weights the ``49 x 3`` samples of each output with one ``MatMul``: half the time of
    the reference's per-value gather and 1x1 convolution.
    """

    def __init__(self, arch, fmap_dim: int, imap_dim: int):
        super().__init__()
        self.fmap_dim, self.imap_dim = fmap_dim, imap_dim
        self.stem_stride = arch.stem_stride
        width = arch.width
        self.conv1 = SphereConv2d(3, width)
        self.norm1 = nn.InstanceNorm2d(width)
        self.relu1 = nn.ReLU()

        def block(cin: int, cout: int, stride: int) -> nn.Module:
            if arch.block == "separable":
                return SeparableBlock(cin, cout, stride)
            return ResidualBlock(cin, cout, "instance", stride, seam=True)

        if arch.stem_stride == 4:
            layers = [block(width, width, 1) for _ in range(arch.blocks)]
            out = width
        else:
            half = arch.blocks // 2
            out = 2 * width
            layers = [block(width, width, 1) for _ in range(half)]
            layers += [block(width, out, 2)] + [block(out, out, 1) for _ in range(half - 1)]
        self.layers = nn.Sequential(*layers)
        self.fhead = nn.Conv2d(out, fmap_dim, kernel_size=1)
        self.ihead = nn.Conv2d(out, imap_dim, kernel_size=1)

    def _maps(self, samples: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both maps from the stem samples channels last, ``(N, h, w, 49, 3)`` (tap, then colour)."""
        weight = self.conv1.weight.permute(0, 2, 3, 1).flatten(1)  # (width, 49 * 3), tap-major like the samples
        x = (samples.flatten(3) @ weight.t() + self.conv1.bias).permute(0, 3, 1, 2)
        x = self.layers(self.relu1(self.norm1(x)))
        heads = ((self.fhead.weight, self.fhead.bias), (self.ihead.weight, self.ihead.bias))
        fmap, imap = (F.conv2d(x, w / OUTPUT_SCALE, b / OUTPUT_SCALE) for w, b in heads)
        return fmap, imap

    def forward_stem(self, stem: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both maps from the gathered stride-2 stem samples ``(N, 3, 49, h1, w1)`` (``reference_stem``)."""
        if self.stem_stride == 4:
            stem = stem[..., ::2, ::2]
        return self._maps(stem.permute(0, 3, 4, 2, 1))

    def forward(self, image: torch.Tensor, stem_index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.stem_stride == 4:
            stem_index = stem_index[:, ::2, ::2]  # only the samples the stride-4 stem reads
        pixels = image.flatten(2).transpose(1, 2)  # (N, H*W, 3)
        return self._maps(gather_pixels(pixels, stem_index.permute(1, 2, 0)))
