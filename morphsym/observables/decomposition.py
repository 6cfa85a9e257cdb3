"""Isotypic decomposition of signals: a data set x (N, d) split into its components x = sum_psi P_psi x.

P_psi = dim(psi) / (|G| T_psi) sum_g chi_psi(g) rho(g) is the orthogonal projector onto the psi-isotypic subspace
(:func:`morphsym.irreps.isotypic_projector`); the projectors are symmetric, idempotent, mutually orthogonal and
sum to the identity, so the components are orthogonal sample by sample and the energy splits exactly:
||x||^2 = sum_psi ||P_psi x||^2. The trivial component is the G-symmetric part of the signal, the others its
antisymmetric parts (for C2: x = (x + g x)/2 + (x - g x)/2). For an observation spec the projectors are
block-diagonal over the fields, so each field's energy splits too. Affine fields (an offset x0, e.g. ``q_js``
about a reference q0) are decomposed about x0; ``center=True`` decomposes the fluctuation x - mean(x) instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..irreps import isotypic_projector, real_irreps
from ..reps import Rep
from .fields import ObservableError
from .spec import ObservationSpec

__all__ = ["SignalDecomposition", "decompose_signals", "isotypic_projectors", "MAX_COMPONENT_ENTRIES"]

MAX_COMPONENT_ENTRIES = 2**28  # float64 entries of the stored components (2 GiB); beyond: keep_components=False
_CHUNK = 65536


def isotypic_projectors(rep: Rep) -> list[tuple[str, np.ndarray]]:
    """(irrep name, P_psi (d, d) float64) for the irreps that occur in ``rep`` (trivial first).

    Args:
        rep: any rep.

    Returns:
        One ``(name, P_psi)`` per irrep present; the projectors sum to the identity.

    Example:
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import regular
        >>> [(name, P.round(2).tolist()) for name, P in isotypic_projectors(regular(cyclic(2)))]
        [('trivial', [[0.5, 0.5], [0.5, 0.5]]), ('A1', [[0.5, -0.5], [-0.5, 0.5]])]
    """
    if not isinstance(rep, Rep):
        raise ObservableError(f"expected a morphsym Rep, got {type(rep).__name__}")
    out = []
    for ir in real_irreps(rep.group):
        P = isotypic_projector(rep, ir)
        if np.trace(P) > 0.5:
            out.append((ir.name, P))
    return out


@dataclass
class SignalDecomposition:
    """The isotypic components of a data set about ``reference`` (x - reference = components.sum(0)); made by
    :func:`decompose_signals`.

    ``irreps`` names the irreps present; ``components`` (n_irreps, N, d) (None with keep_components=False);
    ``energy[k]`` = mean_n ||P_k (x_n - reference)||^2; ``field_energy[name][k]`` the same over one field's
    coordinates (``fields`` gives the slices; the whole signal is the single field "signal" for a plain rep).

    Attributes:
        irreps: the names of the irreps present.
        energy: (n_irreps,) mean squared norm of each component.
        reference: (d,) the point the signal is decomposed about.
        fields: field name -> slice of the coordinates.
        field_energy: field name -> (n_irreps,) energies over that field.
        components: (n_irreps, N, d) or None.
        n_samples: N.
    """

    irreps: list[str]
    energy: np.ndarray
    reference: np.ndarray
    fields: dict[str, slice]
    field_energy: dict[str, np.ndarray]
    components: np.ndarray | None = None
    n_samples: int = 0
    projectors: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def total_energy(self) -> float:
        return float(self.energy.sum())

    @property
    def fraction(self) -> np.ndarray:
        """Energy share per irrep (sums to 1; zeros for a zero signal)."""
        tot = self.energy.sum()
        return self.energy / tot if tot > 0 else np.zeros_like(self.energy)

    def field_fraction(self, name: str) -> np.ndarray:
        e = self.field_energy[name]
        tot = e.sum()
        return e / tot if tot > 0 else np.zeros_like(e)

    def table(self) -> list[dict]:
        """One row per field: field, dim, energy (total), then the fraction of each irrep."""
        rows = []
        for name, sl in self.fields.items():
            e = self.field_energy[name]
            rows.append({"field": name, "dim": sl.stop - sl.start, "energy": float(e.sum()),
                         **{ir: float(f) for ir, f in zip(self.irreps, self.field_fraction(name))}})
        return rows


def _as_signals(x, dim: int) -> np.ndarray:
    if isinstance(x, (str, bytes)) or x is None:
        raise ObservableError(f"signals must be a numeric array (N, {dim}), got {type(x).__name__}")
    try:
        arr = np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x)
    except (TypeError, ValueError) as exc:
        raise ObservableError(f"signals must be a numeric array (N, {dim}): {exc}") from None
    if arr.dtype.kind not in "fiu":  # bool flags have no energy to split
        raise ObservableError(f"signals must be real numbers (float or int), got dtype {arr.dtype}")
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ObservableError(f"signals must have shape (N, {dim}), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ObservableError("signals are empty (N = 0)")
    arr = arr.astype(np.float64, copy=False)
    bad = ~np.isfinite(arr)
    if bad.any():
        n, j = np.argwhere(bad)[0]
        raise ObservableError(f"signals hold a non-finite value at row {n}, column {j}: {arr[n, j]}")
    return arr


def decompose_signals(x, rep_or_spec: Rep | ObservationSpec, center: bool = False,
                      keep_components: bool = True) -> SignalDecomposition:
    """Split x (N, d) into its isotypic components; see the module docstring.

    Args:
        x: the signals (N, d), NumPy or torch.
        rep_or_spec: a Rep of dim d or an :class:`ObservationSpec` (its offset x0 is the reference unless
            ``center``).
        center: take the data mean's invariant part as the reference instead.
        keep_components: store the (n_irreps, N, d) components; False computes the energies in chunks only.

    Returns:
        A :class:`SignalDecomposition` (energy and energy fraction per irrep, per field, the components).

    Example:
        >>> import numpy as np
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import regular
        >>> x = np.array([[1.0, 1.0], [2.0, -2.0]])            # one symmetric, one antisymmetric sample
        >>> dec = decompose_signals(x, regular(cyclic(2)))
        >>> dec.irreps, dec.energy.tolist()
        (['trivial', 'A1'], [1.0, 4.0])
    """
    if isinstance(rep_or_spec, ObservationSpec):
        rep, fields, offset = rep_or_spec.rep, dict(rep_or_spec.slices), np.asarray(rep_or_spec.offset, np.float64)
    elif isinstance(rep_or_spec, Rep):
        rep, fields, offset = rep_or_spec, {"signal": slice(0, rep_or_spec.dim)}, np.zeros(rep_or_spec.dim)
    else:
        raise ObservableError(f"expected a Rep or an ObservationSpec, got {type(rep_or_spec).__name__}")
    arr = _as_signals(x, rep.dim)
    n, d = arr.shape
    reference = arr.mean(axis=0) if center else offset
    projs = isotypic_projectors(rep)
    k = len(projs)
    if keep_components and k * n * d > MAX_COMPONENT_ENTRIES:
        raise ObservableError(f"{k} components of {n} x {d} signals need {k * n * d * 8 / 2**30:.1f} GiB; "
                              "pass keep_components=False for the energies only")
    comps = np.empty((k, n, d)) if keep_components else None
    sq = np.zeros((k, d))  # per irrep, per coordinate: sum_n (P_k x_n)_j^2
    for s in range(0, n, _CHUNK):
        xc = arr[s:s + _CHUNK] - reference
        for i, (_, P) in enumerate(projs):
            c = xc @ P.T
            sq[i] += np.einsum("nj,nj->j", c, c)
            if comps is not None:
                comps[i, s:s + _CHUNK] = c
    sq /= n
    if not np.isfinite(sq).all():
        raise ObservableError(f"the signals' energies overflow float64 (largest |x - reference| "
                              f"{np.abs(arr - reference).max():.3g}); rescale the signals")
    return SignalDecomposition(irreps=[name for name, _ in projs], energy=sq.sum(axis=1), reference=reference,
                               fields=fields, field_energy={f: sq[:, sl].sum(axis=1) for f, sl in fields.items()},
                               components=comps, n_samples=n, projectors=[P for _, P in projs])
