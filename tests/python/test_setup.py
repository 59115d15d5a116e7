"""The set-up gives a working Python environment and hands onnxruntime's library to the Rust side."""

import ctypes
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper


def test_onnxruntime_is_the_pinned_release():
    assert ort.__version__.startswith("1.31."), ort.__version__


def test_venv_link_points_into_the_installed_wheel(root: Path):
    link = root / ".venv" / "ort" / "libonnxruntime.so"
    target = link.resolve()
    assert target.is_file()
    assert Path(ort.__file__).parent in target.parents
    assert target.name.startswith("libonnxruntime.so.")


def test_linked_library_reports_the_wheel_version(root: Path):
    lib = ctypes.CDLL(str(root / ".venv" / "ort" / "libonnxruntime.so"))
    lib.OrtGetApiBase.restype = ctypes.POINTER(ctypes.c_void_p * 2)
    base = lib.OrtGetApiBase().contents
    get_version = ctypes.CFUNCTYPE(ctypes.c_char_p)(base[1])
    assert get_version().decode() == ort.__version__


def test_onnxruntime_runs_a_model_on_the_cpu():
    # y = x @ w, built in memory, so the CPU execution provider is exercised end to end.
    w = np.arange(6, dtype=np.float32).reshape(3, 2)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["x", "w"], ["y"])],
        "matmul",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 3])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, 2])],
        [helper.make_tensor("w", TensorProto.FLOAT, [3, 2], w.ravel())],
    )
    # onnx 1.23 writes IR version 14 by default; onnxruntime 1.31 reads up to 13.
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], ir_version=10)
    onnx.checker.check_model(model)
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    x = np.array([[1.0, 2.0, 3.0]], dtype=np.float32)
    (y,) = session.run(None, {"x": x})
    np.testing.assert_allclose(y, x @ w)


def test_cli_finds_onnxruntime_without_any_environment(dvo360_bin: Path, tmp_path: Path):
    env = {k: v for k, v in os.environ.items() if k != "ORT_DYLIB_PATH"}
    out = subprocess.run(
        [str(dvo360_bin), "info", "--json"], cwd=tmp_path, env=env, capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stdout + out.stderr
    report = json.loads(out.stdout)
    assert report["onnxruntime"]["loaded"] is True
    assert report["onnxruntime"]["found_by"] == ".venv/ort/libonnxruntime.so"
    assert (
        Path(report["onnxruntime"]["path"]).name
        == Path((dvo360_bin.parents[2] / ".venv/ort/libonnxruntime.so").resolve()).name
    )


def test_torch_and_evo_import():
    import evo  # noqa: F401
    import torch

    assert torch.tensor([1.0, 2.0]).sum().item() == 3.0
