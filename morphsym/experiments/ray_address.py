"""``--ray ADDRESS``: the address format checked when the command line is parsed, the cluster probed before any work.

``ray.init(address=...)`` on a name that does not resolve, a closed port or a server that is not Ray retries for
minutes (it logs "Failed to connect to GCS" and waits). So: ``ray_address`` (an argparse type) accepts only
``local``, ``auto``, ``HOST:PORT`` and ``ray://HOST:PORT``; ``check_ray_reachable`` then opens a TCP connection to
HOST:PORT (``RAY_CONNECT_TIMEOUT_S``) and connects a throw-away Ray driver in a child process with Ray's own
GCS timeouts shortened, killed after ``RAY_PROBE_TIMEOUT_S``, so this process's Ray settings stay untouched.
Failures are one ``cannot connect to Ray at ADDRESS: REASON`` line.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import socket
import subprocess
import sys

__all__ = ["RayConnectError", "parse_ray_address", "ray_address", "check_ray_reachable", "RAY_CONNECT_TIMEOUT_S",
           "RAY_PROBE_TIMEOUT_S"]

RAY_CONNECT_TIMEOUT_S = 5.0
RAY_PROBE_TIMEOUT_S = 45.0
#: Ray's GCS client settings (read from the environment by its C++ core) for the probe process only
_PROBE_ENV = {"RAY_gcs_rpc_server_connect_timeout_s": "2", "RAY_gcs_rpc_server_reconnect_timeout_s": "5",
              "RAY_gcs_server_request_timeout_seconds": "5"}
_HOST = r"(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}"\
        r"[A-Za-z0-9])?)*)"
_ADDRESS = re.compile(rf"^(?P<scheme>ray://)?(?P<host>{_HOST}):(?P<port>[0-9]{{1,5}})$")
_PROBE = "import sys, ray; ray.init(address=sys.argv[1], log_to_driver=False); ray.shutdown()"


_REACHABLE: set[str] = set()


class RayConnectError(ValueError):
    """The Ray cluster named by ``--ray`` cannot be reached (the message names the address and why)."""


def _split(address: str) -> tuple[str, str, int] | None:
    """(scheme, host, port) of ``[ray://]HOST:PORT``, or None when ``address`` is not of that form."""
    m = _ADDRESS.match(address)
    if m is None or not 1 <= int(m["port"]) <= 65535:
        return None
    return m["scheme"] or "", m["host"].strip("[]"), int(m["port"])


def parse_ray_address(text: str) -> str:
    """``local``, ``auto`` (any case), ``HOST:PORT`` or ``ray://HOST:PORT`` (port 1..65535), else ValueError."""
    address = str(text).strip()
    if address.lower() in ("local", "auto"):
        return address.lower()
    if _split(address) is None:
        raise ValueError(
            f"not a Ray address: {text!r}; give local (a one-CPU local instance), auto (the running cluster), "
            "HOST:PORT of the head's GCS (e.g. 10.0.0.1:6379) or ray://HOST:PORT (Ray client, e.g. ray://head:10001)")
    return address


def ray_address(text: str) -> str:
    """An argparse ``type``: :func:`parse_ray_address`, its error as argparse's."""
    try:
        return parse_ray_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def check_ray_reachable(address: str, connect_timeout: float = RAY_CONNECT_TIMEOUT_S,
                        probe_timeout: float = RAY_PROBE_TIMEOUT_S) -> None:
    """Refuse (:class:`RayConnectError`) a Ray address that no Ray cluster answers on, within the timeouts.

    ``local`` starts its own instance and is not probed. ``HOST:PORT`` gets a TCP connect first (no Ray import),
    then every address but ``local`` one driver connection in a child process.
    """
    if address == "local" or address in _REACHABLE:
        return
    if importlib.util.find_spec("ray") is None:
        raise ValueError("--ray needs the 'ray' package (pip install ray)")
    parts = _split(address)
    if parts is not None:
        _, host, port = parts
        try:
            with socket.create_connection((host, port), timeout=connect_timeout):
                pass
        except TimeoutError:
            raise RayConnectError(f"cannot connect to Ray at {address}: no answer from {host}:{port} within "
                                  f"{connect_timeout:g} s") from None
        except OSError as exc:
            raise RayConnectError(f"cannot connect to Ray at {address}: {exc.strerror or exc}") from None
    env = {**os.environ, **_PROBE_ENV}
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE, address], env=env, capture_output=True, text=True,
                              timeout=probe_timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise RayConnectError(f"cannot connect to Ray at {address}: no Ray cluster answered within "
                              f"{probe_timeout:g} s (is it a Ray head's GCS port, and the same Ray version?)") from None
    if done.returncode != 0:
        raise RayConnectError(f"cannot connect to Ray at {address}: {_last_error(done.stderr)}")
    _REACHABLE.add(address)  # probed once per process (the CLI probes, then run_sweep would again)


def _last_error(stderr: str) -> str:
    """The exception line of a child's traceback (``ConnectionError: ...``), else its last line."""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if re.match(r"^[A-Za-z_.]*(Error|Exception)\b:", ln):
            return ln.split(": ", 1)[-1] if ": " in ln else ln
    return lines[-1] if lines else "the Ray driver exited without a message"
