"""Deployment: to_dense gives the same function in plain torch layers; ONNX / TorchScript / saved-model files."""

from __future__ import annotations

import json
import os

import numpy as np
import onnxruntime as ort  # the export extra, pulled by the dev extra: a broken install fails instead of skipping
import onnxscript  # noqa: F401  (torch.onnx.export's dynamo exporter needs it)
import pytest
import torch
from torch import nn

from morphsym.cli.main import main
from morphsym.experiments.contact.models import ContactECNN
from morphsym.groups import cyclic, klein4
from morphsym.io import FileInputError
from morphsym.nn import EMLP, MLP, EquivariantConv1d, EquivariantLinear, IsotypicEMLP
from morphsym.nn.export import (
    ExportError,
    ModelFileError,
    export_onnx,
    export_torchscript,
    load_model,
    save_model,
    to_dense,
)
from morphsym.reps import direct_sum, regular, signed_perm, trivial

G = klein4()
IN = direct_sum(regular(G), signed_perm(G, {G.generators[0]: ([1, 0], [1, 1]), G.generators[1]: ([0, 1], [-1, -1])}))
OUT = direct_sum(regular(G), trivial(G))


def _plain(model: nn.Module) -> bool:
    return all(not type(m).__module__.startswith("morphsym.nn") for m in model.modules())


def _rel_err(a, b) -> float:
    a, b = a.detach(), b.detach()
    return float((a - b).abs().max() / max(1.0, float(b.abs().max())))


@pytest.mark.parametrize("cls", [EMLP, IsotypicEMLP])
def test_to_dense_is_the_same_function_in_plain_layers(cls):
    torch.manual_seed(0)
    model = cls(IN, OUT, 4, 2, "tanh").eval()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    dense = to_dense(model)
    assert isinstance(dense, nn.Sequential) and _plain(dense)
    assert [type(m) for m in dense] == [nn.Linear, nn.Tanh, nn.Linear, nn.Tanh, nn.Linear]
    x = torch.randn(64, IN.dim)
    assert _rel_err(dense(x), model(x)) <= 1e-6
    # the dense network is still equivariant: f(rho_in(g) x) = rho_out(g) f(x), checked with dense matrices
    for g in range(len(G)):
        A, B = (torch.as_tensor(r.matrix(g), dtype=torch.float32) for r in (IN, OUT))
        assert torch.allclose(dense(x @ A.T), dense(x) @ B.T, atol=1e-5)
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())  # input untouched
    assert sum(p.numel() for p in dense.parameters()) > model.num_params  # weights expanded


def test_to_dense_float64_isotypic_layers():
    torch.manual_seed(1)
    model = IsotypicEMLP(IN, OUT, 3, 1).double().eval()
    x = torch.randn(16, IN.dim, dtype=torch.float64)
    dense = to_dense(model)
    assert dense[0].weight.dtype == torch.float64
    assert _rel_err(dense(x), model(x)) <= 1e-7  # IsotypicLinear keeps its change of basis Q in float32


class _Holder(nn.Module):
    """Any module holding equivariant layers: converted in place of its children, own forward kept."""

    def __init__(self):
        super().__init__()
        reg = regular(cyclic(3))
        self.conv = EquivariantConv1d(reg, reg * 2, 3, padding=1)
        self.blocks = nn.ModuleDict({"head": EquivariantLinear(reg * 2 * 5, reg), "drop": nn.Dropout(0.5)})

    def forward(self, x):
        return self.blocks["head"](self.blocks["drop"](torch.relu(self.conv(x)).flatten(1)))


def test_to_dense_converts_convolutions_and_nested_layers():
    torch.manual_seed(2)
    model = _Holder().eval()
    dense = to_dense(model)
    assert isinstance(dense.conv, nn.Conv1d) and isinstance(dense.blocks["head"], nn.Linear) and _plain(dense)
    assert not dense.training and dense.conv.padding == (1,)
    x = torch.randn(4, 3, 5)
    assert _rel_err(dense(x), model(x)) <= 1e-6
    e = ContactECNN(regular(G) * 2, regular(G), window=8, channels=(4, 4, 8, 8), fc=(8, 4)).eval()
    d = to_dense(e)
    assert _plain(d)
    xe = torch.randn(3, 8, 8)
    assert _rel_err(d(xe), e(xe)) <= 1e-6


def test_to_dense_rejects_non_modules():
    with pytest.raises(ExportError, match="torch.nn.Module"):
        to_dense(IN)


@pytest.mark.parametrize("cls", [EMLP, IsotypicEMLP])
def test_onnx_and_torchscript_match_the_model(cls, tmp_path):
    torch.manual_seed(3)
    model = cls(IN, OUT, 4, 2)
    err = export_onnx(model, tmp_path / "m.onnx")
    assert err is not None and err <= 1e-5
    # independent check: run the file ourselves, on another batch size than the export's example
    sess = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    x = torch.randn(7, IN.dim)
    y = sess.run(None, {"x": x.numpy()})[0]
    with torch.no_grad():
        assert np.max(np.abs(y - model.eval()(x).numpy())) <= 1e-5
    assert export_torchscript(model, tmp_path / "m.ts") <= 1e-6
    loaded = torch.jit.load(str(tmp_path / "m.ts"))
    with torch.no_grad():
        assert _rel_err(loaded(x), model(x)) <= 1e-6


def test_onnx_of_a_convolutional_model(tmp_path):
    model = _Holder()
    assert export_onnx(model, tmp_path / "c.onnx", example=torch.randn(2, 3, 5)) <= 1e-5
    with pytest.raises(ExportError, match="pass example"):
        export_onnx(model, tmp_path / "d.onnx")


@pytest.mark.parametrize("make", [lambda: EMLP(IN, OUT, 2, 2, "elu"), lambda: IsotypicEMLP(IN, OUT, 2, 1),
                                  lambda: MLP(6, 5, 16, 2, "tanh")])
def test_saved_model_round_trip(make, tmp_path):
    torch.manual_seed(4)
    model = make().eval()
    save_model(model, tmp_path / "m.pt")
    back = load_model(tmp_path / "m.pt")
    assert type(back) is type(model) and not back.training
    x = torch.randn(5, 6)
    assert torch.equal(back(x), model(x))
    raw = torch.load(tmp_path / "m.pt", weights_only=True)
    assert raw["format"] == "morphsym-model" and json.loads(raw["spec"])["kind"] in ("emlp", "isotypic_emlp", "mlp")


class _NotATensor:
    pass


def _write(path, payload):
    torch.save(payload, path)
    return path


def test_bad_model_files_fail_with_one_named_line(tmp_path):
    model = EMLP(IN, OUT, 2, 1)
    save_model(model, tmp_path / "ok.pt")
    good = torch.load(tmp_path / "ok.pt", weights_only=True)
    spec = json.loads(good["spec"])
    key = next(iter(good["state_dict"]))
    cases = {
        "not a torch file": (tmp_path / "t.pt", "not a morphsym model file"),
        "pickled object": (_write(tmp_path / "p.pt", {"x": _NotATensor()}), "weights_only=True"),
        "no format": (_write(tmp_path / "f.pt", {"state_dict": {}}), "no format"),
        "bad version": (_write(tmp_path / "v.pt", {**good, "version": 9}), "version 9"),
        "bad json": (_write(tmp_path / "j.pt", {**good, "spec": "{"}), "not valid JSON"),
        "huge": (_write(tmp_path / "h.pt", {**good, "spec": json.dumps({**spec, "hidden_copies": 1 << 16,
                                                                               "num_layers": 3})}),
                 "weight entries"),
        "wrong shape": (_write(tmp_path / "s.pt", {**good, "state_dict": {**good["state_dict"],
                                                                          key: torch.zeros(3)}}), "has shape"),
        "missing": (_write(tmp_path / "m.pt", {**good, "state_dict": {}}), "missing"),
        "nan": (_write(tmp_path / "n.pt", {**good, "state_dict": {**good["state_dict"],
                                                                  key: good["state_dict"][key] * np.nan}}),
                "non-finite"),
        "bad rep": (_write(tmp_path / "r.pt", {**good, "spec": json.dumps(
            {**spec, "in_rep": {**spec["in_rep"], "perms": [[0] * spec["in_rep"]["dim"]] * 4}})}), "malformed"),
        "bad kind": (_write(tmp_path / "k.pt", {**good, "spec": json.dumps({**spec, "kind": "resnet"})}),
                     "unknown model kind"),
    }
    (tmp_path / "t.pt").write_text("not a zip")
    for name, (path, message) in cases.items():
        with pytest.raises(ModelFileError, match=message) as exc:
            load_model(path)
        assert "\n" not in str(exc.value) and str(path) in str(exc.value), name
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "fifo.pt")
        with pytest.raises(FileInputError, match="FIFO"):
            load_model(tmp_path / "fifo.pt")
    with pytest.raises(ExportError, match="save_model supports"):
        save_model(_Holder(), tmp_path / "x.pt")


def test_export_cli(tmp_path, capsys):
    save_model(EMLP(IN, OUT, 2, 1), tmp_path / "m.pt")
    assert main(["export", str(tmp_path / "m.pt"), "--torchscript", str(tmp_path / "m.ts"),
                 "--onnx", str(tmp_path / "m.onnx")]) == 0
    out = capsys.readouterr().out
    assert "wrote ONNX" in out and "wrote TorchScript" in out and (tmp_path / "m.onnx").stat().st_size > 0
    assert main(["export", str(tmp_path / "m.pt")]) == 2
    assert "nothing to do" in capsys.readouterr().err
    (tmp_path / "bad.pt").write_text("x")
    assert main(["export", str(tmp_path / "bad.pt"), "--onnx", str(tmp_path / "b.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error:") and "Traceback" not in err
