"""The architectures of ``export/nets/arch.py``: each builds, exports to the runtime's ONNX contract and agrees with
PyTorch under onnxruntime; the seam padding wraps; training runs record the architecture in their checkpoint and
export it; the reference architecture (``das``, what ``models/das128`` is) loads and exports exactly as before."""

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from export.nets.arch import ARCHITECTURES, REFERENCE, architecture
from export.nets.checkpoint import VONet, random_init
from export.nets.encoder import SeamConv2d, SharedFeat
from export.nets.sphereconv import flat_stem_index, reference_stem
from export.reference.graph import sliding_window_edges, update_inputs
from export.to_onnx import contract
from export.to_onnx.exporter import export_model, model_dims, random_model
from export.train import loop

SEED = 5
DIM = 32
TOLERANCE = 1e-4  # relative to the largest output value; float32 agrees to about 1e-6
LIGHT = [name for name in ARCHITECTURES if name != REFERENCE]
ROOT = Path(__file__).resolve().parents[2]


def relative_error(ours: np.ndarray, reference: np.ndarray) -> float:
    return float(np.abs(ours - reference).max() / max(np.abs(reference).max(), 1e-12))


def session(path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


@pytest.fixture(scope="module", params=LIGHT)
def exported(request, tmp_path_factory):
    name = request.param
    out = tmp_path_factory.mktemp(name)
    model = random_model(SEED, DIM, arch=name)
    meta = export_model(model, out, {"random_init": f"random-init seed {SEED}", "seed": SEED})
    return name, model, out, meta


def test_model_json_states_the_architecture_and_its_widths(exported):
    name, model, out, meta = exported
    spec = architecture(name)
    assert isinstance(model.patchify, SharedFeat)
    assert model_dims(model) == contract.ModelDims(spec.fmap_dim, DIM, DIM)
    assert meta["dims"] == {"fmap": spec.fmap_dim, "imap": DIM, "hidden": DIM, "corr": 882}
    assert meta["architecture"] == {"name": name, **spec.__dict__}
    assert meta["parameters"] == {
        "encoder": sum(p.numel() for p in model.patchify.parameters()),
        "update": sum(p.numel() for p in model.update.parameters()),
    }
    assert json.loads((out / "model.json").read_text()) == meta
    # The same graph interface as every model: the runtime reads these files through the unchanged contract.
    assert [v["name"] for v in meta["graphs"]["encoder"]["inputs"]] == list(contract.ENCODER_INPUTS)
    assert [v["name"] for v in meta["graphs"]["update"]["outputs"]] == list(contract.UPDATE_OUTPUTS)
    stem = next(v for v in meta["graphs"]["encoder"]["inputs"] if v["name"] == "stem_index")
    assert stem == {"name": "stem_index", "dtype": "int32", "shape": [49, "h1", "w1"]}


@pytest.mark.parametrize(("height", "width", "frames"), [(32, 64, 1), (48, 96, 2)])
def test_encoder_matches_pytorch_and_the_reference_stem_samples(exported, height, width, frames):
    _, model, out, _ = exported
    image = torch.rand(frames, 3, height, width, generator=torch.Generator().manual_seed(width)) * 2 - 0.5
    index = flat_stem_index(height, width)
    fmap, imap = session(out / "encoder.onnx").run(None, {"image": image.numpy(), "stem_index": index})
    with torch.no_grad():
        # forward_stem reads the reference's grid_sample samples: the graph's gather takes the same sphere samples.
        ref_f, ref_i = model.patchify.forward_stem(reference_stem(image))
        own_f, own_i = model.patchify(image, torch.from_numpy(index))
    assert fmap.shape == (frames, model.patchify.fmap_dim, height // 4, width // 4)
    assert imap.shape == (frames, DIM, height // 4, width // 4)
    assert torch.equal(own_f, ref_f) and torch.equal(own_i, ref_i)
    assert relative_error(fmap, ref_f.numpy()) < TOLERANCE
    assert relative_error(imap, ref_i.numpy()) < TOLERANCE


@pytest.mark.parametrize(("frames", "patches"), [(1, 1), (4, 12)])
def test_update_matches_pytorch(exported, frames, patches):
    _, model, out, _ = exported
    ii, jj, kk = sliding_window_edges(frames, patches, 13)
    rng = np.random.default_rng(frames)
    edges = len(kk)
    feeds = {
        "net": rng.standard_normal((edges, DIM)).astype(np.float32),
        "inp": rng.standard_normal((edges, DIM)).astype(np.float32),
        "corr": rng.standard_normal((edges, 882)).astype(np.float32),
    } | update_inputs(ii, jj, kk)
    got = session(out / "update.onnx").run(None, feeds)
    with torch.no_grad():
        want = model.update(*(torch.from_numpy(feeds[name]) for name in contract.UPDATE_INPUTS))
    for ours, theirs in zip(got, want, strict=True):
        assert relative_error(ours, theirs.numpy()) < TOLERANCE


def test_the_light_update_has_the_architectures_number_of_gated_layers():
    for name, spec in ARCHITECTURES.items():
        gru = VONet(DIM, name).update.gru
        assert len(gru) == 2 * spec.update_layers, name


def test_seam_padding_wraps_longitude_and_zero_pads_the_poles():
    torch.manual_seed(0)
    conv = SeamConv2d(3, 4)
    x = torch.randn(1, 3, 6, 10)
    with torch.no_grad():
        y = conv(x)
        # Rolling the input in longitude rolls the output: no seam.
        assert torch.allclose(conv(torch.roll(x, 3, dims=-1)), torch.roll(y, 3, dims=-1), atol=1e-6)
        # Equal to an ordinary zero-padded convolution of the horizontally tiled input, cropped back.
        tiled = torch.cat([x, x, x], dim=-1)
        plain = torch.nn.functional.conv2d(tiled, conv.weight, conv.bias, padding=1)[..., 10:20]
        assert torch.allclose(y, plain, atol=1e-6)
        # A zero-padded (reference) convolution differs at the seam columns only.
        zero = torch.nn.functional.conv2d(x, conv.weight, conv.bias, padding=1)
        assert torch.allclose(y[..., 1:-1], zero[..., 1:-1], atol=1e-6)
        assert not torch.allclose(y[..., 0], zero[..., 0], atol=1e-3)


def test_the_stride4_stem_is_the_stride2_stem_at_even_centres():
    torch.manual_seed(1)
    s4 = SharedFeat(architecture("s4"), 16, 16).eval()
    s2 = SharedFeat(architecture("shared"), 16, 16).eval()
    s2.conv1.load_state_dict(s4.conv1.state_dict())
    stems = {}
    for name, net in (("s2", s2), ("s4", s4)):
        net.norm1.register_forward_hook(lambda _, args, __, name=name: stems.__setitem__(name, args[0]))
    image = torch.rand(1, 3, 32, 64, generator=torch.Generator().manual_seed(2)) * 2 - 0.5
    index = torch.from_numpy(flat_stem_index(32, 64))
    with torch.no_grad():
        s2(image, index)
        s4(image, index)
    assert stems["s2"].shape[-2:] == (16, 32) and stems["s4"].shape[-2:] == (8, 16)
    assert torch.allclose(stems["s4"], stems["s2"][..., ::2, ::2], atol=1e-6)


def test_the_reference_architecture_keeps_the_reference_state_dict():
    model = VONet()
    assert model.arch == REFERENCE and len(model.state_dict()) == 94
    assert sum(p.numel() for p in model.parameters()) == 3_384_324
    assert set(random_init(0).state_dict()) == set(VONet(128, REFERENCE).state_dict())
    with pytest.raises(ValueError, match="unknown architecture 'nope'"):
        VONet(32, "nope")
    with pytest.raises(ValueError, match="sets its own matching width"):
        random_model(0, 32, 32, arch="lite")


def _export_as_shipped(name: str, tmp_path: Path) -> tuple[object, dict, dict, dict]:
    """Exports the run that ``models/<name>`` names in its ``model.json``, checks that its graphs and what describes
    them are the shipped ones, and returns the loaded model, the export's metadata, the shipped one and the run's
    state."""
    from export.train.export import load_run

    shipped = json.loads((ROOT / "models" / name / "model.json").read_text())
    model, state = load_run(ROOT / shipped["source"]["run"])
    meta = export_model(model, tmp_path, shipped["source"], name=name)
    for key in ("dims", "parameters", "description", "stem"):
        assert meta[key] == shipped[key], key
    for graph in ("encoder", "update"):
        assert meta["graphs"][graph]["sha256"] == shipped["graphs"][graph]["sha256"], graph
    return model, meta, shipped, state


def test_the_shipped_default_model_is_its_run_exported(tmp_path):
    model, meta, shipped, state = _export_as_shipped("das128", tmp_path)
    assert shipped["source"]["run"] == "export/runs/das128o"
    assert state["step"] == shipped["source"]["step"] == 509
    assert model.arch == REFERENCE and state["settings"]["arch"] == REFERENCE and "architecture" not in meta


def test_a_checkpoint_saved_before_architectures_were_named_loads_as_the_reference_one(tmp_path):
    # das128i, the previous default, was saved before `--arch` existed: it counts as the reference architecture
    # and exports the same networks' shapes as the shipped model.
    from export.train.export import load_run

    shipped = json.loads((ROOT / "models" / "das128" / "model.json").read_text())
    model, state = load_run(ROOT / "export" / "runs" / "das128i")
    assert "arch" not in state["settings"] and model.arch == REFERENCE
    meta = export_model(model, tmp_path, shipped["source"], name="das128")
    for key in ("dims", "parameters", "description", "stem"):
        assert meta[key] == shipped[key], key
    assert "architecture" not in meta


def test_the_shipped_light_model_is_its_run_exported(tmp_path):
    model, meta, shipped, state = _export_as_shipped("lite64", tmp_path)
    assert model.arch == "lite" and state["settings"]["arch"] == "lite" and state["step"] == shipped["source"]["step"]
    assert meta["architecture"] == shipped["architecture"]


TINY = "--dim 32 --patches 8 --size 128x64 --log-every 1 --stage matching --frames 3 --update-steps 2"


def test_a_light_run_records_its_architecture_resumes_and_exports(tmp_path, monkeypatch):
    import dvo360_rs.synth
    from export.train import export
    from export.train.data import make_clip

    seq = dvo360_rs.synth.render(frames=6, scene="room", motion="easy", size=(128, 64), seed=900_001)
    idx = np.arange(0, 6, 2)
    clip = make_clip(seq.frames[idx], seq.inverse_range[idx], seq.poses[idx], "tiny")
    monkeypatch.setattr(loop, "ClipSource", lambda **_: type("C", (), {"next": lambda self: clip})())
    run = tmp_path / "run"
    argv = ["--out", str(run), "--arch", "lite", "--steps", "3"] + TINY.split()
    state = loop.train(loop.build_parser().parse_args(argv + ["--stop-at", "2"]))
    assert state["step"] == 2 and state["settings"]["arch"] == "lite"
    assert state["architecture"] == architecture("lite").as_json("lite")
    assert json.loads((run / loop.SETTINGS).read_text())["architecture"]["fmap_dim"] == 64
    saved = torch.load(run / loop.CHECKPOINT, map_location="cpu", weights_only=False)
    fresh = VONet(32, "lite")
    fresh.load_state_dict(saved["model"])  # strict: the checkpoint holds exactly the light model's tensors
    assert loop.train(loop.build_parser().parse_args(argv))["step"] == 3
    with pytest.raises(SystemExit, match="other settings.*'arch': \\('lite', 'micro'\\)"):
        loop.train(loop.build_parser().parse_args([a if a != "lite" else "micro" for a in argv]))
    other = ["--out", str(tmp_path / "das"), "--init-from", str(run / loop.CHECKPOINT), "--steps", "3"]
    with pytest.raises(SystemExit, match="--init-from .*architecture lite, expected --arch das"):
        loop.train(loop.build_parser().parse_args(other + TINY.split()))

    out = tmp_path / "model"
    assert export.main([str(run), str(out)]) == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["architecture"]["name"] == "lite" and meta["source"]["settings"]["arch"] == "lite"
    assert meta["dims"] == {"fmap": 64, "imap": 32, "hidden": 32, "corr": 882}
    assert "`lite` architecture" in (out / "README.md").read_text()
    assert "--arch lite" in (out / "README.md").read_text()
    # The exported encoder is the checkpoint's: onnxruntime agrees with the loaded weights.
    model, _ = export.load_run(run)
    image = clip.images[:1]
    index = flat_stem_index(64, 128)
    fmap, _ = session(out / "encoder.onnx").run(None, {"image": image.numpy(), "stem_index": index})
    with torch.no_grad():
        want, _ = model.patchify(image, torch.from_numpy(index))
    assert relative_error(fmap, want.numpy()) < TOLERANCE


def test_cli_exports_a_random_model_of_an_architecture(tmp_path, capsys):
    from export.__main__ import main

    out = tmp_path / "lite64"
    assert main(["--random-init", "2", "--arch", "lite", "--dim", "64", "--out", str(out)]) == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["dims"] == {"fmap": 64, "imap": 64, "hidden": 64, "corr": 882}
    assert meta["source"] == {"random_init": "random-init seed 2", "seed": 2, "dim": 64, "fmap_dim": 64, "arch": "lite"}
    assert meta["architecture"]["name"] == "lite"
    assert "dims fmap 64, imap 64, hidden 64" in capsys.readouterr().out
    refused = (
        ["--random-init", "1", "--arch", "lite", "--fmap-dim", "32"],
        ["--checkpoint", "x.pth", "--arch", "lite"],
    )
    for argv in refused:
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--out", str(tmp_path / "refused")])
        assert exit_info.value.code == 2
    assert not (tmp_path / "refused").exists()
