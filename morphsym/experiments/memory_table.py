"""Memory of the contact E-CNN's equivariant layers (supp. table 1): dense rho_W and B vs what morphsym stores.

For a layer W: R^n -> R^m under G = C2 with regular hidden reps, r = dim Hom_G = mn / |G| (supp. eq. 13).
Dense storage: rho_W(g) = rho_out(g) (x) rho_in(g) in R^{mn x mn} for all g, |G| (mn)^2 floats, and
B in R^{mn x r}, mn r floats. morphsym stores neither: the reps are signed permutations (|G| (n + m) indices)
and B is one signed int32 orbit index per weight entry (4 mn bytes; entries are +-1, so no values).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

__all__ = ["PAPER_TABLE_1", "LAYERS", "MemoryRow", "memory_table", "format_table", "human_bytes"]

FLOAT32_BYTES = 4
#: bytes per stored float implied by the paper's figures (e.g. 54 x 64 conv: 2 (3456)^2 * 32 = 764.41M)
PAPER_BYTES_PER_FLOAT = 32

#: The contact E-CNN layers of the paper's supp. table 1: (kind, n, m)
LAYERS: list[tuple[str, int, int]] = [
    ("conv1d", 54, 64), ("conv1d", 64, 64), ("conv1d", 64, 128), ("conv1d", 128, 128),
    ("linear", 4736, 2048), ("linear", 2048, 512), ("linear", 512, 16),
]

#: The paper's numbers (supp. table 1), bytes, copied verbatim: (n, m) -> (dense rho_W, dense B, sparse rho_W,
#: sparse B). These are the PAPER's values, kept only as reference; morphsym's own figures are measured.
PAPER_TABLE_1: dict[tuple[int, int], tuple[float, float, float, float]] = {
    (54, 64): (764.41e6, 191.10e6, 221.18e3, 110.59e3),
    (64, 64): (1.07e9, 268.43e6, 262.14e3, 131.07e3),
    (64, 128): (4.29e9, 1.07e9, 524.28e3, 262.14e3),
    (128, 128): (17.18e9, 4.29e9, 1.04e6, 524.28e3),
    (4736, 2048): (6.02e15, 1.50e15, 620.75e6, 310.37e6),
    (2048, 512): (70.36e12, 17.59e12, 67.10e6, 33.55e6),
    (512, 16): (4.29e9, 1.07e9, 524.28e3, 262.14e3),
}

EXPLANATION = (
    "paper = 8x the fp32 dense figures: it counts {pb} bytes per float (32 bits read as bytes); "
    "sparse rho_W: paper stores |G| mn nonzeros, morphsym only the perms of rho_in, rho_out; "
    "sparse B: paper mn nonzeros x {pb} B, morphsym one int32 orbit index per entry (values are +-1)"
)


@dataclass
class MemoryRow:
    kind: str
    n: int
    m: int
    group_order: int
    r: int  #: measured number of coefficients (per tap for conv)
    dense_rho_W_bytes: int  #: |G| (mn)^2 * 4
    dense_B_bytes: int  #: mn r * 4
    stored_basis_bytes: int  #: layer.stored_bytes(), measured
    stored_rep_bytes: int  #: perms + signs of rho_in, rho_out, measured
    parameter_bytes: int  #: trainable coefficients (weight + bias), measured
    paper_dense_rho_W: float
    paper_dense_B: float
    paper_sparse_rho_W: float
    paper_sparse_B: float
    build_seconds: float
    note: str

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def human_bytes(x: float) -> str:
    """1234567 -> '1.23M' (decimal prefixes, as the paper)."""
    for unit, scale in (("P", 1e15), ("T", 1e12), ("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(x) >= scale:
            return f"{x / scale:.2f}{unit}"
    return f"{x:.0f}"


def _rep_bytes(rep) -> int:
    return int(rep.perms.nbytes + rep.signs.nbytes) if rep.is_signed_perm else int(rep.matrices().nbytes)


def _note(kind: str, n: int, m: int, paper, dense_rho: int, dense_b: int, stored: int, rep_bytes: int) -> str:
    p_rho, p_b, p_srho, p_sb = paper
    return (f"dense: paper/fp32 = {p_rho / dense_rho:.1f}x, {p_b / dense_b:.1f}x (paper counts "
            f"{PAPER_BYTES_PER_FLOAT} B/float); stored B: {human_bytes(stored)} = 4 B x mn index vs paper "
            f"{human_bytes(p_sb)}; rho_W: {human_bytes(rep_bytes)} of perms vs paper {human_bytes(p_srho)}")


def memory_table(layers: list[tuple[str, int, int]] | None = None, kernel_size: int = 3,
                 progress: bool = True) -> list[MemoryRow]:
    """Build each layer (C2, regular reps: n/2 and m/2 copies) and measure what it stores."""
    import torch
    from tqdm import tqdm

    from ..groups import cyclic
    from ..nn import EquivariantConv1d, EquivariantLinear
    from ..reps import copies, regular

    G = cyclic(2)
    reg = regular(G)
    rows = []
    layers = LAYERS if layers is None else list(layers)
    if not layers:
        raise ValueError("memory_table: layers is empty (None gives the paper's table)")
    for kind, n, m in tqdm(layers, desc="memory table", disable=not progress):
        if kind not in ("conv1d", "linear"):
            raise ValueError(f"unknown layer kind {kind!r}; use 'conv1d' or 'linear'")
        if n % len(G) or m % len(G) or n <= 0 or m <= 0:
            raise ValueError(f"layer {kind} {n} -> {m}: dimensions must be positive multiples of |G| = {len(G)}")
        rin, rout = copies(reg, n // len(G)), copies(reg, m // len(G))
        t0 = time.perf_counter()
        with torch.no_grad():
            layer = (EquivariantConv1d(rin, rout, kernel_size) if kind == "conv1d" else EquivariantLinear(rin, rout))
        seconds = time.perf_counter() - t0
        r = int(layer.num_params)
        mn = n * m
        dense_rho = len(G) * mn * mn * FLOAT32_BYTES
        dense_b = mn * r * FLOAT32_BYTES
        stored = int(layer.stored_bytes())
        rep_bytes = _rep_bytes(rin) + _rep_bytes(rout)
        params = sum(p.numel() * p.element_size() for p in layer.parameters())
        paper = PAPER_TABLE_1.get((n, m), (float("nan"),) * 4)
        rows.append(MemoryRow(kind, n, m, len(G), r, dense_rho, dense_b, stored, rep_bytes, params, *paper,
                              seconds, _note(kind, n, m, paper, dense_rho, dense_b, stored, rep_bytes)))
        del layer
    return rows


def format_table(rows: list[MemoryRow]) -> str:
    """A plain-text table: fp32 dense figures, the paper's figures, and morphsym's measured storage."""
    head = (f"{'layer':7s} {'n':>5s} {'m':>5s} {'r':>9s} | {'dense rho_W':>11s} {'dense B':>9s} | "
            f"{'paper rho_W':>11s} {'paper B':>9s} {'paper sp.rho':>12s} {'paper sp.B':>10s} | "
            f"{'stored B':>9s} {'stored reps':>11s} {'params':>9s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.kind:7s} {r.n:5d} {r.m:5d} {r.r:9d} | {human_bytes(r.dense_rho_W_bytes):>11s} "
            f"{human_bytes(r.dense_B_bytes):>9s} | {human_bytes(r.paper_dense_rho_W):>11s} "
            f"{human_bytes(r.paper_dense_B):>9s} {human_bytes(r.paper_sparse_rho_W):>12s} "
            f"{human_bytes(r.paper_sparse_B):>10s} | {human_bytes(r.stored_basis_bytes):>9s} "
            f"{human_bytes(r.stored_rep_bytes):>11s} {human_bytes(r.parameter_bytes):>9s}")
    lines.append("")
    lines.append("dense = fp32 (4 B/float), computed; paper = supp. table 1 as printed; stored = measured from the "
                 "built morphsym layers (stored_bytes(), rep perms/signs, coefficient tensors).")
    lines.append("Why they differ: " + EXPLANATION.format(pb=PAPER_BYTES_PER_FLOAT) + ".")
    return "\n".join(lines)
