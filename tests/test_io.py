import json

import numpy as np
import pytest

from morphsym.io import atomic_write_text, load_npz, save_figure, save_npz, write_csv, write_json


def test_round_trips(tmp_path):
    write_json(tmp_path / "a" / "r.json", {"x": np.arange(3), "y": np.float32(1.5)})
    assert json.loads((tmp_path / "a" / "r.json").read_text()) == {"x": [0, 1, 2], "y": 1.5}
    write_csv(tmp_path / "r.csv", [{"model": "emlp", "mse": 0.25}, {"model": "mlp", "mse": 0.5}])
    assert (tmp_path / "r.csv").read_text().splitlines() == ["model,mse", "emlp,0.25", "mlp,0.5"]
    save_npz(tmp_path / "d.npz", q=np.eye(2))
    assert np.array_equal(load_npz(tmp_path / "d.npz")["q"], np.eye(2))


def test_failed_write_leaves_old_file_and_no_temp(tmp_path):
    target = tmp_path / "r.json"
    atomic_write_text(target, "old")
    with pytest.raises(TypeError):
        write_json(target, {"bad": object()})
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_save_figure_writes_png(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    out = save_figure(fig, tmp_path / "sub" / "f.png", dpi=50)
    plt.close(fig)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
