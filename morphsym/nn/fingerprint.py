"""Group and representation fingerprints kept in the state dict of every equivariant module.

A state dict of a C4 layer has the same keys and shapes as one of a K4 layer; loaded silently, it computes a
different (and for K4 not equivariant) function. Every equivariant module therefore stores, as its
``_extra_state``, a small dict: the group's name, order and SHA-256 of its Cayley table and element names
(:attr:`FiniteGroup.fingerprint`), and per representation its dim, kind and SHA-256 of the nonzero entries of
every rho(g) (quantized to 1e-9, so the same rep built by another route hashes the same).
``load_state_dict`` refuses a mismatch with :class:`StateDictMismatchError` naming both sides. A state dict
without the entry (saved before fingerprints existed) loads, with a :class:`FingerprintWarning`, also under
``strict=True``. The entry is the fingerprint as UTF-8 JSON in a 1-D uint8 tensor, so every state-dict value
stays a tensor (``{k: v.clone() ...}`` copies work) and ``torch.load(weights_only=True)`` reads it.

``load_state_dict`` (:class:`CheckedLoadMixin`, also on the plain :class:`~morphsym.nn.MLP`) checks the whole
state dict before anything is copied: the module kind named by its root fingerprint (an EMLP's state dict into
an EquivariantLinear), every fingerprint, the keys (under ``strict``) and the shapes, each refused in one line.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..io import parse_json
from ..reps import Rep

if TYPE_CHECKING:  # the mixins are only ever combined with nn.Module (its load_state_dict, state_dict)
    from torch.nn import Module as _MixinBase
else:
    _MixinBase = object

__all__ = ["FORMAT", "StateDictMismatchError", "StateDictValueError", "FingerprintWarning",
           "rep_fingerprint", "CheckedLoadMixin", "FingerprintMixin"]

FORMAT = "morphsym.fingerprint/1"
_QUANTUM = 1e-9
_MAX_BYTES = 1 << 16


class StateDictMismatchError(ValueError):
    """Raised when a state dict was saved from a module of another group or other representations."""


class StateDictValueError(ValueError):
    """Raised when a state dict entry of an equivariant module holds NaN or inf (nothing is loaded)."""


class FingerprintWarning(UserWarning):
    """Warned when a state dict has no group/rep fingerprint (saved by an older morphsym): loaded unchecked."""


def rep_fingerprint(rep: Rep) -> str:
    """SHA-256 hex of the group's fingerprint, the dim and the quantized nonzero entries of every rho(g)."""
    h = hashlib.sha256()
    h.update(rep.group.fingerprint.encode())
    h.update(f"|{rep.dim}|".encode())
    for g, i, j, v in rep.nonzero_entries():
        q = np.rint(np.asarray(v, dtype=np.float64) / _QUANTUM).astype("<i8")
        keep = q != 0
        h.update(f"g{g}".encode())
        h.update(np.stack([np.asarray(i, "<i8")[keep], np.asarray(j, "<i8")[keep], q[keep]], 1).tobytes())
    return h.hexdigest()


def _rep_entry(rep: Rep) -> dict:
    kind = "permutation" if rep.is_permutation else ("signed-permutation" if rep.is_signed_perm else "matrix")
    return {"dim": int(rep.dim), "kind": kind, "sha256": rep_fingerprint(rep)}


def _describe(fp: dict) -> str:
    reps = ", ".join(f"{k} dim {v.get('dim')} {v.get('kind')} (sha {str(v.get('sha256'))[:12]})"
                     for k, v in fp.get("reps", {}).items())
    return (f"group {fp.get('group')} of order {fp.get('order')} (table sha {str(fp.get('group_sha256'))[:12]})"
            + (f", {reps}" if reps else ""))


def _decode(state) -> dict | None:
    """The fingerprint dict stored in an ``_extra_state`` tensor, or None when it is not one."""
    if isinstance(state, torch.Tensor) and state.dtype == torch.uint8 and state.dim() == 1 \
            and state.numel() <= _MAX_BYTES:
        try:
            state = parse_json(bytes(state.cpu().tolist()).decode("utf-8"), what="a layer fingerprint")
        except (UnicodeDecodeError, ValueError):
            return None
    return state if isinstance(state, dict) and state.get("format") == FORMAT else None


def _same(state: dict, mine: dict) -> bool:
    """Whether a decoded fingerprint names the same group and representations as ``mine``."""
    return (state.get("group_sha256") == mine["group_sha256"] and isinstance(state.get("reps"), dict)
            and all(isinstance(state["reps"].get(k), dict) and state["reps"][k].get("sha256") == v["sha256"]
                    for k, v in mine["reps"].items()))


def _a(name: str) -> str:
    """"a"/"an" + name; acronyms by the sound of their first letter (an MLP, an RPPMLP, a CNN)."""
    acronym = len(name) > 1 and name[1].isupper()
    vowel = name[:1].upper() in ("AEFHILMNORSX" if acronym else "AEIOU")
    return ("an " if vowel else "a ") + name


def _keys(keys, limit: int = 3) -> str:
    keys = sorted(keys)
    return ", ".join(repr(k) for k in keys[:limit]) + (f" and {len(keys) - limit} more" if len(keys) > limit else "")


class CheckedLoadMixin(_MixinBase):
    """``load_state_dict`` that refuses, in one line and before copying anything, a state dict of another module
    kind, group or representation, with missing or unexpected keys (``strict``) or entries of another shape."""

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        if hasattr(state_dict, "keys") and hasattr(state_dict, "get"):
            _check_state_dict(self, state_dict, strict)
        return super().load_state_dict(state_dict, strict=strict, assign=assign)


def _check_state_dict(module, state_dict, strict: bool) -> None:
    """The checks of :class:`CheckedLoadMixin`, in order: kind, fingerprints, keys, shapes."""
    name = type(module).__name__
    root = _decode(state_dict.get("_extra_state"))
    saved = root.get("module") if root is not None else None
    full = module.state_dict(keep_vars=True)
    mine = {k: v for k, v in full.items() if not k.endswith("_extra_state")}
    missing = {k for k in mine if k not in state_dict}
    unexpected = {k for k in state_dict if k not in full}
    reshaped = [k for k, h in mine.items() if isinstance(h, torch.Tensor)
                and isinstance(state_dict.get(k), torch.Tensor) and tuple(state_dict[k].shape) != tuple(h.shape)]
    # a subclass may load its parent's state dict (and the reverse) when everything else fits
    if root is not None and isinstance(saved, str) and saved not in {c.__name__ for c in type(module).__mro__} and (
            (strict and (missing or unexpected)) or reshaped
            or (isinstance(module, FingerprintMixin) and not _same(root, module.fingerprint()))):
        raise StateDictMismatchError(f"{name}: the state dict was saved from {_a(saved)} ({_describe(root)}), not "
                                     f"from {_a(name)}; load it into {_a(saved)} built the same way")
    for prefix, sub in module.named_modules():
        prefix = prefix + "." if prefix else ""
        if isinstance(sub, FingerprintMixin):
            if prefix + "_extra_state" in state_dict:
                sub.set_extra_state(state_dict[prefix + "_extra_state"])  # raises on another group / reps
            _check_finite(sub, state_dict, prefix)
    if strict and (missing or unexpected):
        if saved is not None:
            kind = f"was saved from {_a(saved)}"
        elif "_extra_state" in state_dict:
            kind = "has no valid morphsym fingerprint"
        else:
            kind = "has no morphsym fingerprint at its root (an MLP's, a plain torch module's or an older morphsym's)"
        parts = ([f"{len(missing)} of this module's keys missing ({_keys(missing)})"] if missing else []) + \
            ([f"{len(unexpected)} unexpected ({_keys(unexpected)})"] if unexpected else [])
        raise StateDictMismatchError(f"{name}: the state dict {kind} and does not fit this {name}: " + "; ".join(parts))
    if reshaped:
        key = reshaped[0]
        raise StateDictMismatchError(f"{name}: state dict entry {key!r} has shape {tuple(state_dict[key].shape)}, "
                                     f"this module's has {tuple(mine[key].shape)} ({len(reshaped)} of "
                                     f"{len(mine)} entries differ); it was saved from a module of other sizes")


def _check_finite(module, state_dict, prefix: str) -> None:
    """Refuse NaN / inf in the state-dict entries of ``module``'s own parameters and buffers, also once cast to the
    entry's dtype (1e300 in float64 is inf in float32), and entries a float one cannot take without loss: complex
    (torch dropped the imaginary part with a warning), bool or integer ones, no tensor, no values (meta)."""
    for name in (*module._parameters, *module._buffers):
        value, target = state_dict.get(prefix + name), getattr(module, name, None)
        if value is None or not isinstance(target, torch.Tensor) or not target.is_floating_point():
            continue
        where = f"{type(module).__name__}: state dict entry {prefix + name!r}"
        if not isinstance(value, torch.Tensor):
            raise StateDictValueError(f"{where} is a {type(value).__name__}, not a tensor")
        if not value.is_floating_point() or (value.is_meta and not target.is_meta):
            what = "on the meta device (no values)" if value.is_meta else f"{value.dtype}"
            raise StateDictValueError(f"{where} is {what}; this module's is {target.dtype}")
        cast = value if value.dtype == target.dtype else value.to(target.dtype)
        if not cast.is_meta and not bool(torch.isfinite(cast).all()):
            bad = int((~torch.isfinite(cast)).sum())
            how = "" if cast is value else f" once cast to {target.dtype}"
            raise StateDictValueError(f"{where} holds {bad} non-finite value(s) (NaN or inf){how} of {value.numel()}")


class FingerprintMixin(CheckedLoadMixin):
    """State-dict fingerprint for an ``nn.Module`` that defines ``_fingerprint_reps() -> dict[str, Rep]``."""

    def _fingerprint_reps(self) -> dict[str, Rep]:  # pragma: no cover - every user overrides it
        raise NotImplementedError

    def fingerprint(self) -> dict:
        """{"format", "module", "group", "order", "group_sha256", "reps": {name: {"dim", "kind", "sha256"}}}."""
        cached = self.__dict__.get("_fingerprint_cache")
        if cached is None:
            reps = self._fingerprint_reps()
            G = next(iter(reps.values())).group
            cached = {"format": FORMAT, "module": type(self).__name__, "group": str(G.name), "order": len(G),
                      "group_sha256": G.fingerprint, "reps": {k: _rep_entry(r) for k, r in reps.items()}}
            self.__dict__["_fingerprint_cache"] = cached
        return {**cached, "reps": {k: dict(v) for k, v in cached["reps"].items()}}

    def get_extra_state(self) -> torch.Tensor:
        data = json.dumps(self.fingerprint(), sort_keys=True).encode("utf-8")
        return torch.tensor(list(data), dtype=torch.uint8)

    def set_extra_state(self, state) -> None:
        mine = self.fingerprint()
        name = type(self).__name__
        decoded = _decode(state)
        if decoded is None:
            raise StateDictMismatchError(f"{name}: the state dict's _extra_state is not a morphsym fingerprint "
                                         f"({FORMAT}); got {type(state).__name__}")
        state = decoded
        if not _same(state, mine):
            raise StateDictMismatchError(f"{name}: the state dict was saved from {_describe(state)}, but this module "
                                         f"is for {_describe(mine)}; load it into a module built from the same "
                                         "group and representations")

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs):
        key = prefix + "_extra_state"
        present = key in state_dict
        _check_finite(self, state_dict, prefix)  # checked before anything is copied
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                                      error_msgs)
        if not present:
            if key in missing_keys:
                missing_keys.remove(key)
            warnings.warn(f"{type(self).__name__} state dict{' at ' + prefix.rstrip('.') if prefix else ''} has no "
                          "group/representation fingerprint (saved by an older morphsym?); loaded without checking "
                          "that it was made for the same group and representations", FingerprintWarning,
                          stacklevel=5)
