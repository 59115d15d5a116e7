"""Exported graphs (random weights) agree with PyTorch under onnxruntime, and model.json states their contract."""

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from export.fixtures.onnx_parity import fixture_inputs, model_outputs
from export.nets.checkpoint import random_init
from export.nets.sphereconv import flat_stem_index, reference_stem
from export.reference.graph import sliding_window_edges, update_inputs
from export.to_onnx import contract
from export.to_onnx.exporter import export_model, random_init_source

SEED = 7
TOLERANCE = 1e-4


def relative_error(ours: np.ndarray, reference: np.ndarray) -> float:
    """max |ours - reference| / max |reference|."""
    return float(np.abs(ours - reference).max() / max(np.abs(reference).max(), 1e-12))


def session(path: Path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("random_init")
    model = random_init(SEED)
    meta = export_model(model, out, random_init_source(SEED), name="random")
    return model, out, meta


@pytest.mark.parametrize(("batch", "height", "width"), [(1, 32, 64), (2, 48, 96)])
def test_encoder_matches_pytorch(exported, batch, height, width):
    model, out, _ = exported
    image = torch.rand(batch, 3, height, width, generator=torch.Generator().manual_seed(height)) * 2 - 0.5
    feeds = {"image": image.numpy(), "stem_index": flat_stem_index(height, width)}
    fmap, imap = session(out / "encoder.onnx").run(None, feeds)
    with torch.no_grad():
        ref_f, ref_i = model.patchify.forward_stem(reference_stem(image))  # the reference's grid_sample stem
    assert fmap.shape == (batch, 128, height // 4, width // 4) and imap.shape == (batch, 384, height // 4, width // 4)
    assert relative_error(fmap, ref_f.numpy()) < TOLERANCE
    assert relative_error(imap, ref_i.numpy()) < TOLERANCE


def random_graph(rng: np.random.Generator, frames: int, patches: int, keep: float):
    """A shuffled sliding-window graph with a fraction of its edges kept."""
    ii, jj, kk = sliding_window_edges(frames, patches, 13)
    chosen = rng.permutation(len(kk))[: max(1, int(keep * len(kk)))]
    return ii[chosen], jj[chosen], kk[chosen]


@pytest.mark.parametrize(
    ("frames", "patches", "keep"), [(1, 1, 1.0), (1, 4, 1.0), (3, 8, 0.5), (6, 16, 0.7), (14, 24, 1.0)]
)
def test_update_matches_pytorch(exported, frames, patches, keep):
    model, out, _ = exported
    rng = np.random.default_rng(frames * 100 + patches)
    ii, jj, kk = random_graph(rng, frames, patches, keep)
    edges = len(kk)
    feeds = {
        "net": rng.standard_normal((edges, 384), dtype=np.float32),
        "inp": rng.standard_normal((edges, 384), dtype=np.float32),
        "corr": rng.standard_normal((edges, 882), dtype=np.float32),
    } | update_inputs(ii, jj, kk)
    outputs = session(out / "update.onnx").run(list(contract.UPDATE_OUTPUTS), feeds)
    with torch.no_grad():
        reference = model.update(*(torch.from_numpy(feeds[n]) for n in contract.UPDATE_INPUTS))
    for ours, ref in zip(outputs, reference):
        assert ours.shape == ref.shape
        assert relative_error(ours, ref.numpy()) < TOLERANCE


def test_update_handles_lonely_edges_and_single_edge_groups(exported):
    _, out, _ = exported
    # Every edge alone in its patch group and in its frame-pair group: no neighbours at all.
    ii, jj, kk = np.array([0, 1, 2]), np.array([1, 2, 0]), np.array([0, 5, 9])
    feeds = {"net": np.zeros((3, 384), np.float32), "inp": np.ones((3, 384), np.float32)}
    feeds |= {"corr": np.zeros((3, 882), np.float32)} | update_inputs(ii, jj, kk)
    assert feeds["ix_mask"].sum() == 0 and feeds["kk_group"].tolist() == [0, 1, 2]
    net, delta, weight = session(out / "update.onnx").run(None, feeds)
    # Identical inputs and no interaction: identical outputs.
    np.testing.assert_allclose(net, np.broadcast_to(net[:1], net.shape), rtol=1e-6, atol=1e-6)
    assert np.isfinite(delta).all() and ((weight > 0) & (weight < 1)).all()


def test_model_json_states_the_graph_interfaces(exported):
    _, out, meta = exported
    assert json.loads((out / "model.json").read_text()) == meta
    assert meta["source"] == {"random_init": f"random-init seed {SEED}", "seed": SEED}
    assert meta["input"]["normalisation"] == "2*I/255 - 0.5" and meta["input"]["channel_order"] == "BGR"
    assert meta["patch_size"] == 3 and meta["feature_stride"] == 4
    assert meta["correlation"]["radius"] == 3 and meta["correlation"]["levels"] == 2
    assert meta["parameters"] == {"fnet": 181_440, "inet": 198_080, "update": 3_004_804}
    ort_type = {"float32": "tensor(float)", "int32": "tensor(int32)", "int64": "tensor(int64)"}
    interfaces = (
        ("encoder", contract.ENCODER_INPUTS, contract.ENCODER_OUTPUTS),
        ("update", contract.UPDATE_INPUTS, contract.UPDATE_OUTPUTS),
    )
    for graph, inputs, outputs in interfaces:
        desc = meta["graphs"][graph]
        path = out / desc["file"]
        assert desc["sha256"] == contract.sha256_file(path)
        model = onnx.load(str(path))
        assert model.ir_version == contract.IR_VERSION <= 13 and desc["opset"] == {"ai.onnx": contract.OPSET}
        sess = session(path)
        sides = ((desc["inputs"], sess.get_inputs(), inputs), (desc["outputs"], sess.get_outputs(), outputs))
        for declared, actual, names in sides:
            assert [d["name"] for d in declared] == [a.name for a in actual] == list(names)
            assert [ort_type[d["dtype"]] for d in declared] == [a.type for a in actual]
            assert [d["shape"] for d in declared] == [a.shape for a in actual]
    assert meta["graphs"]["encoder"]["inputs"][1] == {"name": "stem_index", "dtype": "int32", "shape": [49, "h1", "w1"]}
    assert meta["graphs"]["update"]["inputs"][3] == {"name": "ix", "dtype": "int64", "shape": ["E"]}


def test_committed_random_init_fixtures_are_reproduced(root, tmp_path):
    data = root / "tests" / "data" / "onnx_parity"
    manifest = json.loads((data / "manifest.json").read_text())
    inputs = fixture_inputs()
    for name, array in inputs.items():
        committed = np.load(data / f"{name}.npy")
        assert committed.dtype == array.dtype and committed.shape == array.shape, name
        np.testing.assert_allclose(committed, array, rtol=1e-6, atol=1e-6, err_msg=name)
    model_dir = tmp_path / "random0"
    export_model(random_init(0), model_dir, random_init_source(0))
    for name, array in model_outputs(model_dir, inputs).items():
        committed = np.load(data / "random_init_0" / f"{name}.npy")
        assert relative_error(array, committed) < manifest["tolerance"]["relative_to_max_abs"], name
