"""The one place that decides how equivariant layers and MLPs compute: which model and which exact path.

Two cost models live here: :func:`linear_path`, the training path of one orbit-basis ``EquivariantLinear``
(gather, lift, output-side lift, block lift; values touched, bottom of this module), and the EMLP model below.

An EMLP in_rep -> (regular(G) * k, sigma) x L -> out_rep can run three exact ways:

* ``"orbit"`` (:class:`~morphsym.nn.EMLP`): orbit coefficients, W gathered per call in training (folded once and
  cached in eval), one ``F.linear`` per layer;
* ``"blocks"`` (:class:`~morphsym.nn.isotypic.IsotypicEMLP`): Schur blocks, hidden layers as block products in
  the isotypic basis (``flop_ratio(G)`` of the dense multiply-adds: 1/|G| for C2, K4, C2^3) with a change of
  basis before and after; the first and last maps as dense products into and out of that layout;
* ``"dense"`` (IsotypicEMLP): W = sum_r A_r (x) S_r expanded from the blocks (per call in training, folded once
  and cached in eval), one ``F.linear`` per layer, like the plain MLP.

Each path's time per call is modelled as a linear function of four counts (:func:`emlp_features`) with the
constants of :data:`COSTS` (microseconds; fitted to interleaved medians of ``morphsym bench planner`` on the
2-core CPU, docs/isotypic.md):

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

__all__ = ["LIFT_ROWS_FACTOR", "OUT_LIFT_FACTOR", "BLOCK_GATHER_FACTOR", "MACS_PER_VALUE", "linear_path",
           "EMLP_PATHS", "COSTS", "ORBIT_MARGIN", "flop_ratio", "emlp_features", "emlp_costs", "emlp_path",
           "emlp_basis"]

#: the paths of an IsotypicEMLP: "auto" asks :func:`emlp_path`
EMLP_PATHS = ("auto", "blocks", "dense")

#: (c_kernel, c_weight, c_mac, c_value) in microseconds per mode and path, CPU: least squares on relative error to
#: ``morphsym bench planner`` medians, then tuned to minimize sum over cells of log(chosen / fastest) (docs/isotypic.md)
COSTS: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "train": {"orbit": (175, 0.00163, 0.000115, 0.00471), "blocks": (287, 0.0109, 0.000148, 0.00112),
             "dense": (185, 0.00487, 0.000127, 0.00479)},
    "eval": {"orbit": (6.84, 0.000119, 3.12e-05, 0.000947), "blocks": (48.5, 0.000383, 5.2e-05, 0.000197),
            "dense": (17.4, 0.000135, 3.11e-05, 0.00114)},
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


# ------------------------------------------------------------------ one orbit-basis layer (EquivariantLinear)
#: train mode takes the cheapest path by a cost model fitted on CPU timings (2 cores): gather
#: LIFT_ROWS_FACTOR * m n, input-side lift N n d_out, output-side lift OUT_LIFT_FACTOR * N (n + m d_in) values
#: touched; ties go to the input-side lift. Refitted on an idle machine (fwd+bwd, median of interleaved trials):
#: the gather's and the lift's overheads over nn.Linear per value are about equal (K4 1024 x 1024 at N = 256:
#: 3.2 vs 3.0 ms; K4 512 x 512: gather 4.2 ms, lift 5.5 ms, so a factor of 2 picked the slower path). The
#: output-side lift scaled poorly over threads when first measured under load, hence its large factor.
LIFT_ROWS_FACTOR = 1.0
OUT_LIFT_FACTOR = 4.0
#: block lift (:mod:`morphsym.nn.blocklift`): values it gathers count BLOCK_GATHER_FACTOR times (forward gather,
#: backward index_add); a multiply-add counts 1 / MACS_PER_VALUE of a value touched. Set from forced-path timings
#: on the loaded 2-core machine (load 8-9, fwd+bwd, batch 1-4096): the block path was 2-10x faster for D4 vectors
#: (300 and 700 copies) and K4 regular -> trivial, and 4-10x slower for a 16384 -> 6 EMLP output layer, whose
#: gathers read the input 6 times; the model picks accordingly. Closer cases are within the machine's noise.
BLOCK_GATHER_FACTOR = 2.0
MACS_PER_VALUE = 64.0


def linear_path(m: int, n: int, rows: int, lift_d_out: int | None, out_lift_d_in: int | None,
                block: tuple[float, float] | None) -> str:
    """The training path of an m x n orbit-basis EquivariantLinear on ``rows`` samples, by values touched:
    "gather" (W formed: LIFT_ROWS_FACTOR m n), "lift" (rows n d_out), "out_lift" (OUT_LIFT_FACTOR rows (n + m d_in))
    or, where no lift applies, "block" (rows (BLOCK_GATHER_FACTOR gathered + macs / MACS_PER_VALUE) per row, against
    the gather plus its product's rows m n / MACS_PER_VALUE); ties go to the lift / block."""
    if block is not None and rows > 0:
        gathered, macs = block
        cost_block = rows * (BLOCK_GATHER_FACTOR * gathered + macs / MACS_PER_VALUE)
        gather = LIFT_ROWS_FACTOR * m * n + rows * m * n / MACS_PER_VALUE
        return "block" if cost_block <= gather else "gather"
    if lift_d_out is None or rows <= 0:
        return "gather"
    costs = {"lift": rows * n * lift_d_out, "gather": LIFT_ROWS_FACTOR * m * n}
    if out_lift_d_in is not None:
        costs["out_lift"] = OUT_LIFT_FACTOR * rows * (n + m * out_lift_d_in)
    return min(costs, key=costs.__getitem__)
