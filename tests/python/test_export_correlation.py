"""The numpy correlation feature (fixtures, the classic model's tests) follows docs/pipeline.md §5.2-§5.3."""

import numpy as np

from export.reference.correlation import correlation, patch_coords, patchify, pyramid


def bilinear_dot(patch_feature, fmap, x, y):
    """<patch_feature, bilinear(fmap)(x, y)> with each out-of-bounds corner contributing zero, by hand."""
    _, h, w = fmap.shape
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    dx, dy = x - x0, y - y0
    total = 0.0
    corners = (
        (x0, y0, (1 - dx) * (1 - dy)),
        (x0 + 1, y0, dx * (1 - dy)),
        (x0, y0 + 1, (1 - dx) * dy),
        (x0 + 1, y0 + 1, dx * dy),
    )
    for xi, yi, weight in corners:
        if 0 <= xi < w and 0 <= yi < h:
            total += weight * float(np.dot(patch_feature, fmap[:, yi, xi]))
    return total


def test_patchify_takes_centred_windows_with_zero_padding():
    fmap = np.arange(2 * 5 * 6, dtype=np.float32).reshape(2, 5, 6)
    windows = patchify(fmap, np.array([[0, 0], [3, 2]]), 1)
    assert windows.shape == (2, 2, 3, 3)
    np.testing.assert_array_equal(windows[1], fmap[:, 1:4, 2:5])
    np.testing.assert_array_equal(windows[0, :, 0, :], 0)
    np.testing.assert_array_equal(windows[0, :, 1:, 1:], fmap[:, 0:2, 0:2])


def test_correlation_layout_and_values_follow_the_spec():
    rng = np.random.default_rng(0)
    fmaps = rng.standard_normal((2, 8, 12, 20)).astype(np.float32)
    gmap = rng.standard_normal((3, 8, 3, 3)).astype(np.float32)
    centres = np.array([[1, 1], [10, 6], [18, 11]])
    coords = patch_coords(centres) + rng.uniform(-1.5, 1.5, (3, 2, 1, 1)).astype(np.float32)
    ii, jj = np.array([0, 1, 2]), np.array([1, 0, 1])
    corr = correlation(gmap, fmaps, coords, ii, jj)
    assert corr.shape == (3, 882) and corr.dtype == np.float32
    levels = pyramid(fmaps)
    assert levels[1].shape == (2, 8, 3, 5)
    np.testing.assert_allclose(levels[1][1, :, 2, 4], fmaps[1, :, 8:12, 16:20].mean(axis=(1, 2)), rtol=1e-6)
    for e in range(3):
        for alpha, beta, p, q in ((0, 0, 0, 0), (3, 3, 1, 1), (6, 1, 2, 0), (2, 5, 0, 2), (6, 6, 2, 2)):
            for level, scale in ((0, 1), (1, 4)):
                flat = (((alpha * 7 + beta) * 3 + p) * 3 + q) * 2 + level
                x = coords[e, 0, p, q] / scale + alpha - 3
                y = coords[e, 1, p, q] / scale + beta - 3
                expected = bilinear_dot(gmap[ii[e], :, p, q], levels[level][jj[e]], x, y)
                np.testing.assert_allclose(corr[e, flat], expected, rtol=1e-4, atol=1e-4)


def test_patch_coords_are_row_major_patch_pixels():
    coords = patch_coords(np.array([[5, 9]]))
    assert coords.shape == (1, 2, 3, 3)
    assert coords[0, :, 0, 2].tolist() == [6, 8]  # p = 0 (row above), q = 2 (column right)
