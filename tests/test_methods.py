"""Methods as values: a method defined here, outside the package, registered and run through
everything that takes a method name (a scenario file, --method, compare, sweep, tune), with its
own setting traced so that sweeps and gradients reach it; and the registry's refusals."""

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxposture as jp
from jaxposture import batch, cli, compare, config, methods, sweep, tune
from jaxposture.cli.tune import run_tune
from jaxposture.core.pytree import pytree_dataclass
from jaxposture.core.qp import damper_settings

ROOT = Path(__file__).resolve().parents[1]


@pytree_dataclass
class Straighten:
    """The toy method's own setting: how fast the joints turn back toward a straight arm [1/step]."""

    gain: float = 0.05


def straighten(arm, theta, obstacles, active, end_effector_motion, params):
    """z = -gain · θ: back toward a straight arm, blind to obstacles."""
    del arm, obstacles, active, end_effector_motion
    return -params.settings.gain * theta


@pytest.fixture(scope="module")
def registered():
    method = jp.Method(
        planar=straighten,
        spatial=straighten,
        settings=Straighten(),
        defaults={"safe_distance": 0.5},
        bounds={"gain": (-1.0, 1.0)},
        description="back toward a straight arm (a test's own)",
    )
    jp.register("straighten", method)
    yield method
    methods.unregister("straighten")


SCENES, STEPS, LINKS = 3, 30, 6  # tests/test_compare.py's shapes


def test_compare_runs_a_method_registered_from_outside(registered):
    rows, success = compare.compare(("clutter",), SCENES, LINKS, STEPS, ("straighten", "pseudoinverse"))
    assert [r["method"] for r in rows] == ["straighten", "pseudoinverse"]
    assert success["clutter"]["straighten"].shape == (SCENES,)
    # Its z moves the joints beyond the plain pseudoinverse's (z = 0): the method really ran.
    assert rows[0]["mean_joint_speed"] > rows[1]["mean_joint_speed"] * 1.05
    assert "straighten" in methods.names(2) and "straighten" in methods.names(3)


def _file(tmp_path, **controller):
    text = (Path(jp.__file__).parent / "scenes" / "fig6_dynamic.toml").read_text()
    text = text.replace("steps = 800", "steps = 30")
    table = "\n".join(f"{k} = {json.dumps(v)}" for k, v in controller.items())
    path = tmp_path / "scene.toml"
    path.write_text(text.replace("[controller]", "[controller]\n" + table, 1))
    return path


def test_a_scenario_file_names_it_and_sets_its_setting(registered, tmp_path):
    scenario = config.load(_file(tmp_path, method="straighten", gain=0.2))
    assert scenario.controller["gain"] == 0.2
    assert scenario.controller["safe_distance"] == pytest.approx(0.3)  # the file's d_s beats the method's 0.5
    params = config.build_params(scenario)
    assert isinstance(params.settings, Straighten) and float(params.settings.gain) == pytest.approx(0.2)
    with pytest.raises(config.ConfigError, match=r"^controller\.gain: must be in \(-1, 1\), got 2$"):
        config.load(_file(tmp_path, method="straighten", gain=2.0))
    with pytest.raises(config.ConfigError, match=r"^controller\.gain: unknown key"):
        config.load(_file(tmp_path, method="posture", gain=0.2))  # another method's setting
    # Switching method drops the setting that belonged to the old one.
    assert "gain" not in scenario.with_controller(method="posture").controller


def test_the_command_line_takes_it(registered, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["run", str(_file(tmp_path)), "--method", "straighten", "--out", str(out), "--no-figures"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == "straighten" and metrics["gain"] == 0.05
    assert "straighten" in capsys.readouterr().out


def test_a_sweep_reaches_its_setting(registered, tmp_path):
    scenario = config.load(_file(tmp_path, method="straighten"))
    assert "gain" in sweep.sweepable_names("straighten")
    result = sweep.run_sweep(
        scenario,
        {"safe_distance": np.array([0.3]), "rotation_step_deg": np.array([10.0]), "gain": np.array([0.0, 0.2])},
    )
    assert result["min_clearance"].shape == (1, 1, 2)
    # gain 0 is z = 0, the plain pseudoinverse; gain 0.2 is not.
    plain = config.build_params(scenario.with_controller(method="pseudoinverse"))
    summary, _ = jax.jit(jp.rollout, static_argnames=("method", "keep_trajectory"))(
        config.build_scene(scenario), plain, method="pseudoinverse", keep_trajectory=False
    )
    np.testing.assert_allclose(result["min_clearance"][0, 0, 0], summary.min_clearance, rtol=1e-5)
    assert abs(result["min_clearance"][0, 0, 1] - result["min_clearance"][0, 0, 0]) > 1e-3


def test_tuning_reaches_its_setting(registered, tmp_path):
    """The tuning loss's gradient has a component for the method's setting, equal to finite
    differences of the loss in it (float64). A small gain: with the joint-step budget spent, the
    null-space share scales z back and the loss no longer depends on its size."""
    scenario = config.load(_file(tmp_path, method="straighten", gain=0.005))
    scene = config.build_scene(scenario, jnp.float64)
    scenes = tune.truncate(jax.tree.map(lambda x: x[None], scene), 10)
    base = config.build_params(scenario, jnp.float64)
    raw = tune.to_raw(base, registered.bounds)
    assert set(raw.settings) == {"gain"}
    value, grad = tune.loss_and_grad(raw, scenes, base, base.safe_distance, tune.Weights(), "straighten")
    g = float(grad.settings["gain"])
    eps = 1e-5
    shifted = [raw._replace(settings={"gain": raw.settings["gain"] + s * eps}) for s in (1, -1)]
    up, down = (
        float(tune.loss_and_grad(r, scenes, base, base.safe_distance, tune.Weights(), "straighten")[0]) for r in shifted
    )
    assert abs(g) > 1e-6
    np.testing.assert_allclose(g, (up - down) / (2 * eps), rtol=1e-4)
    tuned = tune.from_raw(raw, base, registered.bounds)
    assert float(tuned.settings.gain) == pytest.approx(0.005)  # the round trip through the bounds' sigmoid


def test_jaxposture_tune_tunes_it_and_writes_its_setting(registered, tmp_path):
    """run_tune (what `jaxposture tune` runs) on the method: held-out scenes carry its setting too."""
    scenario = config.load(_file(tmp_path, method="straighten", gain=0.005))
    out = tmp_path / "tuned"
    report = run_tune(scenario, out, iterations=1, train_steps=10, dtype=jnp.float64)
    assert "gain" in report["tuned"] and 0 < report["tuned"]["gain"] < 1
    tuned = config.load(out / "tuned.toml")
    assert tuned.controller["method"] == "straighten" and tuned.controller["gain"] == pytest.approx(
        report["tuned"]["gain"]
    )


def test_the_registry_refuses_what_it_cannot_run():
    with pytest.raises(ValueError, match="already registered"):
        jp.register("posture", jp.Method(planar=straighten))
    with pytest.raises(ValueError, match="needs a z function"):
        jp.Method()
    with pytest.raises(ValueError, match="unknown controller parameter"):
        jp.Method(planar=straighten, defaults={"safe_distnace": 1.0})
    with pytest.raises(TypeError, match="expected a jaxposture.methods.Method"):
        jp.register("bare", straighten)
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        methods.get("nope")
    planar_only = jp.Method(planar=straighten)
    with pytest.raises(ValueError, match="no z function for 3-D arms"):
        planar_only.z_function(3)
    with pytest.raises(ValueError, match=r"Method.bounds\['gain'\]: expected finite low < high"):
        jp.Method(planar=straighten, settings=Straighten(), bounds={"gain": (1.0, math.inf)})
    with pytest.raises(ValueError, match="'gian' is not a traced setting"):
        jp.Method(planar=straighten, settings=Straighten(), bounds={"gian": (0.0, 1.0)})

    @pytree_dataclass
    class Clashing:
        safe_distance: float = 0.5

    with pytest.raises(ValueError, match="already name controller parameters"):
        jp.Method(planar=straighten, settings=Clashing())
    with pytest.raises(TypeError, match="needs DamperSettings"):
        damper_settings(jp.methods.default_params("straighten"))


def test_a_method_registered_anew_under_an_old_name_runs_anew(registered, tmp_path):
    """The package's compiled programs are keyed by the Method, not its name."""
    scenario = config.load(_file(tmp_path, method="straighten", gain=0.005))  # below the joint-step bound
    scene, params = config.build_scene(scenario), config.build_params(scenario)
    before, _ = batch.batch_rollout(
        jax.tree.map(lambda x: x[None], scene), params, scene_axes=0, params_axes=None, method="straighten"
    )
    doubled = jp.Method(planar=lambda *a: 2.0 * straighten(*a), settings=Straighten(), bounds=registered.bounds)
    jp.register("straighten", doubled, replace_existing=True)
    try:
        after, _ = batch.batch_rollout(
            jax.tree.map(lambda x: x[None], scene), params, scene_axes=0, params_axes=None, method="straighten"
        )
    finally:
        jp.register("straighten", registered, replace_existing=True)
    assert abs(float(after.max_joint_speed[0]) - float(before.max_joint_speed[0])) > 1e-4
