"""The equirectangular camera model and SE(3) in PyTorch, as the runtime's ``dvo360_core::camera`` and ``lie``.

Poses are world-to-camera transforms ``T = (R, t)``: ``R`` ``(..., 3, 3)``, ``t`` ``(..., 3)``. Pixel ``(x, y)``
of a ``w x h`` grid has longitude ``(x - cx)/fx`` and latitude ``(y - cy)/fy`` with ``fx = w/2pi``,
``fy = -h/pi``, ``cx = w/2``, ``cy = h/2``; the camera looks along +z with x right and y down. Tangent vectors are
``(tau, omega)``, translation first, and updates are applied on the left: ``T <- exp(xi) T``.
"""

import math
from typing import NamedTuple

import torch

# Below this squared angle the exponential's coefficients use their series (the runtime's choice: the
# quaternion series under 1e-8, the left-Jacobian series under 1e-4 rad).
_SERIES_THETA2 = 1e-8


class Intrinsics(NamedTuple):
    """Equirectangular intrinsics of one grid (feature pixels in training and bundle adjustment)."""

    fx: float
    fy: float
    cx: float
    cy: float

    @staticmethod
    def equirect(height: int, width: int) -> "Intrinsics":
        return Intrinsics(width / (2 * math.pi), -height / math.pi, width / 2, height / 2)

    @property
    def width(self) -> float:
        return 2 * math.pi * self.fx


def hat(v: torch.Tensor) -> torch.Tensor:
    """The skew matrices ``[v]x`` ``(..., 3, 3)`` of vectors ``v`` ``(..., 3)``."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(v.shape + (3,))


def so3_exp_coefficients(theta2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``sin t / t``, ``(1 - cos t)/t^2`` and ``(t - sin t)/t^3`` of ``t = sqrt(theta2)``, safe at 0 (also in
    the backward pass: the closed forms are evaluated at a harmless angle where the series is used)."""
    small = theta2 < 1e-6
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    theta = safe2.sqrt()
    sin, cos = theta.sin(), theta.cos()
    a = torch.where(small, 1 - theta2 / 6 + theta2 * theta2 / 120, sin / theta)
    b = torch.where(small, 0.5 - theta2 / 24 + theta2 * theta2 / 720, (1 - cos) / safe2)
    c = torch.where(small, 1 / 6 - theta2 / 120 + theta2 * theta2 / 5040, (theta - sin) / (safe2 * theta))
    return a, b, c


def se3_exp(xi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``exp(tau, omega)`` of tangents ``xi`` ``(..., 6)``: rotation ``exp(omega)`` and translation ``V(omega) tau``."""
    tau, omega = xi[..., :3], xi[..., 3:]
    a, b, c = so3_exp_coefficients((omega * omega).sum(-1))
    w = hat(omega)
    w2 = w @ w
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand(w.shape)
    rotation = eye + a[..., None, None] * w + b[..., None, None] * w2
    v = eye + b[..., None, None] * w + c[..., None, None] * w2
    return rotation, (v @ tau[..., None])[..., 0]


def retract(rotation: torch.Tensor, translation: torch.Tensor, xi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The left update ``exp(xi) T``."""
    r, t = se3_exp(xi)
    return r @ rotation, (r @ translation[..., None])[..., 0] + t


def relative(rotation: torch.Tensor, translation: torch.Tensor, i: torch.Tensor, j: torch.Tensor):
    """``G_ij = T_j T_i^-1`` for index tensors ``i``, ``j``: ``(R_j R_i^T, t_j - R_ij t_i)``."""
    r_ij = rotation[j] @ rotation[i].transpose(-1, -2)
    t_ij = translation[j] - (r_ij @ translation[i][..., None])[..., 0]
    return r_ij, t_ij


def bearing(x: torch.Tensor, y: torch.Tensor, k: Intrinsics) -> torch.Tensor:
    """Unit bearings ``(..., 3)`` of pixels ``(x, y)``."""
    lon = (x - k.cx) / k.fx
    lat = (y - k.cy) / k.fy
    return torch.stack([lat.cos() * lon.sin(), -lat.sin(), lat.cos() * lon.cos()], dim=-1)


# The two range guards of the runtime: reprojection clamps the range at 0.1; bundle adjustment uses 1/rho when
# rho >= 0.2, else an inverse range of 5, and marks the point valid only when rho > 0.2.
REPROJECTION = "reprojection"
BUNDLE_ADJUSTMENT = "bundle_adjustment"


def project(point: torch.Tensor, k: Intrinsics, guard: str = REPROJECTION) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixels ``(..., 2)`` of camera-frame points ``(..., 3)`` and their validity ``(...)``."""
    x, y, z = point.unbind(-1)
    rho = point.norm(dim=-1)
    if guard == REPROJECTION:
        inverse = 1 / rho.clamp(min=0.1)
        valid = torch.ones_like(rho, dtype=torch.bool)
    elif guard == BUNDLE_ADJUSTMENT:
        valid = rho > 0.2
        inverse = torch.where(rho >= 0.2, 1 / rho.clamp(min=0.2), torch.full_like(rho, 5.0))
    else:
        raise ValueError(f"unknown range guard {guard!r}: expected {REPROJECTION!r} or {BUNDLE_ADJUSTMENT!r}")
    # The guards keep |y d| <= 1 up to rounding; the margin keeps asin's derivative finite at the poles.
    limit = 1 - 1e-7 if point.dtype == torch.float32 else 1 - 1e-15
    sin_lat = (y * inverse).clamp(-limit, limit)
    return torch.stack([k.fx * torch.atan2(x, z) + k.cx, -k.fy * torch.asin(sin_lat) + k.cy], dim=-1), valid


def project_jacobian(point: torch.Tensor, k: Intrinsics) -> torch.Tensor:
    """``J_p`` ``(..., 2, 3)``: derivative of the unguarded projection by the camera-frame point."""
    x, y, z = point.unbind(-1)
    s = (x * x + z * z).clamp(min=1e-30)
    rho2 = s + y * y
    sqrt_s = s.sqrt()
    f = k.fy / (rho2 * sqrt_s)
    zero = torch.zeros_like(x)
    rows = [k.fx * z / s, zero, -k.fx * x / s, f * x * y, -k.fy * sqrt_s / rho2, f * y * z]
    return torch.stack(rows, dim=-1).reshape(point.shape[:-1] + (2, 3))


def wrap_dx(dx: torch.Tensor, width: float) -> torch.Tensor:
    """Longitude differences in pixels wrapped into ``(-W/2, W/2]``."""
    return dx + width * torch.floor((0.5 * width - dx) / width)


def wrap_difference(diff: torch.Tensor, width: float, seam_aware: bool) -> torch.Tensor:
    """``(..., 2)`` pixel differences with the longitude wrapped in seam-aware mode."""
    if not seam_aware:
        return diff
    return torch.stack([wrap_dx(diff[..., 0], width), diff[..., 1]], dim=-1)


def reproject(
    rotation: torch.Tensor,
    translation: torch.Tensor,
    coords: torch.Tensor,
    inverse_range: torch.Tensor,
    i: torch.Tensor,
    j: torch.Tensor,
    k: Intrinsics,
) -> torch.Tensor:
    """Pixels ``(E, ..., 2)`` in frame ``j`` of source pixels ``coords`` ``(E, ..., 2)`` of frame ``i`` with
    inverse ranges ``inverse_range`` ``(E, ...)`` (the reprojection guard, as the tracker's correlation uses)."""
    r_ij, t_ij = relative(rotation, translation, i, j)
    point = bearing(coords[..., 0], coords[..., 1], k) / inverse_range[..., None]
    shape = point.shape
    point = point.reshape(shape[0], -1, 3)
    moved = point @ r_ij.transpose(-1, -2) + t_ij[:, None, :]
    pixels, _ = project(moved.reshape(shape), k, REPROJECTION)
    return pixels
