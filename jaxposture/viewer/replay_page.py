"""The replay page: a saved episode scrubbed with a timeline and played with a button (viser)."""

from __future__ import annotations

import threading
import time

import numpy as np

from . import meshes
from .page import ARM, FRAME_S, OBSTACLE, TARGET, ArmDrawing, Viewer, colour, number, stop_on_failure
from .replay import Replay


class ReplayViewer(Viewer):
    """A saved episode scrubbed with a timeline slider and played with a button."""

    @stop_on_failure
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
        self._echo = None  # the thread moving the timeline itself (viser calls back in that thread at once)
        with gui.add_folder("Replay"):
            self.play_button = gui.add_button_group("playback", ("play", "pause"))
            self.play_button.on_click(lambda event: self.press(event.target.value))
            self.timeline = gui.add_slider("step", 0, replay.num_states - 1, 1, 0)
            self.timeline.on_update(self._timeline_moved)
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

    def _timeline_moved(self, _event) -> None:
        if self._echo != threading.get_ident():  # not the server's own move of the timeline
            self.seek(self.timeline.value)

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
                    self._draw()  # the last frame is shown before playback reads as stopped
                    self.playing = not done
            last = now
            self._draw()

    def _draw(self) -> None:
        with self.lock:  # held throughout: a stale frame drawn late would move the timeline back
            self._draw_frame()

    def _draw_frame(self) -> None:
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
                self._echo = threading.get_ident()
                try:
                    self.timeline.value = frame.step
                finally:
                    self._echo = None
            ds = self.replay.metrics.get("safe_distance", 0.0) or 0.0
            self.readout.content = (
                "<div style='font-size:0.85em;line-height:1.5'>"
                f"<b style='color:{colour(frame.clearance, ds)}'>clearance {number(frame.clearance)}</b><br>"
                f"tracking error {number(frame.tracking_error, '.2e')} · ‖z‖ {number(frame.z_norm)} · "
                f"joint speed {number(frame.joint_speed, '.2f')} rad/s<br>"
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
            f"min clearance {number(m.get('min_clearance'))} (d_s = {m.get('safe_distance', '—')}) · "
            f"max tracking error {number(m.get('max_tracking_error'), '.2e')}</div>"
        )
