"""The README's claim for the isotypic fast path: |G| times fewer multiply-adds for C2, K4, C2^3, counted.

Multiply-adds are counted by torch's own FLOP counter (``torch.utils.flop_counter``) on the layer's actual
forward pass, not recomputed from the layer's formulas: the block product (``bmm``/``baddbmm``) against
``nn.Linear`` of the same width, and the two changes of basis (``mm``) against the docs' cost model
(|G| n per sample each way, docs/isotypic.md).
"""

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from morphsym import groups, reps
from morphsym.nn.isotypic import IsotypicLinear

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = {"C2": lambda: groups.cyclic(2), "K4": groups.klein4,
          "C2^3": lambda: groups.direct_product(groups.cyclic(2), groups.klein4())}


def _flops(fn, *args) -> dict[str, int]:
    with FlopCounterMode(display=False) as counter:
        fn(*args)
    return {str(op).removeprefix("aten."): int(v) for op, v in counter.get_flop_counts()["Global"].items()}


@pytest.mark.parametrize("name", list(GROUPS))
def test_block_product_needs_G_times_fewer_multiply_adds(name):
    G = GROUPS[name]()
    k, batch = 16, 8
    rep = reps.regular(G) * k
    n = rep.dim
    layer = IsotypicLinear(rep, rep)
    x = torch.randn(batch, n)
    W, b = layer.dense_weight()
    torch.testing.assert_close(layer(x).double(), x.double() @ W.T + b, atol=1e-5, rtol=1e-5)  # same map

    dense = _flops(torch.nn.Linear(n, n), x)
    assert sum(dense.values()) == 2 * batch * n * n  # FLOPs = 2 multiply-adds
    iso = _flops(layer.forward_internal, layer.lin.to_internal(x))
    block = iso.get("bmm", 0) + iso.get("baddbmm", 0)
    assert block * len(G) == sum(dense.values())
    assert iso.get("mm", 0) == 2 * (2 * len(G) * n * batch)  # two changes of basis, |G| n multiply-adds each
    assert set(iso) <= {"bmm", "baddbmm", "mm"}
