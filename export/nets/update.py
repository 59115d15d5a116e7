"""The update operator (docs/pipeline.md §6), with the reference's module and parameter names.

``Update.forward`` is the ONNX graph's signature: neighbour indices arrive already valid (the reference's -1,
which reads the last row before being masked, is mapped by the caller) together with float masks, and each SoftAgg
grouping arrives as dense group ids plus a padded member table. ``graph.update_inputs`` computes all of them from
``(ii, jj, kk)`` the way the reference does.

The segment reductions are gathers over the member table followed by ordinary ``ReduceMax``/``ReduceSum``:
onnxruntime's ``ScatterND`` with a reduction is wrong under more than one intra-op thread when indices repeat (it
parallelises over the indices without synchronisation) and ``ScatterElements`` is 40x slower (see
``export/README.md``).
"""

import torch
from torch import nn

DIM = 384
CORR_DIM = 2 * 49 * 3 * 3  # two levels x 7x7 window x 3x3 patch pixels
LN_EPS = 1e-3


def _mlp(dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(dim, dim), nn.ReLU(), nn.Linear(dim, dim))


class SoftAgg(nn.Module):
    """Per-group, per-channel softmax-weighted sum of ``f(x)`` with weights from ``g(x)``, then ``h``, expanded."""

    def __init__(self, dim: int = DIM):
        super().__init__()
        self.f = nn.Linear(dim, dim)
        self.g = nn.Linear(dim, dim)
        self.h = nn.Linear(dim, dim)

    def forward(
        self, x: torch.Tensor, group: torch.Tensor, members: torch.Tensor, member_mask: torch.Tensor
    ) -> torch.Tensor:
        """``group`` ``(E,)``: dense id of each edge's group; ``members`` ``(G, L)``: the edges of each group, padded
        with the group's first edge; ``member_mask`` ``(G, L, 1)``: 1 for a real member, 0 for padding."""
        logits = self.g(x)
        peak = logits[members].amax(dim=1)  # padding repeats a member: the max is unchanged
        exp = torch.exp(logits - peak[group])
        total = (exp[members] * member_mask).sum(dim=1)
        weight = exp / total[group]
        return self.h(((self.f(x) * weight)[members] * member_mask).sum(dim=1))[group]


class GatedResidual(nn.Module):
    """``x + sigmoid(gate(x)) * res(x)``."""

    def __init__(self, dim: int = DIM):
        super().__init__()
        self.gate = nn.Sequential(nn.Linear(dim, dim), nn.Sigmoid())
        self.res = _mlp(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.gate(x) * self.res(x)


class GradientClip(nn.Module):
    """The identity at inference (it only clips gradients in training); kept for the Sequential indices."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x


class Update(nn.Module):
    """``(net, inp, corr, ix, jx, ix_mask, jx_mask, kk_*, ij_*) -> (net', delta, weight)`` over E edges.

    ``layers`` is the number of gated residual layers at the end (the reference's 2).
    """

    def __init__(self, dim: int = DIM, layers: int = 2):
        super().__init__()
        self.corr = nn.Sequential(
            nn.Linear(CORR_DIM, dim),
            nn.ReLU(),
            nn.Linear(dim, dim),
            nn.LayerNorm(dim, eps=LN_EPS),
            nn.ReLU(),
            nn.Linear(dim, dim),
        )
        self.norm = nn.LayerNorm(dim, eps=LN_EPS)
        self.c1 = _mlp(dim)
        self.c2 = _mlp(dim)
        self.agg_kk = SoftAgg(dim)
        self.agg_ij = SoftAgg(dim)
        self.gru = nn.Sequential(
            *(m for _ in range(layers) for m in (nn.LayerNorm(dim, eps=LN_EPS), GatedResidual(dim)))
        )
        self.d = nn.Sequential(nn.ReLU(), nn.Linear(dim, 2), GradientClip())
        self.w = nn.Sequential(nn.ReLU(), nn.Linear(dim, 2), GradientClip(), nn.Sigmoid())

    def forward(
        self,
        net: torch.Tensor,
        inp: torch.Tensor,
        corr: torch.Tensor,
        ix: torch.Tensor,
        jx: torch.Tensor,
        ix_mask: torch.Tensor,
        jx_mask: torch.Tensor,
        kk_group: torch.Tensor,
        kk_members: torch.Tensor,
        kk_member_mask: torch.Tensor,
        ij_group: torch.Tensor,
        ij_members: torch.Tensor,
        ij_member_mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        net = net + inp + self.corr(corr)
        net = self.norm(net)
        net = net + self.c1(ix_mask * net[ix])
        net = net + self.c2(jx_mask * net[jx])
        net = net + self.agg_kk(net, kk_group, kk_members, kk_member_mask)
        net = net + self.agg_ij(net, ij_group, ij_members, ij_member_mask)
        net = self.gru(net)
        return net, self.d(net), self.w(net)
