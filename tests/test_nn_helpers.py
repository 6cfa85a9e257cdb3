"""Helpers shared by the tests of morphsym.nn: groups, random signed-permutation reps, group actions."""

from __future__ import annotations

import itertools

import numpy as np
import torch

from morphsym import groups, reps


def all_groups():
    c2 = groups.cyclic(2)
    return {
        "C2": c2,
        "C3": groups.cyclic(3),
        "K4": groups.klein4(),
        "D4": groups.dihedral(4),
        "C2xC2xC2": groups.direct_product(c2, groups.direct_product(groups.cyclic(2), groups.cyclic(2))),
    }


def sign_characters(G) -> list[np.ndarray]:
    """All homomorphisms G -> {+1, -1} (as arrays over element indices)."""
    out = []
    gens = G.generator_indices
    for choice in itertools.product((1, -1), repeat=len(gens)):
        chi = np.ones(len(G), np.int64)
        for a in range(len(G)):
            for k in G.word(a):
                chi[a] *= choice[k]
        if np.array_equal(chi[G.table], chi[:, None] * chi[None, :]):
            out.append(chi)
    return out


def sign_rep(G, chi) -> reps.Rep:
    return reps.Rep(G, perms=np.zeros((len(G), 1), np.int64), signs=chi[:, None])


def conjugate(rep: reps.Rep, rng) -> reps.Rep:
    """P rho(g) P^T for a random signed permutation P (still a signed-permutation rep)."""
    d = rep.dim
    P = np.zeros((d, d))
    P[np.arange(d), rng.permutation(d)] = rng.choice([-1.0, 1.0], size=d)
    return reps.Rep(rep.group, matrices=np.einsum("ij,gjk,lk->gil", P, rep.matrices(), P))


def random_signed_rep(G, rng, max_blocks: int = 3) -> reps.Rep:
    """A random direct sum of regular, trivial, sign and signed-regular blocks, randomly conjugated.

    Sign blocks against trivial blocks produce forced-zero orbits (entries mapped to their own negative).
    """
    chars = sign_characters(G)
    reg = reps.regular(G)
    blocks = []
    for _ in range(int(rng.integers(1, max_blocks + 1))):
        kind = int(rng.integers(4))
        chi = chars[int(rng.integers(len(chars)))]
        if kind == 0:
            blocks.append(reg)
        elif kind == 1:
            blocks.append(reps.trivial(G))
        elif kind == 2:
            blocks.append(sign_rep(G, chi))
        else:
            blocks.append(reps.tensor(reg, sign_rep(G, chi)))
    return conjugate(reps.direct_sum(*blocks), rng)


def act(rep: reps.Rep, g: int, x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """rho(g) x along ``dim`` of a torch tensor."""
    M = torch.as_tensor(rep.matrix(g), dtype=x.dtype)
    x = x.movedim(dim, -1)
    return (x @ M.T).movedim(-1, dim)


def equivariance_errors(f, in_rep, out_rep, x, dim: int = -1) -> list[float]:
    """||f(rho_in(g) x) - rho_out(g) f(x)|| / ||f(x)|| for every g."""
    with torch.no_grad():
        y = f(x)
        scale = max(float(y.norm()), 1e-12)
        return [float((f(act(in_rep, g, x, dim)) - act(out_rep, g, y, dim)).norm()) / scale
                for g in range(len(in_rep.group))]
