"""Models of other widths than the reference's: ``export_model`` writes their own ``dims`` and graphs that agree with
PyTorch under onnxruntime; widths the runtime cannot run, and a ``model.json`` that contradicts its graphs, are
refused."""

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from export.__main__ import main
from export.fixtures.onnx_parity import NARROW_DIM, NARROW_FMAP_DIM, RANDOM_INIT_SEED, fixture_inputs, model_outputs
from export.nets.checkpoint import VONet, random_init
from export.nets.encoder import DasFeat
from export.nets.sphereconv import flat_stem_index, reference_stem
from export.reference.graph import sliding_window_edges, update_inputs
from export.to_onnx import contract
from export.to_onnx.exporter import export_model, model_dims, random_init_source, random_model

SEED = 3
TOLERANCE = 1e-4
WIDTHS = [(64, 128), (64, 32)]  # (dim, fmap_dim)


def relative_error(ours: np.ndarray, reference: np.ndarray) -> float:
    """max |ours - reference| / max |reference|."""
    return float(np.abs(ours - reference).max() / max(np.abs(reference).max(), 1e-12))


def session(path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


@pytest.fixture(scope="module", params=WIDTHS, ids=[f"dim{d}_fmap{f}" for d, f in WIDTHS])
def exported(request, tmp_path_factory):
    dim, fmap_dim = request.param
    out = tmp_path_factory.mktemp(f"dim{dim}_fmap{fmap_dim}")
    model = random_model(SEED, dim, fmap_dim)
    meta = export_model(model, out, random_init_source(SEED, model_dims(model)))
    return model, out, meta, contract.ModelDims(fmap_dim, dim, dim)


def test_model_json_states_the_model_widths(exported):
    model, out, meta, dims = exported
    assert model_dims(model) == dims
    assert meta["dims"] == {"fmap": dims.fmap, "imap": dims.imap, "hidden": dims.hidden, "corr": 882}
    assert json.loads((out / "model.json").read_text()) == meta
    assert meta["name"] == out.name
    assert meta["source"] == {"random_init": f"random-init seed {SEED}", "seed": SEED, "dim": 64, "fmap_dim": dims.fmap}
    declared = {
        graph: {v["name"]: v["shape"] for v in desc["inputs"] + desc["outputs"]}
        for graph, desc in meta["graphs"].items()
    }
    assert declared["encoder"]["fmap"] == ["N", dims.fmap, "h", "w"]
    assert declared["encoder"]["imap"] == ["N", dims.imap, "h", "w"]
    assert declared["update"]["net"] == declared["update"]["net_out"] == ["E", dims.hidden]
    assert declared["update"]["inp"] == ["E", dims.imap] and declared["update"]["corr"] == ["E", 882]
    assert meta["parameters"]["update"] < 3_004_804 / 10  # about (64/384)^2 of the reference's


@pytest.mark.parametrize(("height", "width"), [(32, 64), (48, 96)])
def test_encoder_matches_pytorch(exported, height, width):
    model, out, _, dims = exported
    image = torch.rand(1, 3, height, width, generator=torch.Generator().manual_seed(width)) * 2 - 0.5
    feeds = {"image": image.numpy(), "stem_index": flat_stem_index(height, width)}
    fmap, imap = session(out / "encoder.onnx").run(None, feeds)
    with torch.no_grad():
        ref_f, ref_i = model.patchify.forward_stem(reference_stem(image))
    assert fmap.shape == (1, dims.fmap, height // 4, width // 4)
    assert imap.shape == (1, dims.imap, height // 4, width // 4)
    assert relative_error(fmap, ref_f.numpy()) < TOLERANCE
    assert relative_error(imap, ref_i.numpy()) < TOLERANCE


@pytest.mark.parametrize(("frames", "patches"), [(1, 1), (3, 8), (8, 16)])
def test_update_matches_pytorch(exported, frames, patches):
    model, out, _, dims = exported
    rng = np.random.default_rng(frames * 10 + patches)
    ii, jj, kk = sliding_window_edges(frames, patches, 13)
    edges = len(kk)
    feeds = {
        "net": rng.standard_normal((edges, dims.hidden), dtype=np.float32),
        "inp": rng.standard_normal((edges, dims.imap), dtype=np.float32),
        "corr": rng.standard_normal((edges, 882), dtype=np.float32),
    } | update_inputs(ii, jj, kk)
    outputs = session(out / "update.onnx").run(list(contract.UPDATE_OUTPUTS), feeds)
    with torch.no_grad():
        reference = model.update(*(torch.from_numpy(feeds[n]) for n in contract.UPDATE_INPUTS))
    assert outputs[0].shape == (edges, dims.hidden)
    for ours, ref in zip(outputs, reference):
        assert ours.shape == ref.shape
        assert relative_error(ours, ref.numpy()) < TOLERANCE


def test_random_models_are_deterministic_and_the_reference_is_random_init():
    a, b = random_model(5, 64, 32), random_model(5, 64, 32)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    reference = random_model(5)
    assert model_dims(reference) == contract.REFERENCE_DIMS
    expected = random_init(5).state_dict()
    assert all(torch.equal(v, expected[k]) for k, v in reference.state_dict().items())
    # LayerNorms are perturbed at other widths too.
    assert not torch.equal(a.update.norm.weight, torch.ones(64))


def test_widths_the_runtime_cannot_run_are_refused(tmp_path):
    model = VONet(64)
    model.patchify = DasFeat(128, 96)  # imap 96 feeds an update of width 64
    with pytest.raises(ValueError, match="imap width 96 differs from hidden width 64"):
        export_model(model, tmp_path / "bad", {"test": True})
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ValueError, match="positive integers"):
        random_model(0, 0)


def test_model_json_that_contradicts_the_graphs_is_refused(exported):
    _, out, meta, dims = exported
    wrong = contract.ModelDims(dims.fmap + 1, dims.imap, dims.hidden)
    message = rf"encoder.onnx: fmap has {dims.fmap} channels .* expected dims.fmap = {wrong.fmap}"
    with pytest.raises(ValueError, match=message):
        contract.write_model_json(out, "wrong", "learned", "", {}, {}, wrong)
    wider = contract.ModelDims(dims.fmap, 2 * dims.imap, 2 * dims.hidden)
    with pytest.raises(ValueError, match=rf"encoder.onnx: imap has {dims.imap} channels"):
        contract.write_model_json(out, "wrong", "learned", "", {}, {}, wider)
    assert json.loads((out / "model.json").read_text()) == meta  # nothing written


def test_cli_exports_a_random_model_of_width_dim(tmp_path, capsys):
    out = tmp_path / "d64"
    assert main(["--random-init", "1", "--dim", "64", "--out", str(out)]) == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["dims"] == {"fmap": 128, "imap": 64, "hidden": 64, "corr": 882}
    assert meta["source"]["dim"] == 64 and meta["name"] == "d64"
    assert "dims fmap 128, imap 64, hidden 64" in capsys.readouterr().out
    for argv in (["--checkpoint", "x.pth", "--dim", "64"], ["--random-init", "1", "--dim", "0"]):
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--out", str(tmp_path / "refused")])
        assert exit_info.value.code == 2
    assert not (tmp_path / "refused").exists()


def test_committed_narrow_fixtures_are_reproduced(root, tmp_path):
    data = root / "tests" / "data" / "onnx_parity"
    manifest = json.loads((data / "manifest.json").read_text())
    name = f"random_init_{RANDOM_INIT_SEED}_d{NARROW_DIM}_f{NARROW_FMAP_DIM}"
    widths = {"fmap": NARROW_FMAP_DIM, "imap": NARROW_DIM, "hidden": NARROW_DIM, "corr": 882}
    assert manifest["models"][name]["dims"] == widths
    model = random_model(RANDOM_INIT_SEED, NARROW_DIM, NARROW_FMAP_DIM)
    export_model(model, tmp_path / "narrow", random_init_source(RANDOM_INIT_SEED, model_dims(model)))
    for stem, array in model_outputs(tmp_path / "narrow", fixture_inputs()).items():
        committed = np.load(data / name / f"{stem}.npy")
        assert committed.shape == array.shape, stem
        assert relative_error(array, committed) < manifest["tolerance"]["relative_to_max_abs"], stem
