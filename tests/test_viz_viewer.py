"""`morphsym view`: the viser page draws every symmetric copy; checked in headless Chromium."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess

import numpy as np
import pinocchio as pin
import pytest
import viser  # a core dependency: a broken install fails here instead of skipping

from morphsym.robots import load_robot
from morphsym.viz.viewer import OrbitViewer

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-quic", "--no-first-run", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader", "--hide-scrollbars"]


@pytest.fixture(scope="module")
def viewer(hand_made_solo):
    v = OrbitViewer(hand_made_solo, host="127.0.0.1", port=0)
    yield v
    v.stop()


def test_sliders_move_every_copy(viewer):
    sym = viewer.symmetry
    angles = np.linspace(-0.6, 0.6, len(viewer.sliders))
    configs = viewer.set_joint_angles(angles)
    np.testing.assert_allclose(viewer.joint_angles(), angles, atol=1e-9)
    for c in configs:
        np.testing.assert_allclose(c.q[7:], sym.act_q(c.element, angles), atol=1e-12)
    # the mesh handles of copy g sit where forward kinematics of g.q puts them

    data = viewer.model.createData()
    pin.forwardKinematics(viewer.model, data, configs[2].q)
    part = viewer.geometry.parts[5]
    T = data.oMi[part.joint].homogeneous @ part.placement
    np.testing.assert_allclose(viewer.parts[2][5].position, T[:3, 3], atol=1e-6)
    with pytest.raises(ValueError, match="joint angles"):
        viewer.set_joint_angles([0.0, 1.0])


def test_element_toggle_hides_its_copy(viewer):
    viewer.element_boxes[1].value = False
    viewer._apply_visibility()
    assert viewer.copies[1][0].visible is False and viewer.copies[0][0].visible is True
    viewer.element_boxes[1].value = True
    viewer._apply_visibility()
    assert viewer.copies[1][0].visible is True


def _tinted_pixels(png: bytes) -> tuple[float, int]:
    """(std, number of saturated pixels) of the 3-D view, without the GUI panel, toast and axes gizmo."""
    import io

    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    h, w, _ = img.shape
    canvas = img[160:h - 70, : int(0.55 * w)]
    saturation = canvas.max(axis=2) - canvas.min(axis=2)
    return float(canvas.std()), int((saturation > 0.2).sum())  # copies are tinted; grid/background are grey


class _DevTools:
    """Minimal Chrome DevTools Protocol client over viser's websockets dependency (replies and buffered events).

    Every wait is for a message (a reply or an event); ``timeout`` is only a safety net that fails with a message.
    """

    def __init__(self, ws_url: str, timeout: float):
        from websockets.sync.client import connect

        self.ws = connect(ws_url, max_size=2**26, open_timeout=timeout)
        self.timeout = timeout
        self.events: list[dict] = []
        self._id = 0

    def _recv(self, what: str) -> dict:
        import json

        try:
            return json.loads(self.ws.recv(timeout=self.timeout))
        except TimeoutError:
            pytest.fail(f"chromium sent no {what} within the {self.timeout:.0f} s safety timeout")

    def call(self, method: str, **params) -> dict:
        import json

        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = self._recv(f"reply to {method}")
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def wait_event(self, method: str) -> dict:
        """The first (buffered or next) event named ``method``, e.g. ``Page.loadEventFired``."""
        while True:
            for i, msg in enumerate(self.events):
                if msg["method"] == method:
                    return self.events.pop(i)
            msg = self._recv(f"{method} event")
            if "method" in msg:
                self.events.append(msg)

    def next_frames(self, n: int = 2) -> None:
        """Return after the page has rendered ``n`` more animation frames (its own clock, not ours)."""
        promise = (f"new Promise(r => {{ let k = {int(n)}; "
                   "const f = () => (--k > 0 ? requestAnimationFrame(f) : r(1)); requestAnimationFrame(f); })")
        self.call("Runtime.evaluate", expression=promise, awaitPromise=True)

    def close(self):
        self.ws.close()


def _chromium() -> str:
    """Debian's chromium; a missing browser skips locally but fails in CI (env CI=true), where .ci/run installs it."""
    path = shutil.which("chromium")
    if path is None:
        if os.environ.get("CI", "").lower() in ("true", "1"):
            pytest.fail("CI: Debian's chromium is not installed, so the viewer is not checked in a browser")
        pytest.skip("Debian's chromium is not installed (CI installs it and fails without it)")
    return path


#: safety timeouts only (each fails with a message naming what did not happen); nothing is timed
STARTUP_TIMEOUT_S, DRAW_TIMEOUT_S = 90.0, 180.0


def _start_chromium(chromium: str, tmp_path):
    """Start headless chromium on a port it picks itself (``--remote-debugging-port=0``); returns (process, port).

    Its stderr is drained by a thread into ``chromium.log`` (a pipe nobody reads would block chromium's GL
    warnings); the thread signals the "DevTools listening on" line, or chromium's exit.
    """
    import re
    import threading

    cmd = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,500",
           "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0", "about:blank"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    found: dict[str, int] = {}
    ready = threading.Event()

    def drain():
        with (tmp_path / "chromium.log").open("wb") as log:
            for line in proc.stderr:
                log.write(line)
                log.flush()
                m = re.search(rb"DevTools listening on ws://127\.0\.0\.1:(\d+)/", line)
                if m and not ready.is_set():
                    found["port"] = int(m.group(1))
                    ready.set()
        ready.set()  # EOF: chromium exited (or closed stderr) without announcing a port

    threading.Thread(target=drain, daemon=True).start()
    if not ready.wait(STARTUP_TIMEOUT_S) or "port" not in found:
        log = (tmp_path / "chromium.log").read_text(errors="replace")[-2000:]
        _stop(proc)
        pytest.fail(f"chromium announced no DevTools port (exit code {proc.poll()}); its log ends:\n{log}")
    return proc, found["port"]


def _stop(proc) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=20)


@pytest.mark.slow  # starts a browser: about 10-30 s
def test_headless_chromium_sees_the_robots(viewer, tmp_path):
    """Open the page in headless Chromium (software WebGL): once the page has loaded and its viser client has
    connected, screenshot after each pair of rendered frames until the tinted copies are on the canvas."""
    chromium = _chromium()
    import base64
    import json
    import threading
    import time
    import urllib.request

    connected = threading.Event()
    viewer.server.on_client_connect(lambda _client: connected.set())
    proc, port = _start_chromium(chromium, tmp_path)
    try:
        pages = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list",
                                                  timeout=STARTUP_TIMEOUT_S).read())
        page = next(p for p in pages if p.get("type") == "page")
        tools = _DevTools(page["webSocketDebuggerUrl"], STARTUP_TIMEOUT_S)
        try:
            tools.call("Page.enable")
            tools.call("Page.navigate", url=f"http://127.0.0.1:{viewer.port}")
            tools.wait_event("Page.loadEventFired")  # the page's own "loaded" state
            assert connected.wait(STARTUP_TIMEOUT_S), "the page loaded but its viser client never connected"
            std, tinted, frames, png = 0.0, 0, 0, b""
            deadline = time.monotonic() + DRAW_TIMEOUT_S  # a safety net: the loop waits on the page's frames
            while not (std > 0.02 and tinted > 300):
                if time.monotonic() > deadline:
                    (tmp_path / "view.png").write_bytes(png)
                    pytest.fail(f"after {frames} rendered frames ({DRAW_TIMEOUT_S:.0f} s safety timeout) the "
                                f"canvas has std {std:.3f} and {tinted} tinted pixels (want > 0.02 and > 300): "
                                f"the robots were not drawn; last screenshot {tmp_path / 'view.png'}")
                tools.next_frames(2)
                frames += 2
                png = base64.b64decode(tools.call("Page.captureScreenshot", format="png")["data"])
                std, tinted = _tinted_pixels(png)
            (tmp_path / "view.png").write_bytes(png)
        finally:
            tools.close()
    finally:
        _stop(proc)


def test_skeleton_viewer_for_a_robot_without_meshes():
    from morphsym.viz.geometry import skeleton

    v = OrbitViewer(load_robot("trifinger"), port=0)
    try:
        assert not v.geometry.has_meshes and len(v.symmetry.group) == 3
        configs = v.set_joint_angles(np.full(len(v.sliders), 0.3))
        data = v.model.createData()
        pin.forwardKinematics(v.model, data, configs[1].q)
        pin.updateFramePlacements(v.model, data)
        np.testing.assert_allclose(np.asarray(v.skeletons[1].points), skeleton(v.model, data)[0], atol=1e-5)
        v.show_planes.value = False
        v.update()
        assert all(handle is None for _, _, handle in v.planes)
    finally:
        v.stop()


# ------------------------------------------------------------------ Host / Origin checks of the viewer
def _status(port: int, host: str, origin: str | None = None, websocket: bool = False) -> int:
    """Status code of a GET (or WebSocket upgrade) sent with these Host / Origin headers."""

    lines = ["GET / HTTP/1.1", f"Host: {host}"] + ([f"Origin: {origin}"] if origin else [])
    if websocket:
        lines += ["Upgrade: websocket", "Connection: Upgrade", "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
                  "Sec-WebSocket-Version: 13", f"Sec-WebSocket-Protocol: viser-v{viser.__version__}"]
    with socket.create_connection(("127.0.0.1", port), timeout=20) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        data = b""
        while b"\r\n" not in data:
            chunk = s.recv(4096)
            if not chunk:
                break
            data += chunk
    return int(data.split(b" ", 2)[1])


def test_requests_from_other_origins_or_hosts_are_refused(viewer):
    port = viewer.port
    assert port > 0  # bound to port 0: the OS picked it, read back from the server
    assert _status(port, f"127.0.0.1:{port}") == 200
    assert _status(port, f"localhost:{port}") == 200
    assert _status(port, f"127.0.0.1:{port}", f"http://127.0.0.1:{port}", websocket=True) == 101
    n = len(viewer.guard.refused)
    # DNS rebinding: the attacker's name in Host; cross-site WebSocket: a foreign Origin
    assert _status(port, f"evil.example:{port}") == 403
    assert _status(port, f"evil.example:{port}", websocket=True) == 403
    assert _status(port, f"127.0.0.1:{port}", "http://evil.example", websocket=True) == 403
    assert _status(port, f"127.0.0.1:{port}", "null", websocket=True) == 403
    assert len(viewer.guard.refused) == n + 4


def test_guard_rules():
    from morphsym.viz.viewer import RequestGuard, is_loopback_host

    g = RequestGuard("127.0.0.1", allowed_hosts=["viewer.lab"])
    assert g.reason("127.0.0.1:8080", None) is None and g.reason("[::1]:8080", "http://[::1]:8080") is None
    assert g.reason("viewer.lab:8080", "https://viewer.lab:8080") is None
    assert "not this server" in g.reason("attacker.com:8080", None)
    assert "not this page" in g.reason("127.0.0.1:8080", "http://127.0.0.1:9999")
    assert g.reason(None, None) == "no Host header"
    assert is_loopback_host("127.0.0.1") and is_loopback_host("::1") and is_loopback_host("localhost")
    assert not is_loopback_host("0.0.0.0") and not is_loopback_host("192.168.1.5") and not is_loopback_host("")


def test_view_warns_on_a_public_host(monkeypatch, capsys):
    import morphsym.viz.viewer as viewer_mod
    from morphsym.cli.main import main

    seen = {}

    class FakeViewer:  # stands in for the server: the CLI's job here is the warning and the host it passes
        def __init__(self, robot, host, port, seed):
            seen["host"] = host
            self.port = 1234

        def stop(self):
            seen["stopped"] = True

    monkeypatch.setattr(viewer_mod, "OrbitViewer", FakeViewer)
    import time

    def interrupt(_):
        raise KeyboardInterrupt

    monkeypatch.setattr(time, "sleep", interrupt)
    assert main(["view", "solo", "--host", "0.0.0.0", "--port", "0"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("morphsym: warning: --host 0.0.0.0 is not a loopback address") and seen["stopped"]
    assert main(["view", "solo", "--port", "0"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_orbit_viewer_warns_on_a_public_host(hand_made_solo):
    from morphsym.viz.viewer import PublicHostWarning

    with pytest.warns(PublicHostWarning, match="0.0.0.0"):
        v = OrbitViewer(hand_made_solo, host="0.0.0.0", port=0)
    try:
        assert _status(v.port, f"evil.example:{v.port}") == 403
        assert _status(v.port, f"127.0.0.1:{v.port}") == 200
    finally:
        v.stop()


# ------------------------------------------------------------------ no markup from the model reaches the page
_HOSTILE = '<iframe srcdoc="<script>parent.pwned=1</script>"></iframe>**x**[l](javascript:alert(1))'


def _viser_strings(port: int, want: str, timeout: float = 30.0) -> list[str]:
    """Every string of the websocket messages the page's client receives (until one holds ``want``)."""
    import time

    import msgspec
    import zstandard
    from websockets.sync.client import connect

    def strings(obj):
        if isinstance(obj, str):
            yield obj
        elif isinstance(obj, dict):
            for k, v in obj.items():
                yield from strings(k)
                yield from strings(v)
        elif isinstance(obj, (list, tuple)):
            for v in obj:
                yield from strings(v)

    found: list[str] = []
    with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                 origin=f"http://127.0.0.1:{port}", max_size=2**28, open_timeout=timeout) as ws:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not any(want in s for s in found):
            frame = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
            n_inner, n_comp = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
            inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + n_comp], max_output_size=n_inner)
            found += list(strings(msgspec.msgpack.decode(inner)))
    return found


def test_model_names_reach_the_page_as_text_never_markup(tmp_path):
    """A URDF whose <robot name> is an iframe with a script: the page and the websocket messages hold its
    escaped text in the markdown panel and no tag of it (viser renders raw HTML inside markdown)."""
    import urllib.request
    from xml.sax.saxutils import quoteattr

    from morphsym.robots.library import resolve

    text = resolve("trifinger")[1].read_text()
    head, rest = text.split("<robot", 1)
    rest = rest.split(">", 1)[1]
    urdf = tmp_path / "trifinger.urdf"
    urdf.write_text(f"{head}<robot name={quoteattr(_HOSTILE)}>{rest}")
    robot = load_robot(str(urdf))
    assert robot.symmetry.robot_name == _HOSTILE
    v = OrbitViewer(robot, port=0)
    try:
        page = urllib.request.urlopen(f"http://127.0.0.1:{v.port}/").read().decode("utf-8", "replace")
        assert "pwned" not in page and "<iframe" not in page
        strings = _viser_strings(v.port, "Sliders move the identity copy")  # the markdown panel
        assert not [s for s in strings if "<iframe" in s or "<script" in s or "](javascript" in s]
        from morphsym.viz.viewer import markdown_text

        escaped = markdown_text(_HOSTILE)
        assert [s for s in strings if escaped in s], "the robot name never reached the page"
    finally:
        v.stop()


def test_markdown_text_leaves_no_markup():
    from morphsym.viz.viewer import markdown_text

    out = markdown_text(_HOSTILE + "<!-- c -->&lt;\n# h `c` $x$")
    assert "<" not in out and ">" not in out and "\n" not in out
    assert "&amp;lt;" in out  # the input's own entity stays text, never decoded into a "<"
    assert "\\*\\*x\\*\\*" in out and "\\[l\\]\\(javascript" in out and "\\$x\\$" in out
