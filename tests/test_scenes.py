"""The paper's two experiments, as built-in scenes: the method avoids, the plain pseudoinverse hits."""

import filecmp
from pathlib import Path

import pytest

import jaxposture as jp
from jaxposture import config, episode

ROOT = Path(__file__).resolve().parents[1]
BUILTIN = Path(jp.__file__).parent / "scenes"


@pytest.mark.parametrize("name", ["fig5_static", "fig6_dynamic", "spatial_static", "spatial_dynamic"])
def test_configs_folder_holds_the_builtin_scenes(name):
    assert filecmp.cmp(ROOT / "configs" / f"{name}.toml", BUILTIN / f"{name}.toml", shallow=False)


@pytest.mark.parametrize("name", ["fig5_static", "fig6_dynamic"])
def test_posture_is_collision_free_and_pseudoinverse_collides(name):
    scenario = config.load(BUILTIN / f"{name}.toml")
    scene, params = config.build_scene(scenario), config.build_params(scenario)
    assert scenario.controller["method"] == "posture"
    # The command line's own jitted rollout, called as `jaxposture run` calls it: test_cli.py's
    # runs of the same file reuse these two programs.
    summary, _ = episode.jitted_rollout(scene, params, method=jp.METHODS["posture"])
    assert int(summary.first_contact_step) == -1
    assert float(summary.min_clearance) > 0
    assert float(summary.max_tracking_error) <= 1e-3 * scenario.reach
    plain, _ = episode.jitted_rollout(scene, params, method=jp.METHODS["pseudoinverse"])
    assert int(plain.first_contact_step) >= 0
    assert float(plain.min_clearance) < 0


def test_fig5_shape_is_the_papers():
    s = config.load(BUILTIN / "fig5_static.toml")
    assert s.lengths.tolist() == [3, 2.8, 2.4, 1.8, 1.8, 1.8, 1.6, 1.6, 1.4, 1.2, 1]
    assert len(s.obstacles) == 8 and len(s.waypoints) == 5  # four line segments
    assert s.controller["safe_distance"] == 0.7 and s.controller["rotation_step_deg"] == 10


def test_fig6_shape_is_the_papers():
    s = config.load(BUILTIN / "fig6_dynamic.toml")
    assert s.lengths.tolist() == [2, 1.8, 1.6, 1.4, 1.2, 1, 0.9, 0.8, 0.7]
    moving = [p for p in s.obstacles if (p.velocity != 0).any()]
    assert len(s.obstacles) == 2 and len(moving) == 1 and moving[0].velocity[0] < 0  # right to left
    assert s.controller["safe_distance"] == 0.3 and s.controller["rotation_step_deg"] == 10
