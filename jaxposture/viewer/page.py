"""What the viewer's pages share (viser): the server's life, the camera, the arm drawn as capsules.

:class:`Viewer` starts a viser server, points the camera at the scene (planar scenes lie in the
z = 0 plane, seen from above; 3-D scenes get an oblique view) and runs a page's loop in a
background thread until :meth:`Viewer.stop`; :class:`ArmDrawing` draws an arm.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import viser

from . import meshes

FRAME_S = 1 / 30  # the page is redrawn at most this often
PLOT_S = 0.25  # the clearance plot, this often
MAX_LAG_S = 0.1  # a slow step is not caught up on beyond this: the clock slips instead
ARM = (40, 110, 200)
GHOST = (235, 130, 30)
CONTACT = (220, 30, 30)
OBSTACLE = (150, 150, 160)
TARGET = (220, 40, 60)


def colour(clearance: float, safe_distance: float) -> str:
    """The readout's colour: red on contact, orange below d_s, green above."""
    return "#d01c1c" if clearance <= 0 else "#e07b00" if clearance < safe_distance else "#2a8a2a"


def number(x: float | None, fmt: str = ".3f") -> str:
    return "—" if x is None or not np.isfinite(x) else format(x, fmt)


def stop_on_failure(init):
    """For a viewer's __init__: whatever interrupts it once the server runs (Ctrl-C while the step
    compiles, say) stops the server before it propagates, so no thread is left serving."""

    def wrapped(self, *args, **kwargs):
        try:
            init(self, *args, **kwargs)
        except BaseException:
            if getattr(self, "server", None) is not None:
                self.stop()
            raise

    return wrapped


class ArmDrawing:
    """An arm as capsules: one batched cylinder per link and a sphere at each joint."""

    def __init__(self, scene: Any, name: str, links: int, radius: float, colour, opacity: float | None = None):
        self.radius, self.colour = radius, colour
        cylinder, sphere = meshes.cylinder(), meshes.sphere()
        ones = np.ones((links, 3), np.float32)
        self.links = scene.add_batched_meshes_simple(
            f"{name}/links",
            *cylinder,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (links, 1)),
            batched_positions=np.zeros((links, 3)),
            batched_scales=ones,
            batched_colors=colour,
            opacity=opacity,
            lod="off",
        )
        self.joints = scene.add_batched_meshes_simple(
            f"{name}/joints",
            *sphere,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (links + 1, 1)),
            batched_positions=np.zeros((links + 1, 3)),
            batched_scales=np.full(links + 1, radius, np.float32),
            batched_colors=colour,
            opacity=opacity,
            lod="off",
        )
        self._contact = None

    def draw(self, joints: np.ndarray, contact: bool = False) -> None:
        joints = meshes.lift(joints)
        positions, wxyzs, scales = meshes.capsules(joints)
        scales[:, :2] *= self.radius
        self.links.batched_positions = positions
        self.links.batched_wxyzs = wxyzs
        self.links.batched_scales = scales
        self.joints.batched_positions = joints
        if contact != self._contact:
            self._contact = contact
            self.links.batched_colors = np.asarray(CONTACT if contact else self.colour, np.uint8)

    @property
    def visible(self) -> bool:
        return self.links.visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self.links.visible = self.joints.visible = value


class Viewer:
    """A served page: ``url``, ``server`` (the ViserServer), ``lock`` (held while the state changes)
    and ``stop()``; :class:`LiveViewer` and :class:`ReplayViewer` fill it in."""

    def __init__(self, host: str, port: int, dimension: int, extent: np.ndarray, reach: float):
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.host, self.port = host, self.server.get_port()
        # 0.0.0.0 listens everywhere, this machine included: the URL given is the one that works here.
        self.url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '', '::') else host}:{self.port}"
        self.lock = threading.RLock()
        self.playing = False
        self.speed = 1.0
        self.frames = 0  # pages drawn, for tests and the readout
        self.dimension = dimension
        self.radius = 0.01 * reach
        self._camera(extent)

    def _camera(self, extent: np.ndarray) -> None:
        """Planar: straight down onto the z = 0 plane, +y up. Spatial: an oblique view, +z up."""
        low, high = meshes.lift(extent[0]), meshes.lift(extent[1])
        centre, size = (low + high) / 2, float(np.max(high - low))
        camera = self.server.initial_camera
        if self.dimension == 2:
            self.server.scene.set_up_direction("+y")
            camera.position = centre + np.array([0.0, -0.001 * size, 1.25 * size])
            camera.up = (0.0, 1.0, 0.0)
            self.server.scene.add_grid(
                "/grid", 1.2 * size, 1.2 * size, plane="xy", position=centre - [0, 0, 0.05], **self._cells(size)
            )
        else:
            camera.position = centre + np.array([0.9, -1.3, 0.8]) * size
            camera.up = (0.0, 0.0, 1.0)
            self.server.scene.add_grid(
                "/grid", 1.5 * size, 1.5 * size, plane="xy", position=(*centre[:2], 0.0), **self._cells(size)
            )
        camera.look_at = centre

    @staticmethod
    def _cells(size: float) -> dict[str, Any]:
        """Grid lines at a round spacing near a twentieth of the scene, sections every five."""
        cell = float(10 ** np.floor(np.log10(size / 20)))
        return dict(cell_size=cell, section_size=5 * cell, cell_color=(225, 225, 225), section_color=(190, 190, 190))

    def _start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="jaxposture-viewer", daemon=True)
        self._thread.start()

    def _run(self) -> None:  # the loop of the subclass
        raise NotImplementedError

    def stop(self) -> None:
        """Stop the loop and the server (idempotent)."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self.server is not None:
            self.server.stop()
            self.server = None

    def wait(self) -> None:
        """Until :meth:`stop` or Ctrl-C (which stops the viewer)."""
        try:
            while not self._stopping.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def _notify(self, title: str, body: str) -> None:
        for client in self.server.get_clients().values():
            client.add_notification(title, body, auto_close_seconds=8.0, color="red")
