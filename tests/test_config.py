"""Scenario loading: built-in scenes, defaults, targets, padding, and one test per refusal.

Refusals are built by mutating the parsed Fig. 6 scene (a known-good dict) so that exactly one
thing is wrong; each must raise ConfigError with a one-line message that names the key.
"""

import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely
import tomllib

import jaxposture as jp
from jaxposture import config
from jaxposture.scenarios.schema import controller_defaults

SCENES = Path(jp.__file__).parent / "scenes"
FIG5 = SCENES / "fig5_static.toml"
FIG6 = SCENES / "fig6_dynamic.toml"


def good(path=FIG6) -> dict:
    """A fresh copy of a built-in scene as the dict TOML loads into."""
    return tomllib.loads(path.read_text())


def refusal(data, name="") -> str:
    """The message of the ConfigError that parse(data) must raise, checked to be one line."""
    with pytest.raises(config.ConfigError) as info:
        config.parse(data, name=name)
    return one_line(info.value)


def one_line(error) -> str:
    message = str(error)
    assert message.strip(), "empty message"
    assert len(message.splitlines()) == 1, f"not one line: {message!r}"
    return message


def tip(scenario) -> np.ndarray:
    """Initial end-effector, by jaxposture's kinematics (not config's own formula)."""
    arm = jp.PlanarArm(jnp.asarray(scenario.lengths), jnp.asarray(scenario.base))
    return np.asarray(jp.end_effector(arm, jnp.asarray(scenario.initial_angles)))


# --- the built-in scenes -------------------------------------------------------------------------


@pytest.mark.parametrize("path, links", [(FIG5, 11), (FIG6, 9)], ids=["fig5", "fig6"])
def test_builtin_scene_loads(path, links):
    scenario = config.load(path)
    data = good(path)
    polygons = len(data["obstacles"])
    moving = sum(any(o.get("velocity", [0, 0])) for o in data["obstacles"])
    assert polygons >= 2 and (path == FIG5) == (moving == 0)  # Fig. 5 is static, Fig. 6 has a mover
    assert scenario.name == data["name"]
    assert scenario.lengths.shape == (links,) and scenario.initial_angles.shape == (links,)
    np.testing.assert_array_equal(scenario.lengths, data["arm"]["lengths"])
    assert len(scenario.obstacles) == polygons
    assert sum(bool(np.any(p.velocity)) for p in scenario.obstacles) == moving
    assert scenario.steps == data["path"]["steps"] == 800
    assert math.isclose(scenario.reach, sum(data["arm"]["lengths"]), rel_tol=1e-12)
    # The loader's own start check, repeated with the package's kinematics: within 1e-3 of the length.
    assert np.linalg.norm(tip(scenario) - scenario.waypoints[0]) <= 1e-3 * scenario.reach


def test_name_defaults_to_file_stem(tmp_path):
    data = FIG6.read_text().replace('name = "fig6_dynamic"', "")
    path = tmp_path / "my_scene.toml"
    path.write_text(data)
    assert config.load(path).name == "my_scene"


def test_degrees_become_radians():
    data = good()
    scenario = config.parse(data)
    np.testing.assert_allclose(
        scenario.initial_angles, np.asarray(data["arm"]["initial_angles_deg"]) * np.pi / 180, rtol=1e-15
    )
    params = config.build_params(scenario, dtype=jnp.float64)
    assert float(params.rotation_step) == pytest.approx(math.pi / 18, rel=1e-15)  # 10°
    assert float(params.max_joint_step) == pytest.approx(
        math.radians(scenario.controller["max_joint_step_deg"]), rel=1e-15
    )
    # the Scenario keeps the file's units
    assert scenario.controller["rotation_step_deg"] == 10.0


# --- [controller] defaults and overrides --------------------------------------------------------


def test_missing_controller_keys_take_the_defaults():
    data = good()  # fig6 sets only safe_distance and rotation_step_deg
    resolved = config.parse(data).controller
    defaults = controller_defaults("posture")  # the shared defaults, posture's own and its settings
    assert set(resolved) == set(config.SCHEMA["controller"]) | set(jp.METHODS["posture"].setting_names())
    assert resolved["safe_distance"] == 0.3 and resolved["rotation_step_deg"] == 10.0
    for key, default in defaults.items():
        if key not in data["controller"]:
            assert resolved[key] == default, key
    assert defaults["null_space_gain"] == 1.25 and defaults["follow"] == 0.5  # posture's own
    # The defaults are the package's, converted to file units.
    assert config.SCHEMA["controller"]["max_joint_step_deg"] == pytest.approx(
        math.degrees(jp.DEFAULTS["max_joint_step"])
    )


def test_no_controller_table_means_all_defaults():
    data = good()
    del data["controller"]
    assert config.parse(data).controller == controller_defaults("posture")


def test_with_controller_overrides_and_validates():
    scenario = config.load(FIG6)
    changed = scenario.with_controller(method="pseudoinverse", safe_distance=0.55, rotation_step_deg=None)
    assert changed.controller["method"] == "pseudoinverse"
    assert changed.controller["safe_distance"] == 0.55
    assert changed.controller["rotation_step_deg"] == 10.0  # None: left as it was
    assert scenario.controller["safe_distance"] == 0.3 and scenario.controller["method"] == "posture"  # copy
    assert float(config.build_params(changed, jnp.float64).safe_distance) == 0.55
    with pytest.raises(config.ConfigError, match=r"controller\.safe_distance"):
        scenario.with_controller(safe_distance=-1.0)
    with pytest.raises(config.ConfigError, match=r"controller\.safe_distance.*finite"):
        scenario.with_controller(safe_distance=float("nan"))
    with pytest.raises(config.ConfigError, match=r"controller\.method.*posture.*pseudoinverse"):
        scenario.with_controller(method="rrt")
    with pytest.raises(config.ConfigError, match=r"controller\.saf_distance.*safe_distance"):
        scenario.with_controller(saf_distance=0.4)


# --- targets along the path ----------------------------------------------------------------------


def _point_at_arc_length(waypoints, s):
    """Oracle: walk the polyline segment by segment to arc length s."""
    for i in range(len(waypoints) - 1):
        a, b = waypoints[i], waypoints[i + 1]
        length = math.dist(a, b)
        if s <= length or i == len(waypoints) - 2:
            t = 0.0 if length == 0 else min(s / length, 1.0)
            return a + t * (b - a)
        s -= length
    return waypoints[-1]


@pytest.mark.parametrize("steps", [1, 7, 60])
@pytest.mark.parametrize("seed", [0, 1])
def test_polyline_targets_are_equally_spaced_along_the_path(seed, steps):
    rng = np.random.default_rng(seed)
    waypoints = rng.uniform(-5, 5, size=(5, 2))
    targets = config.polyline_targets(waypoints, steps)
    assert targets.shape == (steps + 1, 2)
    np.testing.assert_array_equal(targets[0], waypoints[0])
    np.testing.assert_allclose(targets[-1], waypoints[-1], atol=1e-12)
    total = np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))
    for k in range(steps + 1):
        np.testing.assert_allclose(targets[k], _point_at_arc_length(waypoints, k * total / steps), atol=1e-9)


def test_polyline_targets_on_a_straight_line_have_equal_steps():
    targets = config.polyline_targets(np.array([[0.0, 0.0], [3.0, 4.0]]), 10)
    np.testing.assert_allclose(np.linalg.norm(np.diff(targets, axis=0), axis=1), 0.5, atol=1e-12)


def test_polyline_targets_degenerate_paths():
    # A repeated waypoint adds no length; a single point is held for every step.
    targets = config.polyline_targets(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), 4)
    np.testing.assert_allclose(targets, [[0, 0], [0.5, 0], [1, 0], [1, 0.5], [1, 1]], atol=1e-12)
    np.testing.assert_array_equal(config.polyline_targets(np.array([[2.0, 3.0]]), 3), [[2.0, 3.0]] * 4)


def test_scenario_targets_follow_the_path():
    scenario = config.load(FIG6)
    np.testing.assert_array_equal(scenario.targets(), config.polyline_targets(scenario.waypoints, 800))


# --- build_scene / build_params ------------------------------------------------------------------


def test_build_scene_shapes_and_values():
    data = good()
    scenario = config.parse(data)
    scene = config.build_scene(scenario, dtype=jnp.float64)
    assert scene.arm.lengths.shape == (9,) and scene.arm.base.shape == (2,) and scene.arm.radius.shape == ()
    assert scene.obstacles.vertices.shape == (2, 4, 2)
    assert scene.obstacles.velocity.shape == (2, 2)
    assert scene.obstacles.active.dtype == bool and scene.obstacles.active.tolist() == [True, True]
    assert scene.targets.shape == (801, 2) and scene.theta0.shape == (9,) and scene.dt.shape == ()
    assert scene.num_steps == 800
    np.testing.assert_array_equal(scene.obstacles.vertices, [o["vertices"] for o in data["obstacles"]])
    np.testing.assert_array_equal(scene.obstacles.velocity, [o.get("velocity", [0.0, 0.0]) for o in data["obstacles"]])
    np.testing.assert_allclose(scene.theta0, np.radians(data["arm"]["initial_angles_deg"]), rtol=1e-15)
    np.testing.assert_allclose(scene.targets, scenario.targets(), rtol=1e-15)
    assert scene.arm.lengths.dtype == jnp.float64 and scene.targets.dtype == jnp.float64
    # the fast path is float32
    assert config.build_scene(scenario).arm.lengths.dtype == jnp.float32
    assert config.build_params(scenario).safe_distance.dtype == jnp.float32


def test_build_params_values():
    data = good()
    data["controller"].update(
        null_space_gain=0.5, tracking_gain=0.8, damping=0.01, singular_threshold=0.2, max_joint_step_deg=3.0
    )
    params = config.build_params(config.parse(data), dtype=jnp.float64)
    expected = dict(
        safe_distance=0.3,
        rotation_step=math.radians(10.0),
        null_space_gain=0.5,
        tracking_gain=0.8,
        damping=0.01,
        singular_threshold=0.2,
        max_joint_step=math.radians(3.0),
    )
    for key, value in expected.items():
        assert getattr(params, key).shape == ()
        assert float(getattr(params, key)) == pytest.approx(value, rel=1e-15), key


def test_polygons_of_different_sizes_are_padded_with_their_last_vertex():
    data = good()
    triangle = [[12.0, 0.7], [13.6, 0.7], [13.0, 2.2]]
    pentagon = [[5.0, 4.0], [7.0, 3.9], [8.0, 4.8], [6.5, 5.6], [4.8, 5.0]]
    data["obstacles"] = [{"vertices": triangle}, {"vertices": pentagon, "velocity": [0.5, 0.0]}]
    scene = config.build_scene(config.parse(data), dtype=jnp.float64)
    vertices = np.asarray(scene.obstacles.vertices)
    assert vertices.shape == (2, 5, 2)
    np.testing.assert_array_equal(vertices[0], triangle + [triangle[-1]] * 2)
    np.testing.assert_array_equal(vertices[1], pentagon)
    np.testing.assert_array_equal(scene.obstacles.velocity, [[0.0, 0.0], [0.5, 0.0]])
    assert scene.obstacles.active.tolist() == [True, True]
    # Padding does not change the distance to the triangle (shapely oracle, float64).
    d = jax.jit(jp.segment_polygon_distance)(
        jnp.array([10.0, -1.0]), jnp.array([11.0, 3.0]), scene.obstacles.vertices[0]
    )[0]
    oracle = shapely.LineString([[10.0, -1.0], [11.0, 3.0]]).distance(shapely.Polygon(triangle))
    assert float(d) == pytest.approx(oracle, abs=1e-12)


def test_padding_to_requested_sizes_adds_inactive_slots():
    data = good()
    scene = config.build_scene(config.parse(data), dtype=jnp.float64, num_vertices=6, num_polygons=4)
    assert scene.obstacles.vertices.shape == (4, 6, 2)
    assert scene.obstacles.active.tolist() == [True, True, False, False]
    last = data["obstacles"][1]["vertices"][-1]
    np.testing.assert_array_equal(scene.obstacles.vertices[1, 4:], [last] * 2)
    np.testing.assert_array_equal(scene.obstacles.vertices[2:], 0.0)
    np.testing.assert_array_equal(scene.obstacles.velocity[2:], 0.0)


def test_a_scene_without_obstacles_gets_one_inactive_slot():
    data = good()
    del data["obstacles"]
    scenario = config.parse(data)
    assert scenario.obstacles == ()
    scene = config.build_scene(scenario, dtype=jnp.float64)
    assert scene.obstacles.vertices.shape == (1, 3, 2)
    assert scene.obstacles.velocity.shape == (1, 2)
    assert scene.obstacles.active.tolist() == [False]


# --- valid inputs the checks must not refuse -----------------------------------------------------


def test_clockwise_polygon_is_accepted_and_measures_the_same():
    data = good()
    counter = config.parse(data)
    data["obstacles"][0]["vertices"].reverse()  # fig6's first polygon is counter-clockwise
    clockwise = config.parse(data)
    assert shapely.Polygon(clockwise.obstacles[0].vertices).exterior.is_ccw is False
    assert shapely.Polygon(counter.obstacles[0].vertices).exterior.is_ccw is True
    values = []
    for scenario in (counter, clockwise):
        scene = config.build_scene(scenario, dtype=jnp.float64)
        values.append(
            float(jax.jit(jp.clearance)(scene.arm, scene.theta0, scene.obstacles.vertices, scene.obstacles.active))
        )
    assert values[0] == pytest.approx(values[1], abs=1e-12)


def test_repeated_closing_vertex_and_straight_vertex_are_accepted():
    data = good()
    square = [[12.0, 0.7], [13.6, 0.7], [13.6, 2.2], [12.0, 2.2]]
    data["obstacles"][1]["vertices"] = square + [square[0]]  # closed ring, as shapely writes it
    assert len(config.parse(data).obstacles[1].vertices) == 4
    data["obstacles"][1]["vertices"] = [[12.0, 0.7], [12.8, 0.7], [13.6, 0.7], [13.6, 2.2], [12.0, 2.2]]
    assert len(config.parse(data).obstacles[1].vertices) == 5


def test_first_waypoint_within_tolerance_is_accepted():
    data = good()
    reach = sum(data["arm"]["lengths"])
    start = tip(config.parse(data))
    data["path"]["waypoints"][0] = (start + [0.9e-3 * reach, 0.0]).tolist()
    config.parse(data)
    data["path"]["waypoints"][0] = (start + [1.1e-3 * reach, 0.0]).tolist()
    assert refusal(data).startswith("path.waypoints[0]")


# --- refusals ------------------------------------------------------------------------------------


def _set(*path_and_value):
    """A mutation that sets data[path...] = value."""
    *path, value = path_and_value

    def mutate(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return mutate


def _delete(*path):
    def mutate(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return mutate


def _add_obstacle(entry):
    return lambda data: data["obstacles"].append(entry)


NAN, INF = float("nan"), float("inf")

REFUSALS = [
    # unknown keys, with the nearest valid key suggested
    pytest.param(
        _set("controller", "safe_distanse", 0.3),
        "controller.safe_distanse",
        "did you mean 'safe_distance'",
        id="unknown-controller-key",
    ),
    pytest.param(_set("arm", "lenghts", [1.0]), "arm.lenghts", "'lengths'", id="unknown-arm-key"),
    pytest.param(
        _set("obstacles", 1, "velocty", [0.0, 0.0]), "obstacles[1].velocty", "'velocity'", id="unknown-obstacle-key"
    ),
    pytest.param(_set("simulaton", {"dt": 0.01}), "simulaton", "'simulation'", id="unknown-table"),
    pytest.param(_set("path", "xyzzy", 1), "path.xyzzy", "steps", id="unknown-key-lists-valid"),
    # wrong types
    pytest.param(
        _set("controller", "safe_distance", "0.3"), "controller.safe_distance", "number", id="string-for-number"
    ),
    pytest.param(_set("controller", "damping", True), "controller.damping", "number", id="bool-for-number"),
    pytest.param(_set("arm", "lengths", 11.4), "arm.lengths", "list", id="number-for-list"),
    pytest.param(_set("arm", "base", [0.0, "0"]), "arm.base[1]", "number", id="string-in-list"),
    pytest.param(_set("path", "steps", 60.5), "path.steps", "whole number", id="float-steps"),
    pytest.param(_set("controller", "method", 1), "controller.method", "posture", id="number-for-method"),
    pytest.param(_set("simulation", [0.01]), "simulation", "table", id="list-for-table"),
    pytest.param(
        _set("obstacles", {"vertices": [[0, 0], [1, 0], [0, 1]]}), "obstacles", "[[obstacles]]", id="table-for-array"
    ),
    pytest.param(_set("obstacles", 0, [[0, 0], [1, 0], [0, 1]]), "obstacles[0]", "table", id="list-for-obstacle"),
    pytest.param(_set("name", 6), "name", "string", id="number-for-name"),
    pytest.param(_set("description", ["x"]), "description", "string", id="list-for-description"),
    # missing required values
    pytest.param(_delete("arm"), "arm", "missing", id="missing-arm"),
    pytest.param(_delete("path", "waypoints"), "path.waypoints", "missing", id="missing-waypoints"),
    pytest.param(_delete("arm", "initial_angles_deg"), "arm.initial_angles_deg", "missing", id="missing-angles"),
    pytest.param(_delete("obstacles", 0, "vertices"), "obstacles[0].vertices", "missing", id="missing-vertices"),
    # non-finite numbers
    pytest.param(_set("controller", "tracking_gain", NAN), "controller.tracking_gain", "finite", id="nan-gain"),
    pytest.param(_set("arm", "base", [INF, 0.0]), "arm.base[0]", "finite", id="inf-base"),
    pytest.param(
        _set("obstacles", 1, "vertices", 2, [13.6, NAN]), "obstacles[1].vertices[2][1]", "finite", id="nan-vertex"
    ),
    pytest.param(_set("simulation", "dt", -INF), "simulation.dt", "finite", id="inf-dt"),
    pytest.param(
        _set("controller", "safe_distance", 10**400), "controller.safe_distance", "finite", id="integer-too-large"
    ),
    pytest.param(_set("arm", "lengths", [1e308] * 9), "arm.lengths", "too large", id="length-overflows"),
    # impossible values
    pytest.param(_set("controller", "tracking_gain", 2.5), "controller.tracking_gain", "(0, 2]", id="unstable-gain"),
    pytest.param(
        _set("controller", "rotation_step_deg", 0.0),
        "controller.rotation_step_deg",
        "positive",
        id="zero-rotation-step",
    ),
    pytest.param(
        _set("controller", "max_joint_step_deg", -2.0),
        "controller.max_joint_step_deg",
        "positive",
        id="negative-joint-step",
    ),
    pytest.param(
        _set("controller", "singular_threshold", 0.0), "controller.singular_threshold", "positive", id="zero-threshold"
    ),
    pytest.param(
        _set("controller", "null_space_gain", -1.0),
        "controller.null_space_gain",
        "non-negative",
        id="negative-null-gain",
    ),
    pytest.param(_set("arm", "lengths", 3, 0.0), "arm.lengths[3]", "positive", id="zero-length"),
    pytest.param(_set("arm", "lengths", [2.0, 1.8]), "arm.lengths", "3 links", id="not-redundant"),
    pytest.param(
        _set("arm", "initial_angles_deg", [70, -40]), "arm.initial_angles_deg", "9 values", id="angles-length"
    ),
    pytest.param(_set("arm", "base", [0.0, 0.0, 0.0]), "arm.base", "2 values", id="base-3d"),
    pytest.param(_set("path", "waypoints", []), "path.waypoints", "non-empty", id="no-waypoints"),
    pytest.param(_set("path", "waypoints", 1, [9.0, 3.5, 0.0]), "path.waypoints[1]", "2 values", id="waypoint-3d"),
    pytest.param(_set("simulation", "dt", 0.0), "simulation.dt", "positive", id="zero-dt"),
    # negative radius, d_s, dt, step count
    pytest.param(_set("arm", "link_radius", -0.05), "arm.link_radius", "non-negative", id="negative-radius"),
    pytest.param(_set("controller", "safe_distance", -0.3), "controller.safe_distance", "positive", id="negative-ds"),
    pytest.param(_set("simulation", "dt", -0.01), "simulation.dt", "positive", id="negative-dt"),
    pytest.param(_set("path", "steps", -5), "path.steps", "between 1 and", id="negative-steps"),
    pytest.param(_set("path", "steps", 0), "path.steps", "between 1 and", id="zero-steps"),
    # unknown method: the valid ones listed
    pytest.param(
        _set("controller", "method", "rrt"),
        "controller.method",
        "maciejewski-klein, posture, posture-paper, potential-field, pseudoinverse",
        id="unknown-method",
    ),
    # polygons
    pytest.param(
        _set("obstacles", 0, "vertices", [[3.5, 3.9], [10.5, 3.9], [7.0, 4.6], [10.0, 5.5], [4.0, 5.5]]),
        "obstacles[0].vertices",
        "split it into convex pieces",
        id="non-convex",
    ),
    pytest.param(
        _set("obstacles", 1, "vertices", [[12.0, 0.7], [13.6, 2.2], [13.6, 0.7], [12.0, 2.2]]),
        "obstacles[1].vertices",
        "convex",
        id="bow-tie",
    ),
    pytest.param(
        _set(
            "obstacles",
            1,
            "vertices",
            [[13 + math.cos(0.8 * math.pi * k), 1.5 + math.sin(0.8 * math.pi * k)] for k in range(5)],
        ),
        "obstacles[1].vertices",
        "self-intersecting",
        id="pentagram",
    ),
    pytest.param(
        _set("obstacles", 1, "vertices", [[12.0, 0.7], [12.0, 0.7], [13.6, 0.7]]),
        "obstacles[1].vertices",
        "3 distinct",
        id="repeated-vertex",
    ),
    pytest.param(
        _set("obstacles", 1, "vertices", [[12.0, 0.7], [13.6, 0.7]]),
        "obstacles[1].vertices",
        "3 distinct",
        id="two-vertices",
    ),
    pytest.param(_set("obstacles", 1, "vertices", []), "obstacles[1].vertices", "3 distinct", id="no-vertices"),
    pytest.param(
        _set("obstacles", 1, "vertices", [[12.0, 0.7], [13.0, 1.7], [14.0, 2.7]]),
        "obstacles[1].vertices",
        "collinear",
        id="collinear",
    ),
    pytest.param(
        _add_obstacle({"vertices": [[-1.0, -1.0], [1.0, -1.0], [0.0, 1.0]]}),
        "obstacles[2].vertices",
        "base",
        id="base-inside",
    ),
    pytest.param(
        _add_obstacle({"vertices": [[0.0, -1.0], [1.0, -1.0], [0.0, 1.0]]}),
        "obstacles[2].vertices",
        "base",
        id="base-on-edge",
    ),
    # velocity of the wrong dimension
    pytest.param(
        _set("obstacles", 1, "velocity", [-1.2, 0.0, 0.0]), "obstacles[1].velocity", "2 values", id="velocity-3d"
    ),
    pytest.param(_set("obstacles", 1, "velocity", [-1.2]), "obstacles[1].velocity", "2 values", id="velocity-1d"),
    pytest.param(_set("obstacles", 1, "velocity", -1.2), "obstacles[1].velocity", "list", id="velocity-scalar"),
    # the path
    pytest.param(_set("path", "waypoints", 2, [15.0, 3.5]), "path.waypoints[2]", "reach 11.4", id="beyond-reach"),
    pytest.param(
        _set("path", "waypoints", 1, [0.0, -11.5]), "path.waypoints[1]", "reach 11.4", id="beyond-reach-below"
    ),
]


@pytest.mark.parametrize("mutate, key, fragment", REFUSALS)
def test_refusal_names_the_key(mutate, key, fragment):
    data = good()
    mutate(data)
    message = refusal(data)
    assert key in message, message
    assert fragment in message, message


def test_first_waypoint_far_from_the_end_effector_says_where_it_is():
    data = good()
    start = tip(config.parse(data))
    data["path"]["waypoints"][0] = [9.9, 3.0]
    message = refusal(data)
    assert "path.waypoints[0]" in message and "end-effector" in message
    where = re.search(r"end-effector at \[([-0-9.e]+), ([-0-9.e]+)\]", message)
    assert where, message
    np.testing.assert_allclose([float(where[1]), float(where[2])], start, atol=1e-4)


def test_unknown_key_suggestion_for_a_misspelt_key_in_a_file(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text(FIG6.read_text().replace("safe_distance = 0.3", "safe_distanse = 0.3"))
    with pytest.raises(config.ConfigError) as info:
        config.load(path)
    message = one_line(info.value)
    assert message.startswith("controller.safe_distanse: unknown key") and "'safe_distance'" in message


def test_a_key_with_a_line_break_still_gives_one_line(tmp_path):
    path = tmp_path / "newline.toml"
    path.write_text(FIG6.read_text().replace("[controller]", '[controller]\n"safe\\ndistance" = 1'))
    with pytest.raises(config.ConfigError) as info:
        config.load(path)
    assert "controller.safe\\ndistance" in one_line(info.value)


FILE_REFUSALS = [
    pytest.param(lambda p: p.write_text("[arm\nlengths = [1, 2, 3]\n"), "not valid TOML", id="not-toml"),
    pytest.param(lambda p: p.write_text("just some words"), "not valid TOML", id="prose"),
    pytest.param(lambda p: p.write_bytes(b'name = "\xff\xfe"\n'), "cannot be read", id="not-utf8"),
    pytest.param(lambda p: None, "cannot be read", id="missing-file"),
    pytest.param(lambda p: p.mkdir(), "cannot be read", id="a-directory"),
    pytest.param(
        lambda p: p.write_text(re.sub(r"velocity = \[(.*)\]", r"velocity = [\1, 0.0]", FIG6.read_text())),
        "obstacles[1].velocity",
        id="bad-velocity-in-file",
    ),
    pytest.param(
        lambda p: p.write_text(FIG6.read_text().replace("dt = 0.01", "dt = nan")), "simulation.dt", id="nan-in-file"
    ),
    pytest.param(
        lambda p: p.write_text(FIG6.read_text().replace("steps = 800", "steps = -800")),
        "path.steps",
        id="negative-steps-in-file",
    ),
]


@pytest.mark.parametrize("write, fragment", FILE_REFUSALS)
def test_load_refuses_bad_files(tmp_path, write, fragment):
    path = tmp_path / "scene.toml"
    write(path)
    with pytest.raises(config.ConfigError) as info:
        config.load(path)
    message = one_line(info.value)
    assert fragment in message, message
    if "read" in fragment or "TOML" in fragment:
        assert str(path) in message  # a file-level problem names the file


def test_parse_refuses_a_non_table():
    assert "scenario" in refusal([1, 2, 3])


def test_limits_on_steps_and_magnitudes_are_refused_in_one_line():
    from pathlib import Path as _P

    import tomllib

    import jaxposture as _jp

    data = tomllib.loads((_P(_jp.__file__).parent / "scenes" / "fig6_dynamic.toml").read_text())
    data["path"]["steps"] = 10**12
    with pytest.raises(config.ConfigError, match=r"^path\.steps: must be between 1 and") as e:
        config.parse(data)
    assert "\n" not in str(e.value)
    data = tomllib.loads((_P(_jp.__file__).parent / "scenes" / "fig6_dynamic.toml").read_text())
    data["obstacles"][0]["vertices"][0][0] = 1e39
    with pytest.raises(config.ConfigError, match=r"obstacles\[0\]\.vertices\[0\]\[0\]: .* too large"):
        config.parse(data)


def test_each_method_takes_its_own_defaults_unless_the_file_sets_them():
    from jaxposture.methods import METHODS, defaults_for

    data = {
        "arm": {"lengths": [1.0, 1.0, 1.0], "initial_angles_deg": [0, 0, 0]},
        "path": {"waypoints": [[3.0, 0.0], [2.5, 0.5]], "steps": 5},
    }
    scenario = config.parse(data)
    assert scenario.controller["safe_distance"] == defaults_for("posture")["safe_distance"]
    own_defaults = {name: m.defaults for name, m in METHODS.items() if m.defaults}
    assert set(own_defaults) == {"potential-field", "maciejewski-klein", "posture"}
    for method in own_defaults:
        own = defaults_for(method)
        switched = scenario.with_controller(method=method)
        assert switched.controller["safe_distance"] == pytest.approx(own["safe_distance"])
        assert math.radians(switched.controller["rotation_step_deg"]) == pytest.approx(own["rotation_step"])
        back = switched.with_controller(method="posture")  # nothing was set by hand: back to posture's
        assert back.controller["safe_distance"] == defaults_for("posture")["safe_distance"]
    given = config.parse({**data, "controller": {"safe_distance": 0.3}}).with_controller(method="potential-field")
    assert given.controller["safe_distance"] == 0.3  # the file's value wins over the method's default
    assert given.with_controller(safe_distance=0.5).controller["safe_distance"] == 0.5
