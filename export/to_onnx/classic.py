"""A training-free model with the learned models' ONNX contract, built with the ``onnx`` package only.

``python -m export.to_onnx.classic --out models/classic [--matcher peak|softargmax]``

- **Encoder.** The same spherical stem samples as DAS-Feat (``stem_index``) are blurred with a fixed Gaussian
  over the 7x7 taps and the three channels (a spherical low-pass at 1/2 resolution), then 2x2 average-pooled to
  1/4. ``fmap`` holds, per pixel, the 7x7 neighbourhood of that intensity, made zero-mean and unit-norm (so a dot
  product is a normalised cross-correlation), in channels 0..48, zeros up to 128. ``imap`` holds the intensity
  and its x/y central differences in channels 0..2, zeros up to 384. Zero padding at the borders, no seam wrap.
- **Update** (``matcher="peak"``, the shipped one). The level-0 7x7 correlation windows of the patch's nine pixels
  are averaged (a 3x3 block match of the normalised descriptors) and the best cell is taken. Per axis, the
  vertex of the parabola through it and its two neighbours refines it by at most half a cell (not at the
  window border), and ``delta`` is that offset from the window centre in feature pixels. ``weight`` per axis is
  the parabola's curvature times ``CURVATURE_SCALE``, the best correlation ramped from ``MATCH_FLOOR`` to 1, and
  its margin over the best cell outside its 3x3 neighbourhood times ``UNIQUENESS_SCALE``, each clipped to
  ``[0, 1]``: sharp, well-matching, unique peaks count; weak or repeated ones are left out.
- **Update** (``matcher="softargmax"``, the first classic update, kept for comparison). ``delta`` is the
  soft-argmax (temperature ``1/TEMPERATURE``) of the level-0 7x7 window at the patch centre; ``weight`` is, per
  axis, the peak of the marginal distribution rescaled from ``[1/7, 1]`` to ``[0, 1]`` times the best
  correlation clipped to ``[0, 1]``.
- With either update ``net_out`` is ``net`` unchanged, and the other inputs are accepted and ignored.
"""

import argparse
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from . import contract

TAPS = 49
NEIGHBOURHOOD = 7
STEM_SIGMA = 1.0  # Gaussian blur over the stem taps, in kernel-tap units
NORM_EPS = 1e-4  # added to the squared norm of a descriptor: flat regions get a near-zero descriptor
TEMPERATURE = 20.0  # correlation (a normalised cross-correlation in [-1, 1]) times this gives the soft-argmax logits

FLOAT = TensorProto.FLOAT
INT64 = TensorProto.INT64


def _const(name: str, array: np.ndarray) -> onnx.TensorProto:
    return numpy_helper.from_array(np.asarray(array), name)


def _stem_weight() -> np.ndarray:
    """1x1 convolution ``(1, 3*49, 1, 1)``: mean over channels of a Gaussian-weighted mean over the 7x7 taps."""
    r = np.arange(NEIGHBOURHOOD) - NEIGHBOURHOOD // 2
    g = np.exp(-(r[:, None] ** 2 + r[None, :] ** 2) / (2 * STEM_SIGMA**2))
    taps = (g / g.sum()).reshape(TAPS)
    return (np.tile(taps, 3) / 3).astype(np.float32).reshape(1, 3 * TAPS, 1, 1)


def _neighbourhood_weight() -> np.ndarray:
    """Convolution ``(49, 1, 7, 7)`` whose output channel ``i*7 + j`` is the input at offset ``(i-3, j-3)``."""
    weight = np.zeros((TAPS, 1, NEIGHBOURHOOD, NEIGHBOURHOOD), dtype=np.float32)
    weight[np.arange(TAPS), 0, np.arange(TAPS) // NEIGHBOURHOOD, np.arange(TAPS) % NEIGHBOURHOOD] = 1
    return weight


def _gradient_weight() -> np.ndarray:
    """Convolution ``(3, 1, 3, 3)``: identity, x central difference, y central difference."""
    weight = np.zeros((3, 1, 3, 3), dtype=np.float32)
    weight[0, 0, 1, 1] = 1
    weight[1, 0, 1, 2], weight[1, 0, 1, 0] = 0.5, -0.5
    weight[2, 0, 2, 1], weight[2, 0, 0, 1] = 0.5, -0.5
    return weight


def _channel_pad(channels: int, total: int) -> np.ndarray:
    return np.array([0, 0, 0, 0, 0, total - channels, 0, 0], dtype=np.int64)


def encoder_graph() -> onnx.GraphProto:
    """``(image, stem_index) -> (fmap, imap)``."""
    nodes = [
        helper.make_node("Shape", ["image"], ["batch_channels"], start=0, end=2),
        helper.make_node("Concat", ["batch_channels", "minus_one"], ["flat_shape"], axis=0),
        helper.make_node("Reshape", ["image", "flat_shape"], ["flat"]),
        helper.make_node("Gather", ["flat", "stem_index"], ["taps"], axis=2),  # (N, 3, 49, h1, w1)
        helper.make_node("Shape", ["taps"], ["taps_hw"], start=3),
        helper.make_node("Concat", ["batch", "taps_channels", "taps_hw"], ["taps_shape"], axis=0),
        helper.make_node("Reshape", ["taps", "taps_shape"], ["taps147"]),
        helper.make_node("Conv", ["taps147", "stem_w"], ["half"]),
        helper.make_node("AveragePool", ["half"], ["gray"], kernel_shape=[2, 2], strides=[2, 2], ceil_mode=1),
        # fmap: zero-mean, unit-norm 7x7 neighbourhood of the intensity.
        helper.make_node("Conv", ["gray", "nbhd_w"], ["nbhd"], pads=[3, 3, 3, 3]),
        helper.make_node("ReduceMean", ["nbhd", "axis1"], ["nbhd_mean"], keepdims=1),
        helper.make_node("Sub", ["nbhd", "nbhd_mean"], ["centred"]),
        helper.make_node("ReduceSumSquare", ["centred", "axis1"], ["sq"], keepdims=1),
        helper.make_node("Add", ["sq", "norm_eps"], ["sq_eps"]),
        helper.make_node("Sqrt", ["sq_eps"], ["norm"]),
        helper.make_node("Div", ["centred", "norm"], ["desc"]),
        helper.make_node("Pad", ["desc", "fmap_pad"], ["fmap"]),
        # imap: intensity and its gradients.
        helper.make_node("Conv", ["gray", "grad_w"], ["grad"], pads=[1, 1, 1, 1]),
        helper.make_node("Pad", ["grad", "imap_pad"], ["imap"]),
    ]
    inits = [
        _const("minus_one", np.array([-1], dtype=np.int64)),
        _const("batch", np.array([0], dtype=np.int64)),  # Reshape: 0 copies the batch dimension
        _const("taps_channels", np.array([3 * TAPS], dtype=np.int64)),
        _const("axis1", np.array([1], dtype=np.int64)),
        _const("stem_w", _stem_weight()),
        _const("nbhd_w", _neighbourhood_weight()),
        _const("norm_eps", np.array(NORM_EPS, dtype=np.float32)),
        _const("fmap_pad", _channel_pad(TAPS, contract.FMAP_DIM)),
        _const("grad_w", _gradient_weight()),
        _const("imap_pad", _channel_pad(3, contract.IMAP_DIM)),
    ]
    inputs = [
        helper.make_tensor_value_info("image", FLOAT, ["N", 3, "H", "W"]),
        helper.make_tensor_value_info("stem_index", TensorProto.INT32, [TAPS, "h1", "w1"]),
    ]
    outputs = [
        helper.make_tensor_value_info("fmap", FLOAT, ["N", contract.FMAP_DIM, "h", "w"]),
        helper.make_tensor_value_info("imap", FLOAT, ["N", contract.IMAP_DIM, "h", "w"]),
    ]
    return helper.make_graph(nodes, "classic_encoder", inputs, outputs, inits)


def _offsets() -> np.ndarray:
    """``(49, 2)``: the ``(x, y)`` offset of window cell ``alpha*7 + beta``."""
    alpha, beta = np.divmod(np.arange(TAPS), 7)
    return np.stack([alpha - 3, beta - 3], axis=1).astype(np.float32)


def _update_interface() -> tuple[list, list]:
    """The update graph's inputs and outputs (the learned model's contract)."""
    dims = {"net": contract.HIDDEN_DIM, "inp": contract.HIDDEN_DIM, "corr": contract.CORR_DIM}
    inputs = [helper.make_tensor_value_info(n, FLOAT, ["E", d]) for n, d in dims.items()]
    inputs += [helper.make_tensor_value_info(n, INT64, ["E"]) for n in ("ix", "jx")]
    inputs += [helper.make_tensor_value_info(n, FLOAT, ["E", 1]) for n in ("ix_mask", "jx_mask")]
    for g in ("kk", "ij"):
        inputs += [
            helper.make_tensor_value_info(f"{g}_group", INT64, ["E"]),
            helper.make_tensor_value_info(f"{g}_members", INT64, [f"G{g}", f"L{g}"]),
            helper.make_tensor_value_info(f"{g}_member_mask", FLOAT, [f"G{g}", f"L{g}", 1]),
        ]
    outputs = [
        helper.make_tensor_value_info("net_out", FLOAT, ["E", contract.HIDDEN_DIM]),
        helper.make_tensor_value_info("delta", FLOAT, ["E", 2]),
        helper.make_tensor_value_info("weight", FLOAT, ["E", 2]),
    ]
    return inputs, outputs


def update_graph() -> onnx.GraphProto:
    """``(net, inp, corr, ix, jx, ix_mask, jx_mask, kk_*, ij_*) -> (net_out, delta, weight)``."""
    nodes = [
        helper.make_node("Identity", ["net"], ["net_out"]),
        helper.make_node("Reshape", ["corr", "corr_shape"], ["corr6"]),  # (E, alpha, beta, p, q, level)
        helper.make_node("Slice", ["corr6", "centre_start", "centre_end", "centre_axes"], ["centre"]),
        helper.make_node("Reshape", ["centre", "flat49"], ["window"]),  # (E, 49), cell alpha*7 + beta
        helper.make_node("Mul", ["window", "temperature"], ["logits"]),
        helper.make_node("Softmax", ["logits"], ["prob"], axis=1),
        helper.make_node("MatMul", ["prob", "offsets"], ["delta"]),
        helper.make_node("Reshape", ["prob", "grid7"], ["prob77"]),
        helper.make_node("ReduceSum", ["prob77", "axis2"], ["marg_x"], keepdims=0),  # over beta: x marginal
        helper.make_node("ReduceSum", ["prob77", "axis1"], ["marg_y"], keepdims=0),  # over alpha: y marginal
        helper.make_node("ReduceMax", ["marg_x", "axis1"], ["peak_x"], keepdims=1),
        helper.make_node("ReduceMax", ["marg_y", "axis1"], ["peak_y"], keepdims=1),
        helper.make_node("Concat", ["peak_x", "peak_y"], ["peak"], axis=1),
        helper.make_node("Sub", ["peak", "uniform"], ["above"]),
        helper.make_node("Div", ["above", "peak_range"], ["sharpness"]),
        helper.make_node("ReduceMax", ["window", "axis1"], ["best"], keepdims=1),
        helper.make_node("Clip", ["best", "zero", "one"], ["match"]),
        helper.make_node("Mul", ["sharpness", "match"], ["weight"]),
    ]
    inits = [
        _const("corr_shape", np.array([-1, 7, 7, 3, 3, 2], dtype=np.int64)),
        _const("centre_start", np.array([1, 1, 0], dtype=np.int64)),
        _const("centre_end", np.array([2, 2, 1], dtype=np.int64)),
        _const("centre_axes", np.array([3, 4, 5], dtype=np.int64)),
        _const("flat49", np.array([-1, TAPS], dtype=np.int64)),
        _const("temperature", np.array(TEMPERATURE, dtype=np.float32)),
        _const("offsets", _offsets()),
        _const("grid7", np.array([-1, 7, 7], dtype=np.int64)),
        _const("axis1", np.array([1], dtype=np.int64)),
        _const("axis2", np.array([2], dtype=np.int64)),
        _const("uniform", np.array(1 / 7, dtype=np.float32)),
        _const("peak_range", np.array(1 - 1 / 7, dtype=np.float32)),
        _const("zero", np.array(0, dtype=np.float32)),
        _const("one", np.array(1, dtype=np.float32)),
    ]
    return helper.make_graph(nodes, "classic_update", *_update_interface(), inits)


MATCH_FLOOR = 0.5  # peak matcher: a best correlation at or below this gives zero weight
UNIQUENESS_SCALE = 5.0  # peak matcher: a best-minus-runner-up correlation of 1/UNIQUENESS_SCALE gives full weight
CURVATURE_SCALE = 2.0  # peak matcher: a per-axis second difference of -1/CURVATURE_SCALE gives full weight


def peak_update_graph() -> onnx.GraphProto:
    """The peak matcher: ``delta`` from the best cell of the level-0 window averaged over the patch's nine pixels,
    refined per axis by the vertex of the parabola through it and its two neighbours (at most half a cell);
    ``weight`` per axis is that parabola's curvature (clipped to [0, 1] after scaling) times the best correlation."""
    nodes = [
        helper.make_node("Identity", ["net"], ["net_out"]),
        helper.make_node("Reshape", ["corr", "corr_shape"], ["corr6"]),  # (E, alpha, beta, p, q, level)
        helper.make_node("Slice", ["corr6", "level0_start", "level0_end", "level_axis"], ["level0"]),
        helper.make_node("ReduceMean", ["level0", "patch_axes"], ["surface"], keepdims=0),  # (E, 7, 7)
        helper.make_node("Reshape", ["surface", "flat49"], ["window"]),  # cell alpha*7 + beta
        helper.make_node("ArgMax", ["window"], ["best_cell"], axis=1, keepdims=1),  # (E, 1)
        helper.make_node("Div", ["best_cell", "seven"], ["alpha"]),
        helper.make_node("Mod", ["best_cell", "seven"], ["beta"]),
        # Neighbours of the best cell in the 9x9 edge-padded window (a border cell's outer neighbour is itself).
        helper.make_node("Pad", ["surface", "surface_pad"], ["padded"], mode="edge"),
        helper.make_node("Reshape", ["padded", "flat81"], ["window81"]),
        helper.make_node("Mul", ["alpha", "nine"], ["row"]),
        helper.make_node("Add", ["row", "beta"], ["row_beta"]),
        helper.make_node("Add", ["row_beta", "centre81"], ["best81"]),
        helper.make_node("Add", ["best81", "neighbour_offsets"], ["taps"]),  # (E, 5): c, x-1, x+1, y-1, y+1
        helper.make_node("GatherElements", ["window81", "taps"], ["values"], axis=1),
        helper.make_node("Split", ["values", "split5"], ["c", "xm", "xp", "ym", "yp"], axis=1),
        helper.make_node("Concat", ["xm", "ym"], ["minus"], axis=1),
        helper.make_node("Concat", ["xp", "yp"], ["plus"], axis=1),
        helper.make_node("Add", ["minus", "plus"], ["outer"]),
        helper.make_node("Mul", ["c", "two"], ["twice_c"]),
        helper.make_node("Sub", ["outer", "twice_c"], ["second"]),  # (E, 2), negative at a maximum
        helper.make_node("Sub", ["minus", "plus"], ["slope"]),
        helper.make_node("Mul", ["second", "two"], ["second2"]),
        helper.make_node("Less", ["second", "minus_eps"], ["curved"]),
        # A best cell on the window's border has no outer neighbour: no sub-cell refinement there.
        helper.make_node("Concat", ["alpha", "beta"], ["cell"], axis=1),
        helper.make_node("Equal", ["cell", "zero_i"], ["low_border"]),
        helper.make_node("Equal", ["cell", "six_i"], ["high_border"]),
        helper.make_node("Or", ["low_border", "high_border"], ["border"]),
        helper.make_node("Not", ["border"], ["inner"]),
        helper.make_node("And", ["curved", "inner"], ["refine"]),
        helper.make_node("Where", ["curved", "second2", "minus_one_f"], ["safe_second2"]),
        helper.make_node("Div", ["slope", "safe_second2"], ["vertex_raw"]),
        helper.make_node("Where", ["refine", "vertex_raw", "zero"], ["vertex_any"]),
        helper.make_node("Clip", ["vertex_any", "minus_half", "half"], ["vertex"]),
        helper.make_node("Cast", ["cell"], ["cell_f"], to=FLOAT),
        helper.make_node("Sub", ["cell_f", "three"], ["cell_offset"]),
        helper.make_node("Add", ["cell_offset", "vertex"], ["delta"]),
        helper.make_node("Mul", ["second", "minus_curvature_scale"], ["curvature"]),
        helper.make_node("Clip", ["curvature", "zero", "one"], ["sharpness"]),
        helper.make_node("Sub", ["c", "match_floor"], ["above_floor"]),
        helper.make_node("Div", ["above_floor", "match_range"], ["match_raw"]),
        helper.make_node("Clip", ["match_raw", "zero", "one"], ["match"]),
        helper.make_node("Mul", ["sharpness", "match"], ["quality"]),
        # Uniqueness: the best cell against the best one outside its 3x3 neighbourhood (repeated texture).
        helper.make_node("Equal", ["cell_ids", "best_cell"], ["is_best"]),
        helper.make_node("Cast", ["is_best"], ["best_f"], to=FLOAT),
        helper.make_node("Reshape", ["best_f", "grid1x7x7"], ["best_map"]),
        helper.make_node("MaxPool", ["best_map"], ["near_best_map"], kernel_shape=[3, 3], pads=[1, 1, 1, 1]),
        helper.make_node("Reshape", ["near_best_map", "flat49"], ["near_best"]),
        helper.make_node("Mul", ["near_best", "exclusion"], ["excluded"]),
        helper.make_node("Sub", ["window", "excluded"], ["others"]),
        helper.make_node("ReduceMax", ["others", "axis1"], ["runner_up"], keepdims=1),
        helper.make_node("Sub", ["c", "runner_up"], ["margin"]),
        helper.make_node("Mul", ["margin", "uniqueness_scale"], ["margin_scaled"]),
        helper.make_node("Clip", ["margin_scaled", "zero", "one"], ["unique"]),
        helper.make_node("Mul", ["quality", "unique"], ["weight"]),
    ]
    inits = [
        _const("cell_ids", np.arange(TAPS, dtype=np.int64)[None]),
        _const("grid1x7x7", np.array([-1, 1, 7, 7], dtype=np.int64)),
        _const("exclusion", np.array(4, dtype=np.float32)),  # more than any correlation range
        _const("axis1", np.array([1], dtype=np.int64)),
        _const("uniqueness_scale", np.array(UNIQUENESS_SCALE, dtype=np.float32)),
        _const("match_floor", np.array(MATCH_FLOOR, dtype=np.float32)),
        _const("match_range", np.array(1 - MATCH_FLOOR, dtype=np.float32)),
        _const("corr_shape", np.array([-1, 7, 7, 3, 3, 2], dtype=np.int64)),
        _const("level0_start", np.array([0], dtype=np.int64)),
        _const("level0_end", np.array([1], dtype=np.int64)),
        _const("level_axis", np.array([5], dtype=np.int64)),
        _const("patch_axes", np.array([3, 4, 5], dtype=np.int64)),
        _const("flat49", np.array([-1, TAPS], dtype=np.int64)),
        _const("flat81", np.array([-1, 81], dtype=np.int64)),
        _const("seven", np.array(7, dtype=np.int64)),
        _const("zero_i", np.array(0, dtype=np.int64)),
        _const("six_i", np.array(6, dtype=np.int64)),
        _const("nine", np.array(9, dtype=np.int64)),
        _const("centre81", np.array(10, dtype=np.int64)),  # padded index of cell (0, 0)
        _const("surface_pad", np.array([0, 1, 1, 0, 1, 1], dtype=np.int64)),
        _const("neighbour_offsets", np.array([[0, -9, 9, -1, 1]], dtype=np.int64)),
        _const("split5", np.ones(5, dtype=np.int64)),
        _const("two", np.array(2, dtype=np.float32)),
        _const("three", np.array(3, dtype=np.float32)),
        _const("minus_eps", np.array(-1e-6, dtype=np.float32)),
        _const("minus_one_f", np.array(-1, dtype=np.float32)),
        _const("zero", np.array(0, dtype=np.float32)),
        _const("one", np.array(1, dtype=np.float32)),
        _const("half", np.array(0.5, dtype=np.float32)),
        _const("minus_half", np.array(-0.5, dtype=np.float32)),
        _const("minus_curvature_scale", np.array(-CURVATURE_SCALE, dtype=np.float32)),
    ]
    return helper.make_graph(nodes, "classic_update_peak", *_update_interface(), inits)


def _write(graph: onnx.GraphProto, path: Path) -> None:
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", contract.OPSET)],
        ir_version=contract.IR_VERSION,
        producer_name="dvo360-export-classic",
    )
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))


MATCHERS = ("peak", "softargmax")
_MATCHING = {
    "peak": "takes the best cell of the level-0 correlation window averaged over the patch, refined to sub-cell "
    "precision by a parabola, and weights it by the peak's curvature, how well it matches and how unique it is",
    "softargmax": "soft-argmaxes the level-0 correlation window at the patch centre",
}


def build(out_dir: Path, matcher: str = "peak") -> dict:
    """Write ``encoder.onnx``, ``update.onnx`` and ``model.json`` of the classic model into ``out_dir``.

    ``matcher`` picks the update: ``"peak"`` (the shipped one) or ``"softargmax"`` (the first classic update,
    kept for comparison)."""
    if matcher not in MATCHERS:
        raise ValueError(f"unknown classic matcher {matcher!r}: expected one of {', '.join(MATCHERS)}")
    out_dir.mkdir(parents=True, exist_ok=True)
    _write(encoder_graph(), out_dir / "encoder.onnx")
    _write(peak_update_graph() if matcher == "peak" else update_graph(), out_dir / "update.onnx")
    contract.check_interface(out_dir / "encoder.onnx", contract.ENCODER_INPUTS, contract.ENCODER_OUTPUTS)
    contract.check_interface(out_dir / "update.onnx", contract.UPDATE_INPUTS, contract.UPDATE_OUTPUTS)
    description = (
        "Training-free stand-in for the 360DVO networks: fixed filters (spherical-stem Gaussian intensity, "
        "normalised 7x7 neighbourhoods as matching features, intensity gradients as context) and an update that "
        f"{_MATCHING[matcher]}. No learned weights, no hidden state."
    )
    source = {"builder": "export/to_onnx/classic.py", "trained": False}
    parameters = {
        "stem_sigma_taps": STEM_SIGMA,
        "neighbourhood": NEIGHBOURHOOD,
        "norm_eps": NORM_EPS,
        "matcher": matcher,
    }
    if matcher == "peak":
        parameters |= {
            "match_floor": MATCH_FLOOR,
            "curvature_scale": CURVATURE_SCALE,
            "uniqueness_scale": UNIQUENESS_SCALE,
        }
    else:
        parameters |= {"softargmax_temperature": TEMPERATURE}
    extra = {"training_free": True, "parameters": parameters}
    return contract.write_model_json(out_dir, "classic", "classic", description, source, extra)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m export.to_onnx.classic", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("models/classic"))
    parser.add_argument("--matcher", choices=MATCHERS, default="peak", help="the update (default: peak)")
    args = parser.parse_args(argv)
    build(args.out, args.matcher)
    print(f"wrote {args.out}/encoder.onnx, update.onnx, model.json ({args.matcher} matcher)")


if __name__ == "__main__":
    main()
