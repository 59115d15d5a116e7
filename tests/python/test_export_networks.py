"""The PyTorch networks in export/ reproduce the reference: names and shapes, the sphere-conv sampling, the update."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from export.nets.checkpoint import VONet, random_init
from export.nets.sphereconv import flat_stem_index, reference_stem, sphere_grid, stem_index, to_taps
from export.reference.graph import PAIR_HASH, group_members, neighbors, sliding_window_edges, update_inputs

ENCODER_LAYOUT = [
    ("conv1", [32, 3, 7, 7]),
    ("layer1.0.conv1", [32, 32, 3, 3]),
    ("layer1.0.conv2", [32, 32, 3, 3]),
    ("layer1.1.conv1", [32, 32, 3, 3]),
    ("layer1.1.conv2", [32, 32, 3, 3]),
    ("layer2.0.conv1", [64, 32, 3, 3]),
    ("layer2.0.conv2", [64, 64, 3, 3]),
    ("layer2.0.downsample.0", [64, 32, 1, 1]),
    ("layer2.1.conv1", [64, 64, 3, 3]),
    ("layer2.1.conv2", [64, 64, 3, 3]),
]
SQUARE = [384, 384]
UPDATE_LAYOUT = [
    ("corr.0", [384, 882]),
    ("corr.2", SQUARE),
    ("corr.3", [384]),
    ("corr.5", SQUARE),
    ("norm", [384]),
    ("c1.0", SQUARE),
    ("c1.2", SQUARE),
    ("c2.0", SQUARE),
    ("c2.2", SQUARE),
    *[(f"{agg}.{f}", SQUARE) for agg in ("agg_kk", "agg_ij") for f in "fgh"],
    ("gru.0", [384]),
    *[(f"gru.1.{m}", SQUARE) for m in ("gate.0", "res.0", "res.2")],
    ("gru.2", [384]),
    *[(f"gru.3.{m}", SQUARE) for m in ("gate.0", "res.0", "res.2")],
    ("d.1", [2, 384]),
    ("w.1", [2, 384]),
]


def expected_state_dict() -> dict[str, list[int]]:
    """Spec §12, table by table. Its tables list 94 tensors (3,384,324 parameters)."""
    shapes = {}
    for net, out in (("fnet", 128), ("inet", 384)):
        for name, shape in ENCODER_LAYOUT + [("conv2", [out, 64, 1, 1])]:
            shapes[f"patchify.{net}.{name}.weight"] = shape
            shapes[f"patchify.{net}.{name}.bias"] = [shape[0]]
    for name, shape in UPDATE_LAYOUT:
        shapes[f"update.{name}.weight"] = shape
        shapes[f"update.{name}.bias"] = [shape[0]]
    return shapes


def test_state_dict_names_and_shapes_are_the_reference_ones():
    state = VONet().state_dict()
    assert {k: list(v.shape) for k, v in state.items()} == expected_state_dict()
    assert len(state) == 94
    parts = ("patchify.fnet", "patchify.inet", "update")
    counts = {p: sum(v.numel() for k, v in state.items() if k.startswith(p + ".")) for p in parts}
    assert counts == {"patchify.fnet": 181_440, "patchify.inet": 198_080, "update": 3_004_804}
    assert sum(counts.values()) == 3_384_324


def test_stem_index_reproduces_the_spec_test_vector():
    rows, cols = stem_index(16, 32)
    a, b = 4, 0
    window_rows = rows[a * 7 : a * 7 + 7, b * 7 : b * 7 + 7]
    window_cols = cols[a * 7 : a * 7 + 7, b * 7 : b * 7 + 7]
    expected_rows = [
        [5, 4, 4, 4, 4, 4, 5],
        [6, 6, 6, 5, 6, 6, 6],
        [7] * 7,
        [8] * 7,
        [8] * 7,
        [9, 9, 9, 10, 9, 9, 9],
        [10, 11, 11, 11, 11, 11, 10],
    ]
    np.testing.assert_array_equal(window_rows, expected_rows)
    np.testing.assert_array_equal(window_cols, [[28, 29, 30, 0, 1, 2, 3]] * 7)


def test_stem_index_matches_grid_sample_at_512x1024():
    height, width = 512, 1024
    grid = sphere_grid(height, width)
    assert grid.dtype == np.float32 and grid.shape == (1, 7 * 256, 7 * 512, 2) and np.isfinite(grid).all()
    rows, cols = stem_index(height, width)
    yy, xx = torch.meshgrid(torch.arange(height).float(), torch.arange(width).float(), indexing="ij")
    sampled = F.grid_sample(torch.stack([yy, xx])[None], torch.from_numpy(grid), mode="nearest", align_corners=True)
    np.testing.assert_array_equal(sampled[0, 0].numpy(), rows)
    np.testing.assert_array_equal(sampled[0, 1].numpy(), cols)
    assert rows.min() == 0 and rows.max() == height - 1 and cols.min() == 0 and cols.max() == width - 1


def test_flat_stem_index_is_the_tap_major_table():
    rows, cols = stem_index(32, 64)
    flat = flat_stem_index(32, 64)
    assert flat.dtype == np.int32 and flat.shape == (49, 16, 32)
    # tap (r, c) = (-3, 2) of output (a, b) = (5, 7)
    assert flat[0 * 7 + 5, 5, 7] == rows[5 * 7 + 0, 7 * 7 + 5] * 64 + cols[5 * 7 + 0, 7 * 7 + 5]


def test_sphere_conv_equals_the_reference_stride7_convolution():
    conv = random_init(3).patchify.fnet.conv1
    image = torch.randn(2, 3, 48, 96)
    grid = torch.from_numpy(sphere_grid(48, 96)).expand(2, -1, -1, -1)
    sampled = F.grid_sample(image, grid, mode="nearest", align_corners=True, padding_mode="zeros")
    with torch.no_grad():
        reference = F.conv2d(sampled, conv.weight, conv.bias, stride=7)
        ours = conv(reference_stem(image))
    torch.testing.assert_close(ours, reference, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(to_taps(sampled).numpy(), reference_stem(image).numpy())


def test_encoder_gather_path_equals_grid_sample_path():
    model = random_init(4).patchify
    image = torch.rand(1, 3, 32, 64) * 2 - 0.5
    with torch.no_grad():
        gathered = model(image, torch.from_numpy(flat_stem_index(32, 64)))
        sampled = model.forward_stem(reference_stem(image))
    for a, b in zip(gathered, sampled):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert gathered[0].shape == (1, 128, 8, 16) and gathered[1].shape == (1, 384, 8, 16)


def test_neighbors_follow_the_spec_example():
    # Edges 10, 11, 12 of patch k target frames 3, 5, 4.
    kk = np.array([0] * 10 + [7, 7, 7])
    jj = np.array(list(range(10)) + [3, 5, 4])
    ix, jx = neighbors(kk, jj)
    assert list(ix[10:]) == [-1, 12, 10] and list(jx[10:]) == [12, -1, 11]


def reference_update(update, net, inp, corr, ii, jj, kk):
    """A transcription of the reference's ``Update.forward`` (batch of one), with its indexing and grouping."""

    def soft_agg(agg, x, labels):
        _, group = torch.unique(labels, return_inverse=True)
        logits, values = agg.g(x), agg.f(x)
        y = torch.zeros(int(group.max()) + 1, x.shape[-1])
        for g in range(y.shape[0]):
            members = group == g
            weights = torch.softmax(logits[0, members], dim=0)
            y[g] = (weights * values[0, members]).sum(dim=0)
        return agg.h(y)[None, group]

    net = net + inp + update.corr(corr)
    net = update.norm(net)
    ix, jx = (torch.from_numpy(a) for a in neighbors(kk.numpy(), jj.numpy()))
    mask_ix = (ix >= 0).float().reshape(1, -1, 1)
    mask_jx = (jx >= 0).float().reshape(1, -1, 1)
    net = net + update.c1(mask_ix * net[:, ix])
    net = net + update.c2(mask_jx * net[:, jx])
    net = net + soft_agg(update.agg_kk, net, kk)
    net = net + soft_agg(update.agg_ij, net, ii * PAIR_HASH + jj)
    net = update.gru(net)
    return net, update.d(net), update.w(net)


@pytest.mark.parametrize(("frames", "patches"), [(1, 1), (2, 3), (4, 5)])
def test_update_contract_equals_the_reference_semantics(frames, patches):
    update = random_init(5).update
    ii, jj, kk = sliding_window_edges(frames, patches, 3)
    # Shuffle the edges and drop some, so groups are unordered and some edges lose their neighbours.
    rng = np.random.default_rng(frames)
    keep = rng.permutation(len(kk))[: max(1, len(kk) - 2)]
    ii, jj, kk = ii[keep], jj[keep], kk[keep]
    edges = len(kk)
    net, inp = (torch.randn(edges, 384) for _ in range(2))
    corr = torch.randn(edges, 882)
    ints = {k: torch.from_numpy(v) for k, v in update_inputs(ii, jj, kk).items()}
    with torch.no_grad():
        ours = update(net, inp, corr, **ints)
        ref = reference_update(update, net[None], inp[None], corr[None], *(torch.from_numpy(a) for a in (ii, jj, kk)))
    for a, b in zip(ours, ref):
        torch.testing.assert_close(a, b[0], rtol=1e-5, atol=1e-5)
    assert ours[2].min() > 0 and ours[2].max() < 1


def test_group_members_list_each_group_padded_with_its_first_edge():
    group = np.array([2, 0, 2, 1, 2, 0])
    members, mask = group_members(group)
    assert members.tolist() == [[1, 5, 1], [3, 3, 3], [0, 2, 4]]
    assert mask[:, :, 0].tolist() == [[1, 1, 0], [1, 0, 0], [1, 1, 1]]
    assert members.dtype == np.int64 and mask.dtype == np.float32 and mask.shape == (3, 3, 1)


def test_update_inputs_group_ids_follow_torch_unique():
    ii, jj, kk = sliding_window_edges(3, 2, 13)
    perm = np.random.default_rng(0).permutation(len(kk))
    ii, jj, kk = ii[perm], jj[perm], kk[perm]
    inputs = update_inputs(ii, jj, kk)
    _, expected_kk = torch.unique(torch.from_numpy(kk), return_inverse=True)
    _, expected_ij = torch.unique(torch.from_numpy(ii * PAIR_HASH + jj), return_inverse=True)
    assert inputs["kk_group"].tolist() == expected_kk.tolist()
    assert inputs["ij_group"].tolist() == expected_ij.tolist()
    for name in ("kk", "ij"):
        members, mask = inputs[f"{name}_members"], inputs[f"{name}_member_mask"][:, :, 0]
        # every edge is listed exactly once as a real member, in the row of its group
        listed = sorted(members[mask == 1].tolist())
        assert listed == list(range(len(kk)))
        rows = np.broadcast_to(np.arange(len(members))[:, None], members.shape)
        assert (inputs[f"{name}_group"][members] == rows).all()
