"""MJCF models whose asset files (meshes, height fields, textures, skins) are absent: identification reads only
kinematics and inertias, so when every body that uses a missing mesh gives its inertia explicitly (``<inertial>``,
with ``inertiafromgeom`` not ``true``) the model is compiled without those files: missing ``<mesh>``,
``<hfield>``, ``<texture>`` and ``<skin>`` assets are dropped, the geoms that used them become small spheres (their
names and classes kept; with an explicit ``<inertial>`` a geom adds no inertia), materials lose the dropped
textures. A body without ``<inertial>`` whose geom needs a missing mesh is refused: its inertia comes from that mesh.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path, PurePath

__all__ = ["missing_asset_files", "strip_missing_assets"]

_DIRS = {"mesh": ("meshdir", "assetdir"), "hfield": ("assetdir",), "skin": ("meshdir", "assetdir"),
         "texture": ("texturedir", "assetdir")}
_GEOM_REF = {"mesh": "mesh", "hfield": "hfield"}


def _roots(files: dict[str, bytes]) -> dict[str, ET.Element]:
    return {k: ET.fromstring(v.decode("utf-8", errors="replace")) for k, v in files.items()}


def _compiler_dirs(roots) -> dict[str, str]:
    out = {}
    for root in roots.values():
        for c in root.iter("compiler"):
            for k in ("meshdir", "texturedir", "assetdir"):
                if c.get(k):
                    out[k] = c.get(k)
    return out


def _exists(model_dir: Path, tag: str, f: str, dirs: dict[str, str]) -> bool:
    if PurePath(f).is_absolute():
        return Path(f).exists()
    cands = [model_dir / f] + [model_dir / dirs[d] / f for d in _DIRS[tag] if d in dirs]
    return any(c.exists() for c in cands)


def missing_asset_files(model_dir: Path, files: dict[str, bytes]) -> dict[str, list[str]]:
    """Per asset tag, the names (``name``, else the file's stem as MuJoCo names it) of assets whose file is absent."""
    roots = _roots(files)
    dirs = _compiler_dirs(roots)
    out: dict[str, list[str]] = {}
    for root in roots.values():
        for tag in _DIRS:
            for el in root.iter(tag):
                f = el.get("file")
                if f and not _exists(model_dir, tag, f, dirs):
                    out.setdefault(tag, []).append(el.get("name") or PurePath(f).stem)
    return out


def strip_missing_assets(model_dir: Path, files: dict[str, bytes], source) -> tuple[dict[str, bytes], str] | None:
    """(the files rewritten without their missing assets, a note naming them), None when nothing is missing;
    raises ValueError when a body's inertia would come from a missing mesh (see the module docstring)."""
    missing = missing_asset_files(model_dir, files)
    if not missing:
        return None
    roots = _roots(files)
    gone = {tag: set(names) for tag, names in missing.items()}
    for root in roots.values():
        for c in root.iter("compiler"):
            if c.get("inertiafromgeom", "").lower() == "true" and (gone.get("mesh") or gone.get("hfield")):
                raise ValueError(f"{source}: mesh files are missing ({_shown(missing)}) and <compiler "
                                 "inertiafromgeom=\"true\"> takes every body's inertia from its geoms")
    default_meshes = any(g.get(ref) in gone.get(tag, ()) for root in roots.values() for d in root.iter("default")
                         for g in d.findall("geom") for tag, ref in _GEOM_REF.items())
    for root in roots.values():
        for body in root.iter("body"):
            if body.find("inertial") is not None:
                continue
            for g in body.findall("geom"):
                uses = any(g.get(ref) in gone.get(tag, ()) for tag, ref in _GEOM_REF.items())
                if uses or (default_meshes and g.get("type") is None and g.get("size") is None):
                    raise ValueError(f"{source}: body {body.get('name') or '(unnamed)'!r} takes its inertia from "
                                     f"a geom whose mesh file is missing ({_shown(missing)}): give the body an "
                                     "<inertial> or provide the mesh files")
    out = {}
    for key, root in roots.items():
        _strip(root, gone)
        out[key] = ET.tostring(root, encoding="unicode").encode()
    note = (f"the model's asset files {_shown(missing)} are missing: compiled without them (every body that used "
            "them gives an explicit <inertial>; the kinematics and inertias do not need them)")
    return out, note


def _strip(root, gone: dict[str, set]) -> None:
    for parent in list(root.iter()):
        for el in list(parent):
            if el.tag in _DIRS and el.get("file") and (el.get("name") or PurePath(el.get("file")).stem) in \
                    gone.get(el.tag, ()):
                parent.remove(el)
    for g in root.iter("geom"):
        for tag, ref in _GEOM_REF.items():
            if g.get(ref) in gone.get(tag, ()):
                del g.attrib[ref]
                g.set("type", "sphere")
                g.set("size", "0.01")
    for mat in root.iter("material"):
        if mat.get("texture") in gone.get("texture", ()):
            del mat.attrib["texture"]
    for el in root.iter():
        if el.get("skin") in gone.get("skin", ()) and el.tag != "skin":
            del el.attrib["skin"]


def _shown(missing: dict[str, list[str]], limit: int = 4) -> str:
    items = [f"{tag} {name!r}" for tag, names in missing.items() for name in names]
    return ", ".join(items[:limit]) + (f" and {len(items) - limit} more" if len(items) > limit else "")
