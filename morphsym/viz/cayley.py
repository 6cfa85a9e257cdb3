"""Cayley diagram of a finite group: one node per element, an edge a -> a*s for every generator s.

Edges are coloured by generator, in the generator's element colour (:mod:`morphsym.viz.palette`, the same
as in the orbit picture); nodes are ringed in their element's colour. An involution (s^2 = e) gives an
undirected edge drawn once, other generators give arrows. Nodes are placed on a circle in breadth-first
word order (cyclic groups come out as a regular polygon, K4 as a square).
"""

from __future__ import annotations

import os

import numpy as np

from ..groups import FiniteGroup, GroupError
from .palette import element_colour

__all__ = ["cayley_edges", "cayley_layout", "draw_cayley"]

def cayley_edges(G: FiniteGroup) -> list[tuple[int, int, int]]:
    """Edges (a, a*s, k) of the Cayley graph for the k-th generator s; involutions listed once per pair."""
    if not isinstance(G, FiniteGroup):
        raise GroupError(f"expected a FiniteGroup, got {type(G).__name__}")
    edges = []
    for k, s in enumerate(G.generator_indices):
        involution = G.element_order(s) == 2
        for a in range(len(G)):
            b = int(G.table[a, s])
            if involution and b < a:
                continue
            edges.append((a, b, k))
    return edges


def cayley_layout(G: FiniteGroup) -> np.ndarray:
    """(|G|, 2) node positions: the cycles of the first generator s laid along a circle, or, when <s> has order
    >= 3 and index 2 (e.g. D_n), two concentric rings with a and a*t at the same angle (t outside <s>)."""
    n = len(G)
    if n == 1:
        return np.zeros((1, 2))
    s = G.generator_indices[0]
    k = G.element_order(s)
    if k >= 3 and 2 * k == n:
        return _two_ring_layout(G, s, k)
    order = _circle_order(G)
    angles = np.pi / 2 - 2 * np.pi * np.arange(n) / n
    pos = np.empty((n, 2))
    pos[order] = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return pos


def _two_ring_layout(G: FiniteGroup, s: int, k: int) -> np.ndarray:
    inner = [0]
    while len(inner) < k:
        inner.append(int(G.table[inner[-1], s]))
    t = next(int(g) for g in range(len(G)) if g not in inner)
    pos = np.empty((len(G), 2))
    for j, a in enumerate(inner):
        ang = np.pi / 2 - 2 * np.pi * j / k
        pos[a] = 0.5 * np.array([np.cos(ang), np.sin(ang)])
        pos[int(G.table[a, t])] = 1.0 * np.array([np.cos(ang), np.sin(ang)])
    return pos


def _circle_order(G: FiniteGroup) -> np.ndarray:
    """Walk the first generator's cycles; each next cycle starts at a generator-neighbour of the last node."""
    n = len(G)
    s = G.generator_indices[0]
    seen = np.zeros(n, bool)
    order: list[int] = []
    start = 0
    while start is not None:
        a = start
        while not seen[a]:
            seen[a] = True
            order.append(a)
            a = int(G.table[a, s])
        start = next((int(G.table[order[-1], t]) for t in G.generator_indices[1:]
                      if not seen[int(G.table[order[-1], t])]), None)
        if start is None and not seen.all():
            start = int(next(b for b in G.bfs_order if not seen[b]))
    return np.asarray(order, dtype=np.int64)


def draw_cayley(G: FiniteGroup, path: str | os.PathLike | None = None, *, title: str | None = None,
                dpi: int = 110):
    """Draw the Cayley diagram of ``G``; write a PNG to ``path`` when given. Returns the matplotlib figure."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch

    pos = cayley_layout(G)
    edges = cayley_edges(G)
    fig, ax = plt.subplots(figsize=(4.6, 4.6))
    node_r = 0.12 if len(G) <= 8 else 0.08
    for a, b, k in edges:
        s = G.generator_indices[k]
        colour = element_colour(s)
        directed = G.element_order(s) != 2
        if a == b:  # only when a generator is the identity; never for from_generators groups
            continue
        arrow = FancyArrowPatch(
            pos[a], pos[b], arrowstyle="-|>" if directed else "-", mutation_scale=14, lw=2.0, color=colour,
            shrinkA=node_r * 130, shrinkB=node_r * 130, connectionstyle=f"arc3,rad={0.12 if directed else 0.0}")
        ax.add_patch(arrow)
    for i, (x, y) in enumerate(pos):
        ax.add_patch(plt.Circle((x, y), node_r, fc="white", ec=element_colour(i), lw=2.0, zorder=3))
        ax.text(x, y, G.names[i], ha="center", va="center", fontsize=9 if len(G.names[i]) < 6 else 6, zorder=4)
    handles = [Line2D([0], [0], color=element_colour(s), lw=2.5,
                      label=f"{G.names[s]}" + ("" if G.element_order(s) == 2 else " (arrow)"))
               for k, s in enumerate(G.generator_indices)]
    if handles:
        ax.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, -0.12), ncol=min(4, len(handles)),
                  frameon=False, title="right multiplication by")
    ax.set_title(title or f"Cayley diagram of {G.name} (|G| = {len(G)})")
    ax.set_xlim(-1.3, 1.3)
    ax.set_ylim(-1.3, 1.3)
    ax.set_aspect("equal")
    ax.axis("off")
    from ..io import plain_texts

    plain_texts(fig)  # names are text, never mathtext (before anything draws)
    fig.tight_layout()
    if path is not None:
        from ..io import save_figure

        save_figure(fig, path, dpi=dpi, bbox_inches="tight")
    return fig
