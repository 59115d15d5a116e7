"""Network architectures by name: the reference's (``das``) and lighter ones with the same ONNX interface.

An ``Architecture`` fixes the structure of the encoder and of the update operator's output stage; the width of
the context features and of the update operator (``dim``, the runtime's ``dims.imap`` = ``dims.hidden``) is chosen
separately, as for the reference (``VONet(dim, arch)``). Every architecture takes the same graph inputs and gives
the same outputs (``export/README.md``): fmap and imap at 1/4 resolution, already divided by 4, and the update's
``(net_out, delta, weight)``.

- ``das``: the reference. Two SphereResNets (``fnet`` with instance norm, ``inet`` without), each a 7x7 stride-2
  sphere-sampled stem, two residual blocks at 1/2 resolution and two at 1/4; the update with two gated residual
  layers. Module and parameter names are the reference's, so official checkpoints and ``das128`` load unchanged.
- ``shared``: one trunk of the reference's layout (instance norm) for both maps, with a 1x1 head each.
- ``s4``: one trunk whose sphere-sampled stem has stride 4 (the stem's sample table read at every other
  stride-2 centre), so that every block runs at 1/4 resolution; plain residual blocks.
- ``s4dw``: as ``s4`` with depthwise-separable residual blocks (3x3 depthwise then 1x1 pointwise, twice), wider.
- ``lite`` and ``litedw``: ``s4`` and ``s4dw`` with 64 matching channels and one gated residual layer in the
  update; ``micro`` is ``lite`` with a single residual block.

Every lighter trunk pads its 3x3 convolutions across the seam (the columns wrap around in longitude, the rows
are zero-padded at the poles), as the sphere sampling of the stem already does.
"""

from dataclasses import asdict, dataclass

REFERENCE = "das"


@dataclass(frozen=True)
class Architecture:
    """Structure of a ``VONet`` apart from its width ``dim``.

    ``encoder``: ``dual`` (the reference's two networks) or ``shared`` (one trunk, two 1x1 heads);
    ``stem_stride``: 2 (blocks at 1/2 then 1/4 resolution, the reference's) or 4 (every block at 1/4);
    ``block``: ``basic`` (two 3x3 convolutions) or ``separable`` (two depthwise 3x3 + pointwise 1x1 pairs);
    ``width``: channels of the stem (with stride 2, the second half of the blocks has twice as many);
    ``blocks``: residual blocks after the stem; ``fmap_dim``: matching channels; ``update_layers``: gated
    residual layers at the end of the update operator (the reference's 2).
    """

    encoder: str = "dual"
    stem_stride: int = 2
    block: str = "basic"
    width: int = 32
    blocks: int = 4
    fmap_dim: int = 128
    update_layers: int = 2

    def check(self, name: str) -> None:
        if self.encoder not in ("dual", "shared") or self.stem_stride not in (2, 4):
            raise ValueError(f"architecture {name!r}: unknown encoder {self.encoder!r} or stride {self.stem_stride}")
        if self.block not in ("basic", "separable") or self.update_layers not in (1, 2):
            raise ValueError(f"architecture {name!r}: unknown block {self.block!r} or {self.update_layers} layers")
        if self.encoder == "dual" and (self.stem_stride, self.block, self.width, self.blocks) != (2, "basic", 32, 4):
            raise ValueError(f"architecture {name!r}: the dual encoder is the reference's only")
        if self.stem_stride == 2 and self.blocks % 2:
            raise ValueError(f"architecture {name!r}: a stride-2 stem needs an even number of blocks")

    def as_json(self, name: str) -> dict:
        return {"name": name} | asdict(self)


ARCHITECTURES = {
    "das": Architecture(),
    "shared": Architecture(encoder="shared"),
    "s4": Architecture(encoder="shared", stem_stride=4, width=32, blocks=2),
    "s4dw": Architecture(encoder="shared", stem_stride=4, block="separable", width=64, blocks=3),
    "lite": Architecture(encoder="shared", stem_stride=4, width=32, blocks=2, fmap_dim=64, update_layers=1),
    "litedw": Architecture(
        encoder="shared", stem_stride=4, block="separable", width=64, blocks=3, fmap_dim=64, update_layers=1
    ),
    "micro": Architecture(encoder="shared", stem_stride=4, width=32, blocks=1, fmap_dim=64, update_layers=1),
}
for _name, _arch in ARCHITECTURES.items():
    _arch.check(_name)


def architecture(name: str) -> Architecture:
    """The architecture called ``name``; ``ValueError`` listing the known ones otherwise."""
    try:
        return ARCHITECTURES[name]
    except KeyError:
        raise ValueError(f"unknown architecture {name!r}; known: {', '.join(ARCHITECTURES)}") from None
