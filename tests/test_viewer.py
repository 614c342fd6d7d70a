"""The viewer's state without a browser: live stepping against the rollout, sliders without
recompiling, dragging the target and obstacles, methods and the ghost, replay indexing, meshes,
and ``jaxposture view``'s refusals.

The live episodes are the built-in Fig. 5 and Fig. 6 scenes in float32, as ``jaxposture view``
runs them; the oracle for an untouched live episode is ``jaxposture run``'s own rollout.
"""

import contextlib
import io
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxposture as jp
from jaxposture import arms, cli, episode, scenarios, viewer
from jaxposture.viewer import SLIDERS, Live, Replay, meshes, replay

SCENES = Path(jp.__file__).parent / "scenes"
F32 = 1e-4  # float32 episodes, coordinates of order 10


@pytest.fixture(scope="module")
def fig5():
    return scenarios.load(SCENES / "fig5_static.toml")


@pytest.fixture(scope="module")
def fig6():
    return scenarios.load(SCENES / "fig6_dynamic.toml")


def run_cli(*argv):
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = cli.main([str(a) for a in argv])
    return code, stdout.getvalue(), stderr.getvalue()


# ---------------------------------------------------------------------------------- live


@pytest.mark.parametrize("name, steps", [("fig6_dynamic", 200), ("spatial_dynamic", 60)])
def test_an_untouched_live_episode_is_the_rollout(name, steps):
    """Step for step, obstacles moving: the joints and clearance `jaxposture run` writes, planar and 3-D."""
    scenario = scenarios.load(SCENES / f"{name}.toml")
    saved = episode.simulate(scenario).arrays
    live = Live(scenario)
    assert live.dtype == jnp.float32
    np.testing.assert_allclose(live.arm.joints, saved["joints"][0], atol=F32)
    for k in range(1, steps + 1):
        live.step()
        np.testing.assert_allclose(live.arm.joints, saved["joints"][k], atol=F32, err_msg=f"step {k}")
        assert live.arm.clearance == pytest.approx(saved["clearance"][k], abs=F32), k
        assert live.arm.tracking_error == pytest.approx(saved["tracking_error"][k], abs=F32), k
    assert live.k == steps and live.time == pytest.approx(steps * scenario.dt)
    # The moving obstacle is where the saved episode has it.
    moving = int(np.argmax(np.linalg.norm(live.velocity, axis=1)))
    np.testing.assert_allclose(
        live.obstacle_centres()[moving], meshes.distinct(saved["obstacles"][steps][moving]).mean(0), atol=F32
    )


def test_a_dragged_polyhedron_is_where_the_controller_sees_it():
    scenario = scenarios.load(SCENES / "spatial_dynamic.toml")
    live = Live(scenario)
    for _ in range(5):
        live.step()
    moved = live.obstacle_centres()[0] + np.array([0.0, -1.0, -2.0])
    live.drag_obstacle(0, moved)
    live.step()
    np.testing.assert_allclose(live.obstacle_centres()[0], moved, atol=1e-12)
    offset = jnp.asarray((moved - live.centroids[0])[None], jnp.float32)
    placed = jp.translate_polyhedron(live.scene.obstacles.polyhedra, offset)
    expected = arms.clearance(live.scene.arm, live.arm.theta, placed, live.active)
    assert live.arm.clearance == pytest.approx(float(expected), abs=1e-5)


def _compiles(fn):
    """(result of fn(), the number of XLA compilations it started)."""
    events = []

    def listen(name, *args, **kwargs):
        if name == "/jax/compilation_cache/compile_requests_use_cache" or name.endswith("backend_compile_duration"):
            events.append(name)

    jax.monitoring.register_event_duration_secs_listener(listen)
    jax.monitoring.register_event_listener(listen)
    try:
        result = fn()
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
        jax.monitoring.unregister_event_listener(listen)
    return result, len([e for e in events if e.endswith("backend_compile_duration")])


def test_sliders_take_effect_next_step_without_recompiling(fig5):
    live, same = Live(fig5), Live(fig5)
    for _ in range(3):
        live.step()
        same.step()
    _, warm = _compiles(live.step)
    same.step()
    values = {"safe_distance": 2.5, "rotation_step_deg": 20.0, "null_space_gain": 0.5, "tracking_gain": 0.8}
    values["max_joint_step_deg"] = 4.0

    def change_and_step():
        for key, value in values.items():
            assert live.set_value(key, value) == value
        live.step()

    _, compiles = _compiles(change_and_step)
    assert warm == 0 and compiles == 0
    p = live.arm.params
    assert float(p.safe_distance) == pytest.approx(2.5) and float(p.null_space_gain) == pytest.approx(0.5)
    assert float(p.rotation_step) == pytest.approx(np.radians(20.0)) and float(p.tracking_gain) == pytest.approx(0.8)
    assert float(p.max_joint_step) == pytest.approx(np.radians(4.0))
    same.step()
    assert not np.allclose(live.arm.joints, same.arm.joints, atol=1e-6)  # the step used them
    # Out of range and non-finite values: clamped, or ignored.
    assert live.set_value("safe_distance", 1e9) == SLIDERS["safe_distance"][2]
    assert live.set_value("null_space_gain", float("nan")) == 0.5


def test_a_target_out_of_reach_is_followed_as_far_as_the_arm_goes(fig5):
    live = Live(fig5)
    far = np.array([1e6, 1e6])
    held = live.drag_target(far)
    assert np.linalg.norm(held - live.base) == pytest.approx(0.999 * live.reach, rel=1e-9)
    np.testing.assert_allclose(held / np.linalg.norm(held), far / np.linalg.norm(far))
    start = np.linalg.norm(live.end_effector() - held)
    for _ in range(400):
        live.step()
    assert live.k == 0, "the path waits while the target is dragged"
    assert np.all(np.isfinite(np.asarray(live.arm.theta)))
    reached = np.linalg.norm(live.end_effector() - live.base)
    assert np.linalg.norm(live.end_effector() - held) < 0.05 * start
    assert reached > 0.97 * live.reach  # stretched out toward it
    live.follow_path()
    live.step()
    assert live.k == 1 and live.override is None


def test_a_dragged_obstacle_is_where_it_was_dropped_with_the_drag_velocity(fig6):
    live = Live(fig6)
    j = 0
    centre = live.obstacle_centres()[j].copy()
    live.grab_obstacle(j)
    live.step()
    live.step()  # held still while grabbed, though the file may move it
    np.testing.assert_allclose(live.obstacle_centres()[j], centre, atol=1e-12)
    moved = centre + np.array([-0.5, 0.25])
    live.drag_obstacle(j, moved)
    np.testing.assert_allclose(live.obstacle_velocities()[j], np.array([-0.5, 0.25]) / (2 * live.dt), rtol=1e-9)
    live.step()
    # The controller measured the arm against the obstacle where it was dropped.
    vertices = np.asarray(live.scene.obstacles.at(live.time)).copy()
    vertices[j] = np.asarray(live.scene.obstacles.vertices)[j] + (moved - live.centroids[j])
    expected = arms.clearance(live.scene.arm, live.arm.theta, jnp.asarray(vertices, jnp.float32), live.active)
    assert live.arm.clearance == pytest.approx(float(expected), abs=1e-5)
    live.release_obstacle(j)
    for _ in range(10):
        live.step()
    np.testing.assert_allclose(live.obstacle_centres()[j], moved + 10 * live.dt * live.velocity[j], atol=1e-9)
    np.testing.assert_allclose(live.obstacle_velocities()[j], live.velocity[j])
    live.reset()
    np.testing.assert_allclose(live.obstacle_centres()[j], live.centroids[j])
    assert live.k == 0 and not live.dragged


def test_the_ghost_collides_where_the_posture_method_passes(fig5):
    """README: on Fig. 5 the pseudoinverse's first contact is at step 154; the paper's method has none."""
    live = Live(fig5, ghost="pseudoinverse")
    ghost_contact = arm_contact = None
    for k in range(1, 171):
        live.step()
        if ghost_contact is None and live.ghost.clearance <= 0:
            ghost_contact = k
        if arm_contact is None and live.arm.clearance <= 0:
            arm_contact = k
    assert ghost_contact == 154 and arm_contact is None
    assert live.readout()["ghost_contact"] and not live.readout()["contact"]


def test_switching_methods_keeps_the_pose_and_takes_the_methods_values(fig5):
    live = Live(fig5)
    for _ in range(5):
        live.step()
    theta = np.asarray(live.arm.theta)
    live.set_method("maciejewski-klein")
    np.testing.assert_array_equal(np.asarray(live.arm.theta), theta)
    # Fig. 5's file sets d_s and Δω; the rest are the method's defaults.
    assert live.arm.values["safe_distance"] == 0.7 and live.arm.name == "maciejewski-klein"
    live.step()
    with pytest.raises(scenarios.ConfigError):
        live.set_method("no-such-method")
    with pytest.raises(scenarios.ConfigError, match="--ghost"):
        Live(fig5, ghost="no-such-method")


# ---------------------------------------------------------------------------------- replay


def _arrays(steps=10, d=2):
    t = np.arange(steps + 1, dtype=float)
    return {
        "joints": np.zeros((steps + 1, 4, d)) + t[:, None, None],
        "target": np.zeros((steps + 1, d)),
        "obstacles": np.zeros((steps + 1, 1, 4, d)),
        "active": np.ones(1, bool),
        "clearance": t,
        "tracking_error": 2 * t,
        "z_norm": 3 * t[:-1],
        "joint_speed": 4 * t[:-1],
    }


def test_replay_indexes_steps_and_times():
    r = Replay(_arrays(), {"dt": 0.05})
    assert r.num_states == 11 and r.dt == 0.05 and r.duration == pytest.approx(0.5)
    assert [r.index(s) for s in (-3, 0, 2.4, 2.6, 10, 99, float("inf"), float("-inf"))] == [0, 0, 2, 3, 10, 10, 10, 0]
    assert r.index_at(0.26) == 5 and r.time_of(7) == pytest.approx(0.35) and r.time_of(50) == pytest.approx(0.5)
    f = r.frame(4)
    assert (f.step, f.clearance, f.tracking_error, f.z_norm, f.joint_speed) == (4, 4.0, 8.0, 12.0, 16.0)
    assert f.joints[0, 0] == 4.0 and f.time == pytest.approx(0.2)
    last = r.frame(10)
    assert last.z_norm is None and last.joint_speed is None and last.clearance == 10.0
    assert r.advance(2.0, 0.1, speed=2.0) == (pytest.approx(6.0), False)
    assert r.advance(8.0, 1.0) == (10.0, True)
    assert Replay(_arrays()).dt == replay.DEFAULT_DT


def test_replay_loads_a_run_folder_and_refuses_what_is_not_one(tmp_path, fig6):
    result = episode.simulate(fig6.with_controller())
    folder = tmp_path / "run"
    folder.mkdir()
    np.savez_compressed(folder / "trajectory.npz", **result.arrays)
    (folder / "metrics.json").write_text('{"dt": 0.02, "scenario": "fig6_dynamic"}')
    for source in (folder, folder / "trajectory.npz"):
        r = viewer.load(source)
        assert isinstance(r, Replay) and r.num_states == fig6.steps + 1 and r.dt == 0.02
    np.testing.assert_array_equal(r.frame(3).joints, result.arrays["joints"][3])
    (tmp_path / "empty").mkdir()
    with pytest.raises(scenarios.ConfigError, match="no trajectory.npz"):
        viewer.load(tmp_path / "empty")
    (tmp_path / "bad.npz").write_text("not a zip")
    with pytest.raises(scenarios.ConfigError, match="cannot be read"):
        viewer.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "partial.npz", joints=result.arrays["joints"])
    with pytest.raises(scenarios.ConfigError, match="no target"):
        viewer.load(tmp_path / "partial.npz")
    assert viewer.load(None).name == "fig5_static"


# ---------------------------------------------------------------------------------- meshes


def test_capsules_point_each_link_along_itself():
    joints = np.array([[0.0, 0, 0], [1, 0, 0], [1, 2, 0], [1, 2, -3], [1, 2, -3]])
    positions, wxyz, scales = meshes.capsules(joints)
    np.testing.assert_array_equal(positions, joints[:-1])
    for q, link, s in zip(wxyz, np.diff(joints, axis=0), scales):
        w, x, y, z = q
        rotated_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])  # R @ ẑ
        length = np.linalg.norm(link)
        assert s[2] == pytest.approx(length)
        if length:
            np.testing.assert_allclose(rotated_z, link / length, atol=1e-6)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-6)


def test_obstacle_meshes_are_closed_prisms_and_hulls():
    square = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1], [0, 1]])  # padded: the last vertex repeats
    vertices, faces = meshes.prism(square, 0.2)
    assert vertices.shape == (8, 3) and faces.shape == (2 * 2 + 2 * 4, 3)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed: every edge between two triangles
    assert np.ptp(vertices[:, 2]) == pytest.approx(0.2)
    cube = np.array(list(np.ndindex(2, 2, 2)), float)
    vertices, faces = meshes.hull(cube)
    assert len(vertices) == 8 and len(faces) == 12
    np.testing.assert_array_equal(meshes.lift(np.ones((3, 2)))[:, 2], 0.0)


# ---------------------------------------------------------------------------------- the command


@pytest.mark.parametrize(
    "argv, message",
    [
        (("view", "no/such/scene.toml"), "cannot be read"),
        (("view", "--method", "no-such-method"), "--method: no method 'no-such-method'"),
        (("view", "--port", "70000"), "--port"),
    ],
)
def test_view_refuses_bad_input_in_one_line(argv, message):
    code, stdout, stderr = run_cli(*argv)
    assert code == 2 and message in stderr and len(stderr.strip().splitlines()) == 1, stderr


def test_view_refuses_a_folder_without_a_trajectory(tmp_path):
    code, _, stderr = run_cli("view", tmp_path)
    assert code == 2 and "no trajectory.npz" in stderr and len(stderr.strip().splitlines()) == 1


def test_the_package_imports_without_viser_and_view_says_how_to_install_it():
    script = (
        "import sys; sys.modules['viser'] = None\n"  # as if viser were not installed
        "import jaxposture, jaxposture.viewer, jaxposture.cli\n"
        "assert 'jaxposture.viewer.app' not in sys.modules\n"
        "sys.exit(jaxposture.cli.main(['view']))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "jaxposture[viewer]"' in lines[0]


def test_view_help_says_what_0000_means():
    with pytest.raises(SystemExit):
        run_cli("view", "--help")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), pytest.raises(SystemExit):
        cli.main(["view", "--help"])
    text = " ".join(stdout.getvalue().split())
    assert "default 127.0.0.1" in text and "--host 0.0.0.0 is your choice" in text
