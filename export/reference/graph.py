"""Edge-graph bookkeeping that the runtime does before calling the update graph (docs/pipeline.md §6.2, §6.3, §7.3).

Everything here works on integer ``numpy`` arrays of edges ``(ii, jj, kk)``: source frame, target frame, patch.
"""

import numpy as np

PAIR_HASH = 12345  # the reference's (source, target) key ii * 12345 + jj


def neighbors(kk: np.ndarray, jj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``fastba.neighbors``: for each edge, the edge of the same patch with the previous / next target frame.

    Returns ``(ix, jx)``, ``int64``, with -1 where there is none.
    """
    kk = np.asarray(kk, dtype=np.int64)
    jj = np.asarray(jj, dtype=np.int64)
    order = np.lexsort((jj, kk))  # by patch, then by target frame
    same = kk[order][1:] == kk[order][:-1]
    ix = np.full(kk.shape, -1, dtype=np.int64)
    jx = np.full(kk.shape, -1, dtype=np.int64)
    ix[order[1:][same]] = order[:-1][same]
    jx[order[:-1][same]] = order[1:][same]
    return ix, jx


def group_ids(labels: np.ndarray) -> np.ndarray:
    """Dense ids ``0..G-1`` of the distinct labels (``torch.unique(..., return_inverse=True)``), ``int64``."""
    return np.unique(np.asarray(labels, dtype=np.int64), return_inverse=True)[1].reshape(-1)


def group_members(group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The padded member table of dense group ids ``group`` ``(E,)``.

    Returns ``members`` ``int64`` ``(G, L)``, ``L`` the largest group's size: row ``g`` lists the edges of group
    ``g`` in increasing order, padded with the group's first edge; and ``mask`` ``float32`` ``(G, L, 1)``, 1 for a
    real member and 0 for padding.
    """
    group = np.asarray(group, dtype=np.int64)
    count = int(group.max()) + 1
    sizes = np.bincount(group, minlength=count)
    order = np.argsort(group, kind="stable")  # edges grouped, increasing within each group
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    slot = np.arange(len(group)) - np.repeat(starts, sizes)
    members = np.repeat(order[starts][:, None], sizes.max(), axis=1)
    members[group[order], slot] = order
    mask = (np.arange(sizes.max())[None, :] < sizes[:, None]).astype(np.float32)[:, :, None]
    return members, mask


def update_inputs(ii: np.ndarray, jj: np.ndarray, kk: np.ndarray) -> dict[str, np.ndarray]:
    """The integer and mask inputs of the update graph for edges ``(ii, jj, kk)``.

    A missing neighbour (-1) is mapped to the last edge, the row the reference reads before masking it out.
    """
    ix, jx = neighbors(kk, jj)
    last = len(kk) - 1
    inputs = {
        "ix": np.where(ix >= 0, ix, last),
        "jx": np.where(jx >= 0, jx, last),
        "ix_mask": (ix >= 0).astype(np.float32)[:, None],
        "jx_mask": (jx >= 0).astype(np.float32)[:, None],
    }
    pair = np.asarray(ii, dtype=np.int64) * PAIR_HASH + np.asarray(jj, dtype=np.int64)
    for name, labels in (("kk", kk), ("ij", pair)):
        group = group_ids(labels)
        members, mask = group_members(group)
        inputs |= {f"{name}_group": group, f"{name}_members": members, f"{name}_member_mask": mask}
    return inputs


def sliding_window_edges(frames: int, patches: int, lifetime: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The edges ``(ii, jj, kk)`` the reference holds after adding ``frames`` keyframes, with nothing removed.

    Each new keyframe adds its forward edges (older patches seen in it) then its backward edges (its patches seen
    in the last ``lifetime`` keyframes, itself included), in k-major order (docs/pipeline.md §7.3 step 8).
    """
    ii, jj, kk = [], [], []
    for n in range(1, frames + 1):
        fwd_k = np.arange(patches * max(n - lifetime, 0), patches * (n - 1))
        bwd_k = np.arange(patches * (n - 1), patches * n)
        bwd_j = np.arange(max(n - lifetime, 0), n)
        for k, j in ((fwd_k, np.array([n - 1])), (bwd_k, bwd_j)):
            k_mesh, j_mesh = (a.reshape(-1) for a in np.meshgrid(k, j, indexing="ij"))
            kk.append(k_mesh)
            jj.append(j_mesh)
            ii.append(k_mesh // patches)
    return tuple(np.concatenate(a).astype(np.int64) for a in (ii, jj, kk))
