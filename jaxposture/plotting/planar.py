"""Planar figures: arm snapshots (as in the paper's Fig. 5 / 6) and animations.

Every function takes plain NumPy arrays (no JAX), writes one file at ``path`` (parent folders
are created) and returns ``None``. Figures are built on ``matplotlib.figure.Figure`` with an Agg
canvas, never through ``pyplot``, so no global figure state is touched.

Shapes used throughout (T control steps, n links, P polygon slots, V vertices per slot):

* ``joints``: (T+1, n+1, 2) joint positions; ``joints[k, 0]`` the base, ``joints[k, -1]`` the
  end-effector [length units].
* ``obstacles``: (T+1, P, V, 2) convex polygons' vertices at each step (a polygon with fewer than V
  vertices repeats its last one); a (P, V, 2) array is taken as static.
* ``active``: (P,) bool; False marks a padding slot, which is never drawn.
* ``target``: (T+1, 2) the end-effector's desired path point at each step.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib import colors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, PathPatch, Polygon
from matplotlib.path import Path as MplPath
from PIL import Image

from .common import (
    DPI,
    GIF_DPI,
    LENGTH,
    MOVING_COLOUR,
    STATIC_EDGE,
    STATIC_FACE,
    TIME_CMAP,
    PathLike,
    evenly_spaced,
    fmt,
    save,
)

__all__ = ["plot_snapshots", "animate"]

# ----------------------------------------------------------------------------- validation (host)


def _episode_arrays(joints, obstacles, active, target):
    """Checks and normalises one episode's arrays; returns float/bool NumPy copies."""
    joints = np.asarray(joints, dtype=float)
    target = np.asarray(target, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float)
    active = np.asarray(active)
    if joints.ndim != 3 or joints.shape[-1] != 2 or joints.shape[1] < 2:
        raise ValueError(f"joints must be (T+1, n+1, 2) with n >= 1, got {joints.shape}")
    steps = joints.shape[0]
    if target.shape != (steps, 2):
        raise ValueError(f"target must be ({steps}, 2) to match joints, got {target.shape}")
    if obstacles.ndim == 3:  # (P, V, 2): static obstacles
        obstacles = np.broadcast_to(obstacles, (steps, *obstacles.shape))
    if obstacles.ndim != 4 or obstacles.shape[0] != steps or obstacles.shape[-1] != 2:
        raise ValueError(f"obstacles must be ({steps}, P, V, 2) or (P, V, 2), got {obstacles.shape}")
    if active.shape != (obstacles.shape[1],) or active.dtype != bool:
        raise ValueError(f"active must be a ({obstacles.shape[1]},) bool array, got {active.shape} {active.dtype}")
    return joints, obstacles, active, target


def _moving(obstacles, active):
    """(P,) bool: active polygons whose vertices change at any step."""
    scale = max(1.0, float(np.nanmax(np.abs(obstacles), initial=0.0)))
    displacement = np.nanmax(np.abs(obstacles - obstacles[:1]), axis=(0, 2, 3), initial=0.0)
    return active & (displacement > 1e-9 * scale)


def _scene_limits(joints, obstacles, active, target, link_radius, margin=0.06):
    """((x0, x1), (y0, y1)) around everything that is drawn (inactive slots excluded)."""
    points = [joints.reshape(-1, 2), target, obstacles[:, active].reshape(-1, 2)]
    points = np.concatenate(points)
    points = points[np.all(np.isfinite(points), axis=1)]
    if points.size == 0:
        return (-1.0, 1.0), (-1.0, 1.0)
    low, high = points.min(axis=0), points.max(axis=0)
    pad = margin * max(float(np.max(high - low)), 1e-9) + (link_radius or 0.0)
    return (low[0] - pad, high[0] + pad), (low[1] - pad, high[1] + pad)


def _scene_figure(limits, extra_width: float, extra_height: float, axes_width: float = 6.0, dpi: float = DPI):
    """A figure whose axes hold ``limits`` at equal aspect without large empty bands."""
    (x0, x1), (y0, y1) = limits
    axes_height = float(np.clip(axes_width * (y1 - y0) / (x1 - x0), 2.5, 8.0))
    fig = Figure(figsize=(axes_width + extra_width, axes_height + extra_height), dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    return fig, ax


# ----------------------------------------------------------------------------- scene drawing


def _capsules(points: np.ndarray, radius: float) -> MplPath:
    """The arm swept by a disc of ``radius``: one compound path of link rectangles and joint
    discs, all wound counter-clockwise so the nonzero fill rule paints their union once."""
    pieces = []
    angles = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    disc = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for a, b in zip(points[:-1], points[1:]):
        d = b - a
        length = math.hypot(*d)
        if length > 0.0:
            normal = radius * np.array([-d[1], d[0]]) / length
            pieces.append(np.array([a - normal, b - normal, b + normal, a + normal]))  # CCW
    pieces.extend(p + disc for p in points)
    vertices, codes = [], []
    for piece in pieces:
        vertices.extend([*piece, piece[0]])
        codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(piece) - 1) + [MplPath.CLOSEPOLY])
    return MplPath(np.array(vertices), codes)


def _draw_static(ax, obstacles, active, moving):
    for p in np.flatnonzero(active & ~moving):
        ax.add_patch(
            Polygon(obstacles[0, p], closed=True, facecolor=STATIC_FACE, edgecolor=STATIC_EDGE, linewidth=1.0, zorder=1)
        )


def _draw_base(ax, base) -> list:
    return [
        *ax.plot(*base, marker="s", markersize=10, color="black", linestyle="none", zorder=6),
        *ax.plot(*base, marker="s", markersize=4, color="white", linestyle="none", zorder=6.1),
    ]


def _legend_handles(moving_colour, arm_colour, any_moving, any_static, link_radius, snapshot, colour_means="step"):
    handles = [
        Line2D([], [], color="0.15", linestyle="--", linewidth=1.0, label="desired path"),
        Line2D(
            [],
            [],
            color=arm_colour,
            linewidth=2.2,
            marker="o",
            markersize=3,
            label=f"arm (colour = {colour_means})" if snapshot else "arm",
        ),
        Line2D(
            [],
            [],
            color=arm_colour,
            marker="o",
            markersize=7,
            markeredgecolor="black",
            linestyle="none",
            label="end-effector",
        ),
        Line2D(
            [],
            [],
            color=arm_colour if snapshot else "tab:red",
            marker="x",
            markersize=7,
            markeredgewidth=1.6,
            linestyle="none",
            label="target point",
        ),
        Line2D([], [], color="black", marker="s", markersize=8, linestyle="none", label="base"),
    ]
    if link_radius:
        handles.append(Patch(facecolor=arm_colour, alpha=0.2, label=f"link radius {link_radius:g}"))
    if any_static:
        handles.append(Patch(facecolor=STATIC_FACE, edgecolor=STATIC_EDGE, label="static obstacle"))
    if any_moving:
        label = f"moving obstacle at that {colour_means}" if snapshot else "moving obstacle"
        handles.append(Patch(facecolor=colors.to_rgba(moving_colour, 0.2), edgecolor=moving_colour, label=label))
        if snapshot:
            handles.append(
                Line2D([], [], color="0.35", linestyle=":", linewidth=1.2, label="moving obstacle's centre path")
            )
    return handles


# ----------------------------------------------------------------------------- public figures


def plot_snapshots(
    path: PathLike,
    joints,
    obstacles,
    active,
    target,
    *,
    moments: int = 6,
    dt: float | None = None,
    link_radius: float | None = None,
    title: str | None = None,
    dpi: float = DPI,
) -> None:
    """The arm at evenly spaced steps over the obstacles, in the manner of the paper's Fig. 5/6.

    The arm at each shown step is coloured by that step (colorbar); static obstacles are filled
    grey once; each moving obstacle is drawn, outlined in the same colour, at every shown step, so
    arm and obstacle can be matched by colour; the desired path is a thin dashed line.

    Args:
      path: output PNG.
      joints: (T+1, n+1, 2) joint positions [length units]; joints[:, 0] the base.
      obstacles: (T+1, P, V, 2) polygon vertices per step, or (P, V, 2) for a static scene.
      active: (P,) bool; False slots are padding and never drawn.
      target: (T+1, 2) desired end-effector point per step.
      moments: how many evenly spaced steps to draw (first and last included).
      dt: seconds per step; if given the colour scale is time [s] instead of step.
      link_radius: if given, each shown arm is also shaded by the disc it sweeps (its real size).
      title: figure title; say what the reader should see.
      dpi: output resolution.
    """
    fig = _snapshots_figure(
        joints, obstacles, active, target, moments=moments, dt=dt, link_radius=link_radius, title=title
    )
    save(fig, path, dpi)


def _snapshots_figure(joints, obstacles, active, target, *, moments, dt, link_radius, title) -> Figure:
    """plot_snapshots' figure, unsaved (tests inspect its artists)."""
    joints, obstacles, active, target = _episode_arrays(joints, obstacles, active, target)
    steps = evenly_spaced(joints.shape[0], moments)
    moving = _moving(obstacles, active)
    last = joints.shape[0] - 1
    scale = 1.0 if dt is None else float(dt)
    norm = colors.Normalize(0.0, max(last, 1) * scale)

    limits = _scene_limits(joints, obstacles, active, target, link_radius)
    fig, ax = _scene_figure(limits, extra_width=1.5, extra_height=1.6)
    _draw_static(ax, obstacles, active, moving)
    for p in np.flatnonzero(moving):  # where each moving polygon went, between the snapshots
        centre = obstacles[:, p].mean(axis=1)
        ax.plot(centre[:, 0], centre[:, 1], linestyle=":", linewidth=1.2, color="0.35", zorder=1.2)
        ax.annotate(
            "",
            xy=centre[-1],
            xytext=centre[max(last - max(last // 20, 1), 0)],
            arrowprops=dict(arrowstyle="-|>", color="0.35", lw=1.2),
            zorder=1.2,
        )
    ax.plot(target[:, 0], target[:, 1], linestyle="--", linewidth=1.0, color="0.15", zorder=2)

    for k in steps:
        colour = TIME_CMAP(norm(k * scale))
        for p in np.flatnonzero(moving):
            ax.add_patch(
                Polygon(
                    obstacles[k, p],
                    closed=True,
                    facecolor=(*colour[:3], 0.16),
                    edgecolor=colour,
                    linewidth=1.6,
                    zorder=1.5,
                )
            )
        if link_radius:
            ax.add_patch(
                PathPatch(_capsules(joints[k], link_radius), facecolor=colour, edgecolor="none", alpha=0.18, zorder=2.5)
            )
        ax.plot(joints[k, :, 0], joints[k, :, 1], color=colour, linewidth=2.2, marker="o", markersize=3, zorder=3)
        ax.plot(
            *joints[k, -1], marker="o", markersize=7, color=colour, markeredgecolor="black", linestyle="none", zorder=4
        )
        ax.plot(*target[k], marker="x", markersize=7, markeredgewidth=1.6, color=colour, linestyle="none", zorder=4.5)
    _draw_base(ax, joints[0, 0])

    ax.set_xlabel(f"x {LENGTH}")
    ax.set_ylabel(f"y {LENGTH}")
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.set_title(title or f"Arm at {len(steps)} evenly spaced steps; colour marks the step")
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=TIME_CMAP), ax=ax, shrink=0.8, pad=0.02)
    bar.set_label("step" if dt is None else "time [s]")
    if len(steps) <= 12:
        bar.set_ticks(steps * scale, labels=[fmt(k * scale) for k in steps])
    handles = _legend_handles(
        TIME_CMAP(0.5),
        TIME_CMAP(0.5),
        moving.any(),
        (active & ~moving).any(),
        link_radius,
        snapshot=True,
        colour_means="step" if dt is None else "time",
    )
    fig.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=8, frameon=False)
    return fig


def animate(
    path: PathLike,
    joints,
    obstacles,
    active,
    target,
    *,
    max_frames: int = 80,
    fps: float = 15,
    dt: float | None = None,
    link_radius: float | None = None,
    title: str | None = None,
    dpi: float = GIF_DPI,
) -> None:
    """An animated GIF of the episode, subsampled to at most ``max_frames`` evenly spaced steps.

    Each frame shows the obstacles where they are at that step, the arm, the target point, and
    the end-effector's trace up to that step (at full step resolution).

    Args:
      path: output GIF.
      joints, obstacles, active, target: the episode (see the module docstring).
      max_frames: at most this many frames (first and last step included).
      fps: frames per second of the GIF.
      dt: seconds per step; if given each frame is labelled with its time.
      link_radius: if given, the arm is also shaded by the disc it sweeps.
      title: figure title; say what the reader should see.
      dpi: output resolution (90 keeps an 80-frame GIF to about 1–3 MB).
    """
    joints, obstacles, active, target = _episode_arrays(joints, obstacles, active, target)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    frames = evenly_spaced(joints.shape[0], max_frames)
    moving = _moving(obstacles, active)
    last = joints.shape[0] - 1

    limits = _scene_limits(joints, obstacles, active, target, link_radius)
    fig, ax = _scene_figure(limits, extra_width=0.6, extra_height=1.6, axes_width=5.6, dpi=dpi)
    _draw_static(ax, obstacles, active, moving)
    movers = {
        int(p): Polygon(
            obstacles[0, p],
            closed=True,
            facecolor=colors.to_rgba(MOVING_COLOUR, 0.3),
            edgecolor=MOVING_COLOUR,
            linewidth=1.5,
            zorder=1.5,
        )
        for p in np.flatnonzero(moving)
    }
    for patch in movers.values():
        ax.add_patch(patch)
    (path_line,) = ax.plot(target[:, 0], target[:, 1], linestyle="--", linewidth=1.0, color="0.15", zorder=2)
    (trace,) = ax.plot([], [], color="tab:green", linewidth=1.2, alpha=0.8, zorder=2.2)
    body = None
    if link_radius:
        body = PathPatch(
            _capsules(joints[0], link_radius), facecolor="tab:blue", edgecolor="none", alpha=0.2, zorder=2.5
        )
        ax.add_patch(body)
    (arm,) = ax.plot([], [], color="tab:blue", linewidth=2.4, marker="o", markersize=3.5, zorder=3)
    (effector,) = ax.plot(
        [], [], marker="o", markersize=7, color="tab:blue", markeredgecolor="black", linestyle="none", zorder=4
    )
    (goal,) = ax.plot(
        [], [], marker="x", markersize=9, markeredgewidth=2.0, color="tab:red", linestyle="none", zorder=4.5
    )
    base = _draw_base(ax, joints[0, 0])
    clock = ax.text(
        0.02,
        0.98,
        "",
        transform=ax.transAxes,
        ha="left",
        va="top",
        fontsize=9,
        bbox=dict(boxstyle="round", facecolor="white", alpha=0.85, edgecolor="0.7"),
        zorder=10,
    )
    # Everything drawn over a moving part is redrawn each frame, in z-order, over a background
    # (axes, labels, legend, static obstacles) rendered once.
    dynamic = [*movers.values(), path_line, trace, arm, effector, goal, *base, clock]
    dynamic += [body] if body is not None else []
    dynamic.sort(key=lambda artist: artist.get_zorder())
    for artist in dynamic:
        artist.set_animated(True)

    ax.set_xlabel(f"x {LENGTH}")
    ax.set_ylabel(f"y {LENGTH}")
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.set_title(title or "Arm tracking its path among the obstacles")
    handles = _legend_handles(
        MOVING_COLOUR, "tab:blue", moving.any(), (active & ~moving).any(), link_radius, snapshot=False
    )
    handles.insert(3, Line2D([], [], color="tab:green", linewidth=1.2, label="end-effector trace"))
    fig.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=8, frameon=False)

    def show(k: int) -> None:
        for p, patch in movers.items():
            patch.set_xy(obstacles[k, p])
        trace.set_data(joints[: k + 1, -1, 0], joints[: k + 1, -1, 1])
        arm.set_data(joints[k, :, 0], joints[k, :, 1])
        effector.set_data([joints[k, -1, 0]], [joints[k, -1, 1]])
        goal.set_data([target[k, 0]], [target[k, 1]])
        if body is not None:
            body.set_path(_capsules(joints[k], link_radius))
        when = f"step {k} / {last}" + ("" if dt is None else f"   t = {k * dt:.2f} s")
        clock.set_text(when)

    # Lay the figure out once, then freeze it so frames neither jitter nor pay for layout.
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    fig.set_layout_engine("none")
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in frames:
        canvas.restore_region(background)
        show(int(k))
        for artist in dynamic:
            ax.draw_artist(artist)
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    fig.clear()

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    # What matplotlib's PillowWriter does, minus its two full redraws per frame.
    images[0].save(
        out, format="GIF", save_all=True, append_images=images[1:], duration=max(int(round(1000 / fps)), 20), loop=0
    )
