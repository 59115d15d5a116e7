"""``python -m export.quantize``: the 8-bit encoder it writes, its ``model.json`` entry, and its refusals."""

import json
import shutil

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from export import quantize
from export.nets.checkpoint import random_init
from export.nets.sphereconv import flat_stem_index
from export.to_onnx import contract
from export.to_onnx.exporter import export_model, random_init_source


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("quantize")
    export_model(random_init(3), out, random_init_source(3), name="random")
    return out


def copy_model(src, dst):
    shutil.copytree(src, dst)
    return dst


def ops(path):
    return [n.op_type for n in onnx.load(str(path)).graph.node]


def test_both_encoders_quantized_with_an_entry_in_model_json(exported, tmp_path):
    model = copy_model(exported, tmp_path / "both")
    before = json.loads((model / "model.json").read_text())
    assert quantize.main([str(model), "--graphs", "encoder", "--sequences", "2", "--per-sequence", "4"]) == 0
    meta = json.loads((model / "model.json").read_text())
    entry = meta["graphs"]["encoder_int8"]
    assert entry["file"] == "encoder.int8.onnx"
    assert entry["inputs"] == before["graphs"]["encoder"]["inputs"]
    assert entry["outputs"] == before["graphs"]["encoder"]["outputs"]
    assert entry["opset"] == {"ai.onnx": 18} and entry["ir_version"] == 8
    q = entry["quantized"]
    # The matching encoder's stem and downsample stay in float32 by default.
    assert q["nets"] == ["fnet", "inet"] and q["convolutions"] == 20
    assert q["kept_float"] == ["/fnet/conv1/Conv", "/fnet/layer2/layer2.0/downsample/downsample.0/Conv"]
    assert q["calibration"]["frames"] == 6 and q["error"]["frames"] == 2
    # The float32 encoder and the rest of model.json are untouched; the update was not asked for.
    assert {k: v for k, v in meta["graphs"].items() if k != "encoder_int8"} == before["graphs"]
    names = ops(model / "encoder.int8.onnx")
    assert names.count("QLinearConv") == 20 and names.count("Conv") == 2

    # It runs, and its maps are near the float32 ones by the error it recorded.
    index = flat_stem_index(64, 128).astype(np.int32)
    image = np.random.default_rng(0).uniform(-0.5, 1.5, (1, 3, 64, 128)).astype(np.float32)
    runs = [
        ort.InferenceSession(str(model / f), providers=["CPUExecutionProvider"]).run(
            None, {"image": image, "stem_index": index}
        )
        for f in ("encoder.onnx", "encoder.int8.onnx")
    ]
    for k, key in enumerate(("fmap", "imap")):
        a, b = runs[1][k], runs[0][k]
        assert a.shape == b.shape
        error = float(np.sqrt(np.mean((a - b) ** 2) / np.mean(b**2)))
        assert 0 < error < 0.5, (key, error)
        assert 0 < q["error"][key] < 0.5


def test_the_update_quantized_dynamically(exported, tmp_path):
    model = copy_model(exported, tmp_path / "update")
    before = json.loads((model / "model.json").read_text())
    assert quantize.main([str(model), "--graphs", "update"]) == 0
    meta = json.loads((model / "model.json").read_text())
    assert "encoder_int8" not in meta["graphs"] and not (model / "encoder.int8.onnx").exists()
    entry = meta["graphs"]["update_int8"]
    assert entry["file"] == "update.int8.onnx"
    assert entry["inputs"] == before["graphs"]["update"]["inputs"]
    assert entry["outputs"] == before["graphs"]["update"]["outputs"]
    names = ops(model / "update.int8.onnx")
    assert names.count("MatMulInteger") == entry["quantized"]["products"] > 0 and "MatMul" not in names
    error = entry["quantized"]["error"]
    assert error["edges"] > 0 and all(0 < error[k] < 0.2 for k in ("net_out", "delta", "weight")), error


def test_one_encoder_only(exported, tmp_path):
    model = copy_model(exported, tmp_path / "inet")
    assert (
        quantize.main([str(model), "--graphs", "encoder", "--nets", "inet", "--sequences", "1", "--per-sequence", "4"])
        == 0
    )
    entry = json.loads((model / "model.json").read_text())["graphs"]["encoder_int8"]
    assert entry["quantized"]["nets"] == ["inet"] and entry["quantized"]["convolutions"] == 11
    assert entry["quantized"]["kept_float"] == [] and entry["quantized"]["error"]["fmap"] == 0.0
    names = ops(model / "encoder.int8.onnx")
    assert names.count("QLinearConv") == 11 and names.count("Conv") == 11


def test_every_convolution(exported, tmp_path):
    model = copy_model(exported, tmp_path / "every")
    assert (
        quantize.main(
            [str(model), "--graphs", "encoder", "--keep-float", "", "--sequences", "1", "--per-sequence", "4"]
        )
        == 0
    )
    assert "Conv" not in ops(model / "encoder.int8.onnx")
    with pytest.raises(SystemExit, match="names no convolution"):
        quantize.main([str(model), "--keep-float", "/fnet/nosuch/", "--sequences", "1", "--per-sequence", "4"])


def test_refusals(root, tmp_path, capsys):
    with pytest.raises(SystemExit):
        quantize.main([str(tmp_path), "--nets", "gnet"])
    assert "--nets" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        quantize.main([str(tmp_path), "--graphs", "encoder,corr"])
    assert "--graphs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        quantize.main([str(tmp_path), "--sequences", "1", "--per-sequence", "3"])
    assert "at least 4 frames" in capsys.readouterr().err
    classic = copy_model(root / "models" / "classic", tmp_path / "classic")
    with pytest.raises(SystemExit, match="expected a learned model"):
        quantize.main([str(classic), "--sequences", "1", "--per-sequence", "4"])


def test_the_shipped_8bit_graphs_are_reproduced(root, tmp_path):
    # `python -m export.quantize models/das128` with its defaults makes the committed files byte for byte.
    shipped = root / "models" / "das128"
    model = tmp_path / "das128"
    model.mkdir()
    meta = json.loads((shipped / "model.json").read_text())
    entries = {key: meta["graphs"].pop(key) for key in ("encoder_int8", "update_int8")}
    (model / "model.json").write_text(json.dumps(meta, indent=2) + "\n")
    for name in ("encoder.onnx", "update.onnx"):
        shutil.copy(shipped / name, model / name)
    assert quantize.main([str(model)]) == 0
    again = json.loads((model / "model.json").read_text())["graphs"]
    for key, entry in entries.items():
        assert again[key] == entry, key
        assert contract.sha256_file(model / entry["file"]) == entry["sha256"]
