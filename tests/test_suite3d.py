"""The 3-D scene families: valid by an exact distance, reproducible, batchable, and `compare` on them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxposture import cli, compare, config
from jaxposture.rollout import rollout
from jaxposture.scenarios import families as suite
from jaxposture.scenarios import spatial as config3d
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
    again = suite.make_scene("clutter3d", 7, num_links=LINKS, steps=STEPS)
    first = families["clutter3d"][0]
    np.testing.assert_array_equal(again.initial_angles, first.initial_angles)
    assert all(np.array_equal(a.vertices, b.vertices) for a, b in zip(again.obstacles, first.obstacles))
    assert not np.array_equal(families["clutter3d"][1].initial_angles, first.initial_angles)
    path = tmp_path / "scene.toml"
    path.write_text(config.to_toml(first))
    loaded = config.load(path)
    np.testing.assert_allclose(loaded.initial_angles, first.initial_angles, atol=1e-9)
    np.testing.assert_allclose(loaded.targets(), first.targets(), atol=1e-8)
    assert len(loaded.obstacles) == len(first.obstacles)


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
