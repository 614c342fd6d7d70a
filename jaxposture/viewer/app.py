"""The viewer's page, served by viser: the live controller (a scenario file) or a saved episode.

:func:`serve` starts the server in background threads and returns a :class:`Viewer` handle
(``.url``, ``.stop()``); ``jaxposture view`` prints the URL and waits for Ctrl-C. The state
behind the page is :class:`~jaxposture.viewer.live.Live` or
:class:`~jaxposture.viewer.replay.Replay`; this module only draws it and wires the controls.
Planar scenes lie in the z = 0 plane, seen from above, obstacles drawn as flat prisms.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import viser

from .. import methods
from ..scenarios import Scenario
from . import meshes
from .live import SLIDERS, Live
from .replay import Replay

FRAME_S = 1 / 30  # the page is redrawn at most this often
PLOT_S = 0.25  # the clearance plot, this often
MAX_LAG_S = 0.1  # a slow step is not caught up on beyond this: the clock slips instead
ARM = (40, 110, 200)
GHOST = (235, 130, 30)
CONTACT = (220, 30, 30)
OBSTACLE = (150, 150, 160)
TARGET = (220, 40, 60)


def _colour(clearance: float, safe_distance: float) -> str:
    """The readout's colour: red on contact, orange below d_s, green above."""
    return "#d01c1c" if clearance <= 0 else "#e07b00" if clearance < safe_distance else "#2a8a2a"


def _number(x: float | None, fmt: str = ".3f") -> str:
    return "—" if x is None or not np.isfinite(x) else format(x, fmt)


def _stop_on_failure(init):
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
        self.url = f"http://{'localhost' if host in ('127.0.0.1', 'localhost') else host}:{self.port}"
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


class LiveViewer(Viewer):
    """The on-line controller in real time, steered from the page (see :class:`Live`)."""

    @_stop_on_failure
    def __init__(self, live: Live, host: str, port: int, playing: bool | None = None):
        self.live = live
        scenario = live.scenario
        points = np.concatenate([live.targets, *[o.vertices for o in scenario.obstacles], live.base[None]])
        super().__init__(host, port, scenario.dimension, np.stack([points.min(0), points.max(0)]), live.reach)
        scene, gui = self.server.scene, self.server.gui
        n = scenario.lengths.size
        self.radius = max(self.radius, float(scenario.link_radius))
        self.arm = ArmDrawing(scene, "/arm", n, self.radius, ARM)
        self.ghost = ArmDrawing(scene, "/ghost", n, self.radius, GHOST, opacity=0.35)
        self.ghost.visible = live.ghost is not None
        path = meshes.lift(np.asarray(scenario.waypoints))
        scene.add_line_segments(
            "/path", np.stack([path[:-1], path[1:]], axis=1), (120, 120, 120), thickness=0.3 * self.radius
        )
        handle_scale = 0.06 * live.reach
        planar = scenario.dimension == 2
        axes = (True, True, not planar)
        self._dragging_target = False
        self.target = scene.add_transform_controls(
            "/target", scale=handle_scale, active_axes=axes, disable_rotations=True, depth_test=False
        )
        scene.add_icosphere("/target/ball", radius=1.6 * self.radius, color=TARGET)
        self.target.on_update(self._on_target)
        self.obstacles = []
        thickness = 0.004 * live.reach
        for j, obstacle in enumerate(scenario.obstacles):
            centre = live.centroids[j]
            gizmo = scene.add_transform_controls(
                f"/obstacles/{j}", scale=0.6 * handle_scale, active_axes=axes, disable_rotations=True,
                position=meshes.lift(centre), depth_test=False,
            )  # fmt: skip
            local = obstacle.vertices - centre
            vertices, faces = meshes.prism(local, thickness) if planar else meshes.hull(local)
            scene.add_mesh_simple(
                f"/obstacles/{j}/shape", vertices, faces, color=OBSTACLE, side="double", cast_shadow=not planar
            )
            gizmo.on_update(lambda event, j=j: self._on_obstacle(j, event))
            self.obstacles.append(gizmo)
        self._gui(gui)
        live.warm_up()
        self.playing = bool(playing)
        if playing is None:  # the clock starts when the first page opens, so no one misses the start
            self.server.on_client_connect(lambda _: self._first_page())
        self.steps = 0
        self.rate = 0.0  # control steps per second of wall time, lately
        self._start()

    def _first_page(self) -> None:
        with self.lock:
            if self.steps == 0 and not self.playing:
                self.playing = True

    # ------------------------------------------------------------------ controls

    def _gui(self, gui: Any) -> None:
        live = self.live
        with gui.add_folder("Playback"):
            buttons = gui.add_button_group("run", ("play", "pause", "step", "reset"))
            buttons.on_click(lambda event: self.press(event.target.value))
            self.speed_slider = gui.add_slider("speed [× real time]", 0.1, 4.0, 0.1, 1.0)
            self.speed_slider.on_update(lambda _: setattr(self, "speed", float(self.speed_slider.value)))
        with gui.add_folder("Controller"):
            names = methods.names(live.scenario.dimension)
            self.method = gui.add_dropdown("method", names, initial_value=live.arm.name)
            self.method.on_update(lambda _: self.choose_method(self.method.value))
            self.ghost_choice = gui.add_dropdown(
                "ghost", ("none", *names), initial_value=live.ghost.name if live.ghost else "none"
            )
            self.ghost_choice.on_update(lambda _: self.choose_ghost(self.ghost_choice.value))
            self.sliders = {}
            for key, (label, low, high, step) in SLIDERS.items():
                slider = gui.add_slider(label, low, high, step, round(live.arm.values[key], 6))
                slider.on_update(lambda _, key=key, slider=slider: self.set_value(key, slider.value))
                self.sliders[key] = slider
        with gui.add_folder("Target"):
            gui.add_markdown("Drag the red target's handle to steer the arm; drag any obstacle's handle to move it.")
            follow = gui.add_button("follow path")
            follow.on_click(lambda _: self.follow_path())
        self.readout = gui.add_html("")
        self.plot = gui.add_uplot(
            (np.zeros(2), np.zeros(2), np.zeros(2)),
            (
                {"label": "t [s]"},
                {"label": "clearance", "stroke": "#2a6fc0", "width": 2},
                {"label": "d_s", "stroke": "#e07b00", "dash": [6, 4]},
            ),
            title="minimum clearance, last seconds",
            scales={"x": {"time": False}},
            aspect=2.0,
        )

    def press(self, button: str) -> None:
        """A playback button: play, pause, step (one dt, then paused) or reset."""
        with self.lock:
            if button == "play":
                self.playing = True
            elif button == "pause":
                self.playing = False
            elif button == "step":
                self.playing = False
                self._step()
            elif button == "reset":
                self.live.reset()

    def set_value(self, key: str, value: float) -> None:
        with self.lock:
            self.live.set_value(key, value)

    def choose_method(self, name: str) -> None:
        with self.lock:
            if name == self.live.arm.name:
                return
            self.live.set_method(name)
            values = dict(self.live.arm.values)
        for key, slider in self.sliders.items():
            slider.value = round(values[key], 6)

    def choose_ghost(self, name: str) -> None:
        with self.lock:
            self.live.set_ghost(None if name == "none" else name)
            self.ghost.visible = self.live.ghost is not None

    def drag_target(self, point) -> None:
        """What dragging the target's handle does (also callable from Python, e.g. by a test)."""
        with self.lock:
            self.live.drag_target(point)

    def follow_path(self) -> None:
        with self.lock:
            self.live.follow_path()

    def _on_target(self, event: Any) -> None:
        phase = getattr(event, "phase", "update")
        self._dragging_target = phase != "end"
        self.drag_target(np.asarray(event.target.position))

    def _on_obstacle(self, j: int, event: Any) -> None:
        phase = getattr(event, "phase", "update")
        with self.lock:
            if phase == "start":
                self.live.grab_obstacle(j)
            self.live.drag_obstacle(j, np.asarray(event.target.position))
            if phase == "end":
                self.live.release_obstacle(j)

    # ------------------------------------------------------------------ the loop

    def _step(self) -> None:
        try:
            self.live.step()
            self.steps += 1
        except Exception as error:  # a bug must not take the page down: pause and say so
            self.playing = False
            self._notify("The controller stopped", f"{type(error).__name__}: {error}")

    def _run(self) -> None:
        dt = self.live.dt
        owed, last, drawn, plotted = 0.0, time.perf_counter(), 0.0, 0.0
        window = (last, self.steps)
        while not self._stopping.is_set():
            now = time.perf_counter()
            if self.playing:
                owed = min(owed + (now - last) * self.speed, MAX_LAG_S * max(self.speed, 1.0) + dt)
                while owed >= dt and time.perf_counter() - now < FRAME_S and not self._stopping.is_set():
                    with self.lock:
                        if not self.playing:
                            break
                        self._step()
                    owed -= dt
            else:
                owed = 0.0
            last = now
            if now - window[0] >= 1.0:
                self.rate = (self.steps - window[1]) / (now - window[0])
                window = (now, self.steps)
            if now - drawn >= FRAME_S:
                drawn = now
                self._draw(plot=now - plotted >= PLOT_S)
                plotted = now if now - plotted >= PLOT_S else plotted
            time.sleep(max(0.0, min(dt - owed, FRAME_S) / max(self.speed, 1.0)) if self.playing else 0.01)

    def _draw(self, plot: bool) -> None:
        with self.lock:
            live = self.live
            readout = live.readout()
            arm = live.arm.joints
            ghost = None if live.ghost is None else live.ghost.joints
            target = live.target
            centres = live.obstacle_centres()
            dragged = set(live.dragged)
            history = live.clearance_history() if plot else None
        try:
            self.arm.draw(arm, readout["contact"])
            if ghost is not None:
                self.ghost.draw(ghost, readout["ghost_contact"])
            if not self._dragging_target:
                self.target.position = meshes.lift(target)
            for j, gizmo in enumerate(self.obstacles):
                if j not in dragged:
                    gizmo.position = meshes.lift(centres[j])
            self.readout.content = self._readout_html(readout)
            if history is not None and len(history[0]) >= 2:
                t, c = history
                self.plot.data = (t, c, np.full_like(t, readout["safe_distance"]))
            self.frames += 1
        except Exception:  # the server is stopping under us
            if not self._stopping.is_set():
                raise

    def _readout_html(self, r: dict) -> str:
        c, ds = r["clearance"], r["safe_distance"]
        state = "contact" if r["contact"] else "below d_s" if c < ds else "clear"
        path = "following the path" if r["following_path"] else "following the dragged target"
        lines = [
            f"<b style='color:{_colour(c, ds)}'>min clearance {_number(c)} ({state})</b>",
            f"tracking error {_number(r['tracking_error'], '.2e')} · ‖z‖ {_number(r['z_norm'], '.3f')}",
            f"t = {r['time']:.2f} s · step {r['step']}/{r['path_steps']} · {path}",
            f"{self.rate:.0f} steps/s ({self.rate * self.live.dt:.2f}× real time){'' if self.playing else ' · paused'}",
        ]
        if "ghost" in r:
            g = r["ghost_clearance"]
            lines.append(
                f"<span style='color:{_colour(g, ds)}'>ghost {r['ghost']}: clearance {_number(g)}"
                f"{' (contact)' if r['ghost_contact'] else ''}</span>"
            )
        return "<div style='font-size:0.85em;line-height:1.5'>" + "<br>".join(lines) + "</div>"


class ReplayViewer(Viewer):
    """A saved episode scrubbed with a timeline slider and played with a button."""

    @_stop_on_failure
    def __init__(self, replay: Replay, host: str, port: int, playing: bool = False):
        self.replay = replay
        a = replay.arrays
        obstacles = a["obstacles"][:, replay.active()] if replay.active().any() else a["obstacles"][:, :0]
        points = np.concatenate([a["joints"].reshape(-1, replay.dimension), obstacles.reshape(-1, replay.dimension)])
        reach = float(replay.metrics.get("arm_length") or np.linalg.norm(np.diff(a["joints"][0], axis=0), axis=1).sum())
        super().__init__(host, port, replay.dimension, np.stack([points.min(0), points.max(0)]), reach)
        radius = replay.metrics.get("link_radius") or 0.0
        self.radius = max(self.radius, float(radius))
        scene, gui = self.server.scene, self.server.gui
        self.arm = ArmDrawing(scene, "/arm", a["joints"].shape[1] - 1, self.radius, ARM)
        path = meshes.lift(a["target"])
        scene.add_line_segments(
            "/path", np.stack([path[:-1], path[1:]], axis=1), (120, 120, 120), thickness=0.3 * self.radius
        )
        self.target = scene.add_icosphere("/target", radius=1.6 * self.radius, color=TARGET)
        self.obstacles = []
        first = a["obstacles"][0]
        for j in np.flatnonzero(replay.active()):
            centre = meshes.distinct(first[j]).mean(axis=0)
            local = first[j] - centre
            vertices, faces = meshes.prism(local, 0.004 * reach) if replay.dimension == 2 else meshes.hull(local)
            self.obstacles.append(
                (
                    j,
                    centre,
                    scene.add_mesh_simple(
                        f"/obstacles/{j}",
                        vertices,
                        faces,
                        color=OBSTACLE,
                        side="double",
                        cast_shadow=replay.dimension == 3,
                    ),
                )
            )
        self.position = 0.0
        with gui.add_folder("Replay"):
            self.play_button = gui.add_button_group("playback", ("play", "pause"))
            self.play_button.on_click(lambda event: self.press(event.target.value))
            self.timeline = gui.add_slider("step", 0, replay.num_states - 1, 1, 0)
            self.timeline.on_update(lambda _: self.seek(self.timeline.value))
            self.speed_slider = gui.add_slider("speed [× real time]", 0.1, 4.0, 0.1, 1.0)
            self.speed_slider.on_update(lambda _: setattr(self, "speed", float(self.speed_slider.value)))
        self.readout = gui.add_html("")
        gui.add_html(self._summary_html())
        self._shown = None
        self._draw()
        self.playing = playing
        self._start()

    def press(self, button: str) -> None:
        with self.lock:
            if button == "play":
                if self.position >= self.replay.num_states - 1:
                    self.position = 0.0
                self.playing = True
            else:
                self.playing = False

    def seek(self, step: float) -> None:
        """Show state ``step`` (the timeline slider moved)."""
        with self.lock:
            if abs(step - self.position) >= 1:
                self.position = float(self.replay.index(step))
        self._draw()

    def _run(self) -> None:
        last = time.perf_counter()
        while not self._stopping.wait(FRAME_S):
            now = time.perf_counter()
            with self.lock:
                if self.playing:
                    self.position, done = self.replay.advance(self.position, now - last, self.speed)
                    self.playing = not done
            last = now
            self._draw()

    def _draw(self) -> None:
        with self.lock:
            frame = self.replay.frame(self.position)
        if frame.step == self._shown:
            return
        self._shown = frame.step
        try:
            contact = frame.clearance <= 0
            self.arm.draw(frame.joints, contact)
            self.target.position = meshes.lift(frame.target)
            for j, centre, mesh in self.obstacles:  # obstacles translate: follow the first vertex
                mesh.position = meshes.lift(centre + frame.obstacles[j][0] - self.replay.arrays["obstacles"][0, j, 0])
            if int(self.timeline.value) != frame.step:
                self.timeline.value = frame.step
            ds = self.replay.metrics.get("safe_distance", 0.0) or 0.0
            self.readout.content = (
                "<div style='font-size:0.85em;line-height:1.5'>"
                f"<b style='color:{_colour(frame.clearance, ds)}'>clearance {_number(frame.clearance)}</b><br>"
                f"tracking error {_number(frame.tracking_error, '.2e')} · ‖z‖ {_number(frame.z_norm)} · "
                f"joint speed {_number(frame.joint_speed, '.2f')} rad/s<br>"
                f"step {frame.step}/{self.replay.num_states - 1} · t = {frame.time:.2f} s</div>"
            )
            self.frames += 1
        except Exception:
            if not self._stopping.is_set():
                raise

    def _summary_html(self) -> str:
        m = self.replay.metrics
        if not m:
            return "<div style='font-size:0.85em'>no metrics.json beside the trajectory</div>"
        contact = m.get("first_contact_step")
        verdict = "collision-free" if contact is None else f"contact first at step {contact}"
        return (
            "<div style='font-size:0.85em;line-height:1.5'>"
            f"<b>{m.get('scenario', '')}</b>: {m.get('method', '')} — {verdict}<br>"
            f"min clearance {_number(m.get('min_clearance'))} (d_s = {m.get('safe_distance', '—')}) · "
            f"max tracking error {_number(m.get('max_tracking_error'), '.2e')}</div>"
        )


def serve(
    source: Scenario | Replay,
    host: str = "127.0.0.1",
    port: int = 8080,
    method: str | None = None,
    ghost: str | None = None,
    playing: bool | None = None,
) -> LiveViewer | ReplayViewer:
    """Serve ``source`` (a scenario: live; a replay) at http://host:port (port 0: a free one; a
    taken port: the next free one) and return the running viewer; call ``.stop()`` to end it.

    ``playing`` (live): True starts the clock now, False paused, None (default) when the first
    page opens. ``method``, ``ghost``: the live arm's method (default: the file's) and a second
    method drawn translucent beside it."""
    if isinstance(source, Replay):
        return ReplayViewer(source, host, port, playing=False)
    return LiveViewer(Live(source, method=method, ghost=ghost), host, port, playing=playing)
