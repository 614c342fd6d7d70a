"""Tests for jaxposture.plotting: every figure is written, is a valid PNG/GIF, and shows data.

"Shows data" means coloured pixels: axes, text and grid are black/grey, so a figure whose data
failed to draw has almost no saturated pixels.
"""

import ast
from pathlib import Path

import numpy as np
import pytest
from matplotlib import colors
from matplotlib.patches import Polygon
from PIL import Image

from jaxposture import plotting
from jaxposture.plotting import planar as planar_plots

_SOURCES = sorted((Path(__file__).resolve().parents[1] / "jaxposture" / "plotting").glob("*.py"))

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GIF_MAGICS = (b"GIF87a", b"GIF89a")
MAX_PNG_BYTES = 1_500_000
MAX_GIF_BYTES = 6_000_000


def _episode(num_steps=60, num_links=5):
    """A 5-link arm sweeping up past one static square, one square moving right to left, and one
    inactive padding slot placed right in the middle of the scene."""
    t = np.linspace(0.0, 1.0, num_steps + 1)
    lengths = np.linspace(2.0, 1.2, num_links)
    relative = np.stack([0.3 + 0.9 * t] + [-0.1 * (i + 1) * t for i in range(num_links - 1)], 1)
    absolute = np.cumsum(relative, axis=1)
    links = lengths[:, None] * np.stack([np.cos(absolute), np.sin(absolute)], axis=-1)
    joints = np.concatenate([np.zeros((num_steps + 1, 1, 2)), np.cumsum(links, axis=1)], axis=1)
    target = joints[:, -1] + 0.05 * t[:, None]
    square = 0.6 * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    static = np.broadcast_to(square + [4.0, 5.5], (num_steps + 1, 4, 2))
    moving = square + np.stack([7.0 - 9.0 * t, np.full_like(t, 2.5)], axis=-1)[:, None, :]
    padding = np.broadcast_to(3.0 * square + [3.0, 3.0], (num_steps + 1, 4, 2))
    obstacles = np.stack([static, moving, padding], axis=1)
    active = np.array([True, True, False])
    return joints, obstacles, active, target


def _metrics(num_steps=60):
    t = np.linspace(0.0, 1.0, num_steps + 1)
    clearance = 0.8 - 0.9 * np.exp(-(((t - 0.6) / 0.1) ** 2))
    tracking_error = 1e-3 + 1e-2 * t
    tracking_error[0] = 0.0  # exact start: must not break the log scale
    return clearance, tracking_error


def _check_png(path):
    """The file is a PNG of sane size whose pixels include coloured data."""
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path.name} is not a PNG"
    assert len(data) < MAX_PNG_BYTES, f"{path.name} is {len(data)} bytes"
    with Image.open(path) as image:
        pixels = np.asarray(image.convert("RGB"), dtype=int)
    assert min(pixels.shape[:2]) >= 300, f"{path.name} is only {pixels.shape[:2]} pixels"
    return pixels


def _colour_fraction(pixels):
    """Fraction of pixels that are clearly coloured (not white, grey or black)."""
    return float(np.mean(pixels.max(axis=-1) - pixels.min(axis=-1) > 60))


def _distinct_colours(pixels):
    return len(np.unique(pixels.reshape(-1, 3), axis=0))


def test_plot_snapshots_writes_coloured_png(tmp_path):
    path = tmp_path / "snapshots.png"
    plotting.plot_snapshots(path, *_episode(), moments=5, title="5-link arm passes a moving square")
    pixels = _check_png(path)
    assert _distinct_colours(pixels) > 50
    assert _colour_fraction(pixels) > 0.01


def test_plot_snapshots_options_and_static_obstacles(tmp_path):
    joints, obstacles, active, target = _episode()
    path = tmp_path / "nested" / "snapshots.png"  # parent folders are created
    plotting.plot_snapshots(
        path,
        joints,
        obstacles[0],
        active,
        target,
        dt=0.05,
        link_radius=0.15,
        title="static (P, V, 2) obstacles, link radius shown",
    )
    assert _colour_fraction(_check_png(path)) > 0.01


def test_inactive_slot_is_never_drawn(tmp_path):
    """Whatever an inactive slot holds (a huge square, NaNs), the picture is pixel-identical."""
    joints, obstacles, active, target = _episode()
    elsewhere = obstacles.copy()
    elsewhere[:, 2] = 100.0 * elsewhere[:, 2]
    garbage = obstacles.copy()
    garbage[:, 2] = np.nan
    images = []
    for i, scene in enumerate((obstacles, elsewhere, garbage)):
        path = tmp_path / f"inactive{i}.png"
        plotting.plot_snapshots(path, joints, scene, active, target, title="inactive slot")
        images.append(_check_png(path))
    np.testing.assert_array_equal(images[0], images[1])  # exact: same drawing, same pixels
    np.testing.assert_array_equal(images[0], images[2])
    # ...and the slot, once active, does change the picture (so the check above can fail).
    path = tmp_path / "active.png"
    plotting.plot_snapshots(path, joints, obstacles, np.ones(3, bool), target, title="all active")
    assert not np.array_equal(images[0], _check_png(path))


def test_snapshots_draw_moving_obstacle_at_each_moment_in_the_arms_colour():
    """Fig. 6's point: at every shown step the moving polygon is drawn where it was then, in the
    colour of the arm at that step; the static one is drawn once, the padding slot never."""
    joints, obstacles, active, target = _episode(num_steps=60)
    fig = planar_plots._snapshots_figure(
        joints, obstacles, active, target, moments=5, dt=None, link_radius=None, title="t"
    )
    ax = fig.axes[0]
    polygons = [patch for patch in ax.patches if isinstance(patch, Polygon)]

    def drawn(vertices):
        return [p for p in polygons if p.get_xy().shape[0] >= 4 and np.allclose(p.get_xy()[:4], vertices, atol=1e-12)]

    def arm_colour(k):
        (line,) = [l for l in ax.lines if np.array_equal(l.get_xydata(), joints[k])]
        return np.array(colors.to_rgba(line.get_color()))

    steps = [0, 15, 30, 45, 60]
    for k in steps:
        (patch,) = drawn(obstacles[k, 1])
        np.testing.assert_allclose(patch.get_edgecolor(), arm_colour(k), atol=1e-12)
    assert len(drawn(obstacles[0, 0])) == 1  # static: once
    assert drawn(obstacles[0, 2]) == []  # padding: never
    assert len(polygons) == 1 + len(steps)
    # Colours differ between moments (first vs last), so matching by colour means something.
    assert not np.allclose(arm_colour(0), arm_colour(60))


def test_moving_obstacles_are_detected():
    joints, obstacles, active, target = _episode()
    np.testing.assert_array_equal(planar_plots._moving(obstacles, active), [False, True, False])
    np.testing.assert_array_equal(planar_plots._moving(obstacles, np.ones(3, bool)), [False, True, False])


def test_plot_metrics_writes_png(tmp_path):
    clearance, tracking_error = _metrics()
    for dt in (None, 0.05):
        path = tmp_path / f"metrics_{dt}.png"
        plotting.plot_metrics(path, clearance, tracking_error, 0.3, dt=dt)
        pixels = _check_png(path)
        assert _colour_fraction(pixels) > 0.003


def test_plot_metrics_without_obstacles(tmp_path):
    """No active obstacle: clearance is +inf throughout, and the figure still renders."""
    clearance, tracking_error = _metrics()
    path = tmp_path / "metrics.png"
    plotting.plot_metrics(path, np.full_like(clearance, np.inf), tracking_error, 0.3, title="no obstacles")
    _check_png(path)


def test_animate_writes_subsampled_gif(tmp_path):
    path = tmp_path / "episode.gif"
    max_frames = 12
    plotting.animate(
        path,
        *_episode(num_steps=60),
        max_frames=max_frames,
        fps=10,
        dt=0.05,
        link_radius=0.1,
        title="arm among obstacles",
    )
    data = path.read_bytes()
    assert data[:6] in GIF_MAGICS
    assert len(data) < MAX_GIF_BYTES
    with Image.open(path) as gif:
        assert 2 <= gif.n_frames <= max_frames
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB"), dtype=int)
    assert _colour_fraction(last) > 0.003


def test_animate_short_episode_has_one_frame_per_step(tmp_path):
    path = tmp_path / "short.gif"
    plotting.animate(path, *_episode(num_steps=4), max_frames=80, title="five steps")
    with Image.open(path) as gif:
        assert gif.n_frames == 5


def test_plot_heatmaps_writes_png(tmp_path):
    safe_distances = np.array([0.1, 0.3, 0.5, 0.7])
    rotation_steps = np.array([2.0, 5.0, 10.0, 20.0, 30.0])
    grid = np.add.outer(safe_distances, -rotation_steps / 50.0)  # rows follow y = d_s
    grid[0, 0] = np.nan
    maps = {"success": grid > 0, "min clearance": grid, "max tracking error": np.abs(grid) * 1e-2}
    path = tmp_path / "heatmaps.png"
    plotting.plot_heatmaps(
        path,
        rotation_steps,
        safe_distances,
        maps,
        x_label="Δω [deg]",
        y_label="$d_s$ [length units]",
        title="success needs small Δω",
    )
    pixels = _check_png(path)
    assert _colour_fraction(pixels) > 0.1
    assert pixels.shape[1] > pixels.shape[0]  # three panels side by side


def test_plot_heatmaps_rejects_transposed_map(tmp_path):
    with pytest.raises(ValueError, match="len\\(y_values\\), len\\(x_values\\)"):
        plotting.plot_heatmaps(
            tmp_path / "bad.png", [1, 2, 3], [1, 2], {"m": np.zeros((3, 2))}, x_label="x", y_label="y", title="bad"
        )


def test_plot_throughput_writes_png(tmp_path):
    batch_sizes = np.array([1, 8, 64, 512])
    path = tmp_path / "throughput.png"
    plotting.plot_throughput(path, batch_sizes, 1e3 * batch_sizes**0.9, loop_arm_steps_per_s=800.0, title="vmap scales")
    assert _colour_fraction(_check_png(path)) > 0.002
    path = tmp_path / "throughput_series.png"
    plotting.plot_throughput(
        path, batch_sizes, {"cpu": batch_sizes * 1e3, "gpu": [np.nan, 1e4, 1e5, 1e6]}, title="two devices"
    )
    _check_png(path)


def test_shape_errors_are_caught_on_the_host(tmp_path):
    joints, obstacles, active, target = _episode()
    with pytest.raises(ValueError, match="target"):
        plotting.plot_snapshots(tmp_path / "x.png", joints, obstacles, active, target[:-1])
    with pytest.raises(ValueError, match="active"):
        plotting.animate(tmp_path / "x.gif", joints, obstacles, active.astype(int), target)
    with pytest.raises(ValueError, match="equal"):
        plotting.plot_metrics(tmp_path / "x.png", np.zeros(5), np.zeros(4), 0.3)
    with pytest.raises(ValueError, match="non-positive"):
        plotting.plot_throughput(tmp_path / "x.png", [1, 2], [1.0, 0.0], title="t")


def test_no_pyplot_figures_left_open(tmp_path):
    """Figures are built without pyplot, so nothing accumulates in its registry."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    plotting.plot_metrics(tmp_path / "m.png", *_metrics(), 0.3)
    plotting.animate(tmp_path / "a.gif", *_episode(num_steps=5), max_frames=3, title="a")
    assert plt.get_fignums() == before


@pytest.mark.parametrize("source", _SOURCES, ids=lambda p: p.name)
def test_module_imports_only_numpy_matplotlib_pillow(source):
    """plotting takes plain arrays: it must not import JAX, nor the package beyond its own
    modules and the NumPy hull of jaxposture.core.hull."""
    roots = set()
    for node in ast.walk(ast.parse(source.read_text())):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 1:
            roots.add("." + (node.module or ""))
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0 or node.module == "core.hull", f"{source.name} imports ..{node.module}"
            roots.add(node.module.split(".")[0])
    assert roots <= {
        "__future__",
        "math",
        "os",
        "collections",
        "pathlib",
        "numpy",
        "matplotlib",
        "PIL",
        "core",
        "mpl_toolkits",
        ".",
        ".common",
        ".charts",
        ".planar",
        ".spatial",
    }, roots
