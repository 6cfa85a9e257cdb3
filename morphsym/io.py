"""Safe, atomic file output: JSON, CSV, NPZ and text written to a temporary file then renamed.

Only safe formats are read or written (no pickle): ``np.load(..., allow_pickle=False)``, JSON, CSV,
YAML through ``yaml.safe_load``. Every JSON and YAML text morphsym parses goes through :func:`parse_json` /
:func:`parse_yaml` (or :func:`check_nesting` before a loader of its own), which refuse nesting deeper than
:data:`MAX_NESTING` levels (:class:`NestingError`) before the recursive parsers see it.

:func:`folder_lock` serialises the processes that write into one results folder (``fcntl.flock`` on a lock
file in it); :func:`claim_folder` marks a folder as in use by a live process (the claim vanishes with it).

Writes only ever create a new file or replace a regular file: a target that is a symlink, a device node,
a FIFO, a socket or a directory is refused (:class:`WriteTargetError`) before anything is written. A
failure of the operating system (permissions, read-only or full file system) is raised as
:class:`FileWriteError`, whose message names the path. New files get the mode the umask gives
(``0o666 & ~umask``); a replaced file keeps its mode.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import stat
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import numpy as np

__all__ = ["FileInputError", "FigureSizeError", "WriteTargetError", "FileWriteError", "NonFiniteDataError",
           "read_regular_file", "check_regular_file",
           "read_regular_text", "atomic_write_bytes", "atomic_write_text", "write_json", "write_csv", "save_npz",
           "load_npz", "save_figure", "current_umask", "check_write_targets", "NestingError", "MAX_NESTING",
           "plain_texts", "check_nesting", "parse_json", "parse_yaml", "read_json", "folder_lock", "FolderClaim",
           "claim_folder",
           "live_claims"]


class FileInputError(ValueError):
    """An input path that is not a readable regular file of bounded size (the message names the path)."""


class WriteTargetError(ValueError):
    """An output path that exists and is not a regular file (symlink, device, FIFO, socket, directory)."""


class FileWriteError(OSError):
    """The operating system refused a write (permissions, read-only or full file system); names the path.

    ``cause_errno`` is the underlying error's errno, ``path`` the target; ``str()`` is one line:
    ``cannot write PATH: REASON``.
    """

    def __init__(self, path, cause: OSError):
        reason = cause.strerror or str(cause) or type(cause).__name__
        super().__init__(f"cannot write {path}: {reason}")
        self.path = str(path)
        self.cause_errno = cause.errno

    def __str__(self) -> str:
        return str(self.args[0])


class NonFiniteDataError(ValueError):
    """A data file holds NaN or inf where finite numbers are required (the message names file and array)."""


class NestingError(ValueError):
    """A JSON or YAML text whose lists / mappings nest deeper than the bound (the message names the input)."""


#: deepest nesting of lists and mappings read from a JSON or YAML text (morphsym's own files nest under 10
#: levels; Python's recursive parsers and everything that walks the result fail near 1000)
MAX_NESTING = 100

_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def _bracket_depth(text: str) -> int:
    """The deepest nesting of ``[ {`` against ``] }`` in ``text`` (vectorised; an upper bound for YAML)."""
    b = np.frombuffer(text.encode("utf-8", errors="replace"), dtype=np.uint8)
    if b.size == 0:
        return 0
    step = ((b == 91) | (b == 123)).astype(np.int64) - ((b == 93) | (b == 125))
    return int(np.cumsum(step).max(initial=0))


def _yaml_depth(text: str, limit: int) -> int:
    """The nesting depth of a YAML text from its parse events (the event parser keeps a stack, no recursion);
    stops counting past ``limit``. A text that does not parse returns 0 (the loader reports it)."""
    import yaml

    depth = deepest = 0
    try:
        for ev in yaml.parse(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
            if isinstance(ev, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                deepest = max(deepest, depth)
                if deepest > limit:
                    break
            elif isinstance(ev, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                depth -= 1
    except yaml.YAMLError:
        return deepest
    return deepest


def check_nesting(text: str, kind: str = "json", what: str = "input", max_depth: int = MAX_NESTING) -> None:
    """Raise :class:`NestingError` when the JSON (``kind="json"``) or YAML text nests lists and mappings more
    than ``max_depth`` levels. JSON: bracket depth outside strings; YAML: a bound from brackets and
    indentation, then (only when that bound is over) the exact depth from the parse events."""
    if kind == "json":
        deepest = _bracket_depth(_JSON_STRING.sub('""', text))
    else:
        indent = max((len(ln) - len(ln.lstrip(" -")) for ln in text.splitlines()), default=0)
        deepest = _bracket_depth(text) + indent + 1
        if deepest > max_depth:
            deepest = _yaml_depth(text, max_depth)
    if deepest > max_depth:
        raise NestingError(f"{what} nests lists or mappings more than {max_depth} levels deep (the limit of "
                           "morphsym's inputs; a malformed or hostile file?)")


def parse_json(text: str | bytes | bytearray, what: str = "JSON input", max_depth: int = MAX_NESTING, **kwargs):
    """``json.loads(text, **kwargs)`` after :func:`check_nesting` (a RecursionError becomes NestingError too)."""
    if isinstance(text, (bytes, bytearray)):
        text = bytes(text).decode("utf-8")
    check_nesting(text, "json", what, max_depth)
    try:
        return json.loads(text, **kwargs)
    except RecursionError:
        raise NestingError(f"{what} nests too deeply to be read") from None


def read_json(path: str | os.PathLike, what: str = "JSON file", max_bytes: int | None = None, **kwargs):
    """The JSON value of the regular file ``path`` (:func:`read_regular_text`, then :func:`parse_json`)."""
    text = read_regular_text(path, max_bytes=MAX_INPUT_BYTES if max_bytes is None else max_bytes, what=what)
    return parse_json(text, what=f"{what} {path}", **kwargs)


def parse_yaml(text: str, what: str = "YAML input", max_depth: int = MAX_NESTING):
    """``yaml.safe_load(text)`` after :func:`check_nesting` (a RecursionError becomes NestingError too)."""
    import yaml

    check_nesting(text, "yaml", what, max_depth)
    try:
        return yaml.safe_load(text)
    except RecursionError:
        raise NestingError(f"{what} nests too deeply to be read") from None


#: Default size bound of a model or spec file read by morphsym (a 200-leg URDF is about 1 MiB).
MAX_INPUT_BYTES = 64 * 1024 * 1024


def read_regular_file(path: str | os.PathLike, *, max_bytes: int = MAX_INPUT_BYTES, what: str = "file") -> bytes:
    """The bytes of ``path``, which must be a regular file (symlinks followed) of at most ``max_bytes``.

    Device nodes, FIFOs, sockets and directories are refused before anything is read (a FIFO would block,
    ``/dev/zero`` never ends); the size is checked on the open descriptor, and the read stops at the bound,
    so a file that grows while it is read cannot exhaust memory.
    """
    path = Path(path)
    _require_regular(path, what, max_bytes)
    try:
        # O_NONBLOCK: a path swapped for a FIFO between stat and open must not block the open
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise FileInputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise FileInputError(f"{what} {path} is not a regular file; only regular files are read")
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise FileInputError(f"{what} {path} is over the {max_bytes}-byte limit")
    return data


def check_regular_file(path: str | os.PathLike, what: str = "file", max_bytes: int = MAX_INPUT_BYTES) -> None:
    """Raise unless ``path`` (symlinks followed) is a regular file of at most ``max_bytes``
    (:class:`FileInputError`; FileNotFoundError / IsADirectoryError for a missing path / a folder)."""
    _require_regular(Path(path), what, max_bytes)


def _require_regular(path: Path, what: str, max_bytes: int) -> None:
    """Raise unless ``path`` (symlinks followed) is a regular file of at most ``max_bytes``."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} not found: {path}") from None
    except OSError as exc:
        raise FileInputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(f"expected a {what}, got the directory {path}")
    if not stat.S_ISREG(st.st_mode):
        raise FileInputError(f"{what} {path} is {_kind(st.st_mode)}; only regular files are read")
    if st.st_size > max_bytes:
        raise FileInputError(f"{what} {path} is {st.st_size} bytes, over the {max_bytes}-byte limit")


def read_regular_text(path: str | os.PathLike, *, max_bytes: int = MAX_INPUT_BYTES, what: str = "file") -> str:
    """:func:`read_regular_file` decoded as UTF-8 (undecodable bytes replaced)."""
    return read_regular_file(path, max_bytes=max_bytes, what=what).decode("utf-8", errors="replace")


def _kind(mode: int) -> str:
    return ("a symlink" if stat.S_ISLNK(mode) else "a directory" if stat.S_ISDIR(mode) else
            "a FIFO" if stat.S_ISFIFO(mode) else
            "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else
            "a socket" if stat.S_ISSOCK(mode) else "not a regular file")


def _existing_regular_mode(path: Path) -> int | None:
    """Permission bits of ``path`` if it is a regular file, None if nothing is there (lstat: links not followed).

    Anything else at ``path`` raises :class:`WriteTargetError`.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise FileWriteError(path, exc) from None
    if not stat.S_ISREG(st.st_mode):
        raise WriteTargetError(f"refusing to write {path}: it is {_kind(st.st_mode)}; "
                               "only a regular file is replaced (or a new one created)")
    return stat.S_IMODE(st.st_mode)


def check_write_targets(*paths: str | os.PathLike) -> None:
    """Refuse now (:class:`WriteTargetError`) the paths a later write would refuse: those that exist and are not
    regular files. For commands that write their summaries only after hours of work."""
    for p in paths:
        _existing_regular_mode(Path(p))


def current_umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux /proc), else set and restored."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def _ensure_folder(path: Path) -> None:
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # the parent (or one above it) exists and is not a directory
        raise FileWriteError(path, NotADirectoryError(20, f"{parent} is not a directory")) from None
    except OSError as exc:
        raise FileWriteError(path, exc) from None
    if not parent.is_dir():
        raise FileWriteError(path, NotADirectoryError(20, f"{parent} is not a directory"))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: temp file in the same folder, fsync, rename over ``path``.

    ``path`` must be absent or a regular file (checked with ``lstat`` before and just before the rename);
    anything else raises :class:`WriteTargetError` and nothing is written. OS failures raise
    :class:`FileWriteError` naming ``path``; the temp file is removed on any failure.
    """
    path = Path(path)
    _ensure_folder(path)
    mode = _existing_regular_mode(path)
    if mode is None:
        mode = 0o666 & ~current_umask()
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fchmod(fh.fileno(), mode)
            os.fsync(fh.fileno())
        _existing_regular_mode(path)  # again: something else may have appeared at path meanwhile
        os.replace(tmp, path)
        tmp = None
        _fsync_folder(path.parent)
    except WriteTargetError:
        raise
    except OSError as exc:
        if isinstance(exc, FileWriteError):
            raise
        raise FileWriteError(path, exc) from None
    finally:
        if tmp is not None and os.path.lexists(tmp):
            os.unlink(tmp)
    return path


def _fsync_folder(folder: Path) -> None:
    """Make the rename durable (best effort: not every OS / file system can fsync a directory)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _jsonable(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def write_json(path: str | os.PathLike, obj, indent: int = 2) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=indent, default=_jsonable) + "\n")


def write_csv(path: str | os.PathLike, rows: Iterable[Mapping], fieldnames: list[str] | None = None) -> Path:
    rows = list(rows)
    if fieldnames is None:
        fieldnames = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fieldnames, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: _jsonable(v) if isinstance(v, (np.generic, np.ndarray)) else v for k, v in r.items()})
    return atomic_write_text(path, buf.getvalue())


def save_npz(path: str | os.PathLike, **arrays) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


#: Default bound of the uncompressed size of an NPZ file read by :func:`load_npz`.
MAX_NPZ_BYTES = 8 * 1024 ** 3


def load_npz(path: str | os.PathLike, *, finite: bool = False, max_bytes: int = MAX_NPZ_BYTES,
             what: str = "NPZ file") -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` file (no pickle), which must be a regular file of at most ``max_bytes``
    uncompressed. ``finite=True`` refuses NaN / inf in any floating or complex array
    (:class:`NonFiniteDataError`, naming the file, the array and the count)."""
    import zipfile

    path = Path(path)
    _require_regular(path, what, max_bytes)
    with open(path, "rb") as fh:
        if fh.read(4) not in (b"PK\x03\x04", b"PK\x05\x06"):  # a zip archive (an empty one: end record)
            raise FileInputError(f"{what} {path} is not a valid NPZ file (no zip header)")
    try:
        with np.load(path, allow_pickle=False) as z:
            total = sum(info.file_size for info in z.zip.infolist())
            if total > max_bytes:
                raise FileInputError(f"{what} {path} holds {total} bytes uncompressed, over the "
                                     f"{max_bytes}-byte limit")
            arrays = {}
            for k in z.files:
                try:
                    arrays[k] = z[k]
                except ValueError as exc:  # NumPy refuses an object (pickled) array without allow_pickle
                    raise FileInputError(f"{what} {path}: array {k!r} cannot be read safely ({exc}); only plain "
                                         "arrays are read, never pickled objects") from None
    except (zipfile.BadZipFile, EOFError) as exc:
        raise FileInputError(f"{what} {path} is not a valid NPZ file: {exc}") from None
    if finite:
        for k, a in arrays.items():
            if a.dtype.kind in "fc":
                bad = int(a.size - np.count_nonzero(np.isfinite(a)))
                if bad:
                    raise NonFiniteDataError(f"{what} {path}: array {k!r} holds {bad} non-finite value(s) "
                                             f"(NaN or inf) of {a.size}")
    return arrays


#: the largest figure rendered: 2^27 pixels (512 MiB as RGBA) and matplotlib's Agg limit of 2^16 pixels a side
MAX_FIGURE_PIXELS = 1 << 27
MAX_FIGURE_SIDE = 1 << 16


class FigureSizeError(ValueError):
    """A figure whose resolution (dpi) is not a positive finite number, or whose pixels would not fit."""


def check_figure_size(fig, dpi=None) -> None:
    """Refuse a ``dpi`` that is not finite and > 0, or a figure of more than MAX_FIGURE_PIXELS pixels (or a side
    over MAX_FIGURE_SIDE) at that dpi, before matplotlib allocates the canvas."""
    import math

    dpi = fig.dpi if dpi is None or dpi == "figure" else dpi
    if isinstance(dpi, bool) or not isinstance(dpi, (int, float)) or not math.isfinite(dpi) or dpi <= 0:
        raise FigureSizeError(f"dpi must be a finite number > 0, got {dpi!r}")
    w, h = (float(x) * dpi for x in fig.get_size_inches())
    if max(w, h) > MAX_FIGURE_SIDE or w * h > MAX_FIGURE_PIXELS:
        raise FigureSizeError(f"a {w:.0f} x {h:.0f} pixel figure at dpi {dpi:g} is too large (at most "
                              f"{MAX_FIGURE_SIDE} pixels a side and {MAX_FIGURE_PIXELS:,} in all); use a smaller dpi")


def plain_texts(fig) -> None:
    """Draw every text of ``fig`` as written (``parse_math`` off), except the tick labels and offset texts
    matplotlib formats itself (log axes use mathtext): names of robots, links, joints and elements in titles,
    labels, legends and annotations are text, never mathtext (``$\\foo{$`` in a robot name raised
    ParseFatalException at draw time). Call it after the texts exist and before anything draws the figure."""
    from matplotlib.text import Text

    own = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis, getattr(ax, "zaxis", None)):
            if axis is not None:
                own.update(axis.get_ticklabels(which="both"))
                own.add(axis.get_offset_text())
    for t in fig.findobj(Text):
        if t not in own:
            t.set_parse_math(False)


def save_figure(fig, path: str | os.PathLike, **savefig_kwargs) -> Path:
    """Render a matplotlib figure (format from the suffix, PNG by default) and write it atomically; a resolution
    that is not positive or too large is refused first (:func:`check_figure_size`), and every text but the tick
    labels is drawn as written (:func:`plain_texts`)."""
    path = Path(path)
    check_figure_size(fig, savefig_kwargs.get("dpi"))
    plain_texts(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", **savefig_kwargs)
    return atomic_write_bytes(path, buf.getvalue())


# --------------------------------------------------------------------------- folders shared by processes
#: the lock file :func:`folder_lock` creates in a folder
LOCK_NAME = ".morphsym.lock"
_CLAIM_GLOB = ".claim-*"  # no .json suffix: run readers glob *.json
_HELD: dict[str, list] = {}  # realpath -> [fd, depth]: the locks this process holds (flock is per open file)


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold the exclusive lock of ``folder`` (created if missing): ``fcntl.flock`` on ``folder/.morphsym.lock``,
    blocking until every other process has released it. Re-entrant within a process. Where ``fcntl`` is
    missing (Windows) the block runs unlocked."""
    folder = Path(folder)
    _ensure_folder(folder / LOCK_NAME)
    key = os.path.realpath(folder)
    held = _HELD.get(key)
    if held is not None:
        held[1] += 1
        try:
            yield folder
        finally:
            held[1] -= 1
        return
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield folder
        return
    path = folder / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o666 & ~current_umask())
    except OSError as exc:
        raise FileWriteError(path, exc) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        _HELD[key] = [fd, 1]
        yield folder
    finally:
        _HELD.pop(key, None)
        os.close(fd)  # closing the descriptor releases the lock


class FolderClaim:
    """A live process's claim on a folder: ``folder/.claim-<pid>-<token>`` holding ``record``, flocked by
    this process for as long as the claim lives, so that :func:`live_claims` in another process sees it while
    this process runs and drops it once the process is gone (however it ended). Create and read claims only
    inside :func:`folder_lock` of the folder."""

    def __init__(self, folder: str | os.PathLike, record: Mapping):
        import fcntl
        import secrets

        self.path = Path(folder) / f".claim-{os.getpid()}-{secrets.token_hex(6)}"
        self.fd: int | None
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
        except OSError as exc:
            raise FileWriteError(self.path, exc) from None
        fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(self.fd, (json.dumps(dict(record), default=_jsonable) + "\n").encode("utf-8"))

    def release(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> FolderClaim:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def claim_folder(folder: str | os.PathLike, record: Mapping) -> FolderClaim | None:
    """A :class:`FolderClaim` on ``folder`` (None where ``fcntl`` is missing: claims need flock)."""
    try:
        import fcntl  # noqa: F401
    except ImportError:  # pragma: no cover - not POSIX
        return None
    return FolderClaim(folder, record)


def live_claims(folder: str | os.PathLike, exclude: FolderClaim | None = None) -> list[dict]:
    """The records of the claims on ``folder`` whose processes are alive (stale claim files are removed)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return []
    out = []
    for p in sorted(Path(folder).glob(_CLAIM_GLOB)):
        if exclude is not None and p == exclude.path:
            continue
        try:
            fd = os.open(p, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
        except OSError:
            continue
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:  # its process holds it: alive
                with os.fdopen(os.dup(fd), "rb") as fh:
                    data = fh.read(MAX_INPUT_BYTES)
                try:
                    record = parse_json(data.decode("utf-8", "replace"), what=f"claim file {p}")
                except ValueError:
                    record = {}
                out.append(record if isinstance(record, dict) else {})
                continue
            with contextlib.suppress(OSError):  # nobody holds it: its process is gone
                os.unlink(p)
        finally:
            os.close(fd)
    return out
