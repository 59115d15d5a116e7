"""The stem gather, with its ONNX form written by hand.

``gather_stem`` is a ``torch.autograd.Function`` whose ``forward`` runs in PyTorch and whose ``symbolic`` is what
the (TorchScript-based) ONNX exporter emits: one ``Gather`` on the flattened image plane with the ``int32``
tap-major index table as indices, so that no ``int64`` copy of the 22.6 M-entry table (1920x960) is made.
"""

import torch


def _i64(g, values: list[int]):
    return g.op("Constant", value_t=torch.tensor(values, dtype=torch.int64))


class _GatherStem(torch.autograd.Function):
    @staticmethod
    def forward(ctx, image: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        return image.flatten(2)[:, :, index.long()]

    @staticmethod
    def symbolic(g, image, index):
        batch_channels = g.op("Slice", g.op("Shape", image), _i64(g, [0]), _i64(g, [2]))
        flat = g.op("Reshape", image, g.op("Concat", batch_channels, _i64(g, [-1]), axis_i=0))
        return g.op("Gather", flat, index, axis_i=2)


def gather_stem(image: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``out[n, ch, t, a, b] = image[n, ch].flat[index[t, a, b]]``: the stem samples, ``(N, 3, 49, h1, w1)``."""
    return _GatherStem.apply(image, index)


class _GatherPixels(torch.autograd.Function):
    @staticmethod
    def forward(ctx, pixels: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        return pixels[:, index.long()]

    @staticmethod
    def symbolic(g, pixels, index):
        return g.op("Gather", pixels, index, axis_i=1)


def gather_pixels(pixels: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``out[n, ..., ch] = pixels[n, index[...], ch]`` for pixel rows ``(N, H*W, C)``: one ``Gather`` on the
    ``int32`` index in ONNX. Gathering whole pixels (``C`` values per index) rather than single values, as
    ``gather_stem`` does, is about twice as fast in onnxruntime. The pixels take no gradient (they are the image)."""
    return _GatherPixels.apply(pixels, index)
