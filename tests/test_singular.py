"""Singular and out-of-reach episodes: a straight arm, a folded arm, a path that leaves the
workspace, a target at the base.

At each, the episode (trajectory and summary), one control step of every method and the gradient
of a rollout loss must be finite, every joint step must stay within ``max_joint_step``, and
``Summary.first_unreachable_step`` must be the first step whose target is farther than the reach
Σl from the base (rollout.py: ``‖target - base‖ > Σl``), or -1 when there is none.

Every scene has the same shapes (6 links, 40 steps, two polygon slots of 4 vertices, float64),
so each method's rollout and step compiles once; the gradient is ``tune.loss_and_grad`` on the
first 20 steps of one scene, the shape test_tune.py compiles too (XLA takes tens of seconds
to compile a gradient through the distance code, so every gradient check shares one program).
"""

import contextlib
import dataclasses
import io
import json
import re
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely

import jaxposture as jp
from jaxposture import cli, config, scenarios, tune

F64 = jnp.float64
LENGTHS = np.array([1.0, 0.75, 0.75, 0.5, 0.5, 0.5])  # dyadic: Σl = 4 and straight tips are exact
REACH = 4.0
HOLE_LENGTHS = np.array([2.5, 0.5, 0.25, 0.25, 0.25, 0.25])  # Σl = 4, but nothing within 1.0 of the base
HOLE_RADIUS = 1.0  # l_1 - (l_2 + … + l_6)
STEPS = 40
GRADIENT_STEPS = 20  # test_tune.py's episode length: one shared compiled gradient
DT = 0.01
PARAMS = jp.controller_params(F64)
BOUND = float(PARAMS.max_joint_step)
STEP_TOL = 1e-12  # |Δθ_i| ≤ bound: float64 rounding of θ + Δθ - θ, angles of order π

_run = jax.jit(jp.rollout, static_argnames=("method", "keep_trajectory"))
_step = jax.jit(jp.posture_step, static_argnames="method")
# The methods whose whole episodes run here (each compiles a rollout); every method in METHODS
# takes one control step at every singular configuration below.
ROLLOUT_METHODS = ("posture", "pseudoinverse")


def _tip(theta, lengths=LENGTHS):
    phi = np.cumsum(theta)
    return np.array([np.sum(lengths * np.cos(phi)), np.sum(lengths * np.sin(phi))])


def _joints(theta, lengths=LENGTHS):
    phi = np.cumsum(theta)
    steps = lengths[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])


def _line(a, b, steps=STEPS):
    s = np.linspace(0.0, 1.0, steps + 1)[:, None]
    return np.asarray(a, float)[None] + s * (np.asarray(b, float) - np.asarray(a, float))[None]


def _box(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def _beside(theta, link, gap, lengths=LENGTHS, side=1.0):
    """A 0.4 × 0.4 square ``gap`` from the middle of link ``link`` (0-based), on one side."""
    H = _joints(theta, lengths)
    a, b = H[link], H[link + 1]
    u = (b - a) / np.linalg.norm(b - a)
    n = side * np.array([-u[1], u[0]])
    centre = (a + b) / 2 + (gap + 0.2) * n
    return centre[None] + 0.2 * np.array([u + n, -u + n, -u - n, u - n])


BENT = np.radians([30.0, -20.0, -10.0, -10.0, -10.0, -10.0])
STRAIGHT = np.zeros(6)
FOLDED = np.array([0.0, np.pi, -np.pi, np.pi, -np.pi, np.pi])  # links on top of each other on [0.25, 1]
AT_BASE = np.array([0.0, np.pi, 0.0, -np.pi, 0.0, np.pi])  # 1 - .75 - .75 + .5 + .5 - .5 = 0: the tip on the base


class Case(NamedTuple):
    theta0: np.ndarray
    targets: np.ndarray  # (STEPS + 1, 2)
    polygon: np.ndarray  # (4, 2), beside a distal link, within d_s of it
    flag: int  # the step first_unreachable_step must report, by construction
    lengths: np.ndarray = LENGTHS


def _out_and_back():
    tip = _tip(BENT)
    far = tip / np.linalg.norm(tip) * 1.3 * REACH
    return np.concatenate([_line(tip, far, STEPS // 2), _line(far, tip, STEPS // 2)[1:]])


CASES = {
    # θ = 0: J has no component along the arm. The start (4, 0) lies exactly at the reach (the
    # straight arm is there), so it is not flagged; every later target is beyond it.
    "straight_outward": Case(STRAIGHT, _line([4.0, 0.0], [5.0, 0.0]), _box(2.6, 3.2, 0.45, 0.85), 1),
    # The same singularity, pulled inward: reachable, but only by bending out of θ = 0.
    "straight_inward": Case(STRAIGHT, _line([4.0, 0.0], [3.0, 0.0]), _box(2.6, 3.2, 0.45, 0.85), -1),
    # Folded flat: links lying on top of each other, J again of rank 1.
    "folded_up": Case(FOLDED, _line(_tip(FOLDED), [0.5, 1.0]), _box(0.5, 1.1, -0.85, -0.45), -1),
    "folded_along": Case(FOLDED, _line(_tip(FOLDED), [2.0, 0.0]), _box(0.5, 1.1, -0.85, -0.45), -1),
    # Out to 1.3 × the reach and back: flagged from the first target beyond it, even after it returns.
    "leaves_and_returns": Case(BENT, _out_and_back(), _beside(BENT, 3, 0.45, side=-1.0), 4),
    # A target at the base: within reach for this arm (it can fold onto the base: it starts there).
    "held_at_base": Case(AT_BASE, np.zeros((STEPS + 1, 2)), _box(-0.2, 0.4, -0.85, -0.45), -1),
    "to_base": Case(BENT, _line(_tip(BENT), [0.0, 0.0]), _beside(BENT, 3, 0.45, side=-1.0), -1),
    # The base of an arm with a hole in its workspace (l_1 > the rest): see test_target_at_the_base.
    "into_the_hole": Case(
        BENT, _line(_tip(BENT, HOLE_LENGTHS), [0.0, 0.0]), _beside(BENT, 3, 0.45, HOLE_LENGTHS, -1.0), -1, HOLE_LENGTHS
    ),
}


def _scene(case: Case, limits: float | None = None) -> jp.Scene:
    """The case as a Scene: float64 leaves as config.build_scene makes them, one padding slot."""
    vertices = np.stack([case.polygon, np.zeros((4, 2))])
    arm = jp.PlanarArm(
        lengths=jnp.asarray(case.lengths, F64),
        base=jnp.zeros(2, F64),
        radius=jnp.asarray(0.0, F64),
        joint_limits=None if limits is None else jnp.asarray(np.tile([-limits, limits], (6, 1)), F64),
    )
    obstacles = jp.Obstacles(jnp.asarray(vertices, F64), jnp.zeros((2, 2), F64), jnp.array([True, False]))
    return jp.Scene(arm, obstacles, jnp.asarray(case.targets, F64), jnp.asarray(case.theta0, F64), jnp.asarray(DT, F64))


def _first_beyond(targets, reach, base=np.zeros(2)) -> int:
    """The first step with ‖target - base‖ > reach, or -1 (the oracle; NumPy, float64)."""
    beyond = np.linalg.norm(targets - base, axis=1) > reach
    return int(np.argmax(beyond)) if beyond.any() else -1


def _all_finite(tree) -> bool:
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(tree))


@pytest.fixture(scope="module")
def episodes():
    """{(case, method): (summary, trajectory)}, each rolled out once."""
    return {(name, m): _run(_scene(case), PARAMS, method=m) for name, case in CASES.items() for m in ROLLOUT_METHODS}


def test_cases_are_what_they_claim():
    """The constructions: start on the initial tip, polygon within d_s of a distal link and clear
    of the base, and the designed flag is the oracle's, with no target within 1e-6 of the reach
    but the exactly-at-reach start of the straight arm (4, 0)."""
    d_s = float(PARAMS.safe_distance)
    for name, case in CASES.items():
        np.testing.assert_allclose(case.targets[0], _tip(case.theta0, case.lengths), atol=1e-12, err_msg=name)
        reach = float(np.sum(case.lengths))
        assert _first_beyond(case.targets, reach) == case.flag, name
        margin = np.abs(np.linalg.norm(case.targets, axis=1) - reach)
        exact = margin == 0
        assert np.all(exact | (margin > 1e-6)), name
        assert not exact.any() or name.startswith("straight_"), name
        H = _joints(case.theta0, case.lengths)
        polygon = shapely.Polygon(case.polygon)
        gaps = [shapely.LineString(H[i : i + 2]).distance(polygon) for i in range(6)]
        assert 0 < min(gaps[2:]) < d_s, (name, gaps)  # Sect. 4 acts on links 3 … n
        assert min(gaps) > 0 and not polygon.covers(shapely.Point(0, 0)), (name, gaps)
    assert np.linalg.norm(CASES["straight_outward"].targets[0]) == REACH


@pytest.mark.parametrize("name", sorted(CASES))
def test_first_unreachable_step_is_the_first_target_beyond_reach(name, episodes):
    """Exact, not ±1: no target is within 1e-6 of the reach (but one exactly on it, which is
    reachable and not flagged), so rounding cannot move the step."""
    case = CASES[name]
    for method in ROLLOUT_METHODS:
        summary, _ = episodes[name, method]
        assert int(summary.first_unreachable_step) == case.flag, method


@pytest.mark.parametrize("method", ROLLOUT_METHODS)
@pytest.mark.parametrize("name", sorted(CASES))
def test_episode_is_finite_and_joint_steps_are_bounded(name, method, episodes):
    summary, trajectory = episodes[name, method]
    assert _all_finite(summary) and _all_finite(trajectory)
    steps = np.abs(np.diff(np.asarray(trajectory.theta), axis=0))
    assert steps.max() <= BOUND + STEP_TOL
    assert float(summary.max_joint_speed) * DT <= BOUND + STEP_TOL
    # No end-effector comes closer to a target than the target's excess over the reach.
    case = CASES[name]
    excess = np.linalg.norm(case.targets, axis=1) - np.sum(case.lengths)
    assert np.all(np.asarray(trajectory.tracking_error) >= excess - 1e-12)


def test_straight_arm_is_a_true_singularity_and_posture_leaves_it(episodes):
    """At θ = 0 the damped J⁺ has no component along the arm: the plain pseudoinverse cannot
    move at all (θ stays exactly 0, and the pulled-in target is missed by the full 1.0), while
    the posture method's null-space motion bends the arm and tracks (observed error 3e-4)."""
    _, plain = episodes["straight_inward", "pseudoinverse"]
    assert np.all(np.asarray(plain.theta) == 0.0)
    np.testing.assert_allclose(plain.tracking_error[-1], 1.0, atol=1e-12)
    _, posture = episodes["straight_inward", "posture"]
    assert float(posture.tracking_error[-1]) < 1e-2
    # Pushed outward, the straight arm is already as close as it can get: the plain
    # pseudoinverse keeps it there, its error exactly the target's excess over the reach.
    _, plain_out = episodes["straight_outward", "pseudoinverse"]
    excess = np.linalg.norm(CASES["straight_outward"].targets, axis=1) - REACH
    np.testing.assert_allclose(plain_out.tracking_error, excess, atol=1e-12)


def test_target_at_the_base(episodes):
    """A target at the base is ``‖target - base‖ = 0 ≤ Σl``, so the flag says -1 (rollout.py
    compares with the outer radius only). For the foldable arm that is right: it holds its tip
    on the base (within 1e-3 over the episode). The arm with l_1 > l_2 + … + l_n cannot get
    within HOLE_RADIUS of its base; the flag documents only "beyond the reach", so it may say
    -1 there, or the first step inside the hole, and nothing else."""
    summary, trajectory = episodes["held_at_base", "posture"]
    assert int(summary.first_unreachable_step) == -1
    assert float(summary.max_tracking_error) < 1e-3
    summary, _ = episodes["to_base", "posture"]
    assert int(summary.first_unreachable_step) == -1
    targets = CASES["into_the_hole"].targets
    inside = np.flatnonzero(np.linalg.norm(targets, axis=1) < HOLE_RADIUS)
    assert inside.size > 0
    for method in ROLLOUT_METHODS:
        summary, trajectory = episodes["into_the_hole", method]
        assert int(summary.first_unreachable_step) in (-1, int(inside[0])), method
        # Physically: the tip stays at least HOLE_RADIUS from the base, so it misses the base.
        assert float(trajectory.tracking_error[-1]) >= HOLE_RADIUS - 1e-12


@pytest.mark.parametrize("name", sorted(CASES))
def test_one_step_of_every_method_at_the_singular_start(name):
    """From θ_0 toward targets[1], and with no motion at all (target = next target = the tip),
    every method's step is finite and within the bound. The arm has wide joint limits (±4π,
    never reached), so these steps share their compiled programs with test_properties.py."""
    case = CASES[name]
    scene = _scene(case, limits=4 * np.pi)
    theta = scene.theta0
    tip = jp.end_effector(scene.arm, theta)
    vertices, active = scene.obstacles.vertices, scene.obstacles.active
    for method in jp.METHODS:
        for target, next_target in ((scene.targets[0], scene.targets[1]), (tip, tip)):
            theta_next, info = _step(scene.arm, vertices, active, theta, target, next_target, PARAMS, method)
            assert _all_finite((theta_next, info)), method
            assert float(jnp.max(jnp.abs(info.joint_step))) <= BOUND + STEP_TOL, method
            np.testing.assert_allclose(theta_next - theta, info.joint_step, atol=1e-15)


def test_a_straight_arm_without_damping_steps_finitely():
    """θ = 0 makes J's first row exactly 0. config.parse accepts controller.damping = 0; there
    J⁺ is the limit of damped least squares (a regression test: it was NaN)."""
    scene = _scene(CASES["straight_inward"], limits=4 * np.pi)
    params = dataclasses.replace(PARAMS, damping=jnp.asarray(0.0, F64))
    vertices, active = scene.obstacles.vertices, scene.obstacles.active
    theta_next, info = _step(
        scene.arm, vertices, active, scene.theta0, scene.targets[0], scene.targets[1], params, "pseudoinverse"
    )
    assert _all_finite((theta_next, info))


@pytest.mark.parametrize("name", sorted(CASES))
def test_loss_gradient_is_finite_through_the_singular_episode(name):
    """The tuning loss (clearance barrier, tracking error, joint steps over the episode,
    rollout.advance inside) differentiated with respect to d_s, Δω, the null-space gain, the
    tracking gain and the damping (through tune's softplus, whose slope is positive and finite,
    so finite and non-zero carry over). The polygon is within d_s of a distal link, so the
    gradients with respect to d_s and Δω are non-zero."""
    scene = tune.truncate(jax.tree.map(lambda x: x[None], _scene(CASES[name])), GRADIENT_STEPS)
    raw = tune.to_raw(PARAMS)
    value, grad = tune.loss_and_grad(raw, scene, PARAMS, PARAMS.safe_distance, tune.Weights(), "posture")
    assert np.isfinite(float(value))
    assert _all_finite(grad), grad
    assert float(grad.safe_distance) != 0.0 and float(grad.rotation_step) != 0.0, grad


# ------------------------------------------------------------------------------------- CLI


def _run_cli(*argv):
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = cli.main([str(a) for a in argv])
    return code, stdout.getvalue(), stderr.getvalue()


def _scenario_data(far):
    tip = _tip(BENT)
    return {
        "name": "reach",
        "arm": {"lengths": LENGTHS.tolist(), "initial_angles_deg": np.degrees(BENT).tolist()},
        "path": {"waypoints": [tip.tolist(), far], "steps": 30},
    }


def test_cli_summary_names_the_step_from_which_the_target_is_out_of_reach(tmp_path, monkeypatch):
    """A scenario FILE with a waypoint beyond the reach is refused (next test), so the
    out-of-reach scenario is handed to ``jaxposture run`` past the file loader (config.load
    patched): the validated scenario with its last waypoint moved out to 1.4 × the reach. The
    same scenario with its waypoint in reach prints no such line."""
    valid = config.parse(_scenario_data([0.0, 3.0]))
    tip = _tip(BENT)
    far = tip / np.linalg.norm(tip) * 1.4 * REACH
    beyond = dataclasses.replace(valid, waypoints=np.stack([tip, far]))
    radii = np.linalg.norm(beyond.targets(), axis=1)
    expected = _first_beyond(beyond.targets(), REACH)
    assert expected > 0 and np.min(np.abs(radii - REACH)) > 1e-3  # float32 cannot move the step
    for scenario, flagged in ((beyond, True), (valid, False)):
        monkeypatch.setattr(scenarios, "load", lambda path, s=scenario: s)
        out = tmp_path / ("beyond" if flagged else "within")
        code, stdout, stderr = _run_cli("run", "reach.toml", "--out", out, "--no-figures", "--method", "pseudoinverse")
        assert code == 0, stderr
        metrics = json.loads((out / "metrics.json").read_text())
        lines = [line for line in stdout.splitlines() if re.search(r"(?i)\breach\b.*\bstep\b", line)]
        if flagged:  # one line, naming the step (today: "OUT OF REACH  the target leaves … from step k")
            assert len(lines) == 1 and re.search(rf"\bstep {expected}$", lines[0]), stdout
            assert metrics["first_unreachable_step"] == expected
        else:
            assert lines == [], stdout
            assert metrics["first_unreachable_step"] is None


def test_cli_refuses_a_scenario_file_with_a_waypoint_beyond_reach(tmp_path):
    data = _scenario_data([0.0, 4.5])  # 4.5 from the base, reach 4
    path = tmp_path / "beyond.toml"
    path.write_text(
        'name = "beyond"\n[arm]\n'
        f"lengths = {data['arm']['lengths']}\ninitial_angles_deg = {data['arm']['initial_angles_deg']}\n"
        f"[path]\nwaypoints = {data['path']['waypoints']}\nsteps = 30\n"
    )
    out = tmp_path / "out"
    code, stdout, stderr = _run_cli("run", path, "--out", out)
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and "path.waypoints[1]" in stderr and "beyond the arm's reach 4" in stderr, stderr
    assert not out.exists()


@pytest.mark.parametrize("rows", [2, 3])
def test_undamped_pseudoinverse_at_an_exact_singularity_is_moore_penrose(rows):
    """Exactly rank-deficient J (a straight planar arm; a 3 × 4 J with a zero row; J = 0) with damping 0: J⁺
    equals NumPy's SVD pseudoinverse (float64, to 1e-6 relative: λ² = 64 eps · trace there)."""
    rng = np.random.default_rng(rows)
    cases = [np.zeros((rows, 4))]
    if rows == 2:
        cases.append(np.asarray(jp.jacobian(jp.PlanarArm(jnp.ones(4), jnp.zeros(2), jnp.asarray(0.0)), jnp.zeros(4))))
    else:
        cases.append(np.concatenate([rng.normal(size=(2, 4)), np.zeros((1, 4))]))  # an exact zero row
    for J in cases:
        got = np.asarray(jp.pseudoinverse(jnp.asarray(J), jnp.asarray(0.0), jnp.asarray(0.1)))
        np.testing.assert_allclose(got, np.linalg.pinv(J), rtol=1e-6, atol=1e-9)
