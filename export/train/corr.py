"""Patchify and the update operator's 882-d correlation input in PyTorch (docs/pipeline.md §4.1, §5.2-§5.3).

The same numbers as the runtime (``dvo360_core::track::correlation``) and as ``export/reference/correlation.py``:
for every edge and each of the nine patch pixels, the 7x7 window of bilinearly interpolated dot products between the
patch's level-0 feature and the target frame's level-0 map at ``coords + offset`` and its 4x4-pooled level-1 map
at ``coords/4 + offset``, laid out as ``(((alpha*7 + beta)*3 + p)*3 + q)*2 + level``. Taps outside the map are
zero, except columns in seam-aware mode, which wrap around the longitude seam. Coordinates do not receive
gradients (as in the reference); features do.

``RegionDots`` computes, per edge, the dot products of the nine pixel features with one shared integer window
that covers all nine 8x8 windows (edges whose pixels spread further use ``WindowDots``, one window per pixel);
both work in chunks of edges and recompute the gathers in their backward pass, so memory stays at the size of
the output rather than of the gathered features.
"""

import torch

RADIUS = 3
WINDOW = 2 * RADIUS + 1
GRID = WINDOW + 1
PATCH = 3
LEVEL1_POOL = 4
CORR_DIM = 2 * WINDOW * WINDOW * PATCH * PATCH
CHUNK = 1024  # edges per chunk in WindowDots


def _grid_indices(x0: torch.Tensor, y0: torch.Tensor, h: int, w: int, wrap: bool, size: int = GRID):
    """Flat indices ``(..., size, size)`` into an ``h x w`` map of the integer grid whose first tap is ``(x0 - R,
    y0 - R)`` (``[..., row b, column a]``), and the mask of taps inside the map."""
    offsets = torch.arange(size, device=x0.device) - RADIUS
    xs = x0[..., None] + offsets  # (..., 8)
    ys = y0[..., None] + offsets
    inside_y = (ys >= 0) & (ys < h)
    if wrap:
        xs = torch.remainder(xs, w)
        inside_x = torch.ones_like(xs, dtype=torch.bool)
    else:
        inside_x = (xs >= 0) & (xs < w)
    index = ys.clamp(0, h - 1)[..., :, None] * w + xs.clamp(0, w - 1)[..., None, :]
    inside = inside_y[..., :, None] & inside_x[..., None, :]
    return index, inside


class WindowDots(torch.autograd.Function):
    """``out[e, n, b, a] = <patch[e, n], rows[index[e, n, b, a]]>`` with zeros where not ``inside``.

    ``patch`` ``(E, 9, C)``; ``rows`` ``(T*h*w, C)``: the target maps as one row per frame and pixel
    (contiguous, so each tap is one contiguous read); ``index``/``inside`` ``(E, 9, 8, 8)``.
    """

    @staticmethod
    def forward(ctx, patch, rows, index, inside):
        ctx.save_for_backward(patch, rows, index, inside)
        e, n, channels = patch.shape
        out = patch.new_empty(index.shape)
        for start in range(0, e, CHUNK):
            sl = slice(start, min(start + CHUNK, e))
            m = index[sl].shape[0]
            taps = rows.index_select(0, index[sl].reshape(-1)).reshape(m * n, GRID * GRID, channels)
            dots = torch.bmm(taps, patch[sl].reshape(m * n, channels, 1)).reshape(m, n, GRID, GRID)
            out[sl] = dots * inside[sl].to(dots.dtype)
        return out

    @staticmethod
    def backward(ctx, grad):
        patch, rows, index, inside = ctx.saved_tensors
        grad = grad * inside.to(grad.dtype)
        e, n, channels = patch.shape
        grad_patch = torch.empty_like(patch) if ctx.needs_input_grad[0] else None
        grad_rows = torch.zeros_like(rows) if ctx.needs_input_grad[1] else None
        for start in range(0, e, CHUNK):
            sl = slice(start, min(start + CHUNK, e))
            m = index[sl].shape[0]
            flat = index[sl].reshape(-1)
            g = grad[sl].reshape(m * n, 1, GRID * GRID)
            if grad_patch is not None:
                taps = rows.index_select(0, flat).reshape(m * n, GRID * GRID, channels)
                grad_patch[sl] = torch.bmm(g, taps).reshape(m, n, channels)
            if grad_rows is not None:
                contrib = g.reshape(m * n, GRID * GRID, 1) * patch[sl].reshape(m * n, 1, channels)
                grad_rows.index_add_(0, flat, contrib.reshape(-1, channels))
        return grad_patch, grad_rows, None, None


SPAN = 3  # the nine pixels of a patch share one gathered region when their floors differ by at most this
REGION = GRID + SPAN


class RegionDots(torch.autograd.Function):
    """``out[e, n, s] = <patch[e, n], rows[index[e, s]]>`` (zero where not ``inside``): the dot products of the
    nine pixel features of a patch with every tap of one shared ``REGION x REGION`` window.

    ``patch`` ``(E, 9, C)``, ``rows`` ``(T*h*w, C)``, ``index``/``inside`` ``(E, REGION*REGION)``. Gathering
    one region per edge instead of nine 8x8 windows reads about 5x less memory.
    """

    @staticmethod
    def forward(ctx, patch, rows, index, inside):
        ctx.save_for_backward(patch, rows, index, inside)
        e, _, channels = patch.shape
        out = patch.new_empty((e, patch.shape[1], index.shape[1]))
        for start in range(0, e, CHUNK):
            sl = slice(start, min(start + CHUNK, e))
            taps = rows.index_select(0, index[sl].reshape(-1)).reshape(-1, index.shape[1], channels)
            out[sl] = torch.bmm(patch[sl], taps.transpose(1, 2)) * inside[sl, None, :].to(patch.dtype)
        return out

    @staticmethod
    def backward(ctx, grad):
        patch, rows, index, inside = ctx.saved_tensors
        grad = grad * inside[:, None, :].to(grad.dtype)
        e, _, channels = patch.shape
        grad_patch = torch.empty_like(patch) if ctx.needs_input_grad[0] else None
        grad_rows = torch.zeros_like(rows) if ctx.needs_input_grad[1] else None
        for start in range(0, e, CHUNK):
            sl = slice(start, min(start + CHUNK, e))
            flat = index[sl].reshape(-1)
            if grad_patch is not None:
                taps = rows.index_select(0, flat).reshape(-1, index.shape[1], channels)
                grad_patch[sl] = torch.bmm(grad[sl], taps)
            if grad_rows is not None:
                grad_rows.index_add_(0, flat, torch.bmm(grad[sl].transpose(1, 2), patch[sl]).reshape(-1, channels))
        return grad_patch, grad_rows, None, None


def pool_level1(fmaps: torch.Tensor) -> torch.Tensor:
    """Level 1 of the pyramid: 4x4 average pool of ``(T, C, h, w)`` (remainder rows and columns dropped)."""
    return torch.nn.functional.avg_pool2d(fmaps, LEVEL1_POOL, LEVEL1_POOL)


def _level(patch, fmap, frame, coords, scale: float, wrap: bool) -> torch.Tensor:
    """The 7x7 bilinear windows ``(E, 9, 7(alpha), 7(beta))`` of one level."""
    _, _, h, w = fmap.shape
    pts = coords.detach().reshape(coords.shape[0], 2, -1).transpose(1, 2) / scale  # (E, 9, 2)
    good = torch.isfinite(pts).all(-1) & (pts.abs() <= 1e6).all(-1)
    pts = torch.where(good[..., None], pts, torch.zeros_like(pts))
    x0, y0 = pts[..., 0].floor(), pts[..., 1].floor()
    dx, dy = pts[..., 0] - x0, pts[..., 1] - y0
    x0, y0 = x0.long(), y0.long()
    rows = fmap.permute(0, 2, 3, 1).reshape(-1, fmap.shape[1])  # (T*h*w, C), contiguous
    base = (frame * (h * w))[:, None, None]
    # Edges whose nine windows fit one shared region: one gather per edge, then each pixel's 8x8 sub-window.
    rx, ry = x0.min(dim=1).values, y0.min(dim=1).values
    shared = ((x0.max(dim=1).values - rx) <= SPAN) & ((y0.max(dim=1).values - ry) <= SPAN) & good.all(dim=1)
    raw = patch.new_zeros(x0.shape + (GRID, GRID))
    if bool(shared.any()):
        sel = shared.nonzero()[:, 0]
        index, inside = _grid_indices(rx[sel], ry[sel], h, w, wrap, REGION)
        index = (index + base[sel]).reshape(len(sel), -1)
        dots = RegionDots.apply(patch[sel], rows, index, inside.reshape(len(sel), -1))  # (e, 9, REGION^2)
        step = torch.arange(GRID, device=x0.device)
        oy = (y0[sel] - ry[sel, None])[..., None, None] + step[:, None]
        ox = (x0[sel] - rx[sel, None])[..., None, None] + step[None, :]
        local = (oy * REGION + ox).reshape(len(sel), 9, -1)
        raw = raw.index_put((sel,), dots.gather(2, local).reshape(len(sel), 9, GRID, GRID))
    if not bool(shared.all()):
        sel = (~shared).nonzero()[:, 0]
        index, inside = _grid_indices(x0[sel], y0[sel], h, w, wrap)
        index = index + base[sel][..., None]
        inside = inside & good[sel][..., None, None]
        raw = raw.index_put((sel,), WindowDots.apply(patch[sel], rows, index, inside))  # [b][a]
    dx, dy = dx[..., None, None].to(raw.dtype), dy[..., None, None].to(raw.dtype)
    win = (
        (1 - dx) * (1 - dy) * raw[..., :-1, :-1]
        + dx * (1 - dy) * raw[..., :-1, 1:]
        + (1 - dx) * dy * raw[..., 1:, :-1]
        + dx * dy * raw[..., 1:, 1:]
    )  # (E, 9, beta, alpha)
    return win.transpose(-1, -2)  # (E, 9, alpha, beta)


def correlation(gmap, fmaps, coords, kk, jj, wrap: bool = True, pyramid: tuple | None = None) -> torch.Tensor:
    """The ``corr`` input ``(E, 882)``.

    ``gmap`` ``(K, C, 3, 3)``: patch features; ``fmaps`` ``(T, C, h, w)``: level-0 maps; ``coords`` ``(E, 2, 3,
    3)``: ``(x, y)`` of each patch pixel in frame ``jj[e]``; ``kk`` indexes ``gmap``. ``pyramid`` may pass
    precomputed ``(level0, level1)`` maps. ``wrap``: seam-aware columns (the runtime's default).
    """
    level0, level1 = pyramid if pyramid is not None else (fmaps, pool_level1(fmaps))
    patch = gmap[kk].flatten(2).transpose(1, 2).contiguous()  # (E, 9, C), pixel n = p*3 + q
    levels = [
        _level(patch, level0, jj, coords, 1.0, wrap),
        _level(patch, level1, jj, coords, float(LEVEL1_POOL), wrap),
    ]
    out = torch.stack(levels, dim=-1)  # (E, 9, alpha, beta, level), n = p*3 + q
    e = out.shape[0]
    out = out.reshape(e, PATCH, PATCH, WINDOW, WINDOW, 2).permute(0, 3, 4, 1, 2, 5)
    return out.reshape(e, CORR_DIM)


def patchify(fmap: torch.Tensor, centres: torch.Tensor, radius: int) -> torch.Tensor:
    """Windows ``(M, C, 2r+1, 2r+1)`` of ``fmap`` ``(C, h, w)`` around integer ``centres`` ``(M, 2)`` as ``(x, y)``,
    zero outside; element ``[m, c, a, b] = fmap[c, y_m + a - r, x_m + b - r]``."""
    _c, _h, _w = fmap.shape  # a (C, h, w) map
    padded = torch.nn.functional.pad(fmap, (radius, radius, radius, radius))
    side = 2 * radius + 1
    rows = centres[:, 1, None] + torch.arange(side, device=fmap.device)
    cols = centres[:, 0, None] + torch.arange(side, device=fmap.device)
    return padded[:, rows[:, :, None], cols[:, None, :]].permute(1, 0, 2, 3)


def patch_coords(centres: torch.Tensor) -> torch.Tensor:
    """Pixel coordinates ``(M, 2, 3, 3)`` of the 3x3 patches at integer ``centres`` ``(M, 2)``."""
    step = torch.arange(PATCH, device=centres.device) - PATCH // 2
    x = centres[:, 0, None, None].float() + step[None, None, :]
    y = centres[:, 1, None, None].float() + step[None, :, None]
    x, y = torch.broadcast_tensors(x, y)
    return torch.stack([x, y], dim=1).float()
