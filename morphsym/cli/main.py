"""`morphsym` entry point: discovers every module of ``morphsym.cli`` that defines ``register(cli)``.

A command module adds its subcommands through :class:`CLI`::

    def register(cli):
        p = cli.command("identify", help="...")               # morphsym identify ...
        q = cli.subcommand("bench", "layers", help="...")     # morphsym bench layers ...
        p.set_defaults(func=run)                               # run(args) -> int exit code

Handlers import heavy modules (torch, pinocchio) lazily so that ``morphsym --help`` stays fast.
Errors derived from ``ValueError``/``FileNotFoundError`` raised by a handler, and any other ``OSError``
(permission denied, read-only or full file system: ``cannot write PATH: REASON``), are printed as one line
(``morphsym: error: ...``) with exit code 2, not as a traceback.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import os
import pkgutil
import sys

GROUP_HELP = {
    "bench": "benchmarks that print measured figures and ratios",
    "experiment": "reproduce the paper's experiments",
}


class CLI:
    def __init__(self, parser: argparse.ArgumentParser):
        self.parser = parser
        self._sub = parser.add_subparsers(dest="command", metavar="COMMAND")
        self._groups: dict[str, argparse._SubParsersAction] = {}

    def command(self, name: str, help: str, **kw) -> argparse.ArgumentParser:
        return self._sub.add_parser(name, help=help, description=help, **kw)

    def subcommand(self, group: str, name: str, help: str, **kw) -> argparse.ArgumentParser:
        if group not in self._groups:
            gp = self._sub.add_parser(group, help=GROUP_HELP.get(group, group), description=GROUP_HELP.get(group))
            self._groups[group] = gp.add_subparsers(dest=f"{group}_command", metavar="NAME")
            gp.set_defaults(func=lambda args, gp=gp: (gp.print_help(), 2)[1])
        return self._groups[group].add_parser(name, help=help, description=help, **kw)


def build_parser() -> argparse.ArgumentParser:
    from morphsym import __version__

    parser = argparse.ArgumentParser(
        prog="morphsym",
        description="Find the discrete morphological symmetries of robots and exploit them in learning.",
    )
    parser.add_argument("--version", action="version", version=f"morphsym {__version__}")
    cli = CLI(parser)
    import morphsym.cli as pkg

    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name == "main":
            continue
        mod = importlib.import_module(f"morphsym.cli.{info.name}")
        if hasattr(mod, "register"):
            mod.register(cli)
    return parser


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """``parser.parse_args(argv)``, but an unknown argument is refused by the command's own parser (its usage),
    naming the closest flag it has and its ``--help``."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        sub = parser
        for dest in ("command", f"{getattr(args, 'command', None)}_command"):
            name = getattr(args, dest, None)
            action = next((a for a in sub._actions if isinstance(a, argparse._SubParsersAction)), None)
            if name is None or action is None or name not in action.choices:
                break
            sub = action.choices[name]
        flags = [f for a in sub._actions if a.help != argparse.SUPPRESS for f in a.option_strings]  # not hidden
        close = difflib.get_close_matches(extra[0].split("=")[0], flags, n=1) if extra[0].startswith("-") else []
        hint = f"did you mean {close[0]}? " if close else ""
        sub.error(f"unrecognized arguments: {' '.join(extra)} ({hint}`{sub.prog} --help` lists its arguments)")
    return args


def _reopen_closed_std_streams() -> None:
    """Put /dev/null on a closed stdin/stdout/stderr (``2>&-``): the next file opened would take that descriptor
    (C libraries' messages landing in it), and ``sys.stderr`` is None then (``sys.stderr.flush()`` failed)."""
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        try:
            os.fstat(fd)
        except OSError:
            got = os.open(os.devnull, os.O_RDWR)  # the lowest free descriptor: this one
            if got != fd:
                os.close(got)
                continue
        if getattr(sys, name) is None:
            setattr(sys, name, open(fd, mode, closefd=False))


def main(argv: list[str] | None = None) -> int:
    from morphsym.workers import configure_openmp, set_adaptive

    configure_openmp()  # the CLI owns its process: OpenMP threads sleep, not spin (before torch loads; docs/nn.md)
    # load-adaptive threads only when asked: torch's own CPU kernels round differently at another thread count, so a
    # thread count read from the load would make results depend on the machine's load
    set_adaptive(os.environ.get("MORPHSYM_ADAPTIVE_THREADS") == "1")
    _reopen_closed_std_streams()
    from .args import join_signed_values

    parser = build_parser()
    args = _parse(parser, join_signed_values(sys.argv[1:] if argv is None else argv))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        _check_device(args)
        rc = args.func(args)
    except ModuleNotFoundError as exc:  # an optional dependency: one line naming the extra that installs it
        from morphsym.extras import missing_extra

        err = missing_extra(exc)
        if err is None:
            raise
        # "this needs X" reads "`morphsym CMD` needs X"; a message with its own subject follows a colon
        msg, cmd = str(err), f"`morphsym {args.command}`"
        line = f"{cmd} {msg.removeprefix('this ')}" if msg.startswith("this needs") else f"{cmd}: {msg}"
        print(f"morphsym: error: {line}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, KeyError, NotADirectoryError, IsADirectoryError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"morphsym: error: {msg}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # an allocation no size check foresaw: one line, not NumPy's traceback
        print(f"morphsym: error: out of memory: {str(exc).splitlines()[0] if str(exc) else 'MemoryError'}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"morphsym: interrupted; {_interrupted_note(args)}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # permissions, read-only or full file system, ...: one line naming the path
        print(f"morphsym: error: {_os_error_line(exc)}", file=sys.stderr)
        return 2
    return int(rc or 0)


def _check_device(args) -> None:
    """A ``--device`` that names no usable backend (xla, vulkan, a CUDA device on a machine without one) is refused
    before the command does any work (it used to fail at the first tensor move, after the data set was built)."""
    device = getattr(args, "device", None)
    if isinstance(device, str) and device not in ("", "auto"):
        from morphsym.experiments.common import choose_device

        choose_device(device)


def _interrupted_note(args) -> str:
    """What an interrupted command kept and how to resume: the run folder of an experiment (``args.resume_note``
    set by the command, else ``--out``); files are written atomically, so no file is left half-written."""
    note = getattr(args, "resume_note", None)
    if note:
        return note
    out = getattr(args, "out", None)
    if getattr(args, "command", None) == "experiment" and out:
        return (f"the runs that finished are kept in {out}/runs; run the same command again to resume (finished "
                "runs are not repeated)")
    return "every file is written atomically, so none is left half-written; run the command again to redo it"


def _os_error_line(exc: OSError) -> str:
    """``cannot write PATH: Permission denied`` for morphsym's own write errors, else ``PATH: REASON``."""
    from morphsym.io import FileWriteError

    if isinstance(exc, FileWriteError) or not exc.strerror:
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror


if __name__ == "__main__":
    raise SystemExit(main())
