"""The 3-D product: built-in spatial scenes, ``jaxposture run`` on them, refusals, sweep and tune.

3-D programs compile slowly, so the file shares them: every episode of a built-in scene goes
through ``episode.jitted_rollout`` (the CLI's own jitted rollout) at the scene's full length, float32,
so the CLI runs below reuse what the scene checks compiled. The refusals never compile.
"""

import contextlib
import dataclasses
import io
import json
import re
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

import jaxposture as jp
from jaxposture import cli, config, episode
from jaxposture.scenarios import spatial as config3d

BUILTIN = Path(jp.__file__).parent / "scenes"
STATIC, DYNAMIC = BUILTIN / "spatial_static.toml", BUILTIN / "spatial_dynamic.toml"
F32 = 1e-4  # float32 episode against a float64 NumPy recomputation, coordinates of order 10


def run_cli(*argv):
    """cli.main(argv) → (exit code, stdout, stderr)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = cli.main([str(a) for a in argv])
    return code, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="module")
def episodes():
    """(scenario, {method: (summary, trajectory)}) per built-in 3-D scene, as the CLI rolls out."""
    out = {}
    # The methods the tests below read (each a 3-D program of its own to compile).
    for path, names in (
        (STATIC, ("posture-paper", "pseudoinverse")),
        (DYNAMIC, ("posture", "posture-paper", "pseudoinverse")),
    ):
        scenario = config.load(path)
        scene = config.build_scene(scenario)
        runs = {}
        for m in names:
            params = config.build_params(scenario.with_controller(method=m))  # each with its own defaults
            runs[m] = episode.jitted_rollout(scene, params, method=jp.METHODS[m])
        out[path.stem] = (scenario, runs)
    return out


def box_distance(points, low, high):
    """(...,) distance from points (..., 3) to the axis-aligned box [low, high] (0 inside)."""
    return np.linalg.norm(np.maximum(np.maximum(low - points, 0.0), points - high), axis=-1)


# --- the built-in scenes -------------------------------------------------------------------------


def test_spatial_scenes_load_as_3d():
    static, dynamic = config.load(STATIC), config.load(DYNAMIC)
    assert isinstance(static, config3d.SpatialScenario) and static.dimension == 3
    assert static.lengths.size == 9 and static.initial_angles.shape == (9, 2) and len(static.obstacles) == 4
    assert dynamic.lengths.size == 8 and len(dynamic.obstacles) == 1
    assert np.any(dynamic.obstacles[0].velocity != 0) and not any(np.any(o.velocity) for o in static.obstacles)
    assert static.steps <= 400 and dynamic.steps <= 400
    scene = config.build_scene(dynamic)
    assert isinstance(scene.arm, jp.SpatialArm) and isinstance(scene.obstacles, jp.SpatialObstacles)
    assert scene.targets.shape == (dynamic.steps + 1, 3) and scene.theta0.shape == (8, 2)
    # The loader's own NumPy kinematics agree with the package's (independent code).
    H = config3d.joint_positions(dynamic.lengths, dynamic.base, dynamic.initial_angles)
    np.testing.assert_allclose(jp.spatial_joint_positions(scene.arm, scene.theta0), H, atol=F32)


# "posture" touches a box of spatial_static at step 144, where the paper's steps pass at 0.23 (docs/3d.md).
@pytest.mark.parametrize(
    "name, method",
    [("spatial_static", "posture-paper"), ("spatial_dynamic", "posture-paper"), ("spatial_dynamic", "posture")],
)
def test_posture_is_collision_free_and_pseudoinverse_collides(episodes, name, method):
    scenario, runs = episodes[name]
    posture, plain = runs[method][0], runs["pseudoinverse"][0]
    assert scenario.controller["method"] == "posture"
    assert int(posture.first_contact_step) == -1 and float(posture.min_clearance) > 0.1
    assert float(posture.max_tracking_error) <= 1e-3 * scenario.reach
    assert int(posture.first_unreachable_step) == -1
    assert int(plain.first_contact_step) > 0 and float(plain.min_clearance) < -0.1


def test_posture_passes_near_every_static_box(episodes):
    """Avoidance matters: the arm comes within d_s of each box, and an independent (sampled,
    axis-aligned) distance agrees that it never touches one."""
    scenario, runs = episodes["spatial_static"]
    joints = np.asarray(runs["posture-paper"][1].joints, float)  # (T+1, n+1, 3)
    t = np.linspace(0.0, 1.0, 200)[:, None]
    points = joints[:, :-1, None] + t * (joints[:, 1:, None] - joints[:, :-1, None])  # (T+1, n, 200, 3)
    boxes = [o for o in scenario.obstacles if len(o.vertices) == 8]
    assert len(boxes) == 3
    clearance = np.asarray(runs["posture-paper"][1].clearance)
    for o in boxes:
        d = box_distance(points, o.vertices.min(axis=0), o.vertices.max(axis=0)).min(axis=(1, 2))  # (T+1,)
        assert np.all(d >= clearance - F32)  # the clearance is a minimum over obstacles, never above one
        assert 0 < d.min() < scenario.controller["safe_distance"]


def test_beyond_reach_targets_are_flagged_in_3d(episodes):
    scenario, _ = episodes["spatial_dynamic"]
    scene, params = config.build_scene(scenario), config.build_params(scenario)
    far = scene.targets.at[200:].set(jnp.asarray(scenario.base + [0.0, 0.0, 2 * scenario.reach], jnp.float32))
    summary, _ = episode.jitted_rollout(dataclasses.replace(scene, targets=far), params, method=jp.METHODS["posture"])
    assert int(summary.first_unreachable_step) == 200


# --- jaxposture run --------------------------------------------------------------------------------


def check_npz(npz, scenario):
    n, T = scenario.lengths.size, scenario.steps
    P, V = len(scenario.obstacles), max(len(o.vertices) for o in scenario.obstacles)
    assert npz["theta"].shape == (T + 1, n, 2)
    assert npz["joints"].shape == (T + 1, n + 1, 3)
    assert npz["target"].shape == (T + 1, 3)
    assert npz["obstacles"].shape == (T + 1, P, V, 3)
    assert npz["active"].shape == (P,) and npz["active"].all()
    assert npz["clearance"].shape == npz["tracking_error"].shape == (T + 1,)
    assert npz["z_norm"].shape == npz["joint_speed"].shape == (T,)
    np.testing.assert_allclose(npz["theta"][0], scenario.initial_angles, atol=1e-6)
    np.testing.assert_allclose(npz["target"], scenario.targets(), atol=1e-5)
    k = np.arange(T + 1)[:, None, None]
    for j, o in enumerate(scenario.obstacles):  # vertices + k dt velocity
        expected = o.vertices[None] + k * scenario.dt * o.velocity[None, None]
        np.testing.assert_allclose(npz["obstacles"][:, j, : len(o.vertices)], expected, atol=1e-5)
    # Joints are the forward kinematics of theta (the loader's NumPy kinematics, not spatial.py).
    for step in (0, T // 2, T):
        H = config3d.joint_positions(scenario.lengths, scenario.base, npz["theta"][step].astype(float))
        np.testing.assert_allclose(npz["joints"][step], H, atol=F32)
    error = np.linalg.norm(npz["joints"][:, -1].astype(float) - npz["target"], axis=1)
    np.testing.assert_allclose(npz["tracking_error"], error, atol=1e-5)


def check_metrics(metrics, npz, scenario):
    planar_keys = [
        "scenario",
        "min_clearance",
        "max_tracking_error",
        "collision_free",
        "first_contact_step",
        "steps",
        "wall_time_s",
        "max_joint_speed",
        "first_unreachable_step",
        "arm_length",
        "link_lengths",
        "link_radius",
        "dt",
        *config.SCHEMA["controller"],
    ]
    assert set(planar_keys) <= set(metrics)
    assert metrics["collision_free"] is True and metrics["first_contact_step"] is None
    assert metrics["steps"] == scenario.steps and metrics["arm_length"] == pytest.approx(scenario.reach)
    assert metrics["min_clearance"] == pytest.approx(float(npz["clearance"].min()), abs=1e-6)
    assert metrics["max_tracking_error"] <= 1e-3 * scenario.reach


def test_run_writes_the_3d_trajectory_and_metrics(episodes, tmp_path):
    scenario, _ = episodes["spatial_static"]
    out = tmp_path / "static"
    code, stdout, stderr = run_cli("run", STATIC, "--method", "posture-paper", "--out", out, "--no-figures")
    assert code == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.npz"]
    npz = dict(np.load(out / "trajectory.npz"))
    metrics = json.loads((out / "metrics.json").read_text())
    check_npz(npz, scenario)
    check_metrics(metrics, npz, scenario)
    assert "spatial_static: posture-paper — collision-free" in stdout.splitlines()[0]
    assert f"{metrics['min_clearance']:.4f}" in stdout


def test_run_draws_the_3d_figures(episodes, tmp_path):
    scenario, _ = episodes["spatial_dynamic"]
    out = tmp_path / "dynamic"
    code, _, stderr = run_cli("run", DYNAMIC, "--out", out)
    assert code == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "episode.gif",
        "metrics.json",
        "metrics.png",
        "snapshots.png",
        "trajectory.npz",
    ]
    check_npz(dict(np.load(out / "trajectory.npz")), scenario)
    # Sizes as the figures are laid out (inches × dpi 130), and images with content: many
    # colours and not one flat background.
    for name, size in (("snapshots.png", (1560, 806)), ("metrics.png", (1170, 780))):
        image = np.asarray(Image.open(out / name).convert("RGB"))
        assert image.shape[1::-1] == size, name
        assert image.std() > 20 and len(np.unique(image.reshape(-1, 3), axis=0)) > 200, name
    gif = Image.open(out / "episode.gif")
    assert gif.n_frames == 60 and gif.size == (576, 540)
    gif.seek(59)
    last = np.asarray(gif.convert("RGB"))
    gif.seek(0)
    assert np.abs(last.astype(int) - np.asarray(gif.convert("RGB")).astype(int)).max() > 100  # it moves


# --- refusals ------------------------------------------------------------------------------------


def spatial_text() -> str:
    return DYNAMIC.read_text()


def replace_line(text, key, line):
    new, count = re.subn(rf"(?m)^{key} = .*$", line, text, count=1)
    assert count == 1, key
    return new


OCTAHEDRON = (
    "vertices = [[6.3, 1.15, 5.2], [4.3, 1.15, 5.2], [5.3, 2.15, 5.2], [5.3, 0.15, 5.2], [5.3, 1.15, 6.2], "
    "[5.3, 1.15, 4.2]]"
)


@pytest.mark.parametrize(
    "key, line, names, fragment",
    [
        ("dimension", "dimension = 4", "arm.dimension", "2 (planar) or 3"),
        ("dimension", "dimension = 2", "arm.base", "expected 2 values, got 3"),
        ("vertices", "vertices = [[0, 0, 9], [1, 0, 9], [0, 1, 9], [1, 1, 9]]", "obstacles[0].vertices", "coplanar"),
        ("vertices", "vertices = [[0, 0, 9], [1, 0, 9], [0, 1, 9]]", "obstacles[0].vertices", "4 to 64 points"),
        (
            "vertices",
            "vertices = [[6.3, 1.15, 5.2], [4.3, 1.15], [5.3, 2.15, 5.2], [5.3, 1.15, 6.2]]",
            "obstacles[0].vertices[1]",
            "expected 3 values",
        ),
        ("velocity", "velocity = [-1.0, 0.0]", "obstacles[0].velocity", "expected 3 values"),
        ("vertices", "vertices = [[-1, -1, -1], [1, -1, -1], [0, 1, -1], [0, 0, 1]]", "obstacles[0].vertices", "base"),
        (
            "waypoints",
            "waypoints = [[7.355767, 0.421161, 2.661496], [0.0, 0.0, 12.0]]",
            "path.waypoints[1]",
            "beyond the arm's reach 9.4",
        ),
        ("waypoints", "waypoints = [[7.355767, 0.421161], [4.8, 2.4]]", "path.waypoints[0]", "expected 3 values"),
        ("waypoints", "waypoints = [[7.0, 0.421161, 2.661496]]", "path.waypoints[0]", "initial end-effector"),
        ("base", "base = [nan, 0.0, 0.0]", "arm.base[0]", "finite"),
        ("base", "base = [0.0, 0.0]", "arm.base", "expected 3 values"),
        (
            "initial_angles_deg",
            "initial_angles_deg = [0, 20, 10, 25, 0, 20, -20, 15]",
            "arm.initial_angles_deg[0]",
            "expected a list",
        ),
        ("method", 'method = "rrt-connect"', "controller.method", "velocity-damper"),
        (
            "lengths",
            "lengths = [1.8, 1.6, 1.4, 1.2, 1.0, 0.9, 0.8, 0.7]\njoint_limits_deg = [[[-90, 90], [-30, 10]]]",
            "arm.joint_limits_deg",
            "expected 8 values",
        ),
        (
            "lengths",
            "lengths = [1.8, 1.6, 1.4, 1.2, 1.0, 0.9, 0.8, 0.7]\njoint_limits_deg = "
            + str([[[-90, 90], [-90, 90]]] * 7 + [[[-90, 90], [-5, 5]]]),
            "arm.initial_angles_deg[7][1]",
            "outside its joint limits",
        ),
    ],
)
def test_3d_refusals_exit_2_with_one_line_naming_the_key(tmp_path, key, line, names, fragment):
    text = spatial_text()
    if key == "method":
        text = text.replace("[controller]\n", f"[controller]\n{line}\n")
    elif key == "vertices" and "base" in fragment:
        text = text.replace(OCTAHEDRON, line)
    else:
        text = replace_line(text, key, line)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, stdout, stderr = run_cli("run", path, "--out", tmp_path / "out", "--no-figures")
    assert code == 2 and stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0] and fragment in lines[0], stderr
    assert not (tmp_path / "out").exists()


def test_joint_limits_in_3d_are_read_in_degrees():
    text = replace_line(
        spatial_text(),
        "lengths",
        "lengths = [1.8, 1.6, 1.4, 1.2, 1.0, 0.9, 0.8, 0.7]\njoint_limits_deg = " + str([[[-90, 90], [-60, 60]]] * 8),
    )
    import tomllib

    scenario = config.parse(tomllib.loads(text))
    assert scenario.joint_limits.shape == (8, 2, 2)
    np.testing.assert_allclose(scenario.joint_limits[0], np.radians([[-90, 90], [-60, 60]]))
    assert config.build_scene(scenario).arm.joint_limits.shape == (8, 2, 2)


# --- sweep and tune ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_dynamic(tmp_path_factory):
    path = tmp_path_factory.mktemp("short") / "spatial_short.toml"
    path.write_text(replace_line(spatial_text(), "steps", "steps = 20"))
    return path


def test_sweep_runs_a_3d_scene(short_dynamic, tmp_path):
    out = tmp_path / "sweep"
    code, stdout, stderr = run_cli(
        "sweep", short_dynamic, "--safe-distance", "0.3:0.7:2", "--rotation-step", "10", "--out", out, "--no-figures"
    )
    assert code == 0, stderr
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["axes"] == {"safe_distance": [0.3, 0.7], "rotation_step_deg": [10.0]}
    clearance = np.asarray(summary["cells"]["min_clearance"])
    assert clearance.shape == (2, 1) and np.all(np.isfinite(clearance))
    assert clearance[0, 0] != clearance[1, 0]  # d_s reached the batched 3-D rollouts
    assert "cells collision-free" in stdout


def test_tune_runs_a_3d_scene(short_dynamic, tmp_path):
    out = tmp_path / "tune"
    code, stdout, stderr = run_cli("tune", short_dynamic, "--iterations", "1", "--train-steps", "10", "--out", out)
    assert code == 0, stderr
    history = json.loads((out / "history.json").read_text())
    assert len(history["loss"]) == 2 and all(np.isfinite(history["loss"])) and history["train_steps"] == 10
    tuned = config.load(out / "tuned.toml")  # written back as a 3-D file
    assert tuned.dimension == 3 and tuned.initial_angles.shape == (8, 2) and len(tuned.obstacles) == 1
    assert "4 held-out clutter3d scenes" in stdout  # checked on 3-D suite scenes
    code, _, stderr = run_cli("tune", short_dynamic, "--family", "clutter", "--out", tmp_path / "no")
    assert code == 2 and "--family" in stderr and "clutter3d" in stderr
