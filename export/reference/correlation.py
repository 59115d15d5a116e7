"""Patch extraction and the two-level correlation feature in numpy (docs/pipeline.md §4.1, §5.1-§5.3), float32.

This is the input the update graph expects in ``corr``; tests and fixtures build it here the way the runtime
does.
"""

import numpy as np

RADIUS = 3
WINDOW = 2 * RADIUS + 1
PATCH = 3
LEVEL_POOL = (1, 4)


def patchify(fmap: np.ndarray, centres: np.ndarray, radius: int) -> np.ndarray:
    """Windows of ``fmap`` ``(C, H, W)`` around integer ``centres`` ``(M, 2)`` as ``(x, y)``, zero outside.

    Returns ``(M, C, 2r+1, 2r+1)``, element ``[m, c, a, b] = fmap[c, y_m + a - r, x_m + b - r]``.
    """
    c, h, w = fmap.shape
    padded = np.zeros((c, h + 2 * radius, w + 2 * radius), dtype=fmap.dtype)
    padded[:, radius : radius + h, radius : radius + w] = fmap
    side = 2 * radius + 1
    rows = centres[:, 1, None] + np.arange(side)  # padded coordinates of y - r .. y + r
    cols = centres[:, 0, None] + np.arange(side)
    return padded[:, rows[:, :, None], cols[:, None, :]].transpose(1, 0, 2, 3)


def pyramid(fmaps: np.ndarray) -> list[np.ndarray]:
    """Levels 0 and 1 of the correlation pyramid of ``fmaps`` ``(T, C, h, w)``: identity and 4x4 average pool."""
    t, c, h, w = fmaps.shape
    h1, w1 = h // 4, w // 4
    coarse = fmaps[:, :, : 4 * h1, : 4 * w1].reshape(t, c, h1, 4, w1, 4).mean(axis=(3, 5), dtype=np.float32)
    return [fmaps, coarse.astype(np.float32)]


def _bilinear(fmaps: np.ndarray, frame: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``fmaps[frame[e]]`` (``fmaps`` ``(T, C, H, W)``) at points ``x, y`` ``(E, ...)``.

    Returns ``(E, ..., C)``; each of the four taps outside the map contributes zero.
    """
    _, c, h, w = fmaps.shape
    x0, y0 = np.floor(x), np.floor(y)
    dx, dy = (x - x0)[..., None], (y - y0)[..., None]
    edge = frame.reshape((len(frame),) + (1,) * (x.ndim - 1))
    out = np.zeros(x.shape + (c,), dtype=np.float32)
    for oy, wy in ((0, 1 - dy), (1, dy)):
        for ox, wx in ((0, 1 - dx), (1, dx)):
            xi, yi = (x0 + ox).astype(np.int64), (y0 + oy).astype(np.int64)
            inside = ((xi >= 0) & (xi < w) & (yi >= 0) & (yi < h))[..., None]
            taps = fmaps[edge, :, np.clip(yi, 0, h - 1), np.clip(xi, 0, w - 1)]
            out += np.where(inside, wx * wy * taps, 0)
    return out


def correlation(gmap: np.ndarray, fmaps: np.ndarray, coords: np.ndarray, ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
    """The update operator's ``corr`` input ``(E, 882)``.

    ``gmap`` ``(K, C, 3, 3)``: patch features; ``fmaps`` ``(T, C, h, w)``: level-0 maps of the target frames;
    ``coords`` ``(E, 2, 3, 3)``: ``(x, y)`` of each patch pixel reprojected into frame ``jj[e]``; ``ii`` indexes
    ``gmap``. Flat index ``(((alpha*7 + beta)*3 + p)*3 + q)*2 + level``, alpha the x offset, beta the y offset.
    """
    offsets = np.arange(WINDOW, dtype=np.float32) - RADIUS
    levels = []
    for scale, fmap in zip(LEVEL_POOL, pyramid(fmaps)):
        base = coords.astype(np.float32) / np.float32(scale)
        x = base[:, None, None, 0] + offsets[None, :, None, None, None]  # (E, alpha, 1, 3, 3)
        y = base[:, None, None, 1] + offsets[None, None, :, None, None]  # (E, 1, beta, 3, 3)
        x, y = np.broadcast_arrays(x, y)
        samples = _bilinear(fmap, jj, x, y)  # (E, alpha, beta, p, q, C)
        patch = gmap[ii].transpose(0, 2, 3, 1)[:, None, None]  # (E, 1, 1, p, q, C)
        levels.append((samples * patch).sum(axis=-1, dtype=np.float32))
    return np.stack(levels, axis=-1).reshape(len(ii), -1).astype(np.float32)


def patch_coords(centres: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``(M, 2, 3, 3)`` of the 3x3 patches at integer ``centres`` ``(M, 2)``: ``[m, :, p, q]``."""
    step = np.arange(PATCH) - PATCH // 2
    x = centres[:, 0, None, None] + step[None, None, :]
    y = centres[:, 1, None, None] + step[None, :, None]
    return np.stack(np.broadcast_arrays(x, y), axis=1).astype(np.float32)
