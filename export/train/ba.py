"""A differentiable ODBA step (docs/pipeline.md §8) in PyTorch with the runtime's semantics (``dvo360_core::ba``).

Gauss-Newton on the centre pixel of each patch: residual ``target - pi(T_j T_i^-1 X(p_k, d_k))`` with the
bundle-adjustment range guard, the validity mask (residual norm, range, bounds), per-axis weights, the Schur
complement on the inverse ranges, the fixed damping, a Cholesky solve and the retractions with the inverse-range
clamps. Everything is made of differentiable tensor operations, so gradients reach the targets and weights (the
update operator's outputs) through the solve, as in training of the reference. Dense: meant for the tens of
poses and thousands of patches of a training clip. ``tests/python/test_train.py`` pins it to the Rust
backend through the fixture in ``tests/data/ba_parity``.
"""

from dataclasses import dataclass

import torch

from . import geometry
from .geometry import Intrinsics


@dataclass(frozen=True)
class BaSettings:
    """The runtime's ``BaParams`` (reference values by default)."""

    iterations: int = 2
    seam_aware: bool = True
    max_residual: float = 128.0
    bounds_margin: float = 64.0
    damping_depth: float = 1e-4
    damping_pose_relative: float = 1e-4
    damping_pose_absolute: float = 1.0
    max_inverse_range: float = 20.0
    reset_inverse_range: float = 1.0
    min_inverse_range: float = 1e-4


def linearize(rotation, translation, centres, inverse_range, ii, jj, kk, target, k: Intrinsics, settings: BaSettings):
    """Residuals ``(E, 2)``, mask ``(E,)`` and the Jacobians of the projection by the source pose, the target
    pose (``(E, 2, 6)`` each) and the inverse range (``(E, 2)``)."""
    r_ij, t_ij = geometry.relative(rotation, translation, ii, jj)
    b = geometry.bearing(centres[kk, 0], centres[kk, 1], k)
    d = inverse_range[kk]
    point_source = b / d[:, None]
    point = (r_ij @ point_source[..., None])[..., 0] + t_ij
    pixel, in_range = geometry.project(point, k, geometry.BUNDLE_ADJUSTMENT)
    rx = target[:, 0] - pixel[:, 0]
    if settings.seam_aware:
        rx = geometry.wrap_dx(rx, k.width)
    residual = torch.stack([rx, target[:, 1] - pixel[:, 1]], dim=-1)
    margin = settings.bounds_margin
    mask = (
        (residual.norm(dim=-1) < settings.max_residual)
        & in_range
        & (pixel[:, 0] > -margin)
        & (pixel[:, 1] > -margin)
        & (pixel[:, 0] < 2 * k.cx + margin)
        & (pixel[:, 1] < 2 * k.cy + margin)
    )
    jp = geometry.project_jacobian(point, k)
    a = jp @ r_ij
    j_target = torch.cat([jp, -jp @ geometry.hat(point)], dim=-1)
    j_source = torch.cat([-a, a @ geometry.hat(point_source)], dim=-1)
    j_depth = (a @ (-b / (d * d)[:, None])[..., None])[..., 0]
    return residual, mask, j_source, j_target, j_depth


def _scatter_blocks(size: int, rows: torch.Tensor, cols: torch.Tensor, blocks: torch.Tensor, ok: torch.Tensor):
    """A dense ``(6 size, 6 size)`` matrix summing 6x6 ``blocks`` ``(E, 6, 6)`` at pose blocks ``(rows, cols)``."""
    n = 6 * size
    offset = torch.arange(6, device=blocks.device)
    r = (6 * rows.clamp(min=0))[:, None, None] + offset[None, :, None]
    c = (6 * cols.clamp(min=0))[:, None, None] + offset[None, None, :]
    flat = (r * n + c).reshape(-1)
    values = (blocks * ok[:, None, None].to(blocks.dtype)).reshape(-1)
    return torch.zeros(n * n, dtype=blocks.dtype, device=blocks.device).index_add(0, flat, values).reshape(n, n)


def _scatter_rows(size: int, rows: torch.Tensor, values: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
    """A ``(6 size, ...)`` tensor summing ``values`` ``(E, 6, ...)`` at pose rows ``rows``."""
    offset = torch.arange(6, device=values.device)
    flat = ((6 * rows.clamp(min=0))[:, None] + offset[None, :]).reshape(-1)
    shaped = values * ok.reshape((-1,) + (1,) * (values.dim() - 1)).to(values.dtype)
    out = torch.zeros((6 * size,) + tuple(values.shape[2:]), dtype=values.dtype, device=values.device)
    return out.index_add(0, flat, shaped.reshape((-1,) + tuple(values.shape[2:])))


def _scatter_columns(size, count, rows, column, values, ok):
    """A ``(6 size, count)`` matrix summing ``values`` ``(E, 6)`` at pose rows ``rows`` and column ``column``."""
    offset = torch.arange(6, device=values.device)
    flat = (((6 * rows.clamp(min=0))[:, None] + offset[None, :]) * count + column[:, None]).reshape(-1)
    shaped = (values * ok[:, None].to(values.dtype)).reshape(-1)
    out = torch.zeros(6 * size * count, dtype=values.dtype, device=values.device)
    return out.index_add(0, flat, shaped).reshape(6 * size, count)


def step(rotation, translation, centres, inverse_range, ii, jj, kk, target, weight, t0, t1, k, settings):
    """One Gauss-Newton iteration: the new ``(rotation, translation, inverse_range, applied)``, out of place.

    As in the runtime, a failed Cholesky factorisation or a non-finite step leaves the state unchanged and
    returns ``applied = False``.
    """
    residual, mask, j_i, j_j, j_d = linearize(
        rotation, translation, centres, inverse_range, ii, jj, kk, target, k, settings
    )
    w = weight * mask[:, None].to(weight.dtype)  # (E, 2)
    patches, column = torch.unique(kk, return_inverse=True)
    size = max(t1 - t0, 0)
    pi, pj = ii - t0, jj - t0
    free_i = (pi >= 0) & (pi < size)
    free_j = (pj >= 0) & (pj < size)

    wj_i = j_i * w[..., None]  # (E, 2, 6)
    wj_j = j_j * w[..., None]
    count = len(patches)
    c = torch.zeros(count, dtype=w.dtype, device=w.device).index_add(0, column, (w * j_d * j_d).sum(-1))
    u = torch.zeros(count, dtype=w.dtype, device=w.device).index_add(0, column, (w * j_d * residual).sum(-1))
    q = 1 / (c + settings.damping_depth)
    delta_depth = q * u
    steps = None
    if size > 0:
        b = (
            _scatter_blocks(size, pi, pi, wj_i.transpose(1, 2) @ j_i, free_i)
            + _scatter_blocks(size, pj, pj, wj_j.transpose(1, 2) @ j_j, free_j)
            + _scatter_blocks(size, pi, pj, wj_i.transpose(1, 2) @ j_j, free_i & free_j)
            + _scatter_blocks(size, pj, pi, wj_j.transpose(1, 2) @ j_i, free_i & free_j)
        )
        v = _scatter_rows(size, pi, (wj_i * residual[..., None]).sum(1), free_i) + _scatter_rows(
            size, pj, (wj_j * residual[..., None]).sum(1), free_j
        )
        # E[:, kappa]: one column per patch, rows of the free poses.
        e_i = (wj_i * j_d[..., None]).sum(1)  # (E, 6)
        e_j = (wj_j * j_d[..., None]).sum(1)
        e = _scatter_columns(size, count, pi, column, e_i, free_i) + _scatter_columns(
            size, count, pj, column, e_j, free_j
        )
        eq = e * q[None, :]
        s = b - eq @ e.T
        y = v - eq @ u
        diagonal = torch.diagonal(s)
        s = s + torch.diag(settings.damping_pose_relative * diagonal + settings.damping_pose_absolute)
        factor, info = torch.linalg.cholesky_ex(s)
        if int(info) != 0:
            return rotation, translation, inverse_range, False
        steps = torch.cholesky_solve(y[:, None], factor)[:, 0]
        delta_depth = q * (u - e.T @ steps)
    if not bool(torch.isfinite(delta_depth).all()) or (steps is not None and not bool(torch.isfinite(steps).all())):
        return rotation, translation, inverse_range, False

    if steps is not None:
        xi = steps.reshape(size, 6)
        r_new, t_new = geometry.retract(rotation[t0:t1], translation[t0:t1], xi)
        rotation = torch.cat([rotation[:t0], r_new, rotation[t1:]])
        translation = torch.cat([translation[:t0], t_new, translation[t1:]])
    d = inverse_range[patches] + delta_depth
    d = torch.where(d > settings.max_inverse_range, torch.full_like(d, settings.reset_inverse_range), d)
    d = d.clamp(min=settings.min_inverse_range)
    inverse_range = inverse_range.index_put((patches,), d)
    return rotation, translation, inverse_range, True


def bundle_adjust(
    rotation, translation, centres, inverse_range, ii, jj, kk, target, weight, t0, t1, k, settings=BaSettings()
):
    """``settings.iterations`` Gauss-Newton iterations on poses ``[t0, t1)`` and the touched inverse ranges.

    ``rotation`` ``(N, 3, 3)``, ``translation`` ``(N, 3)``: world-to-camera poses; ``centres`` ``(K, 2)`` and
    ``inverse_range`` ``(K,)``: patch centres (feature pixels of their source frame) and inverse ranges;
    ``ii``, ``jj``, ``kk`` ``(E,)``: source frame, target frame and patch of each edge; ``target``, ``weight``
    ``(E, 2)``. Returns the new poses and inverse ranges.
    """
    for _ in range(settings.iterations):
        rotation, translation, inverse_range, applied = step(
            rotation, translation, centres, inverse_range, ii, jj, kk, target, weight, t0, t1, k, settings
        )
        if not applied:
            break
    return rotation, translation, inverse_range
