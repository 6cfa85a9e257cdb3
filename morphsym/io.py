"""Safe, atomic file output: JSON, CSV, NPZ and text written to a temporary file then renamed.

Only safe formats are read or written (no pickle): ``np.load(..., allow_pickle=False)``, JSON, CSV,
YAML through ``yaml.safe_load``.

Writes only ever create a new file or replace a regular file: a target that is a symlink, a device node,
a FIFO, a socket or a directory is refused (:class:`WriteTargetError`) before anything is written. A
failure of the operating system (permissions, read-only or full file system) is raised as
:class:`FileWriteError`, whose message names the path. New files get the mode the umask gives
(``0o666 & ~umask``); a replaced file keeps its mode.
"""

from __future__ import annotations

import csv
import io
import json
import os
import stat
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

__all__ = ["FileInputError", "FigureSizeError", "WriteTargetError", "FileWriteError", "NonFiniteDataError",
           "read_regular_file",
           "read_regular_text", "atomic_write_bytes", "atomic_write_text", "write_json", "write_csv", "save_npz",
           "load_npz", "save_figure", "current_umask", "check_write_targets"]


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


def save_figure(fig, path: str | os.PathLike, **savefig_kwargs) -> Path:
    """Render a matplotlib figure (format from the suffix, PNG by default) and write it atomically; a resolution
    that is not positive or too large is refused first (:func:`check_figure_size`)."""
    path = Path(path)
    check_figure_size(fig, savefig_kwargs.get("dpi"))
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", **savefig_kwargs)
    return atomic_write_bytes(path, buf.getvalue())
