"""CoM momentum dataset: x = [q_js - q0, v_js], y = h = A_G(q) v = [l, k] (Pinocchio), cached as NPZ.

Base fixed at the identity with zero base velocity; joint positions uniform within the joint limits,
velocities uniform within +-velocity limits (as the robot's samplers define them). Group action:
``rho_x(g) = rho_Q(g) (+) rho_TqQ(g)`` on x (linear because q0 is subtracted) and
``rho_y(g) = R (+) det(R) R`` on y, with R = rho_E3(g) (k is a pseudo-vector).

Targets are made exactly equivariant by ``symmetrize``:
``"model"`` (default) computes h on the robot model made exactly G-symmetric (``morphsym.robots.symmetrize``);
``"orbit"`` replaces each target by its orbit average ``y(x) = 1/|G| sum_g rho_y(g)^-1 h(rho_x(g) x)``
(the paper's choice, supp. E.3.2); ``"none"`` keeps the raw, approximately equivariant targets.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ...groups import FiniteGroup
from ...io import load_npz, save_npz
from ...reps import Rep, direct_sum
from ...robots.symmetry import RobotSymmetry
from .robot import MomentumRobot, load_momentum_robot

__all__ = ["DatasetSpec", "ComDataset", "load_dataset", "generate_dataset", "output_rep", "input_rep",
           "SYMMETRIZE_MODES", "DEFAULT_SAMPLES", "split_indices", "DEFAULT_CACHE", "save_dataset",
           "read_dataset"]

SYMMETRIZE_MODES = ("model", "orbit", "none")
DEFAULT_SAMPLES = {"solo": 100_000, "atlas": 500_000}
DEFAULT_CACHE = Path("~/.cache/morphsym/com").expanduser()
FORMAT_VERSION = 1


@dataclass(frozen=True)
class DatasetSpec:
    """The parameters a dataset is a pure function of (they form its cache key)."""

    robot: str
    group: str
    samples: int
    seed: int = 0
    symmetrize: str = "model"

    def __post_init__(self):
        if self.symmetrize not in SYMMETRIZE_MODES:
            raise ValueError(f"unknown symmetrize mode {self.symmetrize!r}; choose from {SYMMETRIZE_MODES}")
        if int(self.samples) < 10:
            raise ValueError(f"need at least 10 samples, got {self.samples}")

    @property
    def key(self) -> str:
        """File-name-safe cache key: readable parameters plus a short hash of them."""
        blob = json.dumps({**asdict(self), "v": FORMAT_VERSION}, sort_keys=True)
        digest = hashlib.sha1(blob.encode()).hexdigest()[:10]
        return f"{self.robot}-{self.group}-n{self.samples}-s{self.seed}-{self.symmetrize}-{digest}"


@dataclass
class ComDataset:
    """Inputs ``x`` (N, nq + nv) and targets ``y`` (N, 6) with their representations."""

    spec: DatasetSpec
    x: np.ndarray
    y: np.ndarray
    in_rep: Rep
    out_rep: Rep
    meta: dict

    def __len__(self) -> int:
        return self.x.shape[0]


def input_rep(sym: RobotSymmetry) -> Rep:
    """rho_x = rho_Q (+) rho_TqQ on [q_js - q0, v_js]."""
    return direct_sum(sym.rep_Q, sym.rep_TqQ, name="x=[q_js,v_js]")


def output_rep(sym: RobotSymmetry) -> Rep:
    """rho_y(g) = R (+) det(R) R on h = [l, k], R = rho_E3(g)."""
    R = sym.rep_E3.matrices()
    det = np.linalg.det(R)
    m = np.zeros((len(R), 6, 6))
    m[:, :3, :3] = R
    m[:, 3:, 3:] = det[:, None, None] * R
    return Rep(sym.group, matrices=m, name="h=[l,k]")


def split_indices(n: int, seed: int, fractions=(0.70, 0.15, 0.15)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A seeded random 70/15/15 partition of range(n) into (train, val, test) index arrays."""
    perm = np.random.default_rng([int(seed), 7]).permutation(n)
    n_tr = int(round(fractions[0] * n))
    n_va = int(round(fractions[1] * n))
    return perm[:n_tr], perm[n_tr:n_tr + n_va], perm[n_tr + n_va:]


def generate_dataset(spec: DatasetSpec, robot: MomentumRobot | None = None, progress: bool = True,
                     chunk: int = 4096) -> ComDataset:
    """Sample (q, v) and compute the targets; see the module docstring for ``spec.symmetrize``."""
    t0 = time.perf_counter()
    if robot is None:
        robot = load_momentum_robot(spec.robot, spec.group, symmetrized=spec.symmetrize == "model")
    rng = np.random.default_rng(int(spec.seed))
    n = int(spec.samples)
    q = robot.random_q_js(n, rng)
    v = robot.random_v_js(n, rng)
    sym = robot.symmetry
    full = robot.full_symmetry  # orbit averaging over the whole group keeps subgroup data identical
    full_out = output_rep(full)
    elements = range(len(full.group)) if spec.symmetrize == "orbit" else [0]
    y = np.zeros((n, 6))
    bar = _bar(progress, total=n * len(elements), desc=f"CoM momentum {spec.robot} ({n} samples)")
    for g in elements:
        qg, vg = (q, v) if g == 0 else (full.act_q(g, q), full.act_v(g, v))
        hg = np.empty((n, 6))
        for i in range(0, n, chunk):
            hg[i:i + chunk] = robot.centroidal_momentum(qg[i:i + chunk], vg[i:i + chunk])
            if bar is not None:
                bar.update(min(chunk, n - i))
        y += full_out.apply(int(full.group.inverse_index[g]), hg)
    if bar is not None:
        bar.close()
    y /= len(elements)
    x = np.concatenate([q - sym.q0, v], axis=1)
    meta = {"seconds": time.perf_counter() - t0, "robot_name": sym.robot_name, "group": sym.group.name,
            "element_names": list(sym.group.names), "joint_names": list(sym.joint_names),
            "backend": robot.backend, "format_version": FORMAT_VERSION}
    return ComDataset(spec, x, y, input_rep(sym), output_rep(sym), meta)


def _rep_arrays(prefix: str, rep: Rep) -> dict[str, np.ndarray]:
    if rep.is_signed_perm:
        return {f"{prefix}_perms": rep.perms, f"{prefix}_signs": rep.signs}
    return {f"{prefix}_matrices": rep.matrices()}


def _rep_from_arrays(z: dict, prefix: str, G: FiniteGroup, name: str) -> Rep:
    if f"{prefix}_perms" in z:
        return Rep(G, perms=z[f"{prefix}_perms"], signs=z[f"{prefix}_signs"], name=name)
    return Rep(G, matrices=z[f"{prefix}_matrices"], name=name)


def save_dataset(path: str | Path, ds: ComDataset) -> Path:
    """Write ``ds`` (data, group table and both reps, meta as JSON) to one NPZ file, atomically."""
    G = ds.in_rep.group
    return save_npz(path, x=ds.x, y=ds.y, group_table=G.table, meta=np.array(json.dumps(ds.meta)),
                    **_rep_arrays("in", ds.in_rep), **_rep_arrays("out", ds.out_rep))


def read_dataset(path: str | Path, spec: DatasetSpec) -> ComDataset:
    """Read a file written by :func:`save_dataset`; the group and reps are rebuilt (and checked) from it."""
    try:
        z = load_npz(path)
        meta = json.loads(str(z["meta"]))
        G = FiniteGroup(z["group_table"], meta["element_names"], name=meta["group"])
        rep_x = _rep_from_arrays(z, "in", G, "x=[q_js,v_js]")
        rep_y = _rep_from_arrays(z, "out", G, "h=[l,k]")
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"corrupt dataset cache {path}: {exc}; delete it to regenerate") from None
    if z["x"].shape != (spec.samples, rep_x.dim) or z["y"].shape != (spec.samples, 6):
        raise ValueError(f"dataset cache {path} has shapes {z['x'].shape}, {z['y'].shape} that do not match "
                         f"{spec}; delete it to regenerate")
    return ComDataset(spec, z["x"], z["y"], rep_x, rep_y, meta)


def load_dataset(spec: DatasetSpec, cache_dir: str | Path | None = DEFAULT_CACHE, progress: bool = True,
                 robot: MomentumRobot | None = None) -> ComDataset:
    """The dataset of ``spec`` from ``cache_dir/<key>.npz``, generating (and caching) it when missing.

    ``cache_dir=None`` disables the cache. A cached dataset is read without loading the robot.
    """
    path = None if cache_dir is None else Path(cache_dir).expanduser() / f"{spec.key}.npz"
    if path is not None and path.exists():
        return read_dataset(path, spec)
    ds = generate_dataset(spec, robot, progress=progress)
    if path is not None:
        save_dataset(path, ds)
    return ds


def _bar(progress: bool, total: int, desc: str):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="sample", leave=False)
