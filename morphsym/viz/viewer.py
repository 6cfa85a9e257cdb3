"""`morphsym view`: a local web page (viser) showing all |G| symmetric copies g.q of a robot.

Joint sliders set the identity copy's joint angles q; every copy g is redrawn at g.q (eq. 6 for the base,
rho_QJ(g) for the joints), laid side by side along y. Checkboxes toggle each element's copy, the CoM
momentum arrows g.h = (R l, det(R) R k) (computed for a fixed, seeded velocity v), and the symmetry planes.

Serving: every HTTP and WebSocket request is checked by :class:`RequestGuard` before viser sees it. The
``Host`` header must name this server (an IP address, ``localhost``, the bind name, this machine's host
name, or an extra ``allowed_hosts`` name) and a browser's ``Origin`` must be the page's own
(``http://<Host>``); anything else gets ``403`` (cross-site WebSocket hijacking, DNS rebinding). A
non-loopback ``host`` (e.g. ``0.0.0.0``) serves the page to the network and emits :class:`PublicHostWarning`.

Text from the model (robot, group, joint and element names) is never markup: viser renders raw HTML inside
markdown, so every such string in the markdown panel goes through :func:`markdown_text` (``<``, ``>``, ``&``,
quotes as entities, markdown punctuation backslash-escaped); labels, sliders and checkboxes are plain-text
components.
"""

from __future__ import annotations

import http
import ipaddress
import socket
import threading
import warnings
from collections.abc import Iterable
from contextlib import contextmanager
from urllib.parse import urlsplit

import numpy as np

from .orbit import base_slices, orbit_configurations, symmetry_elements_geometry, transform_momentum
from .palette import ANGULAR_MOMENTUM_COLOUR, LINEAR_MOMENTUM_COLOUR, element_colour, rgb255

__all__ = ["OrbitViewer", "angles_to_q", "RequestGuard", "PublicHostWarning", "ViewerSecurityError",
           "is_loopback_host", "markdown_text"]

_HTML_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}
_MARKDOWN_PUNCTUATION = set("\\`*_{}[]()#+-.!|~$:")


def markdown_text(text) -> str:
    """``text`` as literal text inside markdown: HTML characters as entities (no tag, comment or entity of the
    input survives), markdown punctuation backslash-escaped (no emphasis, link or code), line breaks as spaces."""
    out = []
    for ch in str(text):
        if ch in _HTML_ENTITIES:
            out.append(_HTML_ENTITIES[ch])
        elif ch in _MARKDOWN_PUNCTUATION:
            out.append("\\" + ch)
        elif ch in "\r\n\t" or not ch.isprintable():
            out.append(" ")
        else:
            out.append(ch)
    return "".join(out)


class PublicHostWarning(UserWarning):
    """The viewer binds a non-loopback address: every machine that can reach it may open the page."""


class ViewerSecurityError(RuntimeError):
    """The Host/Origin check could not be installed on this viser version (the viewer is not started)."""


def is_loopback_host(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1); False for wildcards and the rest."""
    h = str(host).strip().strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def _split_host(value: str) -> str:
    """The host name / address of a ``Host`` header value (``name``, ``name:port``, ``[v6]:port``)."""
    value = value.strip().lower()
    if value.startswith("["):
        return value[1:value.find("]")] if "]" in value else value
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return False


class RequestGuard:
    """Accepts a request only if its ``Host`` names this server and its ``Origin`` (when sent) is the page's own.

    Allowed Host names: any IP address literal (DNS rebinding needs a domain name), ``localhost``, the bind
    host, this machine's host names when the bind is not loopback, and ``allowed_hosts``. ``Origin`` must be
    ``http://`` or ``https://`` followed by exactly the request's ``Host``; no ``Origin`` (a non-browser client)
    is accepted. ``refused`` keeps ``(host, origin)`` of the refused requests.
    """

    def __init__(self, bind_host: str, allowed_hosts: Iterable[str] = ()):
        names = {"localhost"} | {h.strip().lower() for h in allowed_hosts if h.strip()}
        bind = str(bind_host).strip().strip("[]").lower()
        if bind and not _is_ip(bind):
            names.add(bind)
        if not is_loopback_host(bind):
            for name in (socket.gethostname(), socket.getfqdn()):
                if name:
                    names.add(name.lower())
        self.names = frozenset(names)
        self.refused: list[tuple[str | None, str | None]] = []
        self.installed = False

    def reason(self, host: str | None, origin: str | None) -> str | None:
        """Why a request with these headers is refused, or None when it is accepted."""
        if not host:
            return "no Host header"
        name = _split_host(host)
        if not (_is_ip(name) or name in self.names):
            return f"Host {host!r} is not this server"
        if origin is None:
            return None
        parts = urlsplit(origin.strip())
        if parts.scheme not in ("http", "https") or parts.netloc.lower() != host.strip().lower():
            return f"Origin {origin!r} is not this page (http://{host})"
        return None

    def wrap(self, process_request):
        """A websockets ``process_request`` that refuses with 403 before calling ``process_request``."""

        def guarded(connection, request):
            host, origin = request.headers.get("Host"), request.headers.get("Origin")
            why = self.reason(host, origin)
            if why is not None:
                self.refused.append((host, origin))
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"morphsym view: refused: {why}\n")
            return process_request(connection, request) if process_request is not None else None

        self.installed = True
        return guarded


class _Proxy:
    """Forwards attribute access to ``target`` except for the names in ``overrides``."""

    def __init__(self, target, overrides: dict):
        self._target, self._overrides = target, overrides

    def __getattr__(self, name):
        if name in self._overrides:
            return self._overrides[name]
        return getattr(self._target, name)


_SERVE_LOCK = threading.Lock()


@contextmanager
def _guarded_viser(guard: RequestGuard):
    """While viser starts its server, its ``websockets.asyncio.server.serve`` call gets ``guard`` in front of
    its ``process_request`` (viser has no hook for request checks); only viser's module reference is swapped."""
    import websockets.asyncio.server as ws_server
    from viser.infra import _infra

    real = _infra.websockets

    def serve(*args, **kwargs):
        kwargs["process_request"] = guard.wrap(kwargs.get("process_request"))
        return ws_server.serve(*args, **kwargs)

    proxy = _Proxy(real, {"asyncio": _Proxy(real.asyncio, {"server": _Proxy(ws_server, {"serve": serve})})})
    with _SERVE_LOCK:
        _infra.websockets = proxy
        try:
            yield
        finally:
            _infra.websockets = real


def _wxyz(R: np.ndarray) -> np.ndarray:
    from .orbit import _matrix_to_quat

    x, y, z, w = _matrix_to_quat(R)
    return np.array([w, x, y, z])


def angles_to_q(model, nq_base: int, angles: np.ndarray, base_q: np.ndarray | None = None) -> np.ndarray:
    """Pinocchio q from one angle per movable joint: theta for 1-coordinate joints, (cos, sin) for continuous."""
    import pinocchio as pin

    q = pin.neutral(model)
    if base_q is not None and nq_base:
        q[:nq_base] = base_q
    first = 2 if nq_base else 1
    for a, j in zip(angles, range(first, model.njoints)):
        iq, nq = model.idx_qs[j], model.nqs[j]
        if nq == 1:
            q[iq] = a
        elif nq == 2:
            q[iq:iq + 2] = np.cos(a), np.sin(a)
    return q


class OrbitViewer:
    """A viser server drawing the orbit of ``robot`` (``.name``, ``.model``, ``.symmetry``, ``.urdf_path``).

    ``host``/``port``: where to serve (viser moves to the next free port if it is taken; ``port=0`` lets the
    OS pick one, read it back from :attr:`port`). Requests pass :class:`RequestGuard` (``allowed_hosts``:
    extra Host names to accept, e.g. a reverse proxy's). ``update()`` redraws and returns the orbit
    configurations drawn; ``stop()`` shuts the server down.
    """

    def __init__(self, robot, host: str = "127.0.0.1", port: int = 8080, seed: int = 0,
                 max_faces_per_part: int = 600, allowed_hosts: Iterable[str] = ()):
        import pinocchio as pin
        import viser

        from .show import robot_geometry

        self.robot = robot
        self.model = robot.model
        self.symmetry = robot.symmetry
        self.data = self.model.createData()
        self.nq_base, self.nv_base = base_slices(self.model, self.symmetry)
        self.geometry = robot_geometry(robot, max_faces_per_part)  # coarse: the browser redraws every frame
        rng = np.random.default_rng(seed)
        self.velocity = 0.5 * rng.standard_normal(self.model.nv)
        self.base_q = pin.neutral(self.model)[:self.nq_base] if self.nq_base else None
        first = 2 if self.nq_base else 1
        self.joint_ids = list(range(first, self.model.njoints))
        if not is_loopback_host(host):
            warnings.warn(f"the viewer binds {host!r}, not a loopback address: every machine that can reach "
                          f"this one may open it", PublicHostWarning, stacklevel=2)
        self.guard = RequestGuard(host, allowed_hosts)
        with _guarded_viser(self.guard):
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if not self.guard.installed:
            self.server.stop()
            raise ViewerSecurityError(f"viser {viser.__version__} started its server without morphsym's "
                                      "Host/Origin check; refusing to serve")
        self._extent = self._robot_extent()
        self.spacing = 1.4 * self._extent
        self._build_scene()
        self._build_gui()
        n = len(self.symmetry.group)
        width = self.spacing * n
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.server.initial_camera.position = (0.75 * width, -0.35 * width, 0.4 * width)
        self.configurations = self.update()

    # ------------------------------------------------------------------ scene
    def _robot_extent(self) -> float:
        import pinocchio as pin

        q = pin.neutral(self.model)
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        if self.geometry.has_meshes:
            pts = np.concatenate([v for v, _ in self.geometry.world_meshes(self.data)])
        else:
            pts = np.array([f.translation for f in self.data.oMf])
        return max(float(np.ptp(pts, axis=0).max()), 0.1)

    def _offset(self, i: int) -> np.ndarray:
        n = len(self.symmetry.group)
        return np.array([0.0, (i - (n - 1) / 2) * self.spacing, 0.0])

    def _build_scene(self) -> None:
        scene = self.server.scene
        n = len(self.symmetry.group)
        scene.add_grid("/ground", width=self.spacing * (n + 1), height=2 * self.spacing, cell_size=0.1,
                       section_size=0.5)
        scene.add_light_directional("/sun", intensity=2.0, wxyz=_wxyz(np.eye(3)), position=(1.0, -1.0, 3.0))
        self.copies, self.parts, self.skeletons, self.arrows, self.planes = [], [], [], [], []
        for i, g in enumerate(self.symmetry.group.elements):
            colour = rgb255(element_colour(g))
            root = scene.add_frame(f"/copy_{i}", show_axes=False, position=self._offset(i))
            scene.add_label(f"/copy_{i}/label", g.name, position=(0.0, 0.0, 0.7 * self._extent))
            handles = []
            if self.geometry.has_meshes:
                for k, part in enumerate(self.geometry.parts):
                    handles.append(scene.add_mesh_simple(f"/copy_{i}/part_{k}", part.vertices, part.faces,
                                                         color=colour, side="double"))
            self.parts.append(handles)
            self.skeletons.append(None)
            self.arrows.append(None)
            kind, vec = symmetry_elements_geometry(self.symmetry.rep_E3.matrix(g))
            self.planes.append((kind, vec, None))
            self.copies.append((root, colour))

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown(f"**{markdown_text(self.symmetry.robot_name)}** — G = "
                         f"{markdown_text(self.symmetry.group.name)} "
                         f"(|G| = {len(self.symmetry.group)}). Sliders move the identity copy; copy g shows g.q.")
        lower, upper = self.model.lowerPositionLimit, self.model.upperPositionLimit
        self.sliders = []
        with gui.add_folder("Joints"):
            for j in self.joint_ids:
                iq, nq = self.model.idx_qs[j], self.model.nqs[j]
                lo = float(lower[iq]) if nq == 1 and np.isfinite(lower[iq]) else -np.pi
                hi = float(upper[iq]) if nq == 1 and np.isfinite(upper[iq]) else np.pi
                lo, hi = max(lo, -np.pi), min(hi, np.pi)
                init = float(np.clip(0.0, lo, hi))
                s = gui.add_slider(self.model.names[j], min=lo, max=hi, step=0.01, initial_value=init)
                s.on_update(lambda _evt: self.update())
                self.sliders.append(s)
        with gui.add_folder("Elements"):
            self.element_boxes = []
            for g in self.symmetry.group.elements:
                box = gui.add_checkbox(g.name, True)
                box.on_update(lambda _evt: self._apply_visibility())
                self.element_boxes.append(box)
        with gui.add_folder("Observables"):
            self.show_linear = gui.add_checkbox("CoM linear momentum (red)", True)
            self.show_angular = gui.add_checkbox("CoM angular momentum (blue)", True)
            self.show_planes = gui.add_checkbox("symmetry planes / axes", True)
            for box in (self.show_linear, self.show_angular, self.show_planes):
                box.on_update(lambda _evt: self.update())

    def _apply_visibility(self) -> None:
        for (root, _), box in zip(self.copies, self.element_boxes):
            root.visible = bool(box.value)

    # ------------------------------------------------------------------ update
    def joint_angles(self) -> np.ndarray:
        return np.array([float(s.value) for s in self.sliders])

    def set_joint_angles(self, angles) -> list:
        """Move the sliders (and so every copy) to ``angles``; returns the configurations drawn."""
        angles = np.asarray(angles, dtype=np.float64).reshape(-1)
        if angles.shape != (len(self.sliders),):
            raise ValueError(f"expected {len(self.sliders)} joint angles, got {angles.size}")
        with self.server.atomic():
            for s, a in zip(self.sliders, angles):
                s.value = float(np.clip(a, s.min, s.max))
        return self.update()

    def update(self) -> list:
        """Redraw all copies at g.q for the sliders' q; returns the :class:`OrbitConfiguration` list."""
        import pinocchio as pin

        q = angles_to_q(self.model, self.nq_base, self.joint_angles(), self.base_q)
        configs = orbit_configurations(self.model, self.symmetry, q, self.velocity)
        pin.computeCentroidalMomentum(self.model, self.data, configs[0].q, configs[0].v)
        l0, k0 = self.data.hg.linear.copy(), self.data.hg.angular.copy()
        scene = self.server.scene
        with self.server.atomic():
            for i, cfg in enumerate(configs):
                pin.forwardKinematics(self.model, self.data, cfg.q)
                pin.updateFramePlacements(self.model, self.data)
                colour = self.copies[i][1]
                if self.parts[i]:
                    for handle, part in zip(self.parts[i], self.geometry.parts):
                        T = self.data.oMi[part.joint].homogeneous @ part.placement
                        handle.position = T[:3, 3]
                        handle.wxyz = _wxyz(T[:3, :3])
                else:
                    from .geometry import skeleton

                    segs, _ = skeleton(self.model, self.data)
                    if self.skeletons[i] is not None:
                        self.skeletons[i].remove()
                    self.skeletons[i] = scene.add_line_segments(
                        f"/copy_{i}/skeleton", segs, colors=colour, thickness=max(0.012 * self._extent, 0.004))
                self._draw_observables(i, cfg, l0, k0)
        self.configurations = configs
        return configs

    def _draw_observables(self, i: int, cfg, l0: np.ndarray, k0: np.ndarray) -> None:
        import pinocchio as pin

        scene = self.server.scene
        R = self.symmetry.rep_E3.matrix(cfg.element)
        gl, gk = transform_momentum(R, l0, k0)
        com = pin.centerOfMass(self.model, self.data, cfg.q)
        if self.arrows[i] is not None:
            self.arrows[i].remove()
            self.arrows[i] = None
        pts, cols = [], []
        for vec, show, colour in ((gl, self.show_linear.value, rgb255(LINEAR_MOMENTUM_COLOUR)),
                                  (gk, self.show_angular.value, rgb255(ANGULAR_MOMENTUM_COLOUR))):
            norm = np.linalg.norm(vec)
            if show and norm > 1e-9:
                pts.append([com, com + 0.5 * self._extent * vec / norm])
                cols.append(colour)
        if pts:
            r = 0.012 * self._extent
            self.arrows[i] = scene.add_arrows(f"/copy_{i}/momentum", np.array(pts), np.array(cols, dtype=np.uint8),
                                              shaft_radius=r, head_radius=2.5 * r, head_length=6 * r)
        kind, vec, handle = self.planes[i]
        if handle is not None:
            handle.remove()
            handle = None
        if self.show_planes.value and kind in ("plane", "axis"):
            base_pos = cfg.q[:3] if self.nq_base else np.zeros(3)
            base_rot = pin.Quaternion(cfg.q[3:7]).toRotationMatrix() if self.nq_base else np.eye(3)
            d = base_rot @ vec
            size = 0.5 * self._extent
            if kind == "plane":
                u = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
                u /= np.linalg.norm(u)
                w = np.cross(d, u)
                corners = np.array([base_pos + size * (a * u + b * w) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
                handle = scene.add_mesh_simple(f"/copy_{i}/plane", corners, np.array([[0, 1, 2], [0, 2, 3]]),
                                               color=self.copies[i][1], opacity=0.25, side="double")
            else:
                handle = scene.add_line_segments(f"/copy_{i}/axis", np.array([[base_pos - size * d,
                                                                                 base_pos + size * d]]),
                                                 colors=self.copies[i][1], thickness=0.006 * self._extent)
        self.planes[i] = (kind, vec, handle)

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    def stop(self) -> None:
        self.server.stop()
