"""CoM momentum dataset: x = [q_js - q0, v_js], y = h = A_G(q) v = [l, k] (Pinocchio), cached as NPZ.

Base fixed at the identity with zero base velocity; joint positions uniform within the joint limits,
velocities uniform within +-velocity limits (as the robot's samplers define them). Group action:
``rho_x(g) = rho_Q(g) (+) rho_TqQ(g)`` on x (linear because q0 is subtracted) and
``rho_y(g) = R (+) det(R) R`` on y, with R = rho_E3(g) (k is a pseudo-vector).

Targets are made exactly equivariant by ``symmetrize``:
``"model"`` (default) computes h on the robot model made exactly G-symmetric (``morphsym.robots.symmetrize``);
``"orbit"`` replaces each target by its orbit average ``y(x) = 1/|G| sum_g rho_y(g)^-1 h(rho_x(g) x)``
(the paper's choice, supp. E.3.2); ``"none"`` keeps the raw, approximately equivariant targets.

The cache is keyed by content: ``sha256`` of the robot model's kinematic and inertial parameters
(:func:`model_fingerprint`: joint types, parents, placements, axes, masses, CoMs, inertias, limits) and of
every generation parameter, so an edited URDF gets a new data set. Files are written only under the cache
folder; a cached file with NaN / inf is refused naming the file.
"""

from __future__ import annotations

import hashlib
import json
import re
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ...groups import FiniteGroup
from ...io import load_npz, parse_json, save_npz
from ...reps import Rep, direct_sum
from ...robots.symmetry import RobotSymmetry
from .robot import MomentumRobot, load_momentum_robot

__all__ = ["DatasetSpec", "ComDataset", "load_dataset", "generate_dataset", "output_rep", "input_rep",
           "SYMMETRIZE_MODES", "DEFAULT_SAMPLES", "split_indices", "DEFAULT_CACHE", "save_dataset",
           "read_dataset", "model_fingerprint", "robot_fingerprint", "cache_path"]

SYMMETRIZE_MODES = ("model", "orbit", "none")
DEFAULT_SAMPLES = {"solo": 100_000, "atlas": 500_000}
DEFAULT_CACHE = Path("~/.cache/morphsym/com").expanduser()
FORMAT_VERSION = 2  # 2: content-keyed (model fingerprint in the key)


@dataclass(frozen=True)
class DatasetSpec:
    """The parameters a dataset is a pure function of (they form its cache key).

    ``model_hash`` is the robot model's :func:`model_fingerprint`; ``None`` means "compute it from
    ``robot``" (bundled name or URDF path, loaded with :func:`morphsym.robots.load_robot`).
    """

    robot: str
    group: str
    samples: int
    seed: int = 0
    symmetrize: str = "model"
    model_hash: str | None = None
    floating_base: bool | None = None  # None: as load_robot decides (bundled entry / URDF root link)

    def __post_init__(self):
        if self.symmetrize not in SYMMETRIZE_MODES:
            raise ValueError(f"unknown symmetrize mode {self.symmetrize!r}; choose from {SYMMETRIZE_MODES}")
        if int(self.samples) < 10:
            raise ValueError(f"need at least 10 samples, got {self.samples}")

    def resolved(self) -> DatasetSpec:
        """This spec with ``model_hash`` filled in (loads the robot model when it is None)."""
        if self.model_hash:
            return self
        return replace(self, model_hash=robot_fingerprint(self.robot, self.floating_base))

    @property
    def key(self) -> str:
        """File-name-safe cache key: readable parameters plus a hash of all of them and of the model."""
        spec = self.resolved()
        params = asdict(spec)
        if spec.floating_base is None:  # the default: the key of a spec without the flag is unchanged
            del params["floating_base"]
        blob = json.dumps({**params, "robot": _display_name(spec.robot), "v": FORMAT_VERSION}, sort_keys=True)
        digest = hashlib.sha256(blob.encode()).hexdigest()[:16]
        base = "" if spec.floating_base is None else ("-floating" if spec.floating_base else "-fixed")
        return (f"{_safe(_display_name(spec.robot))}{base}-{_safe(spec.group)}-n{spec.samples}-s{spec.seed}-"
                f"{spec.symmetrize}-{digest}")


def _display_name(robot: str) -> str:
    """A bundled name as given; a URDF path by its file stem (the path itself is not part of the key)."""
    s = str(robot)
    return Path(s).stem if ("/" in s or "\\" in s or s.lower().endswith((".urdf", ".xml"))) else s


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+=-]", "_", str(text))[:48] or "_"


def _floats_bytes(*arrays) -> bytes:
    """Canonical bytes of float arrays (float64, -0.0 folded into 0.0, NaN kept as one pattern)."""
    return b"".join((np.asarray(a, dtype=np.float64).reshape(-1) + 0.0).tobytes() for a in arrays)


def model_fingerprint(model) -> str:
    """sha256 (hex) of a Pinocchio model's kinematic and inertial parameters.

    Per joint: name, type (``shortname``, which includes a revolute joint's axis letter), parent, placement
    (4 x 4), motion-subspace axes (``S`` at the neutral configuration), the body's mass, centre of mass and
    rotational inertia; plus nq, nv and the position, velocity and effort limits. Anything that changes
    centroidal momentum or the samplers changes the fingerprint.
    """
    import pinocchio as pin

    h = hashlib.sha256()
    h.update(f"nq={model.nq};nv={model.nv};nj={model.njoints}".encode())
    data = model.createData()
    q0 = pin.neutral(model)
    pin.computeJointJacobians(model, data, q0)
    for j in range(model.njoints):
        jm = model.joints[j]
        inertia = model.inertias[j]
        h.update(f"|{model.names[j]}:{jm.shortname()}:{model.parents[j]}:{jm.nq}:{jm.nv}".encode())
        h.update(_floats_bytes(model.jointPlacements[j].homogeneous, inertia.mass, inertia.lever,
                               inertia.inertia))
        if j > 0 and jm.nv:
            h.update(_floats_bytes(data.joints[j].S))
    h.update(_floats_bytes(model.lowerPositionLimit, model.upperPositionLimit, model.velocityLimit,
                           model.effortLimit))
    return h.hexdigest()


def robot_fingerprint(robot: str, floating_base: bool | None = None) -> str:
    """:func:`model_fingerprint` of the robot ``robot`` (bundled name or URDF path) as the experiment loads it
    (``floating_base`` as in :func:`morphsym.robots.load_robot`)."""
    from ...robots import load_robot

    return model_fingerprint(load_robot(robot, floating_base=floating_base).model)


def cache_path(spec: DatasetSpec, cache_dir: str | Path) -> Path:
    """Where ``spec`` is cached: always directly inside ``cache_dir``, whatever ``spec.robot`` is."""
    return Path(cache_dir).expanduser() / f"{spec.key}.npz"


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
        robot = load_momentum_robot(spec.robot, spec.group, symmetrized=spec.symmetrize == "model",
                                    floating_base=spec.floating_base)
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
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError(f"{spec.robot}: the generated CoM data set holds NaN or inf (check the model's "
                         "inertias and joint limits)")
    meta = {"seconds": time.perf_counter() - t0, "robot_name": sym.robot_name, "group": sym.group.name,
            "element_names": list(sym.group.names), "joint_names": list(sym.joint_names),
            "backend": robot.backend, "format_version": FORMAT_VERSION, "model_hash": spec.model_hash}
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
    """Read a file written by :func:`save_dataset`; the group and reps are rebuilt (and checked) from it.

    Refused (``ValueError`` naming the file): unreadable or malformed files, NaN / inf anywhere, shapes or a
    model fingerprint that do not match ``spec``.
    """
    from ...io import FileInputError, NonFiniteDataError

    try:
        z = load_npz(path, finite=True, what="dataset cache")
        meta = parse_json(str(z["meta"]), what="the data set's metadata")
        G = FiniteGroup(z["group_table"], meta["element_names"], name=meta["group"])
        rep_x = _rep_from_arrays(z, "in", G, "x=[q_js,v_js]")
        rep_y = _rep_from_arrays(z, "out", G, "h=[l,k]")
    except (NonFiniteDataError, FileInputError) as exc:
        raise type(exc)(f"{exc}; delete it to regenerate") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"corrupt dataset cache {path}: {exc}; delete it to regenerate") from None
    if z["x"].shape != (spec.samples, rep_x.dim) or z["y"].shape != (spec.samples, 6):
        raise ValueError(f"dataset cache {path} has shapes {z['x'].shape}, {z['y'].shape} that do not match "
                         f"{spec}; delete it to regenerate")
    if spec.model_hash and meta.get("model_hash") != spec.model_hash:
        raise ValueError(f"dataset cache {path} was generated from another robot model (fingerprint "
                         f"{str(meta.get('model_hash'))[:12]}, expected {spec.model_hash[:12]}); delete it")
    return ComDataset(spec, z["x"], z["y"], rep_x, rep_y, meta)


def load_dataset(spec: DatasetSpec, cache_dir: str | Path | None = DEFAULT_CACHE, progress: bool = True,
                 robot: MomentumRobot | None = None) -> ComDataset:
    """The dataset of ``spec`` from ``cache_path(spec, cache_dir)``, generating (and caching) it when missing.

    ``cache_dir=None`` disables the cache. A cached dataset is read without building the symmetric robot
    (only the model is loaded for its fingerprint when ``spec.model_hash`` is None).
    """
    spec = spec.resolved()
    path = None if cache_dir is None else cache_path(spec, cache_dir)
    if path is not None and (path.exists() or path.is_symlink()):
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
