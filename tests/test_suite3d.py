"""The 3-D scene families: valid by an exact distance, reproducible, batchable, and `compare` on them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxposture import cli, compare, config
from jaxposture.rollout import rollout
from jaxposture.scenarios import families as suite
from jaxposture.scenarios import spatial as config3d
from jaxposture.scenarios.families import spatial as spatial_families
from jaxposture.spatial.geometry import pad_polyhedra, translate_polyhedron
from jaxposture.spatial.geometry import signed_distance as signed_distance3d

LINKS, STEPS, SCENES = 6, 40, 3
SIZES = (10, 24, 16, 24)  # vertices, edges, faces, directions: the most a hull of 10 points can have
_run = jax.jit(rollout, static_argnames=("method",))
_gaps = jax.jit(jax.vmap(jax.vmap(signed_distance3d, in_axes=(0, 0, None)), in_axes=(None, None, 0)))


@pytest.fixture(scope="module")
def families():
    return {f: suite.make_family(f, SCENES, seed=7, num_links=LINKS, steps=STEPS) for f in suite.SPATIAL_FAMILIES}


def test_scenes_are_valid_by_the_exact_distance(families):
    """Initial pose clear (base links by 1, the others by 0.35), the path clear by 0.6, the
    moving obstacles off the path and the base links all episode: checked on the hulls exactly."""
    for family, scenarios in families.items():
        for s in scenarios:
            assert s.dimension == 3 and len(s.obstacles) >= 4, s.name
            joints = config3d.joint_positions(s.lengths, s.base, s.initial_angles)
            for o in s.obstacles:
                hull = pad_polyhedra([o.hull], *SIZES)  # one shape for all: one compiled program
                for t in np.linspace(0, s.steps * s.dt, 9 if np.any(o.velocity) else 1):
                    moved = translate_polyhedron(hull, t * o.velocity[None, :])
                    arm = np.asarray(_gaps(jnp.asarray(joints[:-1]), jnp.asarray(joints[1:]), moved))[0]
                    path = np.asarray(_gaps(jnp.asarray(s.waypoints[:-1]), jnp.asarray(s.waypoints[1:]), moved))[0]
                    assert np.all(path >= 0.6), (s.name, t, path.min())
                    assert np.all(arm[:2] >= 1.0 if t == 0 else arm[:2] > 0), (s.name, t, arm[:2])
                    if t == 0:
                        assert np.all(arm[2:] >= 0.35), (s.name, arm)
        moving = sum(np.any(o.velocity) for s in scenarios for o in s.obstacles)
        assert (moving > 0) == (family == "crossing3d"), family


def test_scenes_are_reproducible_and_round_trip_through_toml(families, tmp_path):
    for family in ("clutter3d", "crossing3d"):  # made in one batch, again one by one (crossing3d: moving)
        for i, made in enumerate(families[family]):
            again = suite.make_scene(family, 7 + i, num_links=LINKS, steps=STEPS)
            assert again.name == made.name
            np.testing.assert_array_equal(again.initial_angles, made.initial_angles)
            np.testing.assert_array_equal(again.waypoints, made.waypoints)
            assert len(again.obstacles) == len(made.obstacles)
            for a, b in zip(again.obstacles, made.obstacles):
                np.testing.assert_array_equal(a.vertices, b.vertices)
                np.testing.assert_array_equal(a.velocity, b.velocity)
    first = families["clutter3d"][0]
    assert not np.array_equal(families["clutter3d"][1].initial_angles, first.initial_angles)
    path = tmp_path / "scene.toml"
    path.write_text(config.to_toml(first))
    loaded = config.load(path)
    np.testing.assert_allclose(loaded.initial_angles, first.initial_angles, atol=1e-9)
    np.testing.assert_allclose(loaded.targets(), first.targets(), atol=1e-8)
    assert len(loaded.obstacles) == len(first.obstacles)


def _one_arm_tracker(lengths, angles, targets, every=20, max_step=np.radians(2.0)):
    """The families' tracker as it was before it was batched (0.2.x), for one arm: a loop over
    steps and links."""
    theta = angles.copy()
    poses = []
    for k in range(len(targets) - 1):
        frame, axes, points = np.eye(3), [], [np.zeros(3)]
        for length, (a1, a2) in zip(lengths, theta):
            c, s = np.cos(a1), np.sin(a1)
            axes += [frame[:, 2], -s * frame[:, 0] + c * frame[:, 1]]
            frame = frame @ spatial_families._rotation(a1, a2)
            points.append(points[-1] + length * frame[:, 2])
        joints = np.stack(points)
        if k % every == 0:
            poses.append(joints)
        lever = np.repeat(joints[-1] - joints[:-1], 2, axis=0)
        J = np.ascontiguousarray(np.cross(np.stack(axes), lever).T)
        motion = targets[k + 1] - joints[-1]
        step = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(3), motion)
        step *= min(1.0, max_step / max(np.max(np.abs(step)), 1e-300))
        theta = theta + step.reshape(theta.shape)
    return np.stack(poses)


def test_the_batched_tracker_is_the_loop_per_arm():
    """The tracker that places the obstacles in the way, run for 3 arms at once (make_family)
    against the loop per arm it replaced: the same poses, to the bit (so the same scenes)."""
    rng = np.random.default_rng(3)
    arms = [spatial_families._arm(rng, LINKS, 20.0) for _ in range(3)]
    targets = [
        spatial_families.polyline_targets(
            spatial_families._path(rng, spatial_families._chain(*a), 20.0, "clutter3d"), 90
        )
        for a in arms
    ]
    batched = spatial_families._tracker_poses(
        np.stack([a[0] for a in arms]), np.stack([a[1] for a in arms]), np.stack(targets)
    )
    assert batched.shape == (3, 5, LINKS + 1, 3)
    for (lengths, angles), path, poses in zip(arms, targets, batched):
        np.testing.assert_array_equal(poses, _one_arm_tracker(lengths, angles, path))


def test_compare_on_a_3d_family_is_what_single_rollouts_give():
    # The paper's method (the plain pseudoinverse runs through the same code in the CLI test
    # below; the baselines' 3-D steps: tests/test_baselines3d.py).
    methods = ("posture",)
    rows, success = compare.compare(("crossing3d",), 2, LINKS, STEPS, methods, seed=11)
    scenarios = suite.make_family("crossing3d", 2, seed=11, num_links=LINKS, steps=STEPS)
    stacked = suite.stack_scenes(scenarios)
    assert stacked.theta0.shape == (2, LINKS, 2)
    for row in rows:
        mins, ok = [], []
        for s in scenarios:
            scenario = s.with_controller(method=row["method"])
            summary, _ = _run(config.build_scene(scenario), config.build_params(scenario), method=row["method"])
            mins.append(float(summary.min_clearance))
            ok.append(int(summary.first_contact_step) < 0 and float(summary.max_tracking_error) <= 1e-3 * s.reach)
        assert row["mean_min_clearance"] == pytest.approx(np.mean(mins), abs=1e-4), row["method"]
        assert row["success"] == np.mean(ok) and list(success["crossing3d"][row["method"]]) == ok


def test_cli_compare_takes_3d_families(tmp_path, capsys):
    code = cli.main(
        [
            "compare",
            "--family",
            "corridor3d",
            "--scenes",
            "1",
            "--links",
            "4",
            "--steps",
            "10",
            "--method",
            "pseudoinverse",
            "--out",
            str(tmp_path / "c"),
            "--no-figures",
        ]
    )
    assert code == 0
    table = (tmp_path / "c" / "compare.md").read_text()
    assert "| corridor3d | pseudoinverse |" in table
    assert cli.main(["compare", "--family", "clutter4d", "--out", str(tmp_path / "d")]) == 2
    assert "clutter3d" in capsys.readouterr().err and not (tmp_path / "d").exists()
