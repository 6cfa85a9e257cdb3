"""One CLI grammar over every command: every flag has a help text stating its default at most once, group
names are case-insensitive, lists are comma-separated (space-separated too where a flag takes several values),
the same names for the same things, help naming the command typed; and --fixed-base / --floating-base."""

from __future__ import annotations

import argparse
import contextlib
import io
import re
from pathlib import Path

import pytest

from morphsym.cli.args import CommaList, canonical_group_name, nonnegative_int
from morphsym.cli.main import build_parser, main

LIST_DESTS = {"groups", "models", "methods", "fractions", "widths", "batches", "sim_recordings", "names"}
ROBOT_COMMANDS = {("identify",), ("show",), ("view",), ("experiment", "com"), ("bench", "identify")}


def _subparsers(parser):
    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


def _walk(parser, words=()):
    sub = _subparsers(parser)
    if sub is None:
        yield words, parser
        return
    for name, child in sub.choices.items():
        yield from _walk(child, words + (name,))


def _bench_parsers():
    from morphsym.bench import isotypic, train_paths
    from morphsym.bench.layers import add_arguments

    layers = argparse.ArgumentParser(prog="benchmarks/layers.py")
    add_arguments(layers)
    return [(("bench", "layers", "--isotypic"), isotypic.build_parser("morphsym bench layers --isotypic")),
            (("benchmarks/layers.py",), layers), (("benchmarks/train_paths.py",), train_paths.build_parser())]


ALL = list(_walk(build_parser())) + _bench_parsers()
IDS = [" ".join(w) for w, _ in ALL]


def _required_argv(parser) -> list[str]:
    """The smallest argv that satisfies the parser's required arguments."""
    argv = []
    for a in parser._actions:
        if not a.option_strings and a.nargs not in ("*", "?", argparse.REMAINDER) and a.dest != "help":
            argv.append("solo")
        elif a.required:
            argv += [a.option_strings[0]] + ([] if a.nargs == 0 else ["x"])
    for grp in parser._mutually_exclusive_groups:
        if grp.required:
            a = grp._group_actions[0]
            argv += [a.option_strings[0]] + ([] if a.nargs == 0 else ["x"])
    return argv


def _parse(parser, argv):
    with contextlib.redirect_stderr(io.StringIO()) as err:
        try:
            return parser.parse_args(argv)
        except SystemExit as exc:
            raise AssertionError(f"{argv} does not parse: {err.getvalue().strip()}") from exc


def test_every_command_is_walked():
    names = set(IDS)
    for cmd in ("identify", "robots", "show", "view", "memory-table", "bench augment", "bench layers",
                "bench identify", "experiment com", "experiment contact", "experiment init"):
        assert cmd in names


@pytest.mark.parametrize("words,parser", ALL, ids=IDS)
def test_every_flag_has_a_help_text_with_at_most_one_default(words, parser):
    assert not isinstance(parser.formatter_class, type) or not issubclass(
        parser.formatter_class, argparse.ArgumentDefaultsHelpFormatter), "defaults go into the help text once"
    for a in parser._actions:
        if isinstance(a, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
            continue
        if getattr(a, "deprecated_for", None):  # a renamed flag's old name: hidden, parsed like the new one
            assert a.deprecated_for in parser._option_string_actions
            continue
        name = "/".join(a.option_strings) or a.dest
        assert a.help and a.help is not argparse.SUPPRESS and len(a.help.strip()) > 5, f"{name} has no help"
        assert len(re.findall(r"\(default", a.help)) <= 1 and "(default: None)" not in a.help, name
    text = parser.format_help()
    assert "(default: None)" not in text
    assert words[0].startswith("benchmarks/") or parser.prog.startswith("morphsym " + " ".join(words[:2])), \
        f"help of `{' '.join(words)}` names {parser.prog!r}"


@pytest.mark.parametrize("words,parser", ALL, ids=IDS)
def test_same_names_for_the_same_things(words, parser):
    for a in parser._actions:
        opts = set(a.option_strings)
        if "--seed" in opts or "--seeds" in opts:
            assert a.type in (int, nonnegative_int), f"{words}: {a.option_strings} must be an integer"
        if "--no-progress" in opts:
            assert isinstance(a, argparse._StoreTrueAction) and a.dest == "no_progress"
        if "--device" in opts:
            assert "auto" in a.help and "cuda" in a.help
        if a.dest in LIST_DESTS or (a.dest == "group" and "comma" in (a.help or "")):
            assert isinstance(a, CommaList), f"{words}: {a.option_strings or a.dest} must be a comma list"
        for o in opts:
            assert o not in ("--progress", "--output", "-o", "--dev", "--seed-count", "--group-names",
                             "--no-progress-bar"), f"{words}: use the project's flag name instead of {o}"


@pytest.mark.parametrize("words,parser", ALL, ids=IDS)
def test_group_names_are_case_insensitive_and_lists_comma_separated(words, parser):
    base = _required_argv(parser)
    for a in parser._actions:
        if a.dest not in ("group", "groups"):
            continue
        flag = a.option_strings[0]
        lower, upper = _parse(parser, base + [flag, "k4"]), _parse(parser, base + [flag, "K4"])
        assert getattr(lower, a.dest) == getattr(upper, a.dest)
        value = getattr(upper, a.dest)
        assert value == "K4" or value == ["K4"], f"{words} {flag} k4 gave {value!r}"
        if isinstance(a, CommaList):
            both = getattr(_parse(parser, base + [flag, "c2,K4"]), a.dest)
            assert both == ["C2", "K4"]
            if a.nargs == "+":
                assert getattr(_parse(parser, base + [flag, "C2", "k4"]), a.dest) == both
                assert getattr(_parse(parser, base + [flag, "C2,", "k4"]), a.dest) == both
    for a in parser._actions:
        if isinstance(a, CommaList) and a.dest not in ("group", "groups") and a.option_strings:
            item = {"fractions": "0.5", "hidden": "16", "widths": "16", "batches": "8", "threads": "2",
                    "cases": "emlp", "policies": "spin", "lr_range": "1e-3", "aug": "batch",
                    "modes": "eval"}.get(a.dest, "aug")
            flag = a.option_strings[0]
            assert getattr(_parse(parser, base + [flag, f"{item},{item}"]), a.dest) == [
                getattr(_parse(parser, base + [flag, item]), a.dest)[0]] * 2


def test_canonical_group_names():
    assert [canonical_group_name(s) for s in ("k4", " K4 ", "c2", "c2xc2xc2", "C2XC2", "d4", "c2^3", "Full",
                                              "c2:g_s")] == ["K4", "K4", "C2", "C2xC2xC2", "C2xC2", "D4", "C2^3",
                                                              "full", "C2:g_s"]
    with pytest.raises(ValueError):
        canonical_group_name("  ")


def test_bad_list_items_are_argparse_errors(capsys):
    assert _run(["bench", "layers", "--groups", ",", "--no-timing"])[0] == 2
    assert "expected at least one" in capsys.readouterr().err
    rc, _ = _run(["experiment", "com", "--hidden", "64,zero", "--quick"])
    assert rc == 2 and "bad item 'zero'" in capsys.readouterr().err
    rc, _ = _run(["bench", "augment", "--group", "c3", "--n", "10"])
    assert rc == 2 and "choose from C2, K4" in capsys.readouterr().err


def test_help_names_the_command_typed():
    rc, out = _run(["bench", "layers", "--isotypic", "--help"])
    assert rc == 0 and out.startswith("usage: morphsym bench layers --isotypic")
    assert "--groups" in out and "--no-progress" in out


def _run(argv):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
    return rc, buf.getvalue()


# ---------------------------------------------------------------------------------------------- base
@pytest.mark.parametrize("words", sorted(ROBOT_COMMANDS))
def test_robot_commands_take_fixed_or_floating_base(words):
    parser = dict(ALL)[words]
    base = _required_argv(parser)
    assert _parse(parser, base).floating_base is None
    assert _parse(parser, base + ["--fixed-base"]).floating_base is False
    assert _parse(parser, base + ["--floating-base"]).floating_base is True
    with contextlib.redirect_stderr(io.StringIO()), pytest.raises(SystemExit):
        parser.parse_args(base + ["--fixed-base", "--floating-base"])


def _baxter_urdf() -> Path:
    from morphsym.robots import load_robot

    return Path(load_robot("baxter").urdf_path)  # example-robot-data is a core dependency: missing fails


def test_identify_baxter_by_path_fixed_vs_floating(capsys):
    urdf = str(_baxter_urdf())
    assert main(["identify", "baxter"]) == 0
    assert ", fixed base (" in capsys.readouterr().out.split("\n")[0]  # the bundled entry is fixed
    assert main(["identify", urdf]) == 0
    assert ", floating base (" in capsys.readouterr().out.split("\n")[0]  # a path defaults to floating
    assert main(["identify", urdf, "--fixed-base"]) == 0
    fixed = capsys.readouterr().out
    assert ", fixed base (" in fixed.split("\n")[0]
    assert main(["identify", "baxter", "--floating-base"]) == 0
    floating = capsys.readouterr().out
    assert ", floating base (" in floating.split("\n")[0]
    assert "group C2" in fixed and "group C2" in floating  # the sagittal reflection either way


def test_bench_identify_and_com_say_which_base(capsys, tmp_path):
    urdf = str(_baxter_urdf())
    assert main(["bench", "identify", f"baxter,{urdf}", "--repeats", "1", "--fixed-base"]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.split("\n")[2:] if ln.strip() and
            not ln.startswith("slowest")]
    assert len(rows) == 2 and all(r[1] == "fixed" for r in rows)
    from morphsym.cli.experiment_com import _print_base

    _print_base([urdf], None)
    _print_base([urdf], False)
    assert capsys.readouterr().out.split("\n")[:2] == ["baxter: floating base (default)",
                                                       "baxter: fixed base (--fixed-base)"]


@pytest.mark.parametrize("argv,old,new,dest,value", [
    (["experiment", "com", "--group", "K4,C2"], "--group", "--groups", "group", ["K4", "C2"]),
    (["experiment", "com", "--num-layers", "3"], "--num-layers", "--layers", "num_layers", 3),
    (["experiment", "com", "--samples", "500"], "--samples", "--dataset-size", "samples", 500),
    (["experiment", "contact", "--sim", "--epochs", "4"], "--epochs", "--max-epochs", "epochs", 4),
])
def test_renamed_flags_keep_their_old_name_for_a_release_with_a_note(argv, old, new, dest, value, capsys):
    """One vocabulary: lists are plural (--groups), depth is --layers, the epoch cap --max-epochs, the CoM data set's
    size --dataset-size (identify's --samples are verification states); the old spellings parse alike and say so."""
    from morphsym.cli.main import build_parser

    parser = build_parser()
    assert getattr(parser.parse_args(argv), dest) == value
    assert f"{old} is deprecated; use {new}" in capsys.readouterr().err
    new_argv = [new if a == old else a for a in argv]
    assert getattr(parser.parse_args(new_argv), dest) == value
    assert capsys.readouterr().err == ""
    with pytest.raises(SystemExit):  # --help offers the new name only
        parser.parse_args(argv[:2] + ["--help"])
    offered = re.findall(r"(?<![\w-])--[\w-]+", capsys.readouterr().out)
    assert new in offered and old not in offered


@pytest.mark.parametrize("argv, command, hint", [
    (["identify", "solo", "--jsn"], "morphsym identify", "did you mean --json? `morphsym identify --help`"),
    (["experiment", "com", "--quik"], "morphsym experiment com",
     "did you mean --quick? `morphsym experiment com --help`"),
    (["identify", "solo", "extra"], "morphsym identify", "(`morphsym identify --help` lists"),
    (["experiment", "com", "--grop", "K4"], "morphsym experiment com", "did you mean --groups?"),  # not hidden --group
])
def test_an_unknown_argument_is_refused_by_its_command_naming_the_closest_flag(argv, command, hint):
    """A typo'd flag: the command's own usage, and a last line naming the flag meant and the command's help."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    text = err.getvalue()
    last = text.strip().splitlines()[-1]
    assert text.startswith(f"usage: {command} "), text
    assert last.startswith(f"{command}: error: unrecognized arguments: ") and hint in last, last
