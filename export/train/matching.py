"""Matching pre-training: the encoders and the update operator learn to find and refine correspondences first,
without the bundle adjustment, at a fraction of the unrolled graph's cost per supervised edge.

Every patch of every frame of a clip is paired with every other frame (edge order: by patch, then target
frame). Its nine pixels start at their ground-truth reprojection into the target frame moved by one random offset
per edge: most small (a normal of ``small`` px per axis), some larger (``medium``), and a share ``far_share`` far
off (``far`` to ``2 far`` px, beyond both correlation windows, where nothing can be found). The update operator
then runs ``steps`` times, the pixels moving by its own ``delta`` between runs as the bundle adjustment would
move them (the hidden state carried, the coordinates detached), as in a recurrent flow refinement.

Loss per run, summed over runs: the mean endpoint error at the patch centre, ``|delta - (gt - coords)|``
(longitude wrapped), over the edges that started within reach (not far), plus ``weight_loss`` times the mean
Gaussian negative log-likelihood of the remaining error under the predicted weight as a precision, per axis
``w e^2 - log w`` (error detached, clamped to ``clamp`` px). That term sets each weight to ``1 / e^2``, capped at
1 by the sigmoid: the confidence means the same thing on every edge, far ones included, and the bundle
adjustment reads it as an inverse variance in px^-2.
"""

from dataclasses import dataclass

import torch

from ..nets.checkpoint import VONet
from . import corr, geometry
from .data import Clip
from .model import UPDATE_GRAPH_INPUTS, _graph_tensors, encode_patches


@dataclass(frozen=True)
class MatchSettings:
    """Size and offsets of a matching step."""

    patches: int = 96
    steps: int = 3
    small: float = 1.0
    medium: float = 4.0
    medium_share: float = 0.35
    far: float = 16.0
    far_share: float = 0.15
    weight_loss: float = 0.1
    clamp: float = 10.0
    seam_aware: bool = True


@dataclass
class MatchLog:
    flow: float  # mean endpoint error (px) of the last run over the reachable edges
    start: float  # the same before the first run
    weight_near: float  # mean weight of the last run over reachable edges whose error is below 1 px
    weight_far: float  # mean weight of the last run over the far edges
    edges: int


def draw_offsets(edges: int, settings: MatchSettings, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Offsets ``(E, 2)`` in px and the mask ``(E,)`` of far ones (see the module doc)."""
    kind = torch.rand(edges, generator=generator)
    far = kind < settings.far_share
    medium = (kind >= settings.far_share) & (kind < settings.far_share + settings.medium_share)
    sigma = torch.where(medium, settings.medium, settings.small)
    offsets = torch.randn(edges, 2, generator=generator) * sigma[:, None]
    angle = 2 * torch.pi * torch.rand(edges, generator=generator)
    radius = settings.far * (1 + torch.rand(edges, generator=generator))
    ring = torch.stack([radius * angle.cos(), radius * angle.sin()], dim=-1)
    return torch.where(far[:, None], ring, offsets), far


def match_step(net: VONet, clip: Clip, settings: MatchSettings, generator: torch.Generator):
    """Runs the matching refinement on ``clip``; returns the total loss (a scalar tensor) and a ``MatchLog``."""
    n = clip.images.shape[0]
    m = settings.patches
    fmap, k, gmap, ctx, pixels, gt_d, pyramid = encode_patches(net, clip, m, generator)
    pixels = pixels.permute(0, 2, 3, 1).reshape(-1, 9, 2)  # (K, 9, 2)
    gt_d = gt_d.reshape(n * m, 9)

    # Every patch to every other frame.
    source = torch.arange(n).repeat_interleave(m)
    kk = torch.arange(n * m).repeat_interleave(n - 1)
    ii = source[kk]
    others = torch.stack([torch.cat([torch.arange(f), torch.arange(f + 1, n)]) for f in range(n)])  # (n, n-1)
    jj = others[ii, torch.arange(len(kk)) % (n - 1)]
    graph_inputs = _graph_tensors(ii, jj, kk)
    with torch.no_grad():
        gt = geometry.reproject(clip.rotation, clip.translation, pixels[kk], gt_d[kk].clamp(min=1e-3), ii, jj, k)
        offsets, far = draw_offsets(len(kk), settings, generator)
        coords = gt + offsets[:, None, :]
        coords = torch.stack([torch.remainder(coords[..., 0], k.width), coords[..., 1]], dim=-1)
        keep = torch.isfinite(gt).all(dim=-1).all(dim=-1)
    near = keep & ~far
    gt_centre = gt[:, 4]

    def centre_error(delta: torch.Tensor, at: torch.Tensor) -> torch.Tensor:
        return geometry.wrap_difference(at[:, 4] + delta - gt_centre, k.width, settings.seam_aware)

    start = centre_error(torch.zeros(len(kk), 2), coords)[near].norm(dim=-1).mean()
    net_state = torch.zeros(len(kk), ctx.shape[1])
    total = torch.zeros(())
    for _ in range(settings.steps):
        grid = coords.reshape(-1, 3, 3, 2).permute(0, 3, 1, 2)  # (E, 2, 3, 3)
        correlation = corr.correlation(gmap, fmap, grid, kk, jj, wrap=settings.seam_aware, pyramid=pyramid)
        net_state, delta, weight = net.update(
            net_state, ctx[kk], correlation, *(graph_inputs[name] for name in UPDATE_GRAPH_INPUTS)
        )
        err = centre_error(delta, coords)  # (E, 2)
        flow = err[near].norm(dim=-1).mean()
        e2 = err.detach().clamp(-settings.clamp, settings.clamp).square()
        nll = (weight * e2 - torch.log(weight + 1e-6)).sum(dim=-1)[keep].mean()
        total = total + flow + settings.weight_loss * nll
        coords = (coords + delta.detach()[:, None, :]).detach()
        coords = torch.stack([torch.remainder(coords[..., 0], k.width), coords[..., 1]], dim=-1)
    with torch.no_grad():
        good = near & (err.norm(dim=-1) < 1.0)
        mean_w = weight.mean(dim=-1)
        log = MatchLog(
            flow=float(flow),
            start=float(start),
            weight_near=float(mean_w[good].mean()) if bool(good.any()) else float("nan"),
            weight_far=float(mean_w[keep & far].mean()) if bool((keep & far).any()) else float("nan"),
            edges=len(kk),
        )
    return total, log
