"""The Python bindings, `import dvo360_rs`: every function, the error paths, two threads, the typed stubs, and
agreement with the `dvo360` CLI on the same rendered sequence (`dvo360 synth --frames 64 --seed 21`, tracked
with `--config fast --ba cpu`): same frames, same poses (to 1e-9), same evaluation."""

import json
import os
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import dvo360_rs
from dvo360_rs import Odometry, evaluate, synth, track

FRAMES = 64
SEED = 21


@pytest.fixture(scope="session")
def sequence(dvo360_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bindings") / "seq"
    subprocess.run(
        [dvo360_bin, "synth", out, "--frames", str(FRAMES), "--size", "512x256", "--seed", str(SEED)],
        check=True,
        capture_output=True,
    )
    return out


@pytest.fixture(scope="session")
def rendered() -> synth.SynthSequence:
    return synth.render(frames=FRAMES, size=(512, 256), seed=SEED)


@pytest.fixture(scope="session")
def cli_trajectory(dvo360_bin: Path, sequence: Path) -> Path:
    out = sequence.parent / "cli.tum"
    subprocess.run(
        [
            dvo360_bin,
            "track",
            sequence / "frames",
            "--config",
            "fast",
            "--ba",
            "cpu",
            "--quiet",
            "--out",
            out,
            "--stats",
            sequence.parent / "cli-stats.json",
        ],
        check=True,
        capture_output=True,
    )
    return out


@pytest.fixture(scope="session")
def result(sequence: Path) -> dvo360_rs.TrackResult:
    return track(sequence / "frames", config="fast", ba="cpu")


def read_tum(path: Path) -> np.ndarray:
    return np.loadtxt(path, comments="#").reshape(-1, 8)


def test_stubs_match_the_module() -> None:
    out = subprocess.run([sys.executable, "-m", "mypy.stubtest", "dvo360_rs"], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stdout + out.stderr
    package = Path(dvo360_rs.__file__).parent
    assert (package / "py.typed").is_file()
    assert {"track", "Odometry", "TrackResult", "evaluate", "synth"} <= set(dvo360_rs.__all__)
    assert dvo360_rs.__version__.count(".") == 2


def test_render_matches_dvo360_synth(rendered: synth.SynthSequence, sequence: Path) -> None:
    from PIL import Image

    assert len(rendered) == FRAMES
    assert rendered.frames.shape == (FRAMES, 256, 512, 3) and rendered.frames.dtype == np.uint8
    assert rendered.inverse_range.shape == (FRAMES, 256, 512) and rendered.inverse_range.dtype == np.float32
    assert rendered.poses.shape == (FRAMES, 7) and rendered.gains.shape == (FRAMES,)
    for index in (0, FRAMES - 1):
        png = np.asarray(Image.open(sequence / "frames" / f"{index:06d}.png").convert("RGB"))
        assert np.array_equal(png, rendered.frames[index])
        npy = np.load(sequence / "inverse_range" / f"{index:06d}.npy")
        assert np.array_equal(npy, rendered.inverse_range[index])
    gt = read_tum(sequence / "groundtruth.tum")
    np.testing.assert_allclose(gt[:, 0], rendered.timestamps, rtol=0, atol=1e-9)
    np.testing.assert_allclose(gt[:, 1:], rendered.poses, rtol=0, atol=1e-9)


def test_track_agrees_with_dvo360_track(result: dvo360_rs.TrackResult, cli_trajectory: Path) -> None:
    cli = read_tum(cli_trajectory)
    assert len(result) == FRAMES and result.poses.shape == (FRAMES, 7) and result.timestamps.shape == (FRAMES,)
    np.testing.assert_allclose(result.timestamps, cli[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.poses, cli[:, 1:], rtol=0, atol=1e-9)
    assert result.points.ndim == 2 and result.points.shape[1] == 3 and len(result.points) > 0
    assert result.colors.shape == result.points.shape and result.colors.dtype == np.uint8
    stats = result.stats
    assert stats["frames"] == FRAMES and stats["ba"] == "cpu" and stats["initialized"]
    assert stats["config"]["patches_per_frame"] == "48" and stats["model"].endswith("das128")
    modules = {"read", "encoder", "patchify", "correlation", "update", "ba", "bookkeeping", "loops"}
    assert set(stats["timing_ms"]) == modules and set(stats["timing_ms_per_frame"]) == modules
    # One schema: the keys of `dvo360 track --stats`, at every level.
    cli_stats = json.loads((cli_trajectory.parent / "cli-stats.json").read_text())
    assert set(stats) == set(cli_stats) and stats["evaluation"] is None and stats["evaluation_error"] is None
    for key in ("config", "timing_ms", "timing_ms_per_frame", "loops"):
        assert set(stats[key]) == set(cli_stats[key]), key
    # Remembered features go where the command line puts them by default: a file in the temporary folder.
    assert stats["loops"]["store"] == cli_stats["loops"]["store"]
    assert stats["loops"]["store"].startswith("a file in ")
    assert stats["config"] == cli_stats["config"] and stats["ba"] == cli_stats["ba"] == "cpu"
    # das128 has 8-bit graphs: `encoder_precision = auto` runs its encoder on the CPU, `update_precision = f32`
    # (the default) the float32 update.
    assert stats["config"]["encoder_precision"] == "auto" and stats["config"]["update_precision"] == "f32"
    assert stats["graphs"] == cli_stats["graphs"] == {"encoder": "int8", "update": "f32"}


def test_the_default_configuration_is_the_preset_named_default(rendered: synth.SynthSequence) -> None:
    with Odometry(ba="cpu") as odometry:
        for frame, t in zip(rendered.frames[:3], rendered.timestamps[:3]):
            odometry.push(frame, t)
        stats = odometry.finish().stats
    assert stats["config"]["patches_per_frame"] == "96" and stats["config"]["patch_lifetime"] == "13"
    # Pushed frames: no input and no reading time.
    assert "input" not in stats and "read" not in stats["timing_ms"] and stats["frames"] == 3


def test_the_cpu_fall_back_warns_as_the_cli_prints_it(dvo360_bin: Path, sequence: Path, tmp_path: Path) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        Odometry(config="fast").close()
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    if not messages:
        pytest.skip("a hardware GPU adapter exists here: no fall-back to warn about")
    assert len(messages) == 1 and messages[0].startswith("bundle adjustment on the CPU (no hardware GPU adapter: ")
    cli = subprocess.run(
        [dvo360_bin, "track", sequence / "frames", "--config", "fast", "--quiet", "--out", tmp_path / "t.tum"],
        check=True,
        capture_output=True,
        text=True,
    )
    assert f"dvo360: {messages[0]}" in cli.stderr.splitlines()


def test_save_tum_writes_what_the_cli_writes(
    result: dvo360_rs.TrackResult, cli_trajectory: Path, tmp_path: Path
) -> None:
    result.save_tum(tmp_path / "py.tum")
    assert (tmp_path / "py.tum").read_text() == cli_trajectory.read_text()
    with pytest.raises(OSError, match="cannot write"):
        result.save_tum(tmp_path / "missing" / "x.tum")


def test_odometry_streams_the_same_poses(rendered: synth.SynthSequence, result: dvo360_rs.TrackResult) -> None:
    with Odometry(config="fast", ba="cpu") as odometry:
        keyframes = [odometry.push(frame, t) for frame, t in zip(rendered.frames, rendered.timestamps)]
        assert odometry.frames == FRAMES and any(keyframes)
        timestamps, poses = odometry.trajectory()
        assert poses.shape == (FRAMES, 7) and np.array_equal(timestamps, result.timestamps)
        assert odometry.points().shape[1] == 3
        finished = odometry.finish()
        assert odometry.closed
    np.testing.assert_allclose(finished.poses, result.poses, rtol=0, atol=1e-9)
    with pytest.raises(RuntimeError, match="closed"):
        odometry.push(rendered.frames[0], 100.0)


def test_evaluate_agrees_with_dvo360_eval(
    dvo360_bin: Path,
    sequence: Path,
    cli_trajectory: Path,
    rendered: synth.SynthSequence,
    result: dvo360_rs.TrackResult,
) -> None:
    gt = sequence / "groundtruth.tum"
    for align, delta in (("sim3", 1), ("se3", 5), ("none", 2)):
        cli = subprocess.run(
            [dvo360_bin, "eval", gt, cli_trajectory, "--align", align, "--delta", str(delta), "--json", "-"],
            check=True,
            capture_output=True,
            text=True,
        )
        assert evaluate(gt, cli_trajectory, align=align, delta=delta) == json.loads(cli.stdout)
    from_arrays = evaluate((rendered.timestamps, rendered.poses), result)
    from_files = evaluate(str(gt), cli_trajectory)
    assert from_arrays["matched"] == FRAMES
    assert from_arrays["ate"]["rmse"] == pytest.approx(from_files["ate"]["rmse"], abs=1e-9)
    # The same poses timed at another rate pair only in part, with the warning `dvo360 eval` prints.
    with pytest.warns(RuntimeWarning, match=r"only \d+ of the \d+ estimated poses .* --fps"):
        part = evaluate((rendered.timestamps, rendered.poses), (rendered.timestamps / 4, result.poses))
    assert part["matched"] < FRAMES / 2


def test_two_odometries_in_two_threads(rendered: synth.SynthSequence) -> None:
    frames, stamps = rendered.frames[:24], rendered.timestamps[:24]

    def run() -> np.ndarray:
        with Odometry(config="fast", ba="cpu", threads=1) as odometry:
            for frame, t in zip(frames, stamps):
                odometry.push(frame, t)
            return odometry.finish().poses

    alone = run()
    results: dict[int, np.ndarray] = {}
    threads = [threading.Thread(target=lambda i=i: results.__setitem__(i, run())) for i in range(2)]
    for thread in threads:
        thread.start()
    # The GIL is released while tracking: this thread keeps running meanwhile.
    ticks = 0
    while any(thread.is_alive() for thread in threads):
        ticks += 1
        time.sleep(0.001)
    for thread in threads:
        thread.join()
    assert ticks > 50
    for poses in results.values():
        np.testing.assert_allclose(poses, alone, rtol=0, atol=1e-9)


def test_configuration_files_and_overrides(rendered: synth.SynthSequence, tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text('preset = "fast"\npatches_per_frame = 32\n')
    with Odometry(config=config, overrides={"patch_lifetime": 9, "seed": 3}, ba="cpu") as odometry:
        for frame, t in zip(rendered.frames[:4], rendered.timestamps[:4]):
            odometry.push(frame, t)
        stats = odometry.finish().stats
    assert stats["config"]["patches_per_frame"] == "32" and stats["config"]["patch_lifetime"] == "9"
    assert stats["config"]["seed"] == "3" and stats["frames"] == 4


def test_wrong_arguments_raise(sequence: Path, tmp_path: Path) -> None:
    frames = sequence / "frames"
    with pytest.raises(FileNotFoundError, match="/nonexistent/video.mp4"):
        track("/nonexistent/video.mp4")
    with pytest.raises(FileNotFoundError, match="model.json"):
        track(frames, model="/nonexistent/model")
    with pytest.raises(ValueError, match="slow"):
        track(frames, config="slow")
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        track(frames, config="missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('patch_lifetime = "long"\n')
    with pytest.raises(ValueError, match="patch_lifetime"):
        Odometry(config=bad)
    bad.write_text("patch_lifetime = \n")
    with pytest.raises(ValueError, match="TOML"):
        Odometry(config=bad)
    with pytest.raises(ValueError, match="colour"):
        Odometry(overrides={"colour": "red"})
    with pytest.raises(ValueError, match="overrides"):
        Odometry(overrides={"seed": [1]})
    with pytest.raises(ValueError, match="ba"):
        Odometry(ba="tpu")
    with pytest.raises(ValueError, match="cuda"):
        Odometry(provider="tpu")
    with pytest.raises(ValueError, match="size"):
        track(frames, size="big")
    with pytest.raises(ValueError, match="2:1"):
        track(frames, size=(512, 512))
    with pytest.raises(OverflowError):
        track(frames, threads=-1)
    with pytest.raises(TypeError):
        Odometry(None)  # type: ignore[misc]


def test_pushed_images_are_validated(rendered: synth.SynthSequence) -> None:
    frame = rendered.frames[0]
    with Odometry(ba="cpu") as odometry:
        with pytest.raises(TypeError, match="numpy.ndarray"):
            odometry.push(frame.tolist(), 0.0)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="dtype float32, expected uint8"):
            odometry.push(frame.astype(np.float32), 0.0)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match=r"shape \(256, 512, 4\), expected \(H, W, 3\)"):
            odometry.push(np.zeros((256, 512, 4), np.uint8), 0.0)
        with pytest.raises(ValueError, match=r"shape \(256, 512\)"):
            odometry.push(frame[:, :, 0], 0.0)
        with pytest.raises(ValueError, match="C-contiguous"):
            odometry.push(frame[:, ::-1], 0.0)
        with pytest.raises(ValueError, match="multiple"):
            odometry.push(np.zeros((250, 500, 3), np.uint8), 0.0)
        assert odometry.push(frame, 0.0)
        with pytest.raises(ValueError, match="timestamp"):
            odometry.push(rendered.frames[1], 0.0)
        with pytest.raises(ValueError, match="first frame"):
            odometry.push(np.zeros((128, 256, 3), np.uint8), 1.0)
        assert odometry.frames == 1
    with pytest.raises(RuntimeError, match="closed"):
        odometry.trajectory()


def test_evaluate_and_render_errors(rendered: synth.SynthSequence, tmp_path: Path) -> None:
    pair = (rendered.timestamps, rendered.poses)
    with pytest.raises(ValueError, match="align"):
        evaluate(pair, pair, align="sim2")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="delta"):
        evaluate(pair, pair, delta=0)
    with pytest.raises(ValueError, match=r"shape \(64, 6\), expected \(N, 7\)"):
        evaluate(pair, (rendered.timestamps, rendered.poses[:, :6].copy()))
    with pytest.raises(ValueError, match="timestamps but"):
        evaluate(pair, (rendered.timestamps[:3], rendered.poses))
    with pytest.raises(FileNotFoundError, match="missing.tum"):
        evaluate(tmp_path / "missing.tum", pair)
    (tmp_path / "bad.tum").write_text("0 1 2 3\n")
    with pytest.raises(ValueError, match="bad.tum:1"):
        evaluate(tmp_path / "bad.tum", pair)
    with pytest.raises(TypeError, match="expected a path"):
        evaluate(3, pair)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reference poses"):
        evaluate(pair, (rendered.timestamps + 100.0, rendered.poses))
    with pytest.raises(ValueError, match="scene"):
        synth.render(frames=1, scene="moon")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="motion"):
        synth.render(frames=1, motion="wild")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="image size"):
        synth.render(frames=1, size=(500, 250))
    with pytest.raises(ValueError, match="frames"):
        synth.render(frames=0)


def test_default_model_and_library_are_found_from_anywhere(tmp_path: Path) -> None:
    # A plain `python` outside the repository, without ORT_DYLIB_PATH, finds both through the module's location,
    # and a shipped model named by itself.
    env = {k: v for k, v in os.environ.items() if k not in ("ORT_DYLIB_PATH", "DVO360_MODELS")}
    code = (
        "import dvo360_rs, numpy as np\n"
        "s = dvo360_rs.synth.render(frames=2, size=(128, 64))\n"
        "with dvo360_rs.Odometry(ba='cpu') as o:\n"
        "    [o.push(f, t) for f, t in zip(s.frames, s.timestamps)]\n"
        "    print(o.trajectory()[1].shape)\n"
        "with dvo360_rs.Odometry(model='lite64', ba='cpu') as o:\n"
        "    [o.push(f, t) for f, t in zip(s.frames, s.timestamps)]\n"
        "    print(o.finish().stats['model'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "(2, 7)" in out.stdout
    # Another shipped model by its name alone.
    assert out.stdout.strip().splitlines()[-1].endswith("models/lite64"), out.stdout


def test_the_broader_world_and_the_camera_effects_render() -> None:
    clean = synth.render(frames=3, scene="driving", motion="car", size=(128, 64), seed=4, fps=10.0)
    assert clean.frames.shape == (3, 64, 128, 3)
    # A car at 5-15 m/s sampled at 10 frames/s moves 0.5-1.5 m a frame.
    step = np.linalg.norm(np.diff(clean.poses[:, :3], axis=0), axis=1)
    assert np.all((step > 0.4) & (step < 1.6)), step
    effects = synth.render(
        frames=3, scene="driving", motion="car", size=(128, 64), seed=4, fps=10.0, camera_effects=True
    )
    assert np.array_equal(effects.poses, clean.poses)
    assert not np.array_equal(effects.frames, clean.frames)
    assert not np.all(effects.gains == 1.0)  # auto-exposure swings
    # The holder at the nadir: the bottom row is at its range (0.4 m) in every frame.
    assert np.allclose(effects.inverse_range[:, -1, :], 2.5)
    still = synth.render(frames=20, scene="hall", motion="stopgo", size=(64, 32), seed=1, static_start=0.5)
    assert np.ptp(still.poses[:15, :3], axis=0).max() < 1e-9
    for scene in ("corridor", "hall", "field", "random"):
        assert synth.render(frames=1, scene=scene, size=(64, 32)).frames.std() > 5.0, scene
    with pytest.raises(ValueError, match="jpeg"):
        synth.render(frames=1, jpeg=0)
    with pytest.raises(ValueError, match="vignetting"):
        synth.render(frames=1, vignetting=2.0)
    with pytest.raises(ValueError, match="static_start"):
        synth.render(frames=1, static_start=-1.0)


def test_track_caps_the_working_size_like_the_cli(tmp_path: Path) -> None:
    from PIL import Image

    seq = synth.render(frames=3, size=(128, 64), seed=2)
    for i, frame in enumerate(seq.frames):
        Image.fromarray(frame).save(tmp_path / f"{i:06d}.png")
    classic = Path(__file__).resolve().parents[2] / "models" / "classic"
    whole = dvo360_rs.track(tmp_path, model=classic, config="fast", ba="cpu", max_size=None)
    assert len(whole) == 3
    # A cap below 16 pixels leaves nothing after the crop to multiples of 16: the cap is applied.
    with pytest.raises(ValueError, match="16"):
        dvo360_rs.track(tmp_path, model=classic, config="fast", ba="cpu", max_size=(8, 4))
    assert len(dvo360_rs.track(tmp_path, model=classic, config="fast", ba="cpu", size=(64, 32))) == 3


def test_the_loop_store_is_chosen_as_on_the_command_line(sequence: Path, tmp_path: Path) -> None:
    classic = Path(__file__).resolve().parents[2] / "models" / "classic"
    frames = sequence / "frames"
    # A short window, so that keyframes leave it (and are remembered) within the 64 frames.
    options = {"model": classic, "config": "fast", "ba": "cpu", "overrides": {"removal_window": 10}}
    here = dvo360_rs.track(frames, **options, loop_store="memory")
    loops = here.stats["loops"]
    assert loops["store"] == "memory" and loops["stored_bytes"] == 0 and loops["remembered_keyframes"] > 0
    folder = tmp_path / "store"
    folder.mkdir()
    filed = dvo360_rs.track(frames, **options, loop_store=folder)
    loops = filed.stats["loops"]
    assert loops["store"] == f"a file in {folder}" and loops["stored_bytes"] > 0 and loops["store_failures"] == 0
    # The file has no name in the folder, and the run is the same as with the features in memory.
    assert list(folder.iterdir()) == []
    np.testing.assert_array_equal(filed.poses, here.poses)
    with pytest.raises(OSError, match="loop_store .*missing"):
        dvo360_rs.Odometry(model=classic, ba="cpu", loop_store=tmp_path / "missing")
