"""The one place that decides how an equivariant MLP computes: block products or dense maps (a cost model).

An EMLP between copies of the regular rep of G has two exact ways to run (:class:`~morphsym.nn.isotypic.IsotypicEMLP`):

* ``"blocks"``: per layer a change of basis into the isotypic basis, the Schur blocks (one bmm for C2, K4,
  C2^3; per-irrep products otherwise), the change of basis back; about ``flop_ratio(G)`` of the dense multiply-adds
  plus ``2 |G| (n + m)`` per sample for the changes of basis, in more (smaller) kernels.
* ``"dense"``: per layer W = sum_r A_r (x) S_r expanded from the blocks (one GEMM of R m n multiply-adds, R = |G|
  for regular copies; in eval mode folded once and cached) and one ``F.linear``, as the plain MLP.

:func:`emlp_path` picks the one with the lower modelled time

    t_dense  = sum_layers [ MAC * B m n + EXPAND * R m n * grad ] + LAYER_OVERHEAD["dense"] * L
    t_blocks = sum_layers [ MAC * B (m n rho + COB * 2 |G| (n + m)) ] + LAYER_OVERHEAD["blocks"] * L

(B rows, m x n a layer, rho = the layer's block / dense multiply-adds, ``grad`` 1 when a gradient reaches the
parameters (the expansion and its backward run every call) and 0 otherwise (the fold is cached); backward costs
about twice the forward in both paths, so one factor ``TRAIN`` scales the per-row terms of both and drops out
of the comparison for them). The constants are in MAC units (one multiply-add of a large GEMM) and were fitted on
an idle 2-core CPU (docs/isotypic.md); CUDA uses the same form with its own overhead. The inputs are shapes,
group, dtype, device and a thread count fixed when the model is built: never the machine's momentary load, so the
same model computes the same bits whatever else runs (``morphsym.workers``' adaptive threading changes torch's
thread count between epochs, never a model's path).

:func:`emlp_basis` answers ``make_emlp(..., basis="auto")``: the parameterization to build ("isotypic" wherever the
hidden rep is copies of the regular rep: its two paths cover the orbit EMLP's cases, "orbit" never being faster
than the better of them by more than the timing noise, docs/isotypic.md).
"""

from __future__ import annotations

import torch

from ..irreps import real_irreps

__all__ = ["EMLP_PATHS", "MAC", "EXPAND", "COB", "LAYER_OVERHEAD", "flop_ratio", "emlp_costs", "emlp_path",
           "emlp_basis"]

#: the paths of an IsotypicEMLP: "auto" asks :func:`emlp_path`
EMLP_PATHS = ("auto", "blocks", "dense")

#: modelled cost of one multiply-add of a large GEMM (the unit of the table)
MAC = 1.0
#: cost per multiply-add of the dense expansion W = S @ A and its transpose / backward, relative to MAC
#: (a GEMM with a short inner dimension R and an (m, n) transpose: memory-bound)
EXPAND = 6.0
#: cost per multiply-add of a change of basis ((|G| x |G|) matmul on a (|G|, B k) view, memory-bound), relative
#: to MAC
COB = 4.0
#: fixed cost per layer and call, in MACs (kernel launches and Python: the block path issues about 3x more
#: kernels), per device type
LAYER_OVERHEAD: dict[str, dict[str, float]] = {
    "cpu": {"dense": 2.0e4, "blocks": 1.2e5},
    "cuda": {"dense": 2.0e5, "blocks": 1.0e6},
}


def flop_ratio(group) -> float:
    """Block multiply-adds / dense multiply-adds for regular(G) * k -> regular(G) * k: sum_psi d^3 / T / |G|^2."""
    return sum(ir.dim ** 3 / ir.type_index for ir in real_irreps(group)) / len(group) ** 2


def emlp_costs(group, in_dim: int, width: int, out_dim: int, num_layers: int, rows: int, training: bool,
               device=None, expandable: bool = True) -> dict[str, float]:
    """Modelled time (MAC units) of each path for one call on ``rows`` samples (module docstring)."""
    order = len(group)
    rho = flop_ratio(group)
    kind = torch.device(device).type if device is not None else "cpu"
    over = LAYER_OVERHEAD.get(kind, LAYER_OVERHEAD["cuda"])
    dims = [int(in_dim)] + [int(width)] * int(num_layers) + [int(out_dim)]
    layers = list(zip(dims[:-1], dims[1:]))
    B = max(int(rows), 1)
    dense = blocks = 0.0
    for n, m in layers:
        dense += MAC * B * m * n + (EXPAND * order * m * n if training else 0.0)
        blocks += MAC * B * (m * n * rho + COB * 2 * order * (n + m))
    costs = {"blocks": blocks + over["blocks"] * len(layers)}
    if expandable:
        costs["dense"] = dense + over["dense"] * len(layers)
    return costs


def emlp_path(group, in_dim: int, width: int, out_dim: int, num_layers: int, rows: int, training: bool,
              dtype=None, device=None, threads: int | None = None, expandable: bool = True) -> str:
    """"blocks" or "dense": the path of lower modelled time (:func:`emlp_costs`; ties go to "dense").

    ``dtype`` and ``threads`` are part of the interface (the choice may depend on them, never on the machine's
    load); the fitted table does not: the same choice held for float32 and float64 and for 1 and 2 threads.
    """
    costs = emlp_costs(group, in_dim, width, out_dim, num_layers, rows, training, device, expandable)
    return min(costs, key=lambda k: (costs[k], k != "dense"))


def emlp_basis(in_rep, out_rep=None) -> str:
    """The parameterization ``make_emlp(..., basis="auto")`` builds: "isotypic" (:class:`IsotypicEMLP`, whose
    paths :func:`emlp_path` picks per call) for every group and rep."""
    return "isotypic"
