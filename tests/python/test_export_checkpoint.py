"""Official-layout checkpoints load as the reference loads them, export through the CLI, and bad ones fail clearly."""

import json
import subprocess
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from export.nets.checkpoint import CheckpointError, load_checkpoint, random_init
from export.nets.sphereconv import flat_stem_index
from export.reference.graph import sliding_window_edges, update_inputs
from export.to_onnx import contract


def official_checkpoint(path: Path, seed: int = 11, edit=None) -> dict[str, torch.Tensor]:
    """Save a random state dict the way the official file is laid out: DataParallel names plus ``update.lmbda``."""
    state = random_init(seed).state_dict()
    raw = OrderedDict((f"module.{k}", v.clone()) for k, v in state.items())
    raw["module.update.lmbda"] = torch.tensor([1e-4])
    if edit is not None:
        edit(raw)
    torch.save(raw, path)
    return state


def run_cli(root: Path, *args: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "export", *args]
    return subprocess.run(command, cwd=root, capture_output=True, text=True, check=False)


def test_official_checkpoint_round_trip_through_the_cli(root, tmp_path):
    ckpt = tmp_path / "360dvo.pth"
    state = official_checkpoint(ckpt)
    out = tmp_path / "models" / "official"
    result = run_cli(root, "--checkpoint", str(ckpt), "--out", str(out))
    assert result.returncode == 0, result.stderr

    meta = json.loads((out / "model.json").read_text())
    assert meta["name"] == "official" and meta["kind"] == "learned" and meta["training_free"] is False
    assert meta["source"] == {"checkpoint": str(ckpt), "sha256": contract.sha256_file(ckpt)}

    loaded = load_checkpoint(ckpt)
    for key, value in loaded.state_dict().items():
        assert torch.equal(value, state[key]), key

    rng = np.random.default_rng(0)
    image = rng.uniform(-0.5, 1.5, (1, 3, 32, 64)).astype(np.float32)
    stem = flat_stem_index(32, 64)
    encoder = ort.InferenceSession(str(out / "encoder.onnx"), providers=["CPUExecutionProvider"])
    fmap, imap = encoder.run(None, {"image": image, "stem_index": stem})
    ii, jj, kk = sliding_window_edges(3, 5, 13)
    edges = len(kk)
    dims = (("net", 384), ("inp", 384), ("corr", 882))
    feeds = {n: rng.standard_normal((edges, d), dtype=np.float32) for n, d in dims} | update_inputs(ii, jj, kk)
    update_out = ort.InferenceSession(str(out / "update.onnx"), providers=["CPUExecutionProvider"]).run(None, feeds)
    with torch.no_grad():
        ref_enc = loaded.patchify(torch.from_numpy(image), torch.from_numpy(stem))
        ref_upd = loaded.update(*(torch.from_numpy(feeds[n]) for n in contract.UPDATE_INPUTS))
    for ours, ref in zip([fmap, imap, *update_out], [*ref_enc, *ref_upd]):
        assert np.abs(ours - ref.numpy()).max() <= 1e-4 * np.abs(ref.numpy()).max()


def _drop(key):
    return lambda raw: raw.pop(f"module.{key}")


def _reshape(key, shape):
    return lambda raw: raw.__setitem__(f"module.{key}", torch.zeros(shape))


def _add(key):
    return lambda raw: raw.__setitem__(f"module.{key}", torch.zeros(1))


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (_drop("update.gru.1.gate.0.weight"), ["missing keys (1):", "update.gru.1.gate.0.weight"]),
        (
            _reshape("patchify.fnet.conv2.weight", (384, 64, 1, 1)),
            [
                "shape mismatches (1):",
                "patchify.fnet.conv2.weight: checkpoint [384, 64, 1, 1], expected [128, 64, 1, 1]",
            ],
        ),
        (_add("update.extra.weight"), ["unexpected keys (1):", "update.extra.weight"]),
    ],
)
def test_mismatching_checkpoints_are_refused_with_a_clear_message(tmp_path, edit, expected):
    ckpt = tmp_path / "bad.pth"
    official_checkpoint(ckpt, edit=edit)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(ckpt)
    message = str(err.value)
    assert message.startswith(f"{ckpt} does not match the 360DVO state dict")
    for line in expected:
        assert line in message


def test_cli_reports_a_bad_checkpoint_and_fails(root, tmp_path):
    ckpt = tmp_path / "bad.pth"
    official_checkpoint(ckpt, edit=_drop("update.d.1.bias"))
    result = run_cli(root, "--checkpoint", str(ckpt), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert f"error: {ckpt} does not match" in result.stderr and "update.d.1.bias" in result.stderr
    assert not (tmp_path / "out").exists()


def test_a_file_that_is_not_a_state_dict_is_refused(tmp_path):
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot be read as a PyTorch checkpoint"):
        load_checkpoint(garbage)
    listing = tmp_path / "list.pth"
    torch.save([torch.zeros(1)], listing)
    with pytest.raises(CheckpointError, match="holds a list, not a state dict"):
        load_checkpoint(listing)
