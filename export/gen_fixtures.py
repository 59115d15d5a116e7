"""``python -m export.gen_fixtures``: seeded fixtures for the runtime's parity tests, in ``tests/data/onnx_parity``.

Written (all ``.npy``, little-endian, C order):

- ``stem_index_32x64.npy``: the encoder's ``stem_index`` for a 32x64 input;
- ``encoder_frame_rgb.npy``: two 32x64 RGB ``uint8`` HWC frames, the second the first rolled right by 4 pixels;
  ``encoder_image.npy``: the same frames as the encoder's input, BGR planes, ``2 * (I / 255) - 0.5`` in float32;
- ``corr_*.npy``: a two-level correlation case (``gmap``, ``fmaps``, ``coords``, ``ii``, ``jj`` -> ``corr``) on
  the classic model's matching features of those frames;
- ``update{c}_*.npy``, ``c`` = 0, 1, 2: three edge graphs, each as its edges (``ii``, ``jj``, ``kk``) and the
  update graph's thirteen inputs. Case 0 is hand-made (edges without neighbours and single-edge groups included)
  with the correlation case above as ``corr``; cases 1 and 2 are shuffled, thinned sliding-window graphs with
  random dense inputs;
- ``classic/`` and ``random_init_0/``: each model's encoder and update outputs for those inputs;
  ``random_init_0_d64_f32/``: the same for a random model of other widths (context/update 64, matching 32), whose
  update reads the first 64 columns of each case's ``net`` and ``inp``.

``manifest.json`` lists every array with its shape and dtype, the models (``models/classic``,
``python -m export --random-init 0`` and ``... --dim 64 --fmap-dim 32`` with its dims), the tolerances, and
checksums of the ``int32`` stem tables of larger resolutions, so that a runtime can check its own tables without
storing them: ``sum`` is the plain sum of the entries, ``weighted`` is ``sum((i + 1) * t[i]) mod 2**64`` over the
flat C-order position ``i``.
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import onnxruntime as ort

from . import contract
from .correlation import correlation, patch_coords, patchify
from .graph import sliding_window_edges, update_inputs
from .sphereconv import flat_stem_index

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "onnx_parity"
CLASSIC = ROOT / "models" / "classic"
HEIGHT, WIDTH = 32, 64
SHIFT = 4
HASHED_SIZES = ((512, 1024), (960, 1920))
SEED = 0
RANDOM_INIT_SEED = 0
NARROW_DIM, NARROW_FMAP_DIM = 64, 32  # widths of the fixtures' non-reference random model
RELATIVE_TOLERANCE = 1e-4  # max |a - b| / max |b|, per tensor


def fixture_frames(rng: np.random.Generator) -> np.ndarray:
    """Two RGB ``uint8`` frames ``(2, H, W, 3)``: smooth random texture, then the same rolled right by 4 pixels."""
    noise = rng.standard_normal((HEIGHT // 4, WIDTH // 4, 3))
    texture = np.kron(noise, np.ones((4, 4, 1))) + 0.3 * rng.standard_normal((HEIGHT, WIDTH, 3))
    raw = np.clip(np.rint(128 + 50 * texture), 0, 255).astype(np.uint8)
    return np.stack([raw, np.roll(raw, SHIFT, axis=1)])


def normalise_bgr(frames: np.ndarray) -> np.ndarray:
    """The encoder input of RGB ``uint8`` frames ``(N, H, W, 3)``: ``(N, 3, H, W)`` BGR, as the runtime does it."""
    value = frames[..., ::-1].transpose(0, 3, 1, 2).astype(np.float32)
    return (np.float32(2) * (value / np.float32(255)) - np.float32(0.5)).astype(np.float32)


# Nine patches (centre x, y on the 16x8 feature grid; source frame) and the frames each is seen in. Some are seen
# once (single-edge groups, no neighbours); centres on the border exercise the zero padding.
CENTRES = np.array([[2, 2], [5, 3], [8, 4], [11, 5], [14, 6], [0, 7], [3, 1], [9, 6], [15, 0]])
SOURCE_FRAME = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1])
TARGETS = [[0, 1], [1, 0], [1], [0, 1], [1], [0, 1], [1, 0], [0], [0, 1]]


def edge_graph() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fixture's edges ``(ii, jj, kk)``."""
    kk = np.concatenate([[k] * len(t) for k, t in enumerate(TARGETS)]).astype(np.int64)
    jj = np.concatenate(TARGETS).astype(np.int64)
    return SOURCE_FRAME[kk].astype(np.int64), jj, kk


# Cases 1 and 2: (frames, patches per frame, lifetime, fraction of edges kept) of a shuffled sliding window.
GRAPH_CASES = ((5, 6, 3, 0.8), (6, 10, 4, 0.9))


def run(model_dir: Path, feeds: dict[str, np.ndarray], names: tuple[str, ...]) -> list[np.ndarray]:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(str(model_dir), options, providers=["CPUExecutionProvider"])
    return session.run(list(names), {k: feeds[k] for k in (i.name for i in session.get_inputs())})


def fixture_inputs(classic_dir: Path = CLASSIC) -> dict[str, np.ndarray]:
    """Every input array, keyed by file stem; correlation uses the classic model's ``fmap``."""
    rng = np.random.default_rng(SEED)
    frames = fixture_frames(rng)
    image = normalise_bgr(frames)
    stem_index = flat_stem_index(HEIGHT, WIDTH)
    fmaps = run(classic_dir / "encoder.onnx", {"image": image, "stem_index": stem_index}, ("fmap",))[0]
    ii, jj, kk = edge_graph()
    gmap = np.stack([patchify(fmaps[f], CENTRES[k : k + 1], 1)[0] for k, f in enumerate(SOURCE_FRAME)])
    # Reprojections: the patch pixels moved by the frames' 1-feature-pixel shift, plus sub-pixel noise.
    shift = (jj - ii).astype(np.float32)[:, None, None, None] * np.array([1, 0], dtype=np.float32)[None, :, None, None]
    coords = (patch_coords(CENTRES[kk]) + shift + rng.uniform(-0.5, 0.5, (len(kk), 2, 1, 1))).astype(np.float32)
    corr = correlation(gmap, fmaps, coords, kk, jj)
    arrays = {
        "stem_index_32x64": stem_index,
        "encoder_frame_rgb": frames,
        "encoder_image": image,
        "corr_gmap": gmap,
        "corr_fmaps": fmaps,
        "corr_coords": coords,
        "corr_ii": kk,
        "corr_jj": jj,
        "corr_out": corr,
    }
    arrays |= _update_case("update0", rng, (ii, jj, kk), corr)
    for case, (frames, patches, lifetime, keep) in enumerate(GRAPH_CASES, start=1):
        edges = sliding_window_edges(frames, patches, lifetime)
        chosen = rng.permutation(len(edges[0]))[: int(keep * len(edges[0]))]
        graph = tuple(e[chosen] for e in edges)
        dense = rng.standard_normal((len(chosen), contract.CORR_DIM)).astype(np.float32)
        arrays |= _update_case(f"update{case}", rng, graph, dense)
    return arrays


def _update_case(prefix: str, rng: np.random.Generator, graph: tuple, corr: np.ndarray) -> dict[str, np.ndarray]:
    ii, jj, kk = graph
    edges = len(kk)
    arrays = {f"{prefix}_{n}": a.astype(np.int64) for n, a in zip(("ii", "jj", "kk"), graph)}
    arrays[f"{prefix}_net"] = rng.standard_normal((edges, contract.HIDDEN_DIM)).astype(np.float32)
    arrays[f"{prefix}_inp"] = rng.standard_normal((edges, contract.HIDDEN_DIM)).astype(np.float32)
    arrays[f"{prefix}_corr"] = corr
    arrays |= {f"{prefix}_{k}": v for k, v in update_inputs(ii, jj, kk).items()}
    return arrays


def update_case_names(inputs: dict[str, np.ndarray]) -> list[str]:
    """The update cases present in ``inputs``: ``update0``, ``update1``, ..."""
    return sorted({k.split("_")[0] for k in inputs if k.startswith("update")})


def model_outputs(model_dir: Path, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Encoder and update outputs of the model in ``model_dir`` on the fixture inputs, keyed by file stem; a model
    narrower than the reference reads the first ``dims.hidden`` columns of ``net`` and ``inp``."""
    hidden = json.loads((model_dir / "model.json").read_text())["dims"]["hidden"]
    encoder = run(
        model_dir / "encoder.onnx",
        {"image": inputs["encoder_image"], "stem_index": inputs["stem_index_32x64"]},
        contract.ENCODER_OUTPUTS,
    )
    outputs = {f"encoder_{n}": a for n, a in zip(contract.ENCODER_OUTPUTS, encoder)}
    for case in update_case_names(inputs):
        feeds = {name: inputs[f"{case}_{name}"] for name in contract.UPDATE_INPUTS}
        feeds |= {name: np.ascontiguousarray(feeds[name][:, :hidden]) for name in ("net", "inp")}
        update = run(model_dir / "update.onnx", feeds, contract.UPDATE_OUTPUTS)
        outputs |= {f"{case}_{n}": a for n, a in zip(contract.UPDATE_OUTPUTS, update)}
    return outputs


def stem_index_checksums() -> dict[str, dict[str, int]]:
    """``sum`` and ``weighted`` checksums (see the module doc) of ``flat_stem_index`` at the larger sizes."""
    sums = {}
    for h, w in HASHED_SIZES:
        table = flat_stem_index(h, w).reshape(-1).astype(np.uint64)
        position = np.arange(1, table.size + 1, dtype=np.uint64)
        sums[f"{h}x{w}"] = {"sum": int(table.sum()), "weighted": int((table * position).sum(dtype=np.uint64))}
    return sums


def _describe(arrays: dict[str, np.ndarray], prefix: str = "") -> dict:
    return {f"{prefix}{k}.npy": {"shape": list(v.shape), "dtype": v.dtype.name} for k, v in arrays.items()}


def write(out: Path, random_init_dir: Path, narrow_dir: Path) -> None:
    """Write all fixtures and ``manifest.json`` into ``out``; ``random_init_dir`` holds the seed-0 export,
    ``narrow_dir`` the seed-0 export at the narrow widths."""
    inputs = fixture_inputs()
    random_name = f"random_init_{RANDOM_INIT_SEED}"
    narrow_name = f"{random_name}_d{NARROW_DIM}_f{NARROW_FMAP_DIM}"
    model_dirs = {"classic": CLASSIC, random_name: random_init_dir, narrow_name: narrow_dir}
    outputs = {model: model_outputs(model_dir, inputs) for model, model_dir in model_dirs.items()}
    out.mkdir(parents=True, exist_ok=True)
    for name, array in inputs.items():
        np.save(out / f"{name}.npy", array)
    files = _describe(inputs)
    for model, arrays in outputs.items():
        (out / model).mkdir(exist_ok=True)
        for name, array in arrays.items():
            np.save(out / model / f"{name}.npy", array)
        files |= _describe(arrays, f"{model}/")
    made_by = {
        "classic": "models/classic",
        random_name: f"python -m export --random-init {RANDOM_INIT_SEED}",
        narrow_name: f"python -m export --random-init {RANDOM_INIT_SEED} --dim {NARROW_DIM} "
        f"--fmap-dim {NARROW_FMAP_DIM}",
    }
    models = {}
    for model, command in made_by.items():
        meta = json.loads((model_dirs[model] / "model.json").read_text())
        models[model] = {"made_by": command, "onnx_sha256": {name: g["sha256"] for name, g in meta["graphs"].items()}}
        if model == narrow_name:
            models[model]["dims"] = meta["dims"]
    manifest = {
        "generator": "python -m export.gen_fixtures",
        "seed": SEED,
        "image": {"height": HEIGHT, "width": WIDTH, "frames": 2, "second_frame_roll_px": SHIFT},
        "models": models,
        "tolerance": {"relative_to_max_abs": RELATIVE_TOLERANCE},
        "update_cases": {c: int(inputs[f"{c}_kk"].size) for c in update_case_names(inputs)},
        "stem_index_checksums": stem_index_checksums(),
        "files": files,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m export.gen_fixtures", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    from .onnx_export import export_model, model_dims, random_init_source, random_model

    with tempfile.TemporaryDirectory() as tmp:
        reference, narrow = Path(tmp) / "reference", Path(tmp) / "narrow"
        export_model(random_model(RANDOM_INIT_SEED), reference, random_init_source(RANDOM_INIT_SEED))
        model = random_model(RANDOM_INIT_SEED, NARROW_DIM, NARROW_FMAP_DIM)
        export_model(model, narrow, random_init_source(RANDOM_INIT_SEED, model_dims(model)))
        write(args.out, reference, narrow)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
