"""The unrolled training graph (docs/pipeline.md §10): patches, a growing graph, update steps, ODBA, losses.

A clip of ``n`` frames is encoded once. Its first ``init_frames`` frames start fully connected (every patch of
those frames to every one of them, self-edges included) from identity poses and random inverse ranges, as the
runtime starts; from step ``init_frames`` on, one frame joins per step, with the pose of the previous frame and
the lower median inverse range of the previous frames' patches, with edges from every older patch to it and from
its patches to every active frame. Each step reprojects every patch pixel, correlates, runs the update operator,
sets ``target = centre + delta`` and runs the differentiable ODBA with pose 0 fixed (no pose free during the
structure-only phase, which uses the ground-truth poses).

Loss per step (summed over steps): ``flow_weight * mean over edges with 0 < |i - j| <= 2 of the smallest of the
nine pixel errors`` (estimate vs ground-truth reprojection, longitude wrapped) ``+ pose_weight * (mean
translation error + mean rotation error)`` of all ordered pairs of active frames, ``T_j T_i^-1`` against the
ground truth scaled by the least-squares scale of its positions to the estimate (clamped to ``[0.1, 10]``); the
translation error is the norm of the translation of ``dP dG^-1`` and the rotation error its angle in radians.
The pose term counts from step 2 on and not in the structure-only phase.
"""

from dataclasses import dataclass

import torch

from ..nets.checkpoint import VONet
from ..nets.sphereconv import flat_stem_index
from ..reference import graph as edge_graph
from ..to_onnx.contract import UPDATE_GRAPH_INPUTS
from . import corr, geometry
from .ba import BaSettings, bundle_adjust
from .data import Clip
from .geometry import Intrinsics

FEATURE_STRIDE = 4


@dataclass(frozen=True)
class GraphSettings:
    """Size of the unrolled graph."""

    patches: int = 48
    init_frames: int = 6
    steps: int = 10
    flow_weight: float = 0.1
    pose_weight: float = 10.0
    seam_aware: bool = True
    # Detach the geometry (poses, inverse ranges) between steps: gradients of a step's loss then reach the
    # networks through that step's update outputs and the hidden state, not through earlier solves.
    detach_geometry: bool = True


def select_patches(fmap: torch.Tensor, count: int, generator: torch.Generator) -> torch.Tensor:
    """Patch centres ``(n, count, 2)`` ``(x, y)``: of ``3 count`` uniform candidates in ``1..w-2``, ``1..h-2``,
    the ``count`` with the largest mean feature gradient (the runtime's default selection)."""
    n, _, h, w = fmap.shape
    with torch.no_grad():
        gx = torch.nn.functional.pad(fmap[..., :, 1:] - fmap[..., :, :-1], (0, 1, 0, 0))
        gy = torch.nn.functional.pad(fmap[..., 1:, :] - fmap[..., :-1, :], (0, 0, 0, 1))
        score = (gx * gx + gy * gy + 1e-8).sqrt().mean(dim=1)  # (n, h, w)
        score[..., h - 1, :] = 0
        score[..., :, w - 1] = 0
        xs = torch.randint(1, w - 1, (n, 3 * count), generator=generator)
        ys = torch.randint(1, h - 1, (n, 3 * count), generator=generator)
        picked = score[torch.arange(n)[:, None], ys, xs]
        best = picked.argsort(dim=1, descending=True)[:, :count]
        return torch.stack([xs.gather(1, best), ys.gather(1, best)], dim=-1)


def sample_inverse_range(inverse_range: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Ground-truth inverse range ``(n, M, 3, 3)`` of every patch pixel: the full-resolution map at image pixel
    ``(4x, 4y)``, the same direction as feature pixel ``(x, y)``."""
    n, height, width = inverse_range.shape
    step = torch.arange(-1, 2)
    xs = (FEATURE_STRIDE * (centres[..., 0, None, None] + step[None, :])).clamp(0, width - 1)
    ys = (FEATURE_STRIDE * (centres[..., 1, None, None] + step[:, None])).clamp(0, height - 1)
    xs, ys = torch.broadcast_tensors(xs, ys)
    return inverse_range[torch.arange(n)[:, None, None, None], ys, xs]


def _graph_tensors(ii, jj, kk) -> dict[str, torch.Tensor]:
    inputs = edge_graph.update_inputs(ii.numpy(), jj.numpy(), kk.numpy())
    return {name: torch.from_numpy(value) for name, value in inputs.items()}


def _lower_median(values: torch.Tensor) -> torch.Tensor:
    return values.reshape(-1).sort().values[(values.numel() - 1) // 2]


def _rotation_angle(r: torch.Tensor) -> torch.Tensor:
    cos = ((r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1 + 1e-6, 1 - 1e-6)
    return torch.acos(cos)


def pose_errors(rot, tra, gt_rot, gt_tra, active: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean translation and rotation errors of all ordered pairs of the first ``active`` frames (see module doc)."""
    idx = torch.arange(active)
    i, j = torch.meshgrid(idx, idx, indexing="ij")
    keep = i != j
    i, j = i[keep], j[keep]
    # Positions (camera centres) for the scale: c = -R^T t.
    centre = -(rot[:active].transpose(1, 2) @ tra[:active, :, None])[..., 0].detach()
    gt_centre = -(gt_rot[:active].transpose(1, 2) @ gt_tra[:active, :, None])[..., 0]
    a, b = gt_centre - gt_centre.mean(0), centre - centre.mean(0)
    scale = ((a * b).sum() / (a * a).sum().clamp(min=1e-12)).clamp(0.1, 10.0)
    r_est, t_est = geometry.relative(rot, tra, i, j)
    r_gt, t_gt = geometry.relative(gt_rot, gt_tra * scale, i, j)
    # dP dG^-1 = (R_e R_g^T, t_e - R_e R_g^T t_g)
    r_err = r_est @ r_gt.transpose(1, 2)
    t_err = t_est - (r_err @ t_gt[..., None])[..., 0]
    return t_err.norm(dim=-1).mean(), _rotation_angle(r_err).mean()


def encode_patches(net: VONet, clip: Clip, m: int, generator: torch.Generator):
    """Encodes every frame of ``clip`` and picks ``m`` patches per frame: the level-0 maps ``fmap`` ``(n, C, h,
    w)``, the feature-map intrinsics, patch features ``gmap`` ``(n m, C, 3, 3)``, context ``(n m, D)``, pixel
    coordinates ``(n m, 2, 3, 3)``, ground-truth inverse ranges ``(n, m, 3, 3)`` and the correlation pyramid."""
    images = clip.images
    n, _, height, width = images.shape
    stem = torch.from_numpy(flat_stem_index(height, width))
    fmap, imap = net.patchify(images, stem)
    h, w = fmap.shape[-2:]
    k = Intrinsics.equirect(h, w)
    centres = select_patches(fmap, m, generator)  # (n, M, 2)
    gmap = torch.cat([corr.patchify(fmap[f], centres[f], 1) for f in range(n)])  # (n M, C, 3, 3)
    ctx = imap[torch.arange(n)[:, None], :, centres[..., 1], centres[..., 0]].reshape(n * m, -1)  # (n M, D)
    pixels = corr.patch_coords(centres.reshape(-1, 2))  # (n M, 2, 3, 3)
    gt_d = sample_inverse_range(clip.inverse_range, centres)
    return fmap, k, gmap, ctx, pixels, gt_d, (fmap, corr.pool_level1(fmap))


@dataclass
class StepLog:
    flow: float
    translation: float
    rotation: float
    edges: int


def unroll(
    net: VONet,
    clip: Clip,
    settings: GraphSettings,
    generator: torch.Generator,
    structure_only: bool,
    ba_settings: BaSettings = BaSettings(),
):
    """Runs the unrolled graph on ``clip``; returns the total loss (a scalar tensor) and one ``StepLog`` per step."""
    n = clip.images.shape[0]
    m = settings.patches
    fmap, k, gmap, ctx, pixels, gt_d, pyramid = encode_patches(net, clip, m, generator)
    centre_xy = pixels[:, :, 1, 1]  # (K, 2)
    gt_d = gt_d.reshape(n * m, 3, 3)
    source = torch.arange(n).repeat_interleave(m)  # frame of each patch

    gt_rot, gt_tra = clip.rotation, clip.translation
    rot = torch.eye(3).repeat(n, 1, 1)
    tra = torch.zeros(n, 3)
    if structure_only:
        rot, tra = gt_rot.clone(), gt_tra.clone()
    d = torch.rand(n * m, generator=generator)  # one inverse range per patch, before initialisation

    active = min(settings.init_frames, n)
    ii = jj = kk = None
    net_state = None
    total = torch.zeros(())
    logs = []
    for step in range(settings.steps):
        if step >= settings.init_frames and active < n:
            new = active
            if not structure_only:
                rot = torch.cat([rot[:new], rot[new - 1 : new], rot[new + 1 :]])
                tra = torch.cat([tra[:new], tra[new - 1 : new], tra[new + 1 :]])
            older = d[max(0, (new - 2) * m) : new * m]
            d = torch.cat([d[: new * m], _lower_median(older).expand(m), d[(new + 1) * m :]])
            active += 1
        patch_ids = torch.arange(active * m)
        frames = torch.arange(active)
        # All patches of active frames to all active frames; edge order: by patch, then target frame.
        kk_new = patch_ids.repeat_interleave(active)
        jj_new = frames.repeat(active * m)
        ii_new = source[kk_new]
        if net_state is not None and ii is not None and len(kk_new) != len(kk):
            # Keep the hidden state of edges that existed; new edges start at zero.
            old = {(int(a), int(b)): e for e, (a, b) in enumerate(zip(kk, jj))}
            carry = torch.tensor([old.get((int(a), int(b)), -1) for a, b in zip(kk_new, jj_new)])
            fresh = torch.zeros(len(kk_new), net_state.shape[1])
            net_state = torch.where((carry >= 0)[:, None], net_state[carry.clamp(min=0)], fresh)
        ii, jj, kk = ii_new, jj_new, kk_new
        if net_state is None:
            net_state = torch.zeros(len(kk), ctx.shape[1])
        graph_inputs = _graph_tensors(ii, jj, kk)

        if settings.detach_geometry:
            rot, tra, d = rot.detach(), tra.detach(), d.detach()
        coords = geometry.reproject(
            rot, tra, pixels[kk].permute(0, 2, 3, 1).reshape(-1, 9, 2), d[kk, None].expand(-1, 9), ii, jj, k
        )  # (E, 9, 2)
        coords = coords.reshape(-1, 3, 3, 2).permute(0, 3, 1, 2)  # (E, 2, 3, 3)
        correlation = corr.correlation(gmap, fmap, coords, kk, jj, wrap=settings.seam_aware, pyramid=pyramid)
        net_state, delta, weight = net.update(
            net_state, ctx[kk], correlation, *(graph_inputs[name] for name in UPDATE_GRAPH_INPUTS)
        )
        target = coords[:, :, 1, 1].detach() + delta
        t0, t1 = (active, active) if structure_only else (1, active)
        rot, tra, d = bundle_adjust(rot, tra, centre_xy, d, ii, jj, kk, target, weight, t0, t1, k, ba_settings)

        # Flow loss on edges with 0 < |i - j| <= 2; pixels that hit nothing (inverse range 0) count as far away.
        near = ((ii - jj).abs() > 0) & ((ii - jj).abs() <= 2)
        pix = pixels[kk[near]].permute(0, 2, 3, 1).reshape(-1, 9, 2)
        est = geometry.reproject(rot, tra, pix, d[kk[near], None].expand(-1, 9), ii[near], jj[near], k)
        gt_depth = gt_d[kk[near]].reshape(-1, 9)
        gt = geometry.reproject(gt_rot, gt_tra, pix, gt_depth.clamp(min=1e-3), ii[near], jj[near], k)
        diff = geometry.wrap_difference(est - gt, k.width, settings.seam_aware)
        err = diff.norm(dim=-1).min(dim=-1).values  # (E_near,)
        valid = torch.isfinite(err)
        flow = err[valid].mean() if bool(valid.any()) else torch.zeros(())
        loss = settings.flow_weight * flow
        t_err = r_err = torch.zeros(())
        if step >= 2 and not structure_only:
            t_err, r_err = pose_errors(rot, tra, gt_rot, gt_tra, active)
            loss = loss + settings.pose_weight * (t_err + r_err)
        total = total + loss
        logs.append(StepLog(float(flow.detach()), float(t_err.detach()), float(r_err.detach()), len(kk)))
    return total, logs
