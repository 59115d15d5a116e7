"""`dvo360_rs.batch`: a batch of short rendered walks (256x128, 20 frames) with a broken item (a file that is
no video, a missing file), run on this machine and on a local Ray instance (2 CPUs): the summary, a Ray worker
killed mid-item (the task runs again and every item is recorded once), and resuming without redoing work.

Every run uses the training-free classic model with `fast` and the CPU bundle adjustment."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from dvo360_rs import batch

FRAMES = 20
SETTINGS: dict[str, Any] = {"config": "fast", "ba": "cpu", "provider": "cpu", "max_size": (256, 128)}


def _synth(dvo360_bin: Path, out: Path, scene: str, seed: int) -> None:
    command = [dvo360_bin, "synth", out, "--scene", scene, "--size", "256x128", "--frames", str(FRAMES)]
    subprocess.run([*command, "--seed", str(seed)], check=True, capture_output=True)


@pytest.fixture(scope="session")
def walks(dvo360_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three rendered walks with ground truth and `broken.mp4`, which is no video."""
    dir = tmp_path_factory.mktemp("batch") / "walks"
    for i, scene in enumerate(["room", "street", "forest"]):
        _synth(dvo360_bin, dir / scene, scene, 30 + i)
    (dir / "broken.mp4").write_bytes(b"not a video")
    return dir


@pytest.fixture
def settings(root: Path) -> dict[str, Any]:
    return {**SETTINGS, "model": root / "models" / "classic"}


def _check(summary: dict[str, Any], out: Path) -> None:
    """Every item once: the walks completed with their ATE, the broken file failed with its name."""
    by_name = {r["name"]: r for r in summary["items"]}
    assert sorted(by_name) == ["broken", "forest", "room", "street"]
    assert summary["counts"] == {"completed": 3, "partial": 0, "failed": 1, "pending": 0}
    assert "broken.mp4" in by_name["broken"]["error"]
    for name in ["forest", "room", "street"]:
        record = by_name[name]
        assert record["frames"] == FRAMES and record["status"] == "completed", record
        assert record["ate_percent"] is not None and record["ate_percent"] < 20.0, record
        assert (out / name / "item.json").is_file() and (out / name / "plot.png").is_file()
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["name"] for r in rows] == [r["name"] for r in summary["items"]]


def test_plan_and_its_errors(walks: Path, tmp_path: Path) -> None:
    items = batch.plan(walks)
    assert [i["name"] for i in items] == ["broken", "forest", "room", "street"]
    assert items[2]["input"].endswith("room/frames") and items[2]["gt"].endswith("room/groundtruth.tum")
    manifest = tmp_path / "m.jsonl"
    manifest.write_text(json.dumps({"path": "a.mp4", "speed": 2}) + "\n")
    with pytest.raises(ValueError, match=r"m\.jsonl.*line 1"):
        batch.plan(manifest)
    with pytest.raises(ValueError, match="does not exist"):
        batch.plan(tmp_path / "nowhere")


def test_a_local_batch_writes_the_summary_and_resumes(walks: Path, tmp_path: Path, settings: dict[str, Any]) -> None:
    out = tmp_path / "out"
    done: list[str] = []
    summary = batch.run(walks, out, jobs=2, on_done=lambda r: done.append(r["name"]), **settings)
    _check(summary, out)
    assert sorted(done) == ["broken", "forest", "room", "street"]
    done.clear()
    again = batch.run(walks, out, on_done=lambda r: done.append(r["name"]), **settings)
    assert done == [] and again == summary
    again = batch.run(walks, out, retry_failed=True, on_done=lambda r: done.append(r["name"]), **settings)
    assert done == ["broken"]


def test_a_ray_batch_survives_a_killed_worker_and_resumes(
    walks: Path, tmp_path: Path, settings: dict[str, Any]
) -> None:
    ray = pytest.importorskip("ray")
    out = tmp_path / "out"
    marker = tmp_path / "killed"
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        done: list[str] = []
        summary = batch.run(
            walks, out, use_ray=True, on_done=lambda r: done.append(r["name"]), _kill_once=("room", marker), **settings
        )
        assert marker.is_file(), "the worker of `room` was killed"
        _check(summary, out)
        assert sorted(done) == ["broken", "forest", "room", "street"], "each item recorded once"
        done.clear()
        again = batch.run(walks, out, use_ray=True, on_done=lambda r: done.append(r["name"]), **settings)
        assert done == [] and again == summary
    finally:
        ray.shutdown()


def test_the_module_command_runs_a_manifest_on_ray(walks: Path, tmp_path: Path, root: Path) -> None:
    pytest.importorskip("ray")
    manifest = tmp_path / "items.csv"
    manifest.write_text(
        f"path,gt,name\n{walks / 'room' / 'frames'},{walks / 'room' / 'groundtruth.tum'},r\nmissing.mp4,,\n"
    )
    out = tmp_path / "out"
    command = [sys.executable, "-m", "dvo360_rs.batch", manifest, "--out", out, "--ray", "--config", "fast"]
    command += ["--model", root / "models" / "classic", "--max-size", "256x128"]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 4, result.stderr
    assert "1 completed, 0 partial, 1 failed" in result.stdout, result.stdout
    assert "missing.mp4" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert [r["status"] for r in summary["items"]] == ["completed", "failed"]
