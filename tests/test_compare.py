"""`jaxposture compare`: every method on held-out suite scenes; the table's numbers are the rollouts'."""

import json

import jax
import numpy as np
import pytest

from jaxposture import cli, compare, config
from jaxposture.rollout import rollout
from jaxposture.scenarios import families as suite
from jaxposture.scenarios.spatial import joint_positions

_run = jax.jit(rollout, static_argnames=("method",))

SCENES, STEPS, LINKS = 3, 30, 6
METHODS = ("posture", "pseudoinverse")


@pytest.fixture(scope="module")
def measured():
    return compare.compare(("clutter",), SCENES, LINKS, STEPS, METHODS)


def test_one_row_per_method_with_every_column(measured):
    rows, success = measured
    assert [r["method"] for r in rows] == list(METHODS)
    for r in rows:
        assert {
            "success",
            "collision_free",
            "mean_min_clearance",
            "rms_tracking_error",
            "median_max_tracking_error",
            "mean_joint_speed",
            "compile_s",
            "us_per_arm_step",
        } <= set(r)
        assert 0 <= r["success"] <= r["collision_free"] <= 1
        assert r["us_per_arm_step"] > 0 and r["mean_joint_speed"] >= 0
    assert set(success["clutter"]) == set(METHODS) and success["clutter"]["posture"].shape == (SCENES,)


def test_rows_are_what_single_rollouts_give(measured):
    """Every column recomputed from one un-batched rollout per scene (float64 here, so to ~1e-5)."""
    rows, success = measured
    scenarios = suite.make_family("clutter", SCENES, seed=compare.SEED, num_links=LINKS, steps=STEPS)
    for row in rows:
        mins, errors, speeds, ok = [], [], [], []
        for s in scenarios:
            s = s.with_controller(method=row["method"])
            summary, trajectory = _run(config.build_scene(s), config.build_params(s), method=row["method"])
            mins.append(float(summary.min_clearance))
            errors.append(np.asarray(trajectory.tracking_error))
            speeds.append(np.asarray(trajectory.joint_speed))
            ok.append(int(summary.first_contact_step) < 0 and float(summary.max_tracking_error) <= 1e-3 * s.reach)
        assert row["mean_min_clearance"] == pytest.approx(np.mean(mins), rel=1e-4, abs=1e-5)
        assert row["rms_tracking_error"] == pytest.approx(
            np.sqrt(np.mean(np.concatenate(errors) ** 2)), rel=1e-3, abs=1e-7
        )
        assert row["mean_joint_speed"] == pytest.approx(np.mean(np.concatenate(speeds)), rel=1e-4, abs=1e-6)
        assert list(success["clutter"][row["method"]]) == ok


def test_defeats_finds_a_scene_the_other_method_wins():
    success = {
        "clutter": {
            "posture": np.array([True, False, False]),
            "a": np.array([False, False, True]),
            "b": np.array([True, True, False]),
        },
        "corridor": {"posture": np.array([True, True]), "a": np.array([False, True])},
    }
    found = compare.defeats(success)
    assert found["clutter"] == (1, "b")  # b has the higher success rate, and wins scene 1
    assert found["corridor"] is None


def test_keep_gets_each_scenes_episode_as_single_rollouts_give_it():
    kept = {}
    compare.compare(
        ("clutter",), SCENES, LINKS, STEPS, ("posture",), keep=lambda *run: kept.setdefault(run[:2], run[2:])
    )
    ((ok, summary, trajectory),) = kept.values()
    assert list(kept) == [("clutter", "posture")] and ok.shape == (SCENES,)
    for i, s in enumerate(suite.make_family("clutter", SCENES, seed=compare.SEED, num_links=LINKS, steps=STEPS)):
        scenario = s.with_controller(method="posture")
        one, single = _run(config.build_scene(scenario), config.build_params(scenario), method="posture")
        np.testing.assert_allclose(trajectory.joints[i], single.joints, rtol=0, atol=1e-6)
        assert int(summary.first_contact_step[i]) == int(one.first_contact_step)


@pytest.mark.parametrize("draw", [True, False])
def test_the_cli_keeps_only_the_lost_scenes_episodes(draw):
    from jaxposture.cli.compare import _Losses

    runs = lambda k: (np.full((3, 4, 2), k), np.array([-1, 5, -1]) + k, np.array([0.1, 0.2, 0.3]) * k)  # noqa: E731
    keep, summary = _Losses(draw), lambda r: type("S", (), {"first_contact_step": r[1], "max_tracking_error": r[2]})()
    trajectory = lambda r: type("T", (), {"joints": r[0]})()  # noqa: E731
    for family, method, ok, k in (
        ("clutter", "posture", [True, False, False], 1),
        ("clutter", "pseudoinverse", [False, True, True], 2),
        ("clutter", "posture+damper", [True, True, True], 3),  # behind the filter: not a method of its own
        ("corridor", "posture", [True, True, True], 4),
        ("corridor", "pseudoinverse", [False, True, True], 5),
    ):
        keep(family, method, np.array(ok), summary(runs(k)), trajectory(runs(k)))
    assert set(keep.runs) == ({"corridor"} if draw else set())  # clutter reduced to its lost scene when corridor began
    keep.finish()
    assert keep.lost == {"clutter": (1, "pseudoinverse"), "corridor": None}  # as compare.defeats
    if not draw:
        assert keep.kept == {}
        return
    assert keep.runs == {} and set(keep.kept) == {"clutter"}  # posture loses no corridor scene
    assert set(keep.kept["clutter"]) == {"posture", "pseudoinverse"}
    for method, k in (("posture", 1), ("pseudoinverse", 2)):  # scene 1, the first posture loses
        joints, first, error = keep.kept["clutter"][method]
        np.testing.assert_array_equal(joints, np.full((4, 2), k))
        assert first == 5 + k and error == pytest.approx(0.2 * k)


def test_the_lost_scenes_figures_are_drawn_from_the_kept_episodes(tmp_path):
    from jaxposture.cli.compare import _defeat_figures

    scenario = suite.make_scene("crossing3d", compare.SEED + 2, num_links=LINKS, steps=STEPS)  # moving polyhedra
    start = joint_positions(scenario.lengths, scenario.base, scenario.initial_angles)
    joints = np.broadcast_to(start, (STEPS + 1, LINKS + 1, 3))
    kept = {"crossing3d": {"posture": (joints, np.int32(12), np.float32(3e-3)), "pseudoinverse": (joints, -1, 1e-5)}}
    _defeat_figures(tmp_path, {"crossing3d": (2, "pseudoinverse"), "clutter3d": None}, kept, compare.SEED, LINKS, STEPS)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "defeat_crossing3d_posture.png",
        "defeat_crossing3d_pseudoinverse.png",
    ]


def test_markdown_has_a_line_per_row(measured):
    rows, _ = measured
    table = compare.markdown(rows).strip().splitlines()
    assert len(table) == 2 + len(rows) and table[2].startswith("| clutter | posture |")


def test_cli_writes_table_json_and_figure(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = cli.main(
        [
            "compare",
            "--family",
            "clutter",
            "--scenes",
            str(SCENES),
            "--links",
            str(LINKS),
            "--steps",
            str(STEPS),
            "--method",
            "posture",
            "--method",
            "pseudoinverse",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    names = {p.name for p in out.iterdir()}
    assert {"compare.md", "compare.json", "compare.png"} <= names
    data = json.loads((out / "compare.json").read_text())
    assert [r["method"] for r in data["rows"]] == list(METHODS)
    assert "| clutter | posture |" in capsys.readouterr().out
    lost = data["posture_defeated"]["clutter"]  # [scene, winner], or None where posture lost none
    drawn = {f"defeat_clutter_{m}.png" for m in ("posture", lost[1])} if lost else set()
    assert names - {"compare.md", "compare.json", "compare.png"} == drawn


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["--family", "forest"], "--family"),
        (["--method", "magic"], "--method"),
        (["--scenes", "0"], "--scenes"),
    ],
)
def test_cli_refuses_bad_arguments(tmp_path, capsys, argv, fragment):
    out = tmp_path / "never"
    assert cli.main(["compare", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1
    assert not out.exists()
