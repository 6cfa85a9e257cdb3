"""What a robot looks like: its visual meshes (decimated for drawing) or a link/joint skeleton.

A :class:`RobotGeometry` holds, per visual geometry object, its parent joint, its placement in that joint's
frame and a triangle mesh in local coordinates; :meth:`RobotGeometry.world_meshes` poses them by forward
kinematics, ``x_world = oMi[joint] * placement * (scale * x_local)``. Without meshes, :func:`skeleton` gives
line segments between consecutive joint origins and out to every frame (feet, fingertips).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["MeshPart", "RobotGeometry", "decimate", "skeleton", "load_geometry", "primitive_mesh",
           "visual_model_from_urdf"]

MAX_FACES_PER_PART = 1500


@dataclass
class MeshPart:
    """One visual part: ``vertices`` (V, 3) and ``faces`` (F, 3) in the frame ``placement`` of ``joint``."""

    name: str
    joint: int
    placement: np.ndarray  # (4, 4) homogeneous transform joint -> part
    vertices: np.ndarray
    faces: np.ndarray


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int = MAX_FACES_PER_PART):
    """Vertex-clustering decimation: snap vertices to a grid (coarsened until <= max_faces faces), merge, drop
    degenerate triangles. Keeps the silhouette, which is all a 3-D sketch needs."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= max_faces:
        return vertices, faces
    extent = float(np.ptp(vertices, axis=0).max()) or 1.0
    cells = 64
    while cells >= 4:
        key = np.floor((vertices - vertices.min(0)) / (extent / cells)).astype(np.int64)
        _, inverse = np.unique(key, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        f = inverse[faces]
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        f = f[keep]
        _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)  # drop duplicates, keep winding
        f = f[np.sort(first)]
        if len(f) <= max_faces:
            nv = inverse.max() + 1
            sums = np.zeros((nv, 3))
            np.add.at(sums, inverse, vertices)
            counts = np.bincount(inverse, minlength=nv)[:, None]
            return sums / counts, f
        cells //= 2
    return vertices, faces[:max_faces]


def primitive_mesh(geometry) -> tuple[np.ndarray, np.ndarray] | None:
    """Triangle mesh of a coal primitive (box, sphere, cylinder, capsule); None for other shapes."""
    import trimesh

    kind = type(geometry).__name__
    if kind == "Box":
        m = trimesh.creation.box(extents=2 * np.asarray(geometry.halfSide))
    elif kind == "Sphere":
        m = trimesh.creation.icosphere(subdivisions=1, radius=float(geometry.radius))
    elif kind == "Cylinder":
        m = trimesh.creation.cylinder(radius=float(geometry.radius), height=2 * float(geometry.halfLength),
                                      sections=16)
    elif kind == "Capsule":
        m = trimesh.creation.capsule(radius=float(geometry.radius), height=2 * float(geometry.halfLength), count=[8, 8])
    else:
        return None
    return np.asarray(m.vertices), np.asarray(m.faces)


def _coal_mesh(geometry, max_faces: int = MAX_FACES_PER_PART) -> tuple[np.ndarray, np.ndarray] | None:
    """Triangles of a coal BVH model (the mesh Pinocchio itself loaded, scale applied): DAE without pycollada."""
    if not (hasattr(geometry, "vertices") and hasattr(geometry, "num_tris")) or geometry.num_tris == 0:
        return None
    v = np.asarray(geometry.vertices(), dtype=np.float64).reshape(-1, 3)
    tris = (geometry.tri_indices(i) for i in range(geometry.num_tris))
    f = np.array([[t[0], t[1], t[2]] for t in tris], dtype=np.int64)
    return decimate(v, f, max_faces)


def _load_mesh(path: str, scale, max_faces: int = MAX_FACES_PER_PART) -> tuple[np.ndarray, np.ndarray] | None:
    import trimesh

    if not path or not os.path.isfile(path):
        return None
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception:  # noqa: BLE001 - an unreadable mesh falls back to the skeleton
        return None
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        return None
    v, f = decimate(np.asarray(mesh.vertices) * np.asarray(scale, dtype=np.float64), np.asarray(mesh.faces),
                    max_faces)
    return v, f


class RobotGeometry:
    """Visual parts of a Pinocchio model, posed by forward kinematics."""

    def __init__(self, model, parts: list[MeshPart]):
        self.model = model
        self.parts = parts

    @property
    def has_meshes(self) -> bool:
        return bool(self.parts)

    def world_meshes(self, data) -> list[tuple[np.ndarray, np.ndarray]]:
        """(vertices_world, faces) per part, from ``data.oMi`` filled by ``pinocchio.forwardKinematics``."""
        out = []
        for p in self.parts:
            T = data.oMi[p.joint].homogeneous @ p.placement
            out.append((p.vertices @ T[:3, :3].T + T[:3, 3], p.faces))
        return out


def load_geometry(model, visual_model=None, max_faces: int = MAX_FACES_PER_PART) -> RobotGeometry:
    """Mesh parts from a Pinocchio ``GeometryModel``: mesh files via trimesh, else the BVH Pinocchio loaded (e.g.
    DAE), else coal primitives (box, sphere, cylinder, capsule); no parts when ``visual_model`` is None."""
    parts: list[MeshPart] = []
    if visual_model is not None:
        for obj in visual_model.geometryObjects:
            path = getattr(obj, "meshPath", "")
            mesh = _load_mesh(path, getattr(obj, "meshScale", np.ones(3)), max_faces) if path else None
            if mesh is None:
                mesh = _coal_mesh(obj.geometry, max_faces) or primitive_mesh(obj.geometry)
            if mesh is None:
                continue
            parts.append(MeshPart(obj.name, int(obj.parentJoint), np.asarray(obj.placement.homogeneous),
                                  mesh[0], mesh[1]))
    return RobotGeometry(model, parts)


def visual_model_from_urdf(model, urdf_path: str | os.PathLike):
    """The URDF's visual GeometryModel, with example-robot-data's share folder as package root; None when any
    mesh is missing (the caller then draws a skeleton)."""
    import pinocchio as pin

    urdf_path = Path(urdf_path)
    dirs = [str(urdf_path.parent), str(urdf_path.parent.parent)]
    try:
        import cmeel  # noqa: F401

        share = Path(pin.__file__).resolve().parents[4] / "share"
        dirs.append(str(share))
    except Exception:  # noqa: BLE001
        pass
    try:
        return pin.buildGeomFromUrdf(model, str(urdf_path), pin.GeometryType.VISUAL, package_dirs=dirs)
    except (ValueError, RuntimeError):
        return None


def skeleton(model, data) -> tuple[np.ndarray, np.ndarray]:
    """Line segments (S, 2, 3) parent-joint -> joint and joint -> frame, and joint origins (J, 3), in world."""
    import pinocchio as pin

    segs = []
    mounts = []  # joints attached to the fixed world: drawn as a base plate, not as spokes from the origin
    for j in range(1, model.njoints):
        p = model.parents[j]
        a, b = data.oMi[p].translation, data.oMi[j].translation
        if p > 0:
            segs.append((a.copy(), b.copy()))
        elif model.joints[j].nq != 7:
            mounts.append(b.copy())
    if len(mounts) >= 2:
        mounts = np.array(mounts)
        c = mounts.mean(axis=0)
        ang = np.arctan2(mounts[:, 1] - c[1], mounts[:, 0] - c[0])
        ring = mounts[np.argsort(ang)]
        closed = len(ring) >= 3
        for k in range(len(ring) if closed else 1):
            segs.append((ring[k], ring[(k + 1) % len(ring)]))
    for f, frame in enumerate(model.frames):
        if frame.type not in (pin.FrameType.BODY, pin.FrameType.FIXED_JOINT, pin.FrameType.OP_FRAME):
            continue
        j = int(frame.parentJoint)
        a, b = data.oMi[j].translation, data.oMf[f].translation
        if np.linalg.norm(a - b) > 1e-6:
            segs.append((a.copy(), b.copy()))
    joints = np.array([data.oMi[j].translation for j in range(1, model.njoints)]).reshape(-1, 3)
    return (np.array(segs).reshape(-1, 2, 3), joints)
