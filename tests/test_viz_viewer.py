"""`morphsym view`: the viser page draws every symmetric copy; checked in headless Chromium."""

from __future__ import annotations

import shutil
import socket
import subprocess

import numpy as np
import pytest

pytest.importorskip("viser")
pytest.importorskip("pinocchio")


from morphsym.viz.viewer import OrbitViewer  # noqa: E402

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-quic", "--no-first-run", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader", "--hide-scrollbars"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def viewer(hand_made_solo):
    v = OrbitViewer(hand_made_solo, host="127.0.0.1", port=_free_port())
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
    import pinocchio as pin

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
    """Minimal Chrome DevTools Protocol client over viser's websockets dependency."""

    def __init__(self, ws_url: str):
        from websockets.sync.client import connect

        self.ws = connect(ws_url, max_size=2**26, open_timeout=30)
        self._id = 0

    def call(self, method: str, timeout: float = 60.0, **params):
        import json

        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=timeout))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def close(self):
        self.ws.close()


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
def test_headless_chromium_sees_the_robots(viewer, tmp_path):
    """Open the page in headless Chromium (software WebGL) and poll screenshots until the copies are drawn."""
    import base64
    import json
    import re
    import time
    import urllib.request

    cmd = ["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,500",
           "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0", "about:blank"]
    log = tmp_path / "chromium.log"  # a file, not a pipe: chromium's GL warnings must never block it
    with log.open("w") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
    try:
        port, deadline = None, time.monotonic() + 60
        while port is None and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            m = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", log.read_text(errors="replace"))
            port = int(m.group(1)) if m else None
        assert port is not None, "chromium did not start its DevTools endpoint"
        pages = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30).read())
        page = next(p for p in pages if p.get("type") == "page")
        tools = _DevTools(page["webSocketDebuggerUrl"])
        try:
            tools.call("Page.enable")
            tools.call("Page.navigate", url=f"http://127.0.0.1:{viewer.port}")
            std, tinted, deadline = 0.0, 0, time.monotonic() + 150
            while time.monotonic() < deadline:
                time.sleep(1.0)
                png = base64.b64decode(tools.call("Page.captureScreenshot", format="png")["data"])
                std, tinted = _tinted_pixels(png)
                if std > 0.02 and tinted > 300:
                    break
            (tmp_path / "view.png").write_bytes(png)
        finally:
            tools.close()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=20)
    assert std > 0.02, "the canvas is blank"
    assert tinted > 300, f"only {tinted} tinted pixels: the robots were not drawn"


def test_skeleton_viewer_for_a_robot_without_meshes():
    robots = pytest.importorskip("morphsym.robots")
    if not hasattr(robots, "load_robot"):
        pytest.skip("morphsym.robots.load_robot is not available")
    import pinocchio as pin

    from morphsym.viz.geometry import skeleton

    v = OrbitViewer(robots.load_robot("trifinger"), port=_free_port())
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
