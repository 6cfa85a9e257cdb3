"""Deployment: equivariant networks as plain torch layers, a saved-model file, ONNX and TorchScript export.

``to_dense(model)`` expands every equivariant weight once (W = sum_k c_k B_k, or the isotypic blocks mapped back
by W = Q_out (+)_psi A_psi Q_in^T) into ``nn.Linear`` / ``nn.Conv1d``: the same function, computed by layers
that need only torch (or any ONNX runtime) and cost what an unconstrained network of the same width costs.

Saved model (``save_model`` / ``load_model``): ``torch.save`` of ``{"format": "morphsym-model", "version": 1,
"spec": JSON text, "state_dict": {name: tensor}}``, read with ``torch.load(weights_only=True)``; the spec names the
model kind (``emlp``, ``isotypic_emlp``, ``mlp``), its sizes and activation, the group (Cayley table, element
names, generators) and the reps (signed permutations or matrices).
"""

from __future__ import annotations

import copy
import io
import json

import numpy as np
import torch
from torch import nn

from ..groups import FiniteGroup
from ..io import atomic_write_bytes, parse_json, read_regular_file
from ..reps import Rep
from .conv import EquivariantConv1d
from .isotypic import IsotypicEMLP, IsotypicLinear
from .linear import EquivariantLinear, _EquivariantMap
from .models import EMLP, MLP, _Perceptron, make_activation

__all__ = ["ExportError", "ModelFileError", "to_dense", "save_model", "load_model", "model_spec", "model_from_spec",
           "rep_to_dict", "rep_from_dict", "export_onnx", "export_torchscript", "example_input", "FORMAT"]

FORMAT = "morphsym-model"
VERSION = 1
#: a saved spec may ask for at most this many dense weight entries in total (1 GiB of float32)
MAX_WEIGHT_ENTRIES = 1 << 28
MAX_GROUP_ORDER = 1024


class ExportError(ValueError):
    """A model that cannot be converted or exported, or an export whose outputs differ from the model's."""


class ModelFileError(ValueError):
    """A saved-model file that is not a valid morphsym model (the message names the file and the problem)."""


# ------------------------------------------------------------------ to_dense
def _linear(w: torch.Tensor, b: torch.Tensor | None) -> nn.Linear:
    out = nn.Linear(w.shape[1], w.shape[0], bias=b is not None, device=w.device, dtype=w.dtype)
    with torch.no_grad():
        out.weight.copy_(w)
        if b is not None:
            out.bias.copy_(b)
    return out


def _convert(m: nn.Module) -> nn.Module | None:
    """The plain replacement of an equivariant module, or None when ``m`` is not one."""
    with torch.no_grad():
        if isinstance(m, EquivariantConv1d):
            w, b = m.expanded()
            out = nn.Conv1d(m.in_features, m.out_features, m.kernel_size, stride=m.stride, padding=m.padding,
                            bias=b is not None, device=w.device, dtype=w.dtype)
            out.weight.copy_(w)
            if b is not None:
                assert out.bias is not None  # built with bias=True
                out.bias.copy_(b)
            return out
        if isinstance(m, EquivariantLinear):
            return _linear(*m.expanded())
        if isinstance(m, IsotypicLinear):
            p = next(m.parameters())
            w, b = m.dense_weight()
            return _linear(w.to(p.device, p.dtype), None if b is None else b.to(p.device, p.dtype))
        if isinstance(m, IsotypicEMLP):
            mods: list[nn.Module] = []
            for k, lin in enumerate(m.layers):
                dense = _convert(lin)
                assert dense is not None  # an IsotypicLinear always converts
                mods.append(dense)
                if k < len(m.layers) - 1:
                    mods.append(make_activation(m.activation_name))
            return nn.Sequential(*mods)
        if isinstance(m, _Perceptron):
            return to_dense(m.net)
    return None


def to_dense(model: nn.Module) -> nn.Module:
    """The same network with every equivariant layer replaced by ``nn.Linear`` / ``nn.Conv1d`` (weights expanded
    once). An :class:`EMLP`, :class:`MLP` or :class:`IsotypicEMLP` becomes an ``nn.Sequential``; any other module
    is deep-copied with its equivariant submodules replaced (its own ``forward`` is kept). The input is not
    modified; the copy keeps its train/eval mode, device and dtype."""
    if not isinstance(model, nn.Module):
        raise ExportError(f"to_dense expects a torch.nn.Module, got {type(model).__name__}")
    out = _convert(model)
    if out is None:
        out = copy.deepcopy(model)
        _replace_children(out)
    out.train(model.training)
    left = [type(m).__name__ for m in out.modules() if type(m).__module__.startswith("morphsym.nn")]
    if left:
        raise ExportError(f"to_dense cannot convert {sorted(set(left))}: not a known equivariant layer")
    return out


def _replace_children(module: nn.Module) -> None:
    for name, child in list(module._modules.items()):
        if child is None:
            continue
        new = _convert(child)
        if new is None:
            _replace_children(child)
        else:
            new.train(child.training)
            module._modules[name] = new


# ------------------------------------------------------------------ reps and specs as JSON
def _group_to_dict(G: FiniteGroup) -> dict:
    return {"name": G.name, "names": list(G.names), "table": G.table.tolist(), "generators": list(G.generator_indices)}


def _group_from_dict(d) -> FiniteGroup:
    if not isinstance(d, dict) or not {"table", "names"} <= set(d):
        raise ModelFileError("spec 'group' must be an object with 'table' and 'names'")
    table = d["table"]
    if not isinstance(table, list) or not 0 < len(table) <= MAX_GROUP_ORDER:
        raise ModelFileError(f"spec group table must be a list of 1..{MAX_GROUP_ORDER} rows")
    try:
        arr = np.asarray(table)  # FiniteGroup refuses non-integral entries (never truncated)
        if arr.dtype.kind not in "iuf":
            raise TypeError
    except (ValueError, TypeError, OverflowError):
        raise ModelFileError("spec group table is not a square integer array") from None
    names, gens = d["names"], d.get("generators", [])
    if not isinstance(names, list) or not isinstance(gens, list):
        raise ModelFileError("spec group 'names' and 'generators' must be lists")
    return FiniteGroup(arr, [str(n) for n in names], gens, name=str(d.get("name") or "") or None)


def rep_to_dict(rep: Rep) -> dict:
    """JSON-ready description of a rep (its group is stored once, beside it)."""
    d = {"name": rep.name, "dim": rep.dim}
    if rep.is_signed_perm:
        d.update(perms=rep.perms.tolist(), signs=rep.signs.astype(int).tolist())
    else:
        d["matrices"] = rep.matrices().tolist()
    return d


def rep_from_dict(d, group: FiniteGroup) -> Rep:
    """Inverse of :func:`rep_to_dict`; the homomorphism property is re-checked."""
    if not isinstance(d, dict):
        raise ModelFileError("a spec rep must be an object")
    dim = d.get("dim")
    if isinstance(dim, bool) or not isinstance(dim, int) or not 0 < dim <= 1 << 16:
        raise ModelFileError(f"spec rep dim must be an integer in 1..65536, got {dim!r}")
    try:
        if "perms" in d:
            rep = Rep(group, perms=np.asarray(d["perms"], dtype=np.int64), signs=np.asarray(d["signs"], np.int64),
                      name=d.get("name"))
        else:
            mats = np.asarray(d["matrices"], dtype=np.float64)
            if not np.all(np.isfinite(mats)):
                raise ModelFileError(f"spec rep {d.get('name')!r} has non-finite matrices")
            rep = Rep(group, matrices=mats, name=d.get("name"))
    except (KeyError, ValueError, TypeError, OverflowError) as exc:
        if isinstance(exc, ModelFileError):
            raise
        raise ModelFileError(f"spec rep {d.get('name')!r} is malformed ({exc})") from None
    if rep.dim != dim:
        raise ModelFileError(f"spec rep {d.get('name')!r} says dim {dim} but its matrices act on R^{rep.dim}")
    return rep


def model_spec(model: nn.Module) -> dict:
    """The JSON spec of a savable model: :class:`EMLP`, :class:`IsotypicEMLP` or :class:`MLP`."""
    if isinstance(model, (EMLP, IsotypicEMLP)):
        return {"kind": "emlp" if isinstance(model, EMLP) else "isotypic_emlp",
                "group": _group_to_dict(model.group), "in_rep": rep_to_dict(model.in_rep),
                "out_rep": rep_to_dict(model.out_rep), "hidden_copies": model.hidden_copies,
                "num_layers": model.num_layers, "activation": model.activation_name}
    if isinstance(model, MLP):
        return {"kind": "mlp", "in_dim": model.in_dim, "out_dim": model.out_dim, "hidden": model.hidden,
                "num_layers": model.num_layers, "activation": model.activation_name}
    raise ExportError(f"save_model supports EMLP, IsotypicEMLP and MLP, got {type(model).__name__}; "
                      "other networks: to_dense(model) then export_onnx / export_torchscript")


def _int(spec: dict, key: str, lo: int, hi: int) -> int:
    v = spec.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ModelFileError(f"spec {key!r} must be an integer in {lo}..{hi}, got {v!r}")
    return v


def model_from_spec(spec: dict) -> nn.Module:
    """Build the (untrained) model a spec describes, after checking that its size is bounded."""
    if not isinstance(spec, dict):
        raise ModelFileError("the model spec must be a JSON object")
    kind = spec.get("kind")
    layers = _int(spec, "num_layers", 0, 1000)
    act = str(spec.get("activation", "relu"))
    if kind == "mlp":
        dims = [_int(spec, "in_dim", 1, 1 << 20)] + [_int(spec, "hidden", 1, 1 << 20)] * layers + \
            [_int(spec, "out_dim", 1, 1 << 20)]
        _check_entries(dims)
        return MLP(dims[0], dims[-1], spec["hidden"], layers, act)
    if kind not in ("emlp", "isotypic_emlp"):
        raise ModelFileError(f"unknown model kind {kind!r}; known: emlp, isotypic_emlp, mlp")
    G = _group_from_dict(spec.get("group"))
    in_rep, out_rep = rep_from_dict(spec.get("in_rep"), G), rep_from_dict(spec.get("out_rep"), G)
    copies_ = _int(spec, "hidden_copies", 1, 1 << 20)
    _check_entries([in_rep.dim] + [copies_ * len(G)] * layers + [out_rep.dim])
    cls = EMLP if kind == "emlp" else IsotypicEMLP
    return cls(in_rep, out_rep, copies_, layers, act)


def _check_entries(dims: list[int]) -> None:
    total = sum(a * b for a, b in zip(dims[:-1], dims[1:]))
    if total > MAX_WEIGHT_ENTRIES:
        raise ModelFileError(f"the spec asks for {total} weight entries, over the {MAX_WEIGHT_ENTRIES} limit")


# ------------------------------------------------------------------ saved-model file
def save_model(model: nn.Module, path) -> None:
    """Write ``model`` (EMLP, IsotypicEMLP or MLP) as a morphsym model file (atomic); a model with NaN / inf
    parameters is refused (``load_model`` could not read it back)."""
    spec = model_spec(model)
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    for k, v in state.items():  # load_model refuses such a file: do not write one that cannot be read back
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise ExportError(f"cannot save the model to {path}: parameter {k!r} has non-finite values (NaN or inf; "
                              "a diverged training?)")
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "version": VERSION, "spec": json.dumps(spec), "state_dict": state}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_model(path, map_location="cpu") -> nn.Module:
    """Read a morphsym model file (``torch.load(weights_only=True)``: no code is unpickled), in eval mode."""
    import pickle

    data = read_regular_file(path, what="model file")
    try:
        payload = torch.load(io.BytesIO(data), map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        raise ModelFileError(f"{path} is not a morphsym model file (torch.load(weights_only=True) refuses it: "
                             "not a torch.save file of tensors)") from None
    except (RuntimeError, EOFError, ValueError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelFileError(f"{path} is not a readable morphsym model file ({first})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ModelFileError(f"{path} is not a morphsym model file (no format {FORMAT!r})")
    if payload.get("version") != VERSION:
        raise ModelFileError(f"{path}: unsupported model file version {payload.get('version')!r} (expected {VERSION})")
    raw = payload.get("spec")
    try:
        if not isinstance(raw, (str, bytes, bytearray)):
            raise TypeError(f"the spec is {type(raw).__name__}, not text")
        spec = parse_json(raw, what="the model spec")
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: the model spec is not valid JSON ({exc})") from None
    state = payload.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise ModelFileError(f"{path}: 'state_dict' must map names to tensors")
    for k, v in state.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise ModelFileError(f"{path}: parameter {k!r} has non-finite values")
    try:
        model = model_from_spec(spec)
    except ModelFileError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    except ValueError as exc:  # the group or a rep is inconsistent (GroupError, RepError, ...)
        raise ModelFileError(f"{path}: invalid model spec ({exc})") from None
    expected = model.state_dict()
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise ModelFileError(f"{path}: state_dict does not match the spec (missing {missing}, unexpected {extra})")
    for k, v in expected.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise ModelFileError(f"{path}: parameter {k!r} has shape {tuple(state[k].shape)}, the spec needs "
                                 f"{tuple(v.shape)}")
        got = state[k].dtype
        if v.is_floating_point() and (not got.is_floating_point or got.is_complex):
            raise ModelFileError(f"{path}: parameter {k!r} has dtype {got}, the model needs real floating point "
                                 f"({v.dtype}); a cast would truncate or drop values")
    try:
        model.load_state_dict({k: t.to(expected[k].dtype) for k, t in state.items()})
    except ValueError as exc:  # the fingerprint or a value check of the layers (StateDictMismatchError, ...)
        raise ModelFileError(f"{path}: {str(exc).splitlines()[0]}") from None
    return model.eval()


# ------------------------------------------------------------------ ONNX / TorchScript
def example_input(model: nn.Module, batch: int = 2) -> torch.Tensor:
    """A random input of the right width for a model with ``in_rep`` / ``in_dim`` (else give one explicitly)."""
    in_rep = getattr(model, "in_rep", None)
    dim = in_rep.dim if in_rep is not None else getattr(model, "in_dim", None)
    if dim is None:
        first = next((m for m in model.modules() if isinstance(m, (nn.Linear, _EquivariantMap, IsotypicLinear))),
                     None)
        if first is None or isinstance(first, EquivariantConv1d):
            raise ExportError(f"cannot infer the input shape of {type(model).__name__}; pass example=")
        dim = first.in_features
    p = next(model.parameters())
    return torch.randn(batch, dim, device=p.device, dtype=p.dtype)


def _check_example(model: nn.Module, x) -> torch.Tensor:
    """``x`` as an export example: a float tensor with a batch axis of at least one sample, the model's dtype and
    device and its input width (on the last axis; on axis 1, of three, for a convolution). A wrong one failed deep
    inside ``torch.jit.trace`` / ``torch.onnx.export`` with a RuntimeError."""
    if not isinstance(x, torch.Tensor) or x.dim() < 2 or x.shape[0] < 1:
        what = f"shape {tuple(x.shape)}" if isinstance(x, torch.Tensor) else type(x).__name__
        raise ExportError(f"example must be a batched torch.Tensor (batch >= 1, features, ...), got {what}")
    p = next(model.parameters(), None)
    if p is not None and (x.dtype != p.dtype or x.device != p.device):
        raise ExportError(f"example is {x.dtype} on {x.device}, the model's parameters {p.dtype} on {p.device}")
    first = next((m for m in model.modules() if isinstance(m, (nn.Linear, nn.Conv1d, _EquivariantMap, IsotypicLinear))),
                 None)
    conv = isinstance(first, (nn.Conv1d, EquivariantConv1d))
    dim = getattr(first, "in_features", getattr(first, "in_channels", None))
    dim = model.in_rep.dim if hasattr(model, "in_rep") else dim
    if conv and x.dim() != 3:
        raise ExportError(f"example must be (batch, channels, time) for a convolutional model, got shape "
                          f"{tuple(x.shape)}")
    width = x.shape[1 if conv else -1]
    if dim is not None and width != dim:
        raise ExportError(f"example has {width} input features (shape {tuple(x.shape)}); the model takes {dim}")
    return x


def _check_close(name: str, got: np.ndarray, expected: torch.Tensor, tol: float) -> float:
    want = expected.detach().cpu().numpy()
    if got.shape != want.shape:
        raise ExportError(f"{name} output has shape {got.shape}, the model's {want.shape}")
    err = float(np.max(np.abs(got - want))) if want.size else 0.0
    scale = max(1.0, float(np.max(np.abs(want))) if want.size else 1.0)
    if not err <= tol * scale:
        raise ExportError(f"{name} output differs from the model's by {err:.2e} (tolerance {tol * scale:.1e})")
    return err


def export_onnx(model: nn.Module, path, example: torch.Tensor | None = None, *, opset: int | None = None,
                check: bool = True, tol: float = 1e-5) -> float | None:
    """Write ``to_dense(model)`` as ONNX (torch.onnx dynamo exporter; dynamic batch axis; input ``x``, output
    ``y``). With ``check``, run it in onnxruntime on a fresh batch and return the max |difference| to the model
    (raising :class:`ExportError` above ``tol`` times max(1, |y|))."""
    dense = to_dense(model).eval()
    x = example_input(model) if example is None else _check_example(model, example)
    try:
        import onnxscript  # noqa: F401 - needed by torch.onnx's exporter
    except ImportError:
        raise ExportError("ONNX export needs onnx and onnxscript: pip install 'morphsym[export]'") from None
    import logging
    import warnings

    batch = torch.export.Dim("batch", min=1, max=1 << 20)
    log = logging.getLogger("torch.onnx")
    level = log.level
    log.setLevel(logging.ERROR)  # notes about optional torchvision operators
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            prog = torch.onnx.export(dense, (x,), None, dynamo=True, input_names=["x"], output_names=["y"],
                                     dynamic_shapes=({0: batch},), opset_version=opset, verbose=False)
    finally:
        log.setLevel(level)
    if prog is None:  # dynamo=True returns the program
        raise ExportError("torch.onnx.export returned no ONNX program")
    data = prog.model_proto.SerializeToString()
    atomic_write_bytes(path, data)
    if not check:
        return None
    try:
        import onnxruntime as ort
    except ImportError:
        raise ExportError("checking the ONNX file needs onnxruntime: pip install 'morphsym[export]' "
                          "(or check=False)") from None
    sess = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    xs = torch.randn((x.shape[0] + 1,) + tuple(x.shape[1:]), dtype=x.dtype, device=x.device)
    want = _eval_outputs(model, xs)
    got = sess.run(None, {"x": xs.detach().cpu().numpy()})[0]
    return _check_close("ONNX Runtime", got, want, tol)


def _eval_outputs(model: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """model(x) in eval mode without grad, restoring the model's mode."""
    was = model.training
    try:
        with torch.no_grad():
            return model.eval()(x)
    finally:
        model.train(was)


def export_torchscript(model: nn.Module, path, example: torch.Tensor | None = None, *, check: bool = True,
                       tol: float = 1e-6) -> float | None:
    """Write ``to_dense(model)`` traced as TorchScript (``torch.jit.load`` needs only torch); with ``check``,
    reload it and return the max |difference| to the model on a fresh batch."""
    import warnings

    dense = to_dense(model).eval()
    x = example_input(model) if example is None else _check_example(model, example)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", category=DeprecationWarning)
        try:
            traced = torch.jit.trace(dense, (x,))
        except RuntimeError as exc:  # what no check above foresaw: one line, not torch's traceback
            raise ExportError(f"torch.jit.trace failed: {str(exc).splitlines()[0] if str(exc) else exc!r}") from None
        buf = io.BytesIO()
        torch.jit.save(traced, buf)
    atomic_write_bytes(path, buf.getvalue())
    if not check:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=DeprecationWarning)
        loaded = torch.jit.load(io.BytesIO(buf.getvalue()), map_location=x.device)
    xs = torch.randn((x.shape[0] + 1,) + tuple(x.shape[1:]), dtype=x.dtype, device=x.device)
    with torch.no_grad():
        want = _eval_outputs(model, xs)
        got = loaded(xs).cpu().numpy()
    return _check_close("TorchScript", got, want, tol)
