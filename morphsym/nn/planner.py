"""The one place that decides how an equivariant MLP computes: which model and which exact path (a cost model).

An EMLP in_rep -> (regular(G) * k, sigma) x L -> out_rep can run three exact ways:

* ``"orbit"`` (:class:`~morphsym.nn.EMLP`): orbit coefficients, W gathered per call in training (folded once and
  cached in eval), one ``F.linear`` per layer;
* ``"blocks"`` (:class:`~morphsym.nn.isotypic.IsotypicEMLP`): Schur blocks, hidden layers as block products in
  the isotypic basis (``flop_ratio(G)`` of the dense multiply-adds: 1/|G| for C2, K4, C2^3) with a change of
  basis before and after; the first and last maps as dense products into and out of that layout;
* ``"dense"`` (IsotypicEMLP): W = sum_r A_r (x) S_r expanded from the blocks (per call in training, folded once
  and cached in eval), one ``F.linear`` per layer, like the plain MLP.

Each path's time per call is modelled as a linear function of four counts (:func:`emlp_features`) with the
constants of :data:`COSTS` (microseconds; fitted by least squares on relative error to interleaved medians of
``morphsym bench planner`` on the 2-core CPU, docs/isotypic.md):

    t = kernels * c_kernel + weights * c_weight + macs * c_mac + values * c_value

``kernels``: layers (block layers of groups with irreps other than real 1-d ones count one per irrep);
``weights``: weight entries each call reads (the expanded or folded W; the block path's edge maps and blocks)
and, in training, expands and updates;
``macs``: multiply-adds of the products; ``values``: activation values touched outside the products (the changes
of basis of the block path). :func:`emlp_path` (per call of an IsotypicEMLP) and :func:`emlp_basis`
(``make_emlp(..., basis="auto")``, for the training batch) take the cheapest. Inputs: shapes, group, mode, dtype,
device and a thread count fixed when the model is built -- never the machine's momentary load, so one model
computes the same bits whatever else runs (``morphsym.workers``' adaptive threading changes torch's thread
count between epochs, never a model's path).
"""

from __future__ import annotations

from ..irreps import real_irreps

__all__ = ["EMLP_PATHS", "COSTS", "ORBIT_MARGIN", "flop_ratio", "emlp_features", "emlp_costs", "emlp_path",
           "emlp_basis"]

#: the paths of an IsotypicEMLP: "auto" asks :func:`emlp_path`
EMLP_PATHS = ("auto", "blocks", "dense")

#: (c_kernel, c_weight, c_mac, c_value) in microseconds per mode and path, CPU (fitted, see the module docstring);
#: "mlp" is the plain model's fit, kept for the benchmark's comparison
COSTS: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "train": {"mlp": (146.0, 4.14e-3, 1.04e-4, 1.15e-3), "orbit": (259.0, 2.28e-3, 1.15e-4, 2.31e-4),
              "blocks": (430.0, 1.03e-2, 9.41e-5, 6.54e-4), "dense": (358.0, 5.34e-3, 1.05e-4, 1.39e-3)},
    "eval": {"mlp": (13.0, 0.0, 4.25e-5, 1.17e-4), "orbit": (12.8, 0.0, 4.19e-5, 5.71e-5),
             "blocks": (47.5, 8.17e-3, 3.74e-5, 4.39e-4), "dense": (16.5, 0.0, 4.33e-5, 5.61e-4)},
}


#: make_emlp(basis="auto") builds the IsotypicEMLP unless the orbit EMLP's modelled train step is this many times
#: cheaper: within the margin the IsotypicEMLP's two paths make it the better model for inference too
ORBIT_MARGIN = 1.05


def flop_ratio(group) -> float:
    """Block multiply-adds / dense multiply-adds for regular(G) * k -> regular(G) * k: sum_psi d^3 / T / |G|^2."""
    return sum(ir.dim ** 3 / ir.type_index for ir in real_irreps(group)) / len(group) ** 2


def _group_shape(group) -> tuple[int, float, int]:
    """(|G|, flop ratio, block products per hidden layer: 1 for real 1-d irreps only, else one per irrep)."""
    irreps = real_irreps(group)
    uniform = all(ir.dim == 1 and ir.type_index == 1 for ir in irreps)
    return len(group), flop_ratio(group), 1 if uniform else len(irreps)


def emlp_features(path: str, group, in_dim: int, width: int, out_dim: int, num_layers: int, rows: int,
                  training: bool) -> tuple[float, float, float, float]:
    """(kernels, weights, macs, values) of one call of ``path`` ("mlp", "orbit", "blocks", "dense")."""
    order, rho, products = _group_shape(group)
    dims = [int(in_dim)] + [int(width)] * int(num_layers) + [int(out_dim)]
    layers = list(zip(dims[:-1], dims[1:]))
    hidden = layers[1:-1]
    B = max(int(rows), 1)
    entries = sum(n * m for n, m in layers)
    if path == "blocks" and hidden:
        edges = entries - sum(n * m for n, m in hidden)
        kernels = 2 + products * len(hidden)
        weights = edges + sum(n * m for n, m in hidden) / order
        macs = B * (edges + rho * sum(n * m for n, m in hidden))
        values = B * sum(4 * order * n for n, _ in hidden)
        return float(kernels), float(weights), float(macs), float(values)
    weights = entries
    return float(len(layers)), float(weights), float(B * entries), float(B * int(num_layers) * int(width))


def emlp_costs(group, in_dim: int, width: int, out_dim: int, num_layers: int, rows: int, training: bool,
               paths=("orbit", "blocks", "dense")) -> dict[str, float]:
    """Modelled microseconds per call of each of ``paths`` (module docstring)."""
    table = COSTS["train" if training else "eval"]
    out = {}
    for p in paths:
        f = emlp_features(p, group, in_dim, width, out_dim, num_layers, rows, training)
        out[p] = sum(a * b for a, b in zip(f, table[p]))
    return out


def emlp_path(group, in_dim: int, width: int, out_dim: int, num_layers: int, rows: int, training: bool,
              dtype=None, device=None, threads: int | None = None, expandable: bool = True) -> str:
    """"blocks" or "dense" for one IsotypicEMLP call: the lower modelled time (ties: "dense").

    ``dtype``, ``device`` and ``threads`` are part of the interface, never the machine's load; the fitted table
    is the CPU's for float32 and holds for 1 and 2 threads (docs/isotypic.md); other devices use it as is.
    Without the expansion constants (``expandable`` False: huge non-copies reps) only "blocks" exists.
    """
    if not expandable:
        return "blocks"
    c = emlp_costs(group, in_dim, width, out_dim, num_layers, rows, training, ("blocks", "dense"))
    return "blocks" if c["blocks"] < c["dense"] else "dense"


def emlp_basis(group, in_dim: int, width: int, out_dim: int, num_layers: int, batch: int, signed_perm: bool,
               dtype=None, device=None, threads: int | None = None) -> str:
    """The model ``make_emlp(..., basis="auto")`` builds for training batches of ``batch``: "isotypic" (an
    IsotypicEMLP, whose path :func:`emlp_path` picks per call) unless the orbit EMLP's modelled train step is
    cheaper than both of its paths by more than ``ORBIT_MARGIN``; always "isotypic" for reps that are not signed
    permutations (no orbit basis)."""
    if not signed_perm:
        return "isotypic"
    c = emlp_costs(group, in_dim, width, out_dim, num_layers, batch, True)
    return "isotypic" if min(c["blocks"], c["dense"]) <= ORBIT_MARGIN * c["orbit"] else "orbit"
