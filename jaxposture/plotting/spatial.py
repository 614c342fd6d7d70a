"""3-D figures: arm snapshots from two viewpoints, and the episode as a GIF (mplot3d).

The spatial counterpart of :mod:`jaxposture.plotting`, on the same terms: plain NumPy arrays in,
one file written at ``path``, ``matplotlib.figure.Figure`` with an Agg canvas, never ``pyplot``.
The clearance and tracking plot is the planar :func:`jaxposture.plotting.charts.plot_metrics`.

Shapes (T control steps, n links, P polyhedron slots, V vertices per slot):

* ``joints``: (T+1, n+1, 3) joint positions; ``joints[k, 0]`` the base [length units];
* ``obstacles``: (T+1, P, V, 3) each polyhedron's vertices at each step (a hull with fewer than V
  corners repeats its last one), or (P, V, 3) for a static scene; the faces drawn are those of
  each slot's convex hull;
* ``active``: (P,) bool, False slots are padding and never drawn;
* ``target``: (T+1, 3) the end-effector's desired path point at each step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from PIL import Image

from ..core.hull import convex_hull_faces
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

__all__ = ["plot_snapshots", "animate", "hull_faces"]

# Two viewpoints (elevation, azimuth) [deg]: from the front-left, and from above.
VIEWS = ((22.0, -62.0), (68.0, -100.0))


def _episode_arrays(joints, obstacles, active, target):
    """Checks and normalises one 3-D episode's arrays; returns float/bool NumPy copies."""
    joints = np.asarray(joints, dtype=float)
    target = np.asarray(target, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float)
    active = np.asarray(active)
    if joints.ndim != 3 or joints.shape[-1] != 3 or joints.shape[1] < 2:
        raise ValueError(f"joints must be (T+1, n+1, 3) with n >= 1, got {joints.shape}")
    steps = joints.shape[0]
    if target.shape != (steps, 3):
        raise ValueError(f"target must be ({steps}, 3) to match joints, got {target.shape}")
    if obstacles.ndim == 3:
        obstacles = np.broadcast_to(obstacles, (steps, *obstacles.shape))
    if obstacles.ndim != 4 or obstacles.shape[0] != steps or obstacles.shape[-1] != 3:
        raise ValueError(f"obstacles must be ({steps}, P, V, 3) or (P, V, 3), got {obstacles.shape}")
    if active.shape != (obstacles.shape[1],) or active.dtype != bool:
        raise ValueError(f"active must be a ({obstacles.shape[1]},) bool array, got {active.shape} {active.dtype}")
    return joints, obstacles, active, target


def hull_faces(points) -> list[np.ndarray]:
    """The faces of the convex hull of (V, 3) points, as index arrays into ``points``.

    Each face is one polygon (coplanar hull triangles merged), its corners in order around it;
    repeated points (padding) are ignored. A translated copy of the points has the same faces.
    """
    points = np.asarray(points, dtype=float)
    _, first = np.unique(points, axis=0, return_index=True)
    first = np.sort(first)
    _, faces = convex_hull_faces(points[first])  # the package's own hull: no scipy needed
    return [first[np.asarray(face)] for face in faces]


def _moving(obstacles, active):
    """(P,) bool: active polyhedra whose vertices change at any step."""
    scale = max(1.0, float(np.nanmax(np.abs(obstacles), initial=0.0)))
    displacement = np.nanmax(np.abs(obstacles - obstacles[:1]), axis=(0, 2, 3), initial=0.0)
    return active & (displacement > 1e-9 * scale)


def _limits(joints, obstacles, active, target, margin=0.04):
    """(low (3,), high (3,)) of a cube-ish box around everything drawn, equal scale on all axes."""
    points = np.concatenate([joints.reshape(-1, 3), target, obstacles[:, active].reshape(-1, 3)])
    points = points[np.all(np.isfinite(points), axis=1)]
    low, high = points.min(axis=0), points.max(axis=0)
    pad = margin * max(float(np.max(high - low)), 1e-9)
    return low - pad, high + pad


def _axes(fig, position, limits, view):
    low, high = limits
    ax = fig.add_subplot(*position, projection="3d", computed_zorder=False)
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_zlim(low[2], high[2])
    ax.set_box_aspect(high - low)  # equal length units on every axis
    ax.view_init(elev=view[0], azim=view[1])
    ax.set_xlabel(f"x {LENGTH}", fontsize=8, labelpad=-2)
    ax.set_ylabel(f"y {LENGTH}", fontsize=8, labelpad=-2)
    ax.set_zlabel(f"z {LENGTH}", fontsize=8, labelpad=-2)
    ax.tick_params(labelsize=7, pad=-1)
    ax.set_title(f"view from elevation {view[0]:g}°, azimuth {view[1]:g}°", fontsize=9)
    return ax


def _solid(polygons, face, edge, alpha):
    return Poly3DCollection(polygons, facecolors=colors.to_rgba(face, alpha), edgecolors=edge, linewidths=0.6)


def _legend(fig, any_static, any_moving, snapshot, colour_means="step"):
    arm = TIME_CMAP(0.5) if snapshot else "tab:blue"
    handles = [
        Line2D([], [], color="0.15", linestyle="--", linewidth=1.0, label="desired path"),
        Line2D(
            [],
            [],
            color=arm,
            linewidth=2.2,
            marker="o",
            markersize=3,
            label=f"arm (colour = {colour_means})" if snapshot else "arm",
        ),
        Line2D(
            [], [], color=arm, marker="o", markersize=7, markeredgecolor="black", linestyle="none", label="end-effector"
        ),
        Line2D([], [], color="black", marker="s", markersize=7, linestyle="none", label="base"),
    ]
    if any_static:
        handles.append(Patch(facecolor=STATIC_FACE, edgecolor=STATIC_EDGE, label="static obstacle"))
    if any_moving:
        label = f"moving obstacle at that {colour_means}" if snapshot else "moving obstacle"
        handles.append(
            Patch(
                facecolor=colors.to_rgba(TIME_CMAP(0.5) if snapshot else MOVING_COLOUR, 0.25),
                edgecolor=TIME_CMAP(0.5) if snapshot else MOVING_COLOUR,
                label=label,
            )
        )
    fig.legend(handles=handles, loc="lower center", ncols=len(handles), fontsize=8, frameon=False)


def plot_snapshots(
    path: PathLike,
    joints,
    obstacles,
    active,
    target,
    *,
    moments: int = 6,
    dt: float | None = None,
    views=VIEWS,
    title: str | None = None,
    dpi: float = DPI,
) -> None:
    """The arm at evenly spaced steps among the polyhedra, from two viewpoints side by side.

    As the planar :func:`jaxposture.plotting.planar.plot_snapshots`: the arm at each shown step is
    coloured by that step (colorbar), static obstacles are drawn once in grey, each moving one at
    every shown step in that step's colour, the desired path is a thin dashed line.

    Args:
      path: output PNG.
      joints, obstacles, active, target: the episode (module docstring).
      moments: how many evenly spaced steps to draw (first and last included).
      dt: seconds per step; if given the colour scale is time [s] instead of step.
      views: two (elevation, azimuth) pairs [deg], one per panel.
      title: figure title; say what the reader should see.
      dpi: output resolution.
    """
    joints, obstacles, active, target = _episode_arrays(joints, obstacles, active, target)
    steps = evenly_spaced(joints.shape[0], moments)
    moving = _moving(obstacles, active)
    last = joints.shape[0] - 1
    scale = 1.0 if dt is None else float(dt)
    norm = colors.Normalize(0.0, max(last, 1) * scale)
    faces = {int(p): hull_faces(obstacles[0, p]) for p in np.flatnonzero(active)}
    limits = _limits(joints, obstacles, active, target)

    fig = Figure(figsize=(12.0, 6.2))
    for panel, view in enumerate(views):
        ax = _axes(fig, (1, len(views), panel + 1), limits, view)
        for p in np.flatnonzero(active & ~moving):
            ax.add_collection3d(_solid([obstacles[0, p][f] for f in faces[p]], STATIC_FACE, STATIC_EDGE, 0.35))
        for p in np.flatnonzero(moving):  # where each moving polyhedron's centre went
            centre = obstacles[:, p].mean(axis=1)
            ax.plot(centre[:, 0], centre[:, 1], centre[:, 2], linestyle=":", linewidth=1.2, color="0.35")
        ax.plot(target[:, 0], target[:, 1], target[:, 2], linestyle="--", linewidth=1.0, color="0.15")
        for k in steps:
            colour = TIME_CMAP(norm(k * scale))
            for p in np.flatnonzero(moving):
                ax.add_collection3d(_solid([obstacles[k, p][f] for f in faces[p]], colour[:3], colour, 0.14))
            ax.plot(
                joints[k, :, 0],
                joints[k, :, 1],
                joints[k, :, 2],
                color=colour,
                linewidth=2.2,
                marker="o",
                markersize=2.5,
            )
            ax.plot(
                *joints[k, -1, :, None],
                marker="o",
                markersize=6,
                color=colour,
                markeredgecolor="black",
                linestyle="none",
            )
        ax.plot(*joints[0, 0, :, None], marker="s", markersize=8, color="black", linestyle="none")
    fig.suptitle(title or f"Arm at {len(steps)} evenly spaced steps; colour marks the step")
    fig.subplots_adjust(left=0.0, right=0.9, bottom=0.08, top=0.9, wspace=0.02)
    bar_axes = fig.add_axes((0.91, 0.2, 0.012, 0.6))
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=TIME_CMAP), cax=bar_axes)
    bar.set_label("step" if dt is None else "time [s]")
    if len(steps) <= 12:
        bar.set_ticks(steps * scale, labels=[fmt(k * scale) for k in steps])
    _legend(fig, (active & ~moving).any(), moving.any(), snapshot=True, colour_means="step" if dt is None else "time")
    save(fig, path, dpi)


def animate(
    path: PathLike,
    joints,
    obstacles,
    active,
    target,
    *,
    max_frames: int = 60,
    fps: float = 12,
    dt: float | None = None,
    view=VIEWS[0],
    title: str | None = None,
    dpi: float = GIF_DPI,
) -> None:
    """An animated GIF of the 3-D episode from one viewpoint, at most ``max_frames`` frames.

    Each frame shows the obstacles where they are at that step, the arm, and the end-effector's
    trace so far.

    Args:
      path: output GIF.
      joints, obstacles, active, target: the episode (module docstring).
      max_frames: at most this many evenly spaced frames (first and last step included).
      fps: frames per second of the GIF.
      dt: seconds per step; if given each frame is labelled with its time.
      view: (elevation, azimuth) [deg].
      title: figure title; say what the reader should see.
      dpi: output resolution.
    """
    joints, obstacles, active, target = _episode_arrays(joints, obstacles, active, target)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    frames = evenly_spaced(joints.shape[0], max_frames)
    moving = _moving(obstacles, active)
    last = joints.shape[0] - 1
    faces = {int(p): hull_faces(obstacles[0, p]) for p in np.flatnonzero(active)}

    fig = Figure(figsize=(6.4, 6.0), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = _axes(fig, (1, 1, 1), _limits(joints, obstacles, active, target), view)
    for p in np.flatnonzero(active & ~moving):
        ax.add_collection3d(_solid([obstacles[0, p][f] for f in faces[p]], STATIC_FACE, STATIC_EDGE, 0.35))
    movers = {}
    for p in np.flatnonzero(moving):
        movers[int(p)] = _solid([obstacles[0, p][f] for f in faces[p]], MOVING_COLOUR, MOVING_COLOUR, 0.3)
        ax.add_collection3d(movers[int(p)])
    ax.plot(target[:, 0], target[:, 1], target[:, 2], linestyle="--", linewidth=1.0, color="0.15")
    (trace,) = ax.plot([], [], [], color="tab:green", linewidth=1.2)
    (arm,) = ax.plot([], [], [], color="tab:blue", linewidth=2.4, marker="o", markersize=3)
    (effector,) = ax.plot(
        [], [], [], marker="o", markersize=6, color="tab:blue", markeredgecolor="black", linestyle="none"
    )
    ax.plot(*joints[0, 0, :, None], marker="s", markersize=8, color="black", linestyle="none")
    clock = fig.text(0.02, 0.95, "", fontsize=9)
    fig.suptitle(title or "Arm tracking its path among the obstacles", fontsize=10)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.08, top=0.92)
    _legend(fig, (active & ~moving).any(), moving.any(), snapshot=False)

    images = []
    for k in frames:
        k = int(k)
        for p, solid in movers.items():
            solid.set_verts([obstacles[k, p][f] for f in faces[p]])
        trace.set_data_3d(joints[: k + 1, -1, 0], joints[: k + 1, -1, 1], joints[: k + 1, -1, 2])
        arm.set_data_3d(joints[k, :, 0], joints[k, :, 1], joints[k, :, 2])
        effector.set_data_3d(joints[k, -1, :1], joints[k, -1, 1:2], joints[k, -1, 2:])
        clock.set_text(f"step {k} / {last}" + ("" if dt is None else f"   t = {k * dt:.2f} s"))
        canvas.draw()
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    fig.clear()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(
        out, format="GIF", save_all=True, append_images=images[1:], duration=max(int(round(1000 / fps)), 20), loop=0
    )
