"""The docs' results tables that carry a ``<!-- table: ... -->`` marker equal what tools/results_tables.py computes
from the raw CSVs (mean +- sample sd over seeds)."""

import importlib.util
from pathlib import Path

import pytest

pytestmark = pytest.mark.light

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("results_tables", ROOT / "tools" / "results_tables.py")
rt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rt)


def _pages():
    return [p for p in sorted((ROOT / "docs").glob("*.md")) if "<!-- table:" in p.read_text(encoding="utf-8")]


def test_generated_tables_in_the_docs_are_current():
    pages = _pages()
    assert {p.name for p in pages} >= {"results.md", "rl.md"}
    for page in pages:
        text = page.read_text(encoding="utf-8")
        assert rt.regenerate(text, ROOT) == text, f"{page.name}: run python tools/results_tables.py docs/{page.name}"


def test_cells_use_the_sample_sd():
    # values 1, 2, 3: sample sd 1 (ddof 1); the population sd 0.816 is what the tables printed before
    assert rt.fmt_mean_sd([1.0, 2.0, 3.0]) == "2.00 +- 1.0"
    rows = [{"fraction": "0.1", "n_train": "7000", "model": "mlp", "test_mse": str(v), "stopped": s}
            for v, s in [(0.1, "cap"), (0.2, "patience"), (0.3, "cap")]]
    table = rt.com_table(rows, ["0.1", "0.5"], ["mlp", "emlp"])
    assert table[2] == "| 7,000 (0.1) | 0.200 +- 0.100 (n=3, 2 capped) | pending |"
    assert table[3].endswith("| pending | pending |")


def test_check_reports_a_stale_table_and_rewrite_fixes_it(tmp_path, capsys):
    (tmp_path / "r.csv").write_text("method,seed,return,episode_length,symmetry_index,contact_asymmetry,wall_s\n"
                                    + "".join(f"{m},{s},{s + 1},{10 * s},0.5,0.1,{s + 2}\n"
                                              for m in rt.RL_METHODS for s in range(3)))
    page = tmp_path / "p.md"
    page.write_text("text\n<!-- table: rl r.csv --eval-steps 50 -->\n| old |\n|---|\n| plain | 2 +- 0.8 |\n\nafter\n")
    assert rt.main([str(page), "--check", "--root", str(tmp_path)]) == 1
    assert "stale" in capsys.readouterr().out
    assert rt.main([str(page), "--root", str(tmp_path)]) == 0
    text = page.read_text()
    assert "| plain | 2.00 +- 1.0 | 10.0 +- 10 | 0.500 +- 0 | 0.100 +- 0 | 3.00 +- 1.0 |" in text
    assert "episode length (of 50)" in text and text.endswith("\nafter\n")
    assert rt.main([str(page), "--check", "--root", str(tmp_path)]) == 0


def test_bad_markers_are_refused(tmp_path):
    with pytest.raises(rt.TableError, match="not followed by a table"):
        rt.regenerate("<!-- table: rl r.csv -->\nno table\n", tmp_path)
    with pytest.raises(rt.TableError, match="bad table marker"):
        rt.regenerate("<!-- table: bogus r.csv -->\n| a |\n", tmp_path)


def test_rl_table_methods_option_picks_and_orders_rows(tmp_path):
    (tmp_path / "r.csv").write_text("method,seed,return,episode_length,symmetry_index,contact_asymmetry,wall_s\n"
                                    + "".join(f"{m},{s},{s + 1},{10 * s},0.5,0.1,{s + 2}\n"
                                              for m in ("gru", "plain") for s in range(2)))
    table = rt.build("rl r.csv --methods plain,gru", tmp_path)
    assert [row.split(" | ")[0] for row in table[2:]] == ["| plain", "| gru"]
    with pytest.raises(rt.TableError, match="no rows for method 'aug'"):
        rt.build("rl r.csv", tmp_path)
