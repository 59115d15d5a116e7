"""Training code: the differentiable ODBA (against the Rust backend's fixture, central differences, convergence,
gradients), the correlation (against the numpy version the runtime fixtures come from), clips, and a few
seeded training steps whose loss must fall.

Tolerances: float64 throughout except the training steps. Jacobians vs central differences (h = 1e-6): 1e-6
relative per row. Fixture reproduction: 1e-12 relative (same code, same inputs). Correlation vs numpy (float32,
different summation order): 1e-4 absolute on values of order 10.
"""

import contextlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from export.fixtures import ba_parity
from export.nets.checkpoint import VONet
from export.reference import correlation as np_corr
from export.train import ba, corr, geometry, loop
from export.train.data import make_clip
from export.train.geometry import Intrinsics
from export.train.model import GraphSettings, unroll


def _numbers(text: str) -> list[float]:
    out = []
    for line in text.splitlines():
        if line.startswith("#"):
            continue
        for field in line.split()[1:] if line.split() and line.split()[0].isalpha() else line.split():
            with contextlib.suppress(ValueError):
                out.append(float(field))
    return out


@pytest.mark.parametrize("mode", sorted(ba_parity.MODES))
def test_bundle_adjustment_reproduces_the_committed_rust_parity_fixture(mode):
    committed = (ba_parity.FIXTURE_DIR / f"{mode}.txt").read_text()
    fresh = ba_parity.render(ba_parity.problem(), mode)
    a, b = np.array(_numbers(committed)), np.array(_numbers(fresh))
    assert a.shape == b.shape
    # float64 throughout, but the summation order of torch's kernels differs between CPUs: values drift by up
    # to 5.5e-12 relative (measured on a second 2-core box); the Rust side is held to 1e-9 of the same fixture,
    # and a change to the solver moves values by far more than either.
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12)


def _random_edges(rng, count, k):
    rot = torch.tensor(ba_parity.quaternion_to_matrix(rng.normal(size=(2, 4)) * [0.2, 0.2, 0.2, 1]))
    rot = rot / torch.linalg.det(rot)[:, None, None] ** (1 / 3)
    tra = torch.tensor(rng.normal(scale=0.3, size=(2, 3)))
    centres = torch.tensor(np.stack([rng.uniform(0, 2 * k.cx, count), rng.uniform(3, 2 * k.cy - 3, count)], -1))
    d = torch.tensor(rng.uniform(0.2, 1.5, count))
    return rot, tra, centres, d


def test_edge_jacobians_match_central_differences():
    rng = np.random.default_rng(3)
    k = Intrinsics.equirect(40, 80)
    count = 50
    rot, tra, centres, d = _random_edges(rng, count, k)
    ii = torch.zeros(count, dtype=torch.long)
    jj = torch.ones(count, dtype=torch.long)
    kk = torch.arange(count)
    target = torch.zeros(count, 2, dtype=torch.float64)
    settings = ba.BaSettings()
    _, _, j_i, j_j, j_d = ba.linearize(rot, tra, centres, d, ii, jj, kk, target, k, settings)

    def pixels(r, t, dd):
        residual, *_ = ba.linearize(r, t, centres, dd, ii, jj, kk, target, k, settings)
        return -residual  # target is 0, so this is pi(X_j), longitude wrapped

    h = 1e-6
    for frame, jac in ((0, j_i), (1, j_j)):
        numeric = torch.zeros_like(jac)
        for c in range(6):
            xi = torch.zeros(2, 6, dtype=torch.float64)
            xi[frame, c] = h
            diff = pixels(*geometry.retract(rot, tra, xi), d) - pixels(*geometry.retract(rot, tra, -xi), d)
            diff[:, 0] = geometry.wrap_dx(diff[:, 0], k.width)
            numeric[:, :, c] = diff / (2 * h)
        err = (numeric - jac).norm(dim=-1)  # per row (E, 2)
        assert bool((err <= 1e-6 * jac.norm(dim=-1)).all()), (frame, float((err / jac.norm(dim=-1)).max()))
    step = h * d
    numeric = pixels(rot, tra, d + step) - pixels(rot, tra, d - step)
    numeric[:, 0] = geometry.wrap_dx(numeric[:, 0], k.width)
    numeric = numeric / (2 * step[:, None])
    assert float((numeric - j_d).norm(dim=-1).max()) <= 1e-6 * float(j_d.norm(dim=-1).max())


def test_exponential_matches_the_closed_form_and_is_smooth_at_zero():
    xi = torch.tensor([[0.1, -0.2, 0.3, 0.4, -0.1, 0.2], [1e-9, 0, 0, 1e-7, 0, 0]], dtype=torch.float64)
    r, t = geometry.se3_exp(xi)
    omega = xi[0, 3:]
    theta = float(omega.norm())
    w = geometry.hat(omega)
    expected = (
        torch.eye(3, dtype=torch.float64) + math.sin(theta) / theta * w + (1 - math.cos(theta)) / theta**2 * w @ w
    )
    torch.testing.assert_close(r[0], expected, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(r[0] @ r[0].T, torch.eye(3, dtype=torch.float64), rtol=0, atol=1e-12)
    torch.testing.assert_close(t[1], xi[1, :3], rtol=0, atol=1e-12)
    zero = torch.zeros(6, dtype=torch.float64, requires_grad=True)
    r0, t0 = geometry.se3_exp(zero)
    (r0.sum() + t0.sum()).backward()
    assert bool(torch.isfinite(zero.grad).all())


def test_bundle_adjustment_recovers_poses_up_to_scale_from_exact_targets():
    p = ba_parity.problem()
    k = p["intrinsics"]
    rng = np.random.default_rng(1)
    edges = torch.tensor(p["edges"])
    true_rot = torch.tensor(ba_parity.quaternion_to_matrix(p["quats"]))
    true_tra = torch.tensor(p["trans"]) * 0
    true_tra[:, 0] = torch.arange(6) * 0.15
    true_d = torch.tensor(rng.uniform(0.3, 1.2, len(p["centres"])))
    centres = torch.tensor(p["centres"])
    target = geometry.reproject(
        true_rot, true_tra, centres[edges[:, 2]][:, None], true_d[edges[:, 2]][:, None], edges[:, 0], edges[:, 1], k
    )[:, 0]
    weight = torch.ones_like(target)
    tra = true_tra + torch.cat([torch.zeros(1, 3), torch.tensor(rng.normal(scale=0.02, size=(5, 3)))])
    settings = ba.BaSettings(iterations=15)
    rot, tra, d = ba.bundle_adjust(
        true_rot, tra, centres, true_d.clone(), edges[:, 0], edges[:, 1], edges[:, 2], target, weight, 1, 6, k, settings
    )
    # Monocular: the solution is exact up to the free scale (pose 0 fixes only the frame).
    scale = float((tra * true_tra).sum() / (true_tra * true_tra).sum())
    assert 0.5 < scale < 2
    assert float((tra - scale * true_tra).norm(dim=-1).max()) < 1e-6
    assert float(((d * scale - true_d) / true_d).abs().max()) < 1e-5
    torch.testing.assert_close(rot, true_rot, rtol=0, atol=1e-6)


def test_bundle_adjustment_gradients_reach_targets_and_weights():
    p = ba_parity.problem()
    sub = p["edges"][:40]
    k = p["intrinsics"]
    edges = torch.tensor(sub)
    rot = torch.tensor(ba_parity.quaternion_to_matrix(p["quats"]))
    tra = torch.tensor(p["trans"])
    centres = torch.tensor(p["centres"])
    d = torch.tensor(p["inverse_range"])
    target = torch.tensor(p["target"][:40], requires_grad=True)
    weight = torch.tensor(p["weight"][:40] + 0.1, requires_grad=True)
    settings = ba.BaSettings(iterations=1)

    def f(target, weight):
        _, t, dd = ba.bundle_adjust(
            rot, tra, centres, d, edges[:, 0], edges[:, 1], edges[:, 2], target, weight, 1, 6, k, settings
        )
        return t[1:].sum() + dd.sum()

    assert torch.autograd.gradcheck(f, (target, weight), eps=1e-6, atol=1e-5, fast_mode=True)


def _corr_inputs(seed=0, t=3, c=16, h=12, w=20, e=25):
    rng = np.random.default_rng(seed)
    fmaps = rng.standard_normal((t, c, h, w)).astype(np.float32)
    gmap = rng.standard_normal((10, c, 3, 3)).astype(np.float32)
    kk, jj = rng.integers(0, 10, e), rng.integers(0, t, e)
    coords = np.empty((e, 2, 3, 3), dtype=np.float32)
    coords[:, 0] = rng.uniform(-3, w + 3, (e, 3, 3))
    coords[:, 1] = rng.uniform(-2, h + 2, (e, 3, 3))
    return gmap, fmaps, coords, kk, jj


def test_correlation_matches_the_numpy_version_without_wrap():
    gmap, fmaps, coords, kk, jj = _corr_inputs()
    expected = np_corr.correlation(gmap, fmaps, coords, kk, jj)
    found = corr.correlation(*(torch.from_numpy(v) for v in (gmap, fmaps, coords, kk, jj)), wrap=False)
    np.testing.assert_allclose(found.numpy(), expected, rtol=0, atol=1e-4)


def test_seam_aware_correlation_equals_correlation_on_horizontally_tiled_maps():
    gmap, fmaps, coords, kk, jj = _corr_inputs(seed=1)
    w = fmaps.shape[-1]
    # Level 1 pools 4x4 cells, so tiling is exact at both levels when w is a multiple of 4.
    tiled = np.concatenate([fmaps, fmaps, fmaps], axis=-1)
    shifted = coords.copy()
    shifted[:, 0] += w
    expected = np_corr.correlation(gmap, tiled, shifted, kk, jj)
    found = corr.correlation(*(torch.from_numpy(v) for v in (gmap, fmaps, coords, kk, jj)), wrap=True)
    np.testing.assert_allclose(found.numpy(), expected, rtol=0, atol=1e-4)


def test_correlation_gradients_match_finite_differences():
    gmap, fmaps, coords, kk, jj = _corr_inputs(seed=2, t=2, c=3, h=8, w=12, e=6)
    g = torch.tensor(gmap, dtype=torch.float64, requires_grad=True)
    f = torch.tensor(fmaps, dtype=torch.float64, requires_grad=True)
    c = torch.tensor(coords, dtype=torch.float64)
    fn = lambda a, b: corr.correlation(a, b, c, torch.tensor(kk), torch.tensor(jj), wrap=True)
    assert torch.autograd.gradcheck(fn, (g, f), eps=1e-6, atol=1e-6, fast_mode=True)


# The tiny model and clips of the training-loop tests (with --steps, --frames, ... of each test).
TINY = "--dim 32 --patches 8 --size 128x64 --log-every 1"


def _tiny_clip(frames=5):
    import dvo360_rs.synth

    seq = dvo360_rs.synth.render(frames=2 * frames, scene="room", motion="easy", size=(128, 64), seed=900_001)
    idx = np.arange(0, 2 * frames, 2)
    return make_clip(seq.frames[idx], seq.inverse_range[idx], seq.poses[idx], "tiny")


def test_clip_poses_are_relative_to_the_first_frame_and_scaled():
    clip = _tiny_clip()
    torch.testing.assert_close(clip.rotation[0], torch.eye(3), rtol=0, atol=1e-6)
    torch.testing.assert_close(clip.translation[0], torch.zeros(3), rtol=0, atol=1e-6)
    hit = clip.inverse_range[clip.inverse_range > 0]
    assert abs(float(torch.quantile(hit, 0.98)) - 1 / 0.7) < 0.05
    assert clip.images.shape == (5, 3, 64, 128)
    assert float(clip.images.min()) >= -0.5 and float(clip.images.max()) <= 1.5


def test_a_few_training_steps_lower_the_loss():
    torch.manual_seed(0)
    clip = _tiny_clip()
    model = VONet(32)
    settings = GraphSettings(patches=8, init_frames=4, steps=3)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(12):
        generator = torch.Generator().manual_seed(7)  # the same patches every step: only the weights change
        loss, logs = unroll(model, clip, settings, generator, structure_only=False)
        assert len(logs) == 3 and all(math.isfinite(s.flow) for s in logs)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss))
    assert np.mean(losses[-3:]) < 0.8 * np.mean(losses[:3]), losses


def test_training_checkpoints_and_resumes(tmp_path, monkeypatch):
    from export.train import data

    clip = _tiny_clip(frames=4)

    class FixedClips:
        def __init__(self, **_):
            pass

        def next(self):
            return clip

    monkeypatch.setattr(loop, "ClipSource", FixedClips)
    argv = [
        "--out",
        str(tmp_path),
    ] + f"{TINY} --steps 4 --frames 4 --init-frames 3 --update-steps 3 --structure-only 1".split()
    state = loop.train(loop.build_parser().parse_args(argv + ["--stop-at", "2"]))
    assert state["step"] == 2
    # A process stopped after logging step 3 but before its checkpoint: the resumed run logs step 3 once.
    with (tmp_path / loop.LOG).open("a") as log:
        log.write(json.dumps({"step": 3, "loss": 1.0}) + "\n")
    state = loop.train(loop.build_parser().parse_args(argv))
    assert state["step"] == 4
    lines = (tmp_path / loop.LOG).read_text().splitlines()
    assert [json.loads(line)["step"] for line in lines] == [1, 2, 3, 4]
    with pytest.raises(SystemExit, match="other settings"):
        loop.train(loop.build_parser().parse_args([a if a != "32" else "64" for a in argv]))
    assert data.TRAIN_SEED_BASE >= 1000  # validation seeds stay below it


def test_a_run_exports_as_a_model_folder_with_its_card(tmp_path, monkeypatch):
    from export.train import export

    clip = _tiny_clip(frames=4)
    monkeypatch.setattr(loop, "ClipSource", lambda **_: type("C", (), {"next": lambda self: clip})())
    run = tmp_path / "run"
    argv = [
        "--out",
        str(run),
    ] + f"{TINY} --steps 2 --frames 4 --init-frames 3 --update-steps 3 --structure-only 0".split()
    loop.train(loop.build_parser().parse_args(argv))
    out = tmp_path / "model"
    assert export.main([str(run), str(out)]) == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["dims"] == {"fmap": 128, "imap": 32, "hidden": 32, "corr": 882}
    assert meta["source"]["trained"] is True and meta["source"]["step"] == 2
    card = (out / "README.md").read_text()
    assert "steps done | 2 of 2" in card and export.VALIDATION_MARK in card
    assert f"python -m export.train.reproduce {run} ROOT" in card
    assert "scenes room, street, forest" in card and "--world" not in card
    with pytest.raises(SystemExit, match="no checkpoint"):
        export.main([str(tmp_path / "missing"), str(out)])


def test_a_broad_world_run_card_names_its_world_and_how_to_train_on_it():
    from export.train import data, export

    settings = {
        "steps": 4,
        "size": [512, 256],
        "frames": 7,
        "seed": 3,
        "lr": 1e-4,
        "world": "broad",
        "fast_share": 0.25,
    }
    text = export._data_text(settings)
    assert "the broad world" in text and all(scene in text for scene in data.BROAD_SCENES)
    assert "with probability 0.25 hard, car, spin" in text
    assert export._arguments(settings).endswith("--world broad --fast-share 0.25")
    classic = export._arguments(settings | {"world": "classic"})
    assert "--world" not in classic and "--fast-share" not in classic


def test_validation_summary_counts_failed_runs_as_unsuccessful() -> None:
    from export.train.validate import summary

    good = {"frames": 200, "posed": 200, "path": 10.0, "ate": 0.1, "rpe_r": 0.5}
    bad_ate = {"frames": 200, "posed": 200, "path": 10.0, "ate": 2.0, "rpe_r": 1.5}
    failed = {"frames": 200, "posed": 0, "path": 10.0, "ok": False, "error": ["cannot align"]}
    rows = summary({("m", "fast"): [good, bad_ate, failed], ("m", "default"): [failed]}, success_ate=10.0)
    assert rows[2] == "| m | fast | 10.50 (2 of 3 evaluated) | 1.000 | 1/3 |"
    assert rows[3] == "| m | default | — (none evaluated) | — | 0/1 |"
    assert summary({("m", "fast"): [good]}, 10.0)[2] == "| m | fast | 1.00 | 0.500 | 1/1 |"


def test_matching_offsets_follow_their_classes():
    from export.train.matching import MatchSettings, draw_offsets

    settings = MatchSettings()
    offsets, far = draw_offsets(20_000, settings, torch.Generator().manual_seed(3))
    again, _ = draw_offsets(20_000, settings, torch.Generator().manual_seed(3))
    assert torch.equal(offsets, again)  # seeded
    assert abs(float(far.float().mean()) - settings.far_share) < 0.01
    radius = offsets.norm(dim=-1)
    # Far offsets lie beyond both correlation windows (level 1 reaches 4 * 3 px), the others are mostly small.
    assert float(radius[far].min()) >= settings.far and float(radius[far].max()) <= 2 * settings.far
    assert settings.far > corr.LEVEL1_POOL * corr.RADIUS
    assert float(radius[~far].median()) < 2 * settings.medium


def test_a_few_matching_steps_lower_the_loss_and_learn_confidence():
    from export.train.matching import MatchSettings, match_step

    torch.manual_seed(0)
    clip = _tiny_clip(frames=3)
    model = VONet(32)
    settings = MatchSettings(patches=16, steps=2)
    optimiser = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses, logs = [], []
    for _ in range(20):
        generator = torch.Generator().manual_seed(7)  # the same patches and offsets every step
        loss, log = match_step(model, clip, settings, generator)
        assert log.edges == 3 * 16 * 2 and math.isfinite(log.flow)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
        logs.append(log)
    assert np.mean(losses[-3:]) < 0.85 * np.mean(losses[:3]), losses
    # The edges that cannot match (far) end up with less confidence than those within reach.
    assert logs[-1].weight_far < logs[0].weight_far and logs[-1].start == logs[0].start


def test_a_graph_run_starts_from_a_matching_run_and_old_runs_resume(tmp_path, monkeypatch):
    clip = _tiny_clip(frames=3)
    monkeypatch.setattr(loop, "ClipSource", lambda **_: type("C", (), {"next": lambda self: clip})())
    common = f"{TINY} --steps 2 --frames 3 --update-steps 2 --structure-only 0".split()
    matching = tmp_path / "matching"
    first = loop.train(loop.build_parser().parse_args(["--out", str(matching), "--stage", "matching"] + common))
    assert first["settings"]["stage"] == "matching" and first["graph"]["patches"] == 8
    records = [json.loads(line) for line in (matching / loop.LOG).read_text().splitlines()]
    assert {"flow_px", "start_px", "weight_near", "weight_far"} <= set(records[0])

    # Zero steps of a graph run started from it keep its weights exactly.
    graph = tmp_path / "graph"
    argv = ["--out", str(graph), "--init-from", str(matching / loop.CHECKPOINT), "--init-frames", "2"] + common
    state = loop.train(loop.build_parser().parse_args(argv + ["--stop-at", "0"]))
    assert state["step"] == 0
    for key, value in first["model"].items():
        assert torch.equal(state["model"][key], value), key
    # Trained on, its card names the stage it started from and how to reproduce both.
    from export.train import export

    loop.train(loop.build_parser().parse_args(argv))
    assert export.main([str(graph), str(tmp_path / "model")]) == 0
    card = (tmp_path / "model" / "README.md").read_text()
    assert f"`{matching}` (matching stage, step 2 of 2" in card
    assert f"--out ROOT/{matching.name} --stage matching --steps 2" in card and "--stop-at 2" in card
    assert f"--init-from ROOT/{matching.name}/{loop.CHECKPOINT}" in card
    # The graph run finished its schedule, so its own command has no stop; exported short of it, it stops there.
    assert card.count("--stop-at") == 1
    short = tmp_path / "short"
    loop.train(loop.build_parser().parse_args(["--out", str(short), *argv[2:], "--steps", "4", "--stop-at", "3"]))
    assert export.main([str(short), str(tmp_path / "model3")]) == 0
    card = (tmp_path / "model3" / "README.md").read_text()
    assert card.count("--stop-at") == 2 and "--steps 4" in card and "--seed 0 --stop-at 3\n" in card
    with pytest.raises(SystemExit, match="--init-from .*width 32, expected --dim 64"):
        loop.train(
            loop.build_parser().parse_args(
                ["--out", str(tmp_path / "wide"), "--init-from", str(matching / loop.CHECKPOINT)]
                + common
                + ["--dim", "64"]
            )
        )
    with pytest.raises(SystemExit, match="no such checkpoint"):
        loop.train(
            loop.build_parser().parse_args(
                ["--out", str(tmp_path / "none"), "--init-from", str(tmp_path / "missing.pt")] + common
            )
        )

    # A run saved before --stage and --init-from existed resumes: the missing settings count as their defaults.
    old = tmp_path / "old"
    argv = ["--out", str(old), "--init-frames", "2"] + common
    state = loop.train(loop.build_parser().parse_args(argv + ["--stop-at", "1"]))
    for key in ("stage", "init_from"):
        del state["settings"][key]
    loop.save_checkpoint(old / loop.CHECKPOINT, state)
    assert loop.train(loop.build_parser().parse_args(argv))["step"] == 2
    with pytest.raises(SystemExit, match="other settings.*'stage': \\('graph', 'matching'\\)"):
        loop.train(loop.build_parser().parse_args(argv + ["--stage", "matching"]))


def stand_in_model(folder: Path) -> Path:
    """A model folder as validation reads it (settings and two networks' files), for a stand-in binary."""
    folder.mkdir()
    (folder / "model.json").write_text(json.dumps({"name": "m", "dims": {"fmap": 128}}))
    (folder / "encoder.onnx").write_bytes(b"enc")
    (folder / "update.onnx").write_bytes(b"upd")
    return folder


def test_validation_reuses_a_track_only_while_binary_model_and_config_are_unchanged(tmp_path) -> None:
    from export.train.validate import fingerprint, run_sequence

    seq = tmp_path / "seq"
    seq.mkdir()
    gt = np.array([[i, 0.1 * i, 0, 0, 0, 0, 0, 1] for i in range(5)], dtype=float)
    np.savetxt(seq / "groundtruth.tum", gt)
    # A stand-in for the binary: writes the trajectory and the stats it was asked for, and counts its runs.
    binary = tmp_path / "dvo360"
    binary.write_text(
        "#!/usr/bin/env python3\n"
        "import json, sys\n"
        "a = sys.argv\n"
        "open(a[a.index('--out') + 1], 'w').write(open(a[a.index('--gt') + 1]).read())\n"
        "ev = {'ate': {'rmse': 0.02}, 'rpe': {'translation': {'rmse': 0.01}, 'rotation_deg': {'rmse': 0.1}}}\n"
        "json.dump({'evaluation': ev, 'wall_s': 1.0}, open(a[a.index('--stats') + 1], 'w'))\n"
        f"open({str(tmp_path / 'count')!r}, 'a').write('x')\n"
    )
    binary.chmod(0o755)
    model = stand_in_model(tmp_path / "m")

    def runs() -> int:
        return len((tmp_path / "count").read_text())

    def track(reuse=True):
        return run_sequence(binary, seq, model, "fast", "m", reuse=reuse, key=fingerprint(binary, model, "fast"))

    first = track()
    assert runs() == 1 and first["posed"] == 5 and first["ate"] == 0.02 and not first.get("reused")
    assert abs(first["path"] - 0.4) < 1e-12
    again = track()
    assert runs() == 1 and again["reused"] and again["ate"] == first["ate"]
    assert track(reuse=False) and runs() == 2
    # A renamed model keeps its results; other networks, settings, configurations or binaries do not.
    (model / "model.json").write_text(json.dumps({"name": "renamed", "dims": {"fmap": 128}}))
    assert track()["reused"] and runs() == 2
    (model / "update.onnx").write_bytes(b"other")
    assert not track().get("reused") and runs() == 3
    (model / "model.json").write_text(json.dumps({"name": "renamed", "dims": {"fmap": 64}}))
    assert not track().get("reused") and runs() == 4
    assert not run_sequence(binary, seq, model, "default", "m", reuse=True).get("reused") and runs() == 5
    binary.write_text(binary.read_text() + "# another build\n")
    assert not track().get("reused") and runs() == 6
    # A failed track leaves no record, so it is never read back.
    binary.write_text("#!/bin/sh\necho 'cannot align' >&2\nexit 3\n")
    failed = track()
    assert failed == {"frames": 5, "posed": 0, "path": failed["path"], "ok": False, "error": ["cannot align"]}
    assert not (seq / "run-m-fast.json").exists()


def test_validation_tracks_each_sequence_at_the_frame_rate_it_was_rendered_at(tmp_path) -> None:
    from export.train.validate import fingerprint, run_sequence

    seq = tmp_path / "seq"
    seq.mkdir()
    # Ground truth at 5 frames/s; the stand-in binary times its poses by --fps (as an image folder is) and
    # reports how many of them match the ground truth by time, as `dvo360 track --gt` does.
    gt = np.array([[i / 5, 0.5 * i, 0, 0, 0, 0, 0, 1] for i in range(12)], dtype=float)
    np.savetxt(seq / "groundtruth.tum", gt)
    (seq / "settings.json").write_text(json.dumps({"fps": 5.0}))
    binary = tmp_path / "dvo360"
    binary.write_text(
        "#!/usr/bin/env python3\n"
        "import json, sys\n"
        "a = sys.argv\n"
        "fps = float(a[a.index('--fps') + 1]) if '--fps' in a else 30.0\n"
        "rows = [l.split() for l in open(a[a.index('--gt') + 1]) if l.strip()]\n"
        "times = [float(r[0]) for r in rows]\n"
        "est = [[k / fps] + r[1:] for k, r in enumerate(rows)]\n"
        "open(a[a.index('--out') + 1], 'w').write(''.join(' '.join(map(str, r)) + '\\n' for r in est))\n"
        "matched = sum(any(abs(r[0] - t) <= 0.01 for t in times) for r in est)\n"
        "ev = {'matched': matched, 'ate': {'rmse': 0.02}, 'rpe': {'translation': {'rmse': 0.01},"
        " 'rotation_deg': {'rmse': 0.1}}}\n"
        "json.dump({'evaluation': ev, 'wall_s': 1.0}, open(a[a.index('--stats') + 1], 'w'))\n"
        f"open({str(tmp_path / 'rates')!r}, 'a').write(a[a.index('--fps') + 1] + ' ')\n"
    )
    binary.chmod(0o755)
    model = stand_in_model(tmp_path / "m")
    key = fingerprint(binary, model, "fast")

    def rates() -> list[str]:
        return (tmp_path / "rates").read_text().split()

    # At the rendered rate every pose matches; timed at 30 frames/s only every sixth one would.
    done = run_sequence(binary, seq, model, "fast", "m", reuse=True, key=key)
    assert rates() == ["5"] and done["posed"] == 12 == done["frames"]
    assert json.loads((seq / "run-m-fast.json").read_text()) == key | {"fps": 5.0}
    assert run_sequence(binary, seq, model, "fast", "m", reuse=True, key=key)["reused"]
    wrong = run_sequence(binary, seq, model, "fast", "m", reuse=True, key=key, fps=30)
    assert rates() == ["5", "30"] and not wrong.get("reused") and wrong["posed"] == 2
    # A record of an earlier track at the default rate (no frame rate in it) is not one at 5 frames/s.
    (seq / "run-m-fast.json").write_text(json.dumps(key))
    assert run_sequence(binary, seq, model, "fast", "m", reuse=True, key=key, fps=30)["reused"]
    assert not run_sequence(binary, seq, model, "fast", "m", reuse=True, key=key).get("reused")
    assert rates() == ["5", "30", "5"]


def test_a_chain_of_runs_is_trained_again_from_one_command(tmp_path, monkeypatch, capsys):
    from export.train import reproduce

    clip = _tiny_clip(frames=3)
    monkeypatch.setattr(loop, "ClipSource", lambda **_: type("C", (), {"next": lambda self: clip})())
    common = f"{TINY} --steps 3 --frames 3 --update-steps 2 --structure-only 0 --init-frames 2".split()
    first, second = tmp_path / "orig" / "first", tmp_path / "orig" / "second"
    start = loop.train(
        loop.build_parser().parse_args(["--out", str(first), "--stage", "matching", "--stop-at", "2"] + common)
    )
    original = loop.train(
        loop.build_parser().parse_args(
            ["--out", str(second), "--init-from", str(first / loop.CHECKPOINT), "--seed", "5"] + common
        )
    )
    # Each run keeps its record without the weights in settings.json; once the second stage has started from the
    # first one's weights, the first can drop its checkpoint: its settings.json is all that reproduce and the
    # model card read of it.
    for run, state in ((first, start), (second, original)):
        assert json.loads((run / loop.SETTINGS).read_text()) == loop.run_record(state)
        assert loop.read_run(run)["settings"]["init_from"] == state["settings"]["init_from"]
    (first / loop.CHECKPOINT).unlink()
    from export.train import export

    assert export.main([str(second), str(tmp_path / "orig-model")]) == 0
    assert f"`{first}` (matching stage, step 2 of 3" in (tmp_path / "orig-model" / "README.md").read_text()

    root = tmp_path / "again"
    argvs = reproduce.commands(second, root)
    assert [a[a.index("--out") + 1] for a in argvs] == [str(root / "first"), str(root / "second")]
    assert argvs[0][-2:] == ["--stop-at", "2"] and "--init-from" not in argvs[0]
    assert argvs[1][argvs[1].index("--init-from") + 1] == str(root / "first" / loop.CHECKPOINT)
    assert reproduce.main([str(second), str(root), "--dry-run"]) == 0
    assert "--stage matching" in capsys.readouterr().out

    # No time left: nothing is trained; the same command then runs the whole chain. With the same clips (an
    # uninterrupted original) the weights come out identical, and the last stage is exported with its card.
    assert reproduce.main([str(second), str(root), "--max-minutes", "1e-9"]) == 0
    assert reproduce.main([str(second), str(root)]) == 0
    again = torch.load(root / "second" / loop.CHECKPOINT, map_location="cpu", weights_only=False)
    assert again["step"] == original["step"] == 3
    for key, value in original["model"].items():
        assert torch.equal(again["model"][key], value), key
    assert json.loads((root / "model" / "model.json").read_text())["source"]["step"] == 3
    with pytest.raises(SystemExit, match="no checkpoint"):
        reproduce.commands(tmp_path / "missing", root)


def test_the_broad_validation_set_covers_every_family_and_regime() -> None:
    from export.train.validate import FAMILIES, REGIMES, regime_table, sequences

    broad = sequences("broad", 101, 200)
    assert len(broad) >= 18
    assert {FAMILIES[s["scene"]] for s in broad} == {"indoor", "driving", "outdoor", "procedural"}
    assert {REGIMES[s["motion"]] for s in broad} == set(REGIMES.values())
    assert {s["fps"] for s in broad if s["motion"] == "car"} >= {5, 10, 30}
    history = sequences("history", 101, 200)
    assert [s["seed"] for s in history] == list(range(101, 107))
    # Seeds never collide between the sets, nor reach the training seeds.
    from export.train.data import TRAIN_SEED_BASE

    seeds = [s["seed"] for s in sequences("all", 101, 200)]
    assert len(set(seeds)) == len(seeds) and max(seeds) < TRAIN_SEED_BASE
    good = {"frames": 120, "posed": 120, "path": 10.0, "ate": 0.1}
    bad = {"frames": 120, "posed": 100, "path": 10.0, "ate": 0.1}
    rows = [
        ("room", "easy", 101, "m", "fast", good, "history", "easy@30"),
        ("room", "handheld", 201, "m", "fast", good, "broad", "handheld@30"),
        ("driving", "car", 207, "m", "fast", bad, "broad", "car@10"),
    ]
    table = regime_table(rows, 5.0)
    assert table[0].startswith("| model | config | history (6) | walk |")
    cells = [c.strip() for c in table[2].split("|")[1:-1]]
    head = [c.strip() for c in table[0].split("|")[1:-1]]
    row = dict(zip(head, cells))
    assert row["history (6)"] == "1.00 (1/1)" and row["walk"] == "1.00 (1/1)"
    assert row["car"] == "1.00 (0/1)"  # not every frame posed: no success
    assert row["spin"] == "—" and row["broad success"] == "1/2"


def test_broad_clip_options_are_seeded_and_span_the_world() -> None:
    from export.train.data import BROAD_SCENES, broad_options

    draws = [broad_options(np.random.default_rng(5)) for _ in range(2)]
    assert draws[0] == draws[1]
    rng = np.random.default_rng(1)
    many = [broad_options(rng) for _ in range(400)]
    assert {d["scene"] for d in many} == set(BROAD_SCENES)
    assert {d["motion"] for d in many} >= {"car", "spin", "drone", "stopgo", "handheld", "helmet"}
    assert all("nadir" not in d and "camera_effects" not in d for d in many)
    slow = [broad_options(rng, fast_share=0.0)["motion"] for _ in range(100)]
    assert not {"car", "spin", "hard"} & set(slow)


def test_the_curriculum_ramps_fast_motion_in_and_old_runs_keep_the_classic_world() -> None:
    assert loop.curriculum(0.4, 0, 1000) == 0.0
    assert loop.curriculum(0.4, 250, 1000) == pytest.approx(0.2)
    assert loop.curriculum(0.4, 900, 1000) == pytest.approx(0.4)
    args = loop.build_parser().parse_args(["--out", "x"])
    saved = {k: v for k, v in loop._settings(args).items() if k not in ("world", "fast_share")}
    # A run saved before the broad world existed continues unchanged; asking for another world is refused.
    assert loop._settings_changes(saved, loop._settings(args)) == {}
    broad = loop.build_parser().parse_args(["--out", "x", "--world", "broad"])
    assert loop._settings_changes(saved, loop._settings(broad)) == {"world": ("classic", "broad")}


def test_broad_clips_come_from_the_renderer_with_their_options() -> None:
    from export.train.data import ClipSource

    source = ClipSource(seed=3, frames=3, size=(64, 32), pool=2, sequence_frames=8, world="broad", fast_share=1.0)
    clip = source.next()
    assert clip.images.shape == (3, 3, 32, 64) and clip.inverse_range.shape == (3, 32, 64)
    assert clip.name.split("/")[1].split("@")[0] in ("hard", "car", "spin")
    assert torch.isfinite(clip.translation).all()
    again = ClipSource(seed=3, frames=3, size=(64, 32), pool=2, sequence_frames=8, world="broad", fast_share=1.0)
    assert again.next().name == clip.name
    with pytest.raises(ValueError, match="world"):
        ClipSource(seed=3, frames=3, size=(64, 32), world="moon")
