"""`morphsym bench planner`: its rows and their contract (no timing assertions)."""

import json

import pytest

from morphsym.bench.planner import group_reps
from morphsym.cli.main import main as cli_main
from morphsym.nn import planner
from morphsym.nn.isotypic import choose_basis


def test_grid_rows_report_every_path_and_the_planners_choice(capsys):
    assert cli_main(["bench", "planner", "--groups", "d4,C3-VEC", "--threads", "1", "--widths", "16", "--batches",
                     "1,8", "--no-targets", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[0].startswith("# morphsym bench planner:") and "load average" in out[0]
    rows = [json.loads(s) for s in out if s.startswith("{")]
    assert [(r["group"], r["mode"], r["batch"]) for r in rows] == [
        (g, m, b) for g in ("D4", "C3-vec") for m in ("train", "eval") for b in (1, 8)]
    for r in rows:
        in_rep, out_rep = group_reps(r["group"])
        variants = {"blocks", "dense"} | ({"orbit"} if in_rep.is_signed_perm else set())
        assert set(r["ratio"]) == variants and set(r["seconds"]) == variants | {"mlp"}
        copies = r["width"] // len(in_rep.group)
        basis = choose_basis(in_rep, copies, out_rep, batch=r["batch"], threads=1)
        want = "orbit" if basis == "orbit" else planner.emlp_path(
            in_rep.group, in_rep.dim, r["width"], out_rep.dim, 2, r["batch"], r["mode"] == "train")
        assert r["auto"] == want
        assert r["auto_over_best"] >= 1.0 and r["best"] in variants
    assert "worst auto/best" in out[-1]


@pytest.mark.parametrize("argv,msg", [
    (["--groups", "K4,Q8"], "--groups"),
    (["--modes", "train,infer"], "--modes"),
    (["--widths", "0"], "--widths"),
    (["--targets-only", "--no-targets"], "not allowed"),
])
def test_bad_arguments_are_named_errors(argv, msg, capsys):
    try:
        rc = cli_main(["bench", "planner", *argv])
    except SystemExit as exc:
        rc = exc.code
    captured = capsys.readouterr()
    assert rc == 2 and msg in captured.err + captured.out
