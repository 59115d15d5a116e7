"""The training-free classic model: committed as built, same contract as the learned one, and it finds shifts
(both matchers; sub-pixel shifts and repeated texture for the shipped peak matcher)."""

import json

import numpy as np
import onnxruntime as ort
import pytest

from export.fixtures.onnx_parity import fixture_inputs, model_outputs
from export.nets.sphereconv import flat_stem_index
from export.reference.correlation import correlation, patch_coords, patchify
from export.reference.graph import update_inputs
from export.to_onnx import classic, contract

HEIGHT, WIDTH = 128, 256


def _sessions(model):
    files = ("encoder.onnx", "update.onnx")
    return tuple(ort.InferenceSession(str(model / f), providers=["CPUExecutionProvider"]) for f in files)


@pytest.fixture(scope="module")
def sessions(root):
    """The committed classic model (the peak matcher)."""
    return _sessions(root / "models" / "classic")


@pytest.fixture(scope="module", params=classic.MATCHERS)
def matcher_sessions(request, tmp_path_factory):
    """Each matcher, built afresh."""
    out = tmp_path_factory.mktemp(request.param)
    classic.build(out, request.param)
    return _sessions(out)


def test_committed_files_are_what_the_builder_writes(root, tmp_path):
    meta = classic.build(tmp_path)
    committed = root / "models" / "classic"
    for name in ("encoder.onnx", "update.onnx", "model.json"):
        assert (tmp_path / name).read_bytes() == (committed / name).read_bytes(), name
    assert meta["kind"] == "classic" and meta["training_free"] is True and meta["source"]["trained"] is False
    assert "Training-free" in meta["description"]


def test_interface_is_the_learned_contract(root):
    meta = json.loads((root / "models" / "classic" / "model.json").read_text())
    encoder, update = meta["graphs"]["encoder"], meta["graphs"]["update"]
    assert [i["name"] for i in encoder["inputs"]] == list(contract.ENCODER_INPUTS)
    assert [o["name"] for o in encoder["outputs"]] == list(contract.ENCODER_OUTPUTS)
    assert [i["name"] for i in update["inputs"]] == list(contract.UPDATE_INPUTS)
    assert [o["name"] for o in update["outputs"]] == list(contract.UPDATE_OUTPUTS)
    assert encoder["inputs"][1] == {"name": "stem_index", "dtype": "int32", "shape": [49, "h1", "w1"]}
    assert [o["shape"] for o in encoder["outputs"]] == [["N", 128, "h", "w"], ["N", 384, "h", "w"]]
    assert update["outputs"] == [
        {"name": "net_out", "dtype": "float32", "shape": ["E", 384]},
        {"name": "delta", "dtype": "float32", "shape": ["E", 2]},
        {"name": "weight", "dtype": "float32", "shape": ["E", 2]},
    ]
    assert encoder["ir_version"] <= 13 and update["ir_version"] <= 13


def texture(rng: np.random.Generator) -> np.ndarray:
    """A smooth random BGR image in 0..255, ``(3, H, W)``, periodic in x like an equirectangular frame."""
    spectrum = rng.standard_normal((HEIGHT, WIDTH)) + 1j * rng.standard_normal((HEIGHT, WIDTH))
    fy, fx = np.meshgrid(np.fft.fftfreq(HEIGHT), np.fft.fftfreq(WIDTH), indexing="ij")
    smooth = np.real(np.fft.ifft2(spectrum * np.exp(-(fx**2 + fy**2) / (2 * 0.04**2))))
    gray = np.clip(128 + 60 * smooth / smooth.std(), 0, 255)
    return np.stack([gray, 0.8 * gray + 20, 0.6 * gray + 40]).astype(np.float32)


def normalise(image: np.ndarray) -> np.ndarray:
    return (2 * image / 255 - 0.5)[None].astype(np.float32)


def update_name(update) -> str:
    return update.get_modelmeta().graph_name


def run_update(update, gmap, fmap2, centres, coords=None):
    """Update outputs for patches ``gmap`` of frame 0 seen in frame 1 at ``coords`` (default: their own pixels,
    identity motion)."""
    count = len(centres)
    kk = np.arange(count)
    coords = patch_coords(centres) if coords is None else coords
    corr = correlation(gmap, fmap2[None], coords, kk, np.zeros(count, dtype=np.int64))
    feeds = {"net": np.zeros((count, 384), np.float32), "inp": np.zeros((count, 384), np.float32), "corr": corr}
    feeds |= update_inputs(np.zeros(count, dtype=np.int64), np.ones(count, dtype=np.int64), kk)
    return update.run(None, feeds)


@pytest.mark.parametrize(("axis", "shift"), [(2, -3), (2, -2), (2, -1), (2, 1), (2, 2), (2, 3), (1, -2), (1, 1)])
def test_update_recovers_a_known_shift(matcher_sessions, axis, shift):
    encoder, update = matcher_sessions
    image = texture(np.random.default_rng(0))
    stem = flat_stem_index(HEIGHT, WIDTH)
    fmap1 = encoder.run(["fmap"], {"image": normalise(image), "stem_index": stem})[0][0]
    moved = np.roll(image, 4 * shift, axis=axis)  # 4 image pixels = 1 feature pixel
    fmap2 = encoder.run(["fmap"], {"image": normalise(moved), "stem_index": stem})[0][0]
    # Patches near the equator, away from the right border where the stem's align-corners pull breaks symmetry.
    cx, cy = np.meshgrid(np.arange(8, 48, 4), np.arange(10, 23, 4))
    centres = np.stack([cx.ravel(), cy.ravel()], axis=1)
    gmap = patchify(fmap1, centres, 1)
    net_out, delta, weight = run_update(update, gmap, fmap2, centres)
    expected = np.zeros(2)
    expected[0 if axis == 2 else 1] = shift
    np.testing.assert_allclose(delta, np.broadcast_to(expected, delta.shape), atol=0.25)
    if update_name(update) == "classic_update_peak":
        # Weights follow the texture's curvature per axis; a match on the window's border (shift 3) may continue
        # outside it, so it is trusted less.
        median, least = (0.8, 0.2) if abs(shift) < 3 else (0.3, 0.05)
    else:
        median, least = 0.9, 0.5
    assert np.median(weight) > median and weight.min() > least, (np.median(weight), weight.min())
    assert net_out.shape == (len(centres), 384)


def test_update_passes_the_hidden_state_through(sessions):
    _, update = sessions
    edges = 5
    rng = np.random.default_rng(2)
    dims = (("net", 384), ("inp", 384), ("corr", 882))
    feeds = {n: rng.standard_normal((edges, d), dtype=np.float32) for n, d in dims}
    feeds |= update_inputs(np.zeros(edges, dtype=np.int64), np.arange(edges) + 1, np.zeros(edges, dtype=np.int64))
    net_out, _, weight = update.run(None, feeds)
    np.testing.assert_array_equal(net_out, feeds["net"])
    assert ((weight >= 0) & (weight <= 1)).all()


def test_weight_is_low_when_nothing_matches(matcher_sessions):
    encoder, update = matcher_sessions
    stem = flat_stem_index(HEIGHT, WIDTH)
    images = [normalise(texture(np.random.default_rng(seed))) for seed in (3, 4)]
    fmaps = [encoder.run(["fmap"], {"image": image, "stem_index": stem})[0][0] for image in images]
    centres = np.stack(np.meshgrid(np.arange(8, 48, 8), np.arange(10, 23, 6)), axis=-1).reshape(-1, 2)
    _, _, weight = run_update(update, patchify(fmaps[0], centres, 1), fmaps[1], centres)
    assert np.median(weight) < 0.5


def features(encoder, image):
    return encoder.run(["fmap"], {"image": normalise(image), "stem_index": flat_stem_index(HEIGHT, WIDTH)})[0][0]


@pytest.mark.parametrize(("dx", "dy"), [(0.5, 0), (-1.25, 0), (1.75, 0), (0, 0.75), (0, -1.5), (0.75, 0.5)])
def test_peak_matcher_recovers_sub_pixel_shifts(sessions, dx, dy):
    """Shifted by a fraction of a feature pixel (integer image pixels), then tracked from the unshifted position
    by three updates that re-centre the window as the runtime does: within 0.1 feature pixels (median over 40
    patches; the softargmax matcher is off by about 0.25 here)."""
    encoder, update = sessions
    image = texture(np.random.default_rng(5))
    moved = np.roll(image, (round(4 * dy), round(4 * dx)), axis=(1, 2))
    fmap1, fmap2 = features(encoder, image), features(encoder, moved)
    cx, cy = np.meshgrid(np.arange(8, 48, 4), np.arange(10, 23, 4))
    centres = np.stack([cx.ravel(), cy.ravel()], axis=1)
    gmap = patchify(fmap1, centres, 1)
    coords = patch_coords(centres).astype(np.float32)
    for _ in range(3):
        _, delta, weight = run_update(update, gmap, fmap2, centres, coords)
        coords = coords + delta[:, :, None, None]
    error = coords[:, :, 1, 1] - (centres + np.array([dx, dy]))
    assert np.median(np.linalg.norm(error, axis=1)) < 0.1
    assert np.median(weight) > 0.5


def test_peak_matcher_distrusts_repeated_texture(sessions):
    """Vertical stripes with a period of two feature pixels match equally well two cells away: the weight across
    the stripes is low (the peak is not unique), along them as well (the texture is flat, nothing curves)."""
    encoder, update = sessions
    x = np.arange(WIDTH)
    gray = 128 + 60 * np.sin(2 * np.pi * x / 8.0)  # 8 image pixels = 2 feature pixels
    image = np.broadcast_to(gray, (3, HEIGHT, WIDTH)).astype(np.float32).copy()
    fmap = features(encoder, image)
    centres = np.stack(np.meshgrid(np.arange(8, 48, 8), np.arange(10, 23, 6)), axis=-1).reshape(-1, 2)
    _, _, weight = run_update(update, patchify(fmap, centres, 1), fmap, centres)
    assert np.median(weight[:, 0]) < 0.2 and np.median(weight[:, 1]) < 0.2, np.median(weight, axis=0)
    textured = features(encoder, texture(np.random.default_rng(6)))
    _, _, weight = run_update(update, patchify(textured, centres, 1), textured, centres)
    assert np.median(weight) > 0.5


def test_committed_classic_fixtures_are_reproduced(root):
    data = root / "tests" / "data" / "onnx_parity"
    tolerance = json.loads((data / "manifest.json").read_text())["tolerance"]["relative_to_max_abs"]
    for name, array in model_outputs(root / "models" / "classic", fixture_inputs()).items():
        committed = np.load(data / "classic" / f"{name}.npy")
        assert np.abs(array - committed).max() <= tolerance * max(np.abs(committed).max(), 1e-12), name
