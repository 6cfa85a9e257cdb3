"""The one argument grammar of every morphsym command (and of the `morphsym bench` parsers).

* Lists are comma-separated (``--groups C2,K4``); where a flag takes several values, space-separated values
  (``--groups C2 K4``) and a mix are accepted too. Empty items are ignored; an empty list is an error. Commands
  whose runs are named by an item (models, methods, groups) count a repeated item once.
* Numbers are checked when the command line is parsed, before any work starts: ``positive_int`` (>= 1),
  ``nonnegative_int`` (>= 0), ``positive_float`` (finite, > 0); NaN and inf are refused.
* Group names are case-insensitive: ``k4``, ``K4``, ``c2xc2xc2`` and ``C2xC2xC2`` name the same group.
* The same flag names for the same things: ``--group`` / ``--groups``, ``--seed`` (one seed) /
  ``--seeds`` (how many, 0..N-1), ``--out``, ``--device``, ``--no-progress``, ``--fixed-base`` /
  ``--floating-base``; every flag has a help text that states its default once, as ``(default X)``.

Parse errors go through argparse (``morphsym CMD: error: argument --groups: ...``, exit 2).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable, Sequence

__all__ = [
    "canonical_group_name",
    "group_choice",
    "CommaList",
    "add_list_argument",
    "add_device_argument",
    "add_seed_argument",
    "add_progress_argument",
    "add_base_arguments",
    "add_identify_arguments",
    "UP_AXES",
    "join_signed_values",
    "add_lr_schedule_argument",
    "positive_int",
    "nonnegative_int",
    "positive_float",
    "fraction",
    "check_width_fits",
    "base_text",
    "floats",
    "ints",
    "check_out_dir",
]

class GroupNameError(argparse.ArgumentTypeError, ValueError):
    """A group name that names nothing (argparse prints its message as is: ``argument --group: empty group name``)."""


_FACTOR = re.compile(r"^([A-Za-z])(\d+)(\^\d+)?$")


def canonical_group_name(text: str) -> str:
    """The library's spelling of a group name typed in any case: ``k4`` -> ``K4``, ``c2xc2`` -> ``C2xC2``.

    Each factor of a direct product (``x`` between factors) is a letter and an order, optionally ``^k``; the
    letter is upper-cased. Other words (``full``) are lower-cased; a ``NAME:elements`` suffix is kept as is.
    """
    text = str(text).strip()
    if not text:
        raise GroupNameError("empty group name")
    name, sep, rest = text.partition(":")
    factors = re.split(r"(?<=\d)[xX](?=[A-Za-z])", name.strip())
    if all(_FACTOR.match(f) for f in factors):
        name = "x".join(f[0].upper() + f[1:] for f in factors)
    else:
        name = name.strip().lower()
    return name + sep + rest.strip()


def group_choice(choices: Sequence[str]) -> Callable[[str], str]:
    """An argparse ``type``: one of ``choices`` (group names), matched case-insensitively."""
    by_key = {c.lower(): c for c in choices}

    def parse(text: str) -> str:
        key = str(text).strip().lower()
        if key not in by_key:
            raise argparse.ArgumentTypeError(f"unknown group {text!r}; choose from {', '.join(choices)} "
                                             "(any case)")
        return by_key[key]

    parse.__name__ = "group"
    return parse


class CommaList(argparse.Action):
    """Store a list: every value is split at commas and each item converted with ``item`` (an argparse-style
    type: a callable raising ``ValueError`` / ``ArgumentTypeError``); ``choices`` are checked per item."""

    def __init__(self, option_strings, dest, item: Callable[[str], object] = str, item_choices=None, **kw):
        self.item, self.item_choices = item, item_choices
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        values = [values] if isinstance(values, str) else list(values or [])
        out = []
        for text in values:
            for part in str(text).split(","):
                part = part.strip()
                if not part:
                    continue
                try:
                    val = self.item(part)
                except (ValueError, TypeError, argparse.ArgumentTypeError) as exc:
                    raise argparse.ArgumentError(self, f"bad item {part!r}: {exc}") from None
                if self.item_choices is not None and val not in self.item_choices:
                    raise argparse.ArgumentError(self, f"unknown item {part!r}; choose from "
                                                       f"{', '.join(map(str, self.item_choices))}")
                out.append(val)
        if not out and self.nargs not in ("*", "?"):
            raise argparse.ArgumentError(self, "expected at least one comma-separated value")
        setattr(namespace, self.dest, out)


def add_deprecated_alias(p, old: str, new: str) -> argparse.Action:
    """``old`` as a hidden alias of the already-added flag ``new`` (same parsing, same destination); using it
    prints one ``morphsym: note:`` line naming ``new``. Kept for one release after a flag is renamed."""
    import sys

    target = p._option_string_actions[new]
    base = type(target)

    class Deprecated(base):  # type: ignore[valid-type, misc]
        def __call__(self, parser, namespace, values, option_string=None):
            print(f"morphsym: note: {option_string} is deprecated; use {new}", file=sys.stderr)
            super().__call__(parser, namespace, values, option_string)

    kw = {k: getattr(target, k) for k in ("dest", "nargs", "type", "choices", "metavar") if getattr(target, k, None)
          is not None}
    if isinstance(target, CommaList):
        kw.update(item=target.item, item_choices=target.item_choices)
    action = p.add_argument(old, action=Deprecated, default=argparse.SUPPRESS, help=argparse.SUPPRESS, **kw)
    action.deprecated_for = new  # hidden from --help; the grammar tests check the flag it stands for
    return action


def add_list_argument(p, *flags: str, item: Callable[[str], object] = str, choices=None, nargs: str | None = "+",
                      **kw) -> argparse.Action:
    """A comma-list flag (``nargs="+"`` also takes space-separated values; ``None`` for exactly one token,
    e.g. where a positional argument may follow)."""
    return p.add_argument(*flags, action=CommaList, item=item, item_choices=choices, nargs=nargs, **kw)


def add_lr_search_grid_arguments(p, low: float, high: float, range_text: str, from_help: str) -> None:
    """``--lr-grid`` / ``--lr-range`` / ``--lr-from`` of a command with ``--lr-search`` (one grammar everywhere)."""
    p.add_argument("--lr-grid", type=positive_int, default=20,
                   help="number of log-spaced rates of --lr-search (default 20, as the paper)")
    add_list_argument(p, "--lr-range", item=float, default=[low, high], metavar="LR",
                      help=f"LOW,HIGH: the rates of --lr-search (default {range_text}; the paper does not state its "
                           "range)")
    p.add_argument("--lr-from", default=None, metavar="FILE", help=from_help)


def add_lr_schedule_argument(p) -> None:
    """``--lr-schedule {constant,plateau}`` of every training command (one flag, one help text)."""
    p.add_argument("--lr-schedule", type=str.lower, choices=("constant", "plateau"), default="constant",
                   help="learning-rate schedule: constant (default, the paper's protocol) or plateau (torch's "
                        "ReduceLROnPlateau: lr x 0.5 once the validation loss has gone more than patience // 10 "
                        "epochs without a 1e-4 relative improvement; training still ends by early stopping or the "
                        "epoch cap)")


def positive_int(text: str) -> int:
    """An argparse ``type``: an integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """An argparse ``type``: an integer >= 0 (a seed, a count that may be zero)."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_float(text: str) -> float:
    """An argparse ``type``: a finite number > 0 (a learning rate, a duration)."""
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def fraction(text: str) -> float:
    """An argparse ``type``: a training fraction, a finite number in (0, 1]."""
    value = float(text)
    if not (math.isfinite(value) and 0 < value <= 1):
        raise argparse.ArgumentTypeError(f"must be a training fraction in (0, 1], got {text!r}")
    return value


def add_device_argument(p, default: str = "auto") -> None:
    """``--device``: ``auto`` (CUDA, then MPS, then CPU), ``cpu``, ``cuda``, ``cuda:1``, ``mps``."""
    p.add_argument("--device", default=default,
                   help=f"torch device: auto (CUDA, then MPS, then CPU), cpu, cuda, cuda:1, mps (default {default})")


def add_seed_argument(p, what: str, default: int = 0) -> None:
    """``--seed``: one integer seed (``--seeds`` is the count of seeds 0..N-1 where a command runs several)."""
    p.add_argument("--seed", type=nonnegative_int, default=default, help=f"seed of {what} (default {default})")


def add_progress_argument(p, help: str = "no progress bars (for logs and scripts)") -> None:
    """``--no-progress``: no progress bars (log-friendly output); ``help`` says what is printed instead."""
    p.add_argument("--no-progress", action="store_true", help=help)


def add_base_arguments(p) -> None:
    """``--fixed-base`` / ``--floating-base`` (mutually exclusive) into ``args.floating_base``: None (default:
    bundled robots as the library lists them; a URDF path floating unless its root link is ``world``)."""
    base = p.add_mutually_exclusive_group()
    base.add_argument("--fixed-base", dest="floating_base", action="store_const", const=False, default=None,
                      help="load the robot with its root link fixed to the world")
    base.add_argument("--floating-base", dest="floating_base", action="store_const", const=True,
                      help="load the robot with a free-flyer root joint (default: bundled robots as listed by "
                           "`morphsym robots`; a URDF path floating unless its root link is 'world')")


#: ``--up-axis`` values: the world axis that points up in the robot's file (``auto``: detected from the model)
UP_AXES = ("x", "y", "z", "-x", "-y", "-z", "auto")
#: flags whose value may start with ``-`` (``--up-axis -y``; argparse would take ``-y`` for a flag)
_SIGNED_VALUE_FLAGS = ("--up-axis",)


def join_signed_values(argv: Sequence[str]) -> list[str]:
    """``[..., "--up-axis", "-y", ...]`` -> ``[..., "--up-axis=-y", ...]`` (argparse reads a lone ``-y`` as a flag)."""
    out, argv = [], list(argv)
    k = 0
    while k < len(argv):
        if argv[k] in _SIGNED_VALUE_FLAGS and k + 1 < len(argv) and argv[k + 1] in UP_AXES:
            out.append(f"{argv[k]}={argv[k + 1]}")
            k += 2
            continue
        out.append(argv[k])
        k += 1
    return out


def add_identify_arguments(p, progress_help: str | None = None) -> None:
    """The identification flags of every command that identifies a robot (``identify``, ``show``, ``view``): the
    base flags, ``--up-axis``, ``--spec``, ``--subgroup``, ``--threshold``, ``--samples``, ``--ignore-limits``,
    ``--q0``, ``--no-q0-search``, ``--kinetic``, ``--approximate`` and ``--no-progress``; the same names and meanings
    everywhere, so a group found with flags is found again by any of these commands with the same flags."""
    add_base_arguments(p)
    p.add_argument("--up-axis", type=str.lower, choices=UP_AXES, default="z",
                   help="the world axis that points up (against gravity) in the robot's file: the model is rotated "
                        "at load so that this axis is z; `auto` detects it from a floating-base robot's feet "
                        "(write -x/-y/-z as --up-axis=-y or --up-axis -y) (default z)")
    p.add_argument("--subgroup", metavar="g_s,...", help="keep only the subgroup generated by these elements")
    p.add_argument("--threshold", type=float, default=None,
                   help="acceptance threshold on the relative dynamics residual (default 0.2)")
    p.add_argument("--spec", metavar="FILE", help="verify this hand-written symmetry spec instead of identifying "
                   "(a MorphoSymm robot config is detected by its keys and cross-checked against identification)")
    p.add_argument("--samples", type=int, default=16,
                   help="random states (>= 1) used to verify each element on the dynamics (default 16)")
    p.add_argument("--ignore-limits", action="store_true",
                   help="accept actions whose image of the joint limits differs from the limits (dynamics only)")
    p.add_argument("--q0", metavar="X,Y,...", help="reference joint configuration (nq_j comma-separated values) "
                   "about which the action is affine (default: searched among zero, the mid-range and coplanar "
                   "configurations)")
    p.add_argument("--no-q0-search", action="store_true",
                   help="without --q0, use the zero configuration only (no reference-configuration search)")
    p.add_argument("--kinetic", action="store_true",
                   help="put kinetic-energy-only symmetries (those that flip gravity) into the group, for data "
                   "without gravity")
    p.add_argument("--approximate", action="store_true",
                   help="put approximately symmetric elements into the group (under the threshold, but their "
                   "residuals over 1e-3 and 1000 times those of the others); by default they are listed apart")
    add_progress_argument(p, help=progress_help or "no phase lines on stderr while a large robot is being "
                          "identified")


def check_width_fits(flag: str, width: int, layers: int, networks: int = 1, bytes_per_weight: int = 16) -> None:
    """Refuse (``LayerMemoryError``, with the figure) a width / depth whose hidden weights cannot fit in memory.

    A lower bound: ``networks * max(layers - 1, 1) * width^2`` hidden-to-hidden weights at ``bytes_per_weight``
    each (float32 weight, gradient and Adam's two moments: 16). Checked before any network is built, so a typo
    like ``--hidden 100000000`` fails at once instead of allocating until the machine swaps.
    """
    from morphsym.nn.memory import check_fits

    weights = int(networks) * max(int(layers) - 1, 1) * int(width) ** 2
    check_fits(f"{flag} {width} ({layers} hidden layers)", weights * bytes_per_weight,
               f"{weights:,} hidden weights at {bytes_per_weight} B each",
               f"use a smaller {flag} or fewer hidden layers")


def check_out_dir(path, flag: str = "--out") -> None:
    """Refuse, before any work, an output folder that cannot be made: a file or FIFO at ``path`` or above it, or
    an unwritable parent. Nothing is created (a run that fails later leaves no empty folder)."""
    import os
    from pathlib import Path

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"{flag} {path} exists and is not a directory")
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise NotADirectoryError(f"cannot write {path}: Not a directory ({flag}: {probe} is not a folder)")
    if probe != path and not os.access(probe, os.W_OK | os.X_OK):
        raise PermissionError(13, f"cannot write {path}: Permission denied ({flag})")


def base_text(floating_base: bool) -> str:
    """``floating base`` / ``fixed base``: how the output names the base a robot was loaded with."""
    return "floating base" if floating_base else "fixed base"


def floats(value, what: str) -> list[float]:
    """Numbers from a comma string (``"0.1,1.0"``) or a list of numbers / strings; an empty list is an error."""
    items = value if isinstance(value, (list, tuple)) else str(value).split(",")
    try:
        vals = [float(t) for t in items if str(t).strip()]
    except ValueError:
        raise ValueError(f"{what} must be a comma list of numbers, got {value!r}") from None
    if not vals:
        raise ValueError(f"{what} is empty")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what} must be finite numbers, got {value!r}")
    return vals


def ints(value, what: str) -> list[int]:
    """Positive integers from a comma string or a list."""
    vals = floats(value, what)
    if any(v != int(v) or v < 1 for v in vals):
        raise ValueError(f"{what} must be positive integers, got {value!r}")
    return [int(v) for v in vals]
