"""The live page: the on-line controller in real time, steered from the browser (viser)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .. import methods
from . import meshes
from .live import SLIDERS, Live
from .page import (
    ARM,
    FRAME_S,
    GHOST,
    MAX_LAG_S,
    OBSTACLE,
    PLOT_S,
    TARGET,
    ArmDrawing,
    Viewer,
    colour,
    number,
    stop_on_failure,
)


class LiveViewer(Viewer):
    """The on-line controller in real time, steered from the page (see :class:`Live`)."""

    @stop_on_failure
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
            f"<b style='color:{colour(c, ds)}'>min clearance {number(c)} ({state})</b>",
            f"tracking error {number(r['tracking_error'], '.2e')} · ‖z‖ {number(r['z_norm'], '.3f')}",
            f"t = {r['time']:.2f} s · step {r['step']}/{r['path_steps']} · {path}",
            f"{self.rate:.0f} steps/s ({self.rate * self.live.dt:.2f}× real time){'' if self.playing else ' · paused'}",
        ]
        if "ghost" in r:
            g = r["ghost_clearance"]
            lines.append(
                f"<span style='color:{colour(g, ds)}'>ghost {r['ghost']}: clearance {number(g)}"
                f"{' (contact)' if r['ghost_contact'] else ''}</span>"
            )
        return "<div style='font-size:0.85em;line-height:1.5'>" + "<br>".join(lines) + "</div>"
