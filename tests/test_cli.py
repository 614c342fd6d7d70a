"""``jaxposture run``: the files it writes, checked against independent recomputation, and refusals.

The episodes are the built-in Fig. 6 scene at its full length (float32, the CLI's path): the
programs test_scenes.py compiles (the two files run on one worker), and one 800-step episode runs
in milliseconds. Runs that share the scene's shapes and method reuse one compiled rollout.
"""

import contextlib
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

import jaxposture as jp
from jaxposture import cli, config
from jaxposture.cli import run as cli_run

FIG6 = Path(jp.__file__).parent / "scenes" / "fig6_dynamic.toml"
STEPS = 800  # the built-in file's own length
F32 = 1e-4  # float32 episode vs float64 oracle, coordinates of order 10


def run_cli(*argv):
    """cli.main(argv) → (exit code, stdout, stderr)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = cli.main([str(a) for a in argv])
    return code, stdout.getvalue(), stderr.getvalue()


def fig6_copy(folder: Path) -> Path:
    text = FIG6.read_text()
    assert re.search(rf"(?m)^steps = {STEPS}$", text)
    path = folder / "fig6_copy.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    return fig6_copy(tmp_path_factory.mktemp("scene"))


@pytest.fixture(scope="module")
def scenario(scene_file):
    return config.load(scene_file)


@pytest.fixture(scope="module")
def base_run(scene_file, tmp_path_factory):
    """One posture run without figures: (exit code, stdout, stderr, out folder, npz, metrics)."""
    out = tmp_path_factory.mktemp("base") / "out"
    code, stdout, stderr = run_cli("run", scene_file, "--out", out, "--no-figures")
    npz = dict(np.load(out / "trajectory.npz")) if code == 0 else None
    metrics = json.loads((out / "metrics.json").read_text()) if code == 0 else None
    return code, stdout, stderr, out, npz, metrics


def oracle_clearances(joints, obstacles, active, radius):
    """(T+1,) min over links and active polygons of shapely's distance, minus the link radius."""
    T1, n1 = joints.shape[:2]
    links = shapely.linestrings(np.stack([joints[:, :-1], joints[:, 1:]], axis=2).reshape(-1, 2, 2).astype(float))
    links = links.reshape(T1, n1 - 1)
    polygons = shapely.polygons(obstacles.astype(float))  # (T+1, P); repeated padding vertices are harmless
    d = shapely.distance(links[:, :, None], polygons[:, None, :])  # (T+1, n, P)
    assert not np.any(shapely.intersects(links[:, :, None], polygons[:, None, :])[..., active]), "contact"
    return np.min(d[..., active], axis=(1, 2)) - radius


# --- one run, checked ----------------------------------------------------------------------------


def test_run_succeeds_and_writes_only_the_data_files(base_run):
    code, stdout, stderr, out, _, _ = base_run
    assert code == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.npz"]
    # written atomically: nothing but the result is left beside it
    assert [p.name for p in out.parent.iterdir()] == ["out"]


def test_run_output_folder_has_mkdir_permissions(base_run):
    out = base_run[3]
    plain = out.parent / "plain"
    plain.mkdir()
    try:
        assert (out.stat().st_mode & 0o777) == (plain.stat().st_mode & 0o777)
    finally:
        plain.rmdir()


def test_npz_shapes_match_the_scenario(base_run, scenario):
    npz = base_run[4]
    n, P, V = scenario.lengths.size, len(scenario.obstacles), max(len(p.vertices) for p in scenario.obstacles)
    assert npz["theta"].shape == (STEPS + 1, n)
    assert npz["joints"].shape == (STEPS + 1, n + 1, 2)
    assert npz["target"].shape == (STEPS + 1, 2)
    assert npz["obstacles"].shape == (STEPS + 1, P, V, 2)
    assert npz["active"].shape == (P,) and npz["active"].all()
    assert npz["clearance"].shape == npz["tracking_error"].shape == (STEPS + 1,)


def test_npz_values_are_the_scenario(base_run, scenario):
    npz = base_run[4]
    np.testing.assert_allclose(npz["theta"][0], scenario.initial_angles, atol=1e-6)
    np.testing.assert_allclose(npz["target"], scenario.targets(), atol=1e-5)
    # Obstacles as placed at step k: vertices + k dt velocity.
    k = np.arange(STEPS + 1)[:, None, None]
    for j, polygon in enumerate(scenario.obstacles):
        expected = polygon.vertices[None] + k * scenario.dt * polygon.velocity[None, None]
        np.testing.assert_allclose(npz["obstacles"][:, j, : len(polygon.vertices)], expected, atol=1e-5)
    # Joints are the forward kinematics of theta (a NumPy recomputation).
    phi = np.cumsum(npz["theta"].astype(float), axis=1)
    links = scenario.lengths[None, :, None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    joints = np.concatenate(
        [np.broadcast_to(scenario.base, (STEPS + 1, 1, 2)), scenario.base + np.cumsum(links, axis=1)], axis=1
    )
    np.testing.assert_allclose(npz["joints"], joints, atol=F32)


def test_min_clearance_matches_an_independent_recomputation(base_run, scenario):
    _, _, _, _, npz, metrics = base_run
    assert metrics["collision_free"] is True and metrics["first_contact_step"] is None
    oracle = oracle_clearances(npz["joints"], npz["obstacles"], npz["active"], scenario.link_radius)
    np.testing.assert_allclose(npz["clearance"], oracle, atol=F32)
    assert metrics["min_clearance"] == pytest.approx(oracle.min(), abs=F32)
    assert oracle.min() > 0
    # the episode comes near enough to the obstacles for avoidance to matter
    assert oracle.min() < 2 * metrics["safe_distance"]


def test_max_tracking_error_matches_the_joints(base_run):
    _, _, _, _, npz, metrics = base_run
    error = np.linalg.norm(npz["joints"][:, -1].astype(float) - npz["target"], axis=1)
    np.testing.assert_allclose(npz["tracking_error"], error, atol=1e-5)
    assert metrics["max_tracking_error"] == pytest.approx(error.max(), abs=1e-5)
    assert metrics["max_tracking_error"] < 1e-2 * metrics["arm_length"]


def test_metrics_hold_every_resolved_parameter(base_run, scenario):
    metrics = base_run[5]
    for key in ("min_clearance", "max_tracking_error", "collision_free", "first_contact_step", "steps", "wall_time_s"):
        assert key in metrics, key
    assert metrics["steps"] == STEPS
    assert metrics["wall_time_s"] > 0
    for key, value in scenario.controller.items():
        assert metrics[key] == value, key
    assert set(config.SCHEMA["controller"]) <= set(metrics)
    assert metrics["dt"] == scenario.dt and metrics["link_radius"] == scenario.link_radius
    assert metrics["link_lengths"] == scenario.lengths.tolist()


def test_summary_is_printed(base_run):
    _, stdout, _, out, _, metrics = base_run
    lines = stdout.splitlines()
    assert 1 <= len(lines) <= 8
    assert "collision-free" in lines[0] and "posture" in lines[0]
    assert f"{metrics['min_clearance']:.4f}" in stdout
    assert str(out) in stdout


def test_contact_is_reported(tmp_path):
    # The static polygon moved onto the first link at the start (same shapes: no recompilation).
    text = fig6_copy(tmp_path).read_text()
    first = re.search(r"(?m)^vertices = .*$", text)
    text = text[: first.start()] + "vertices = [[0.2, 0.5], [1.0, 0.5], [1.0, 1.0], [0.2, 1.0]]" + text[first.end() :]
    path = tmp_path / "contact.toml"
    path.write_text(text)
    code, stdout, stderr = run_cli("run", path, "--out", tmp_path / "out", "--no-figures")
    assert code == 0, stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    npz = np.load(tmp_path / "out" / "trajectory.npz")
    links = shapely.linestrings(np.stack([npz["joints"][0, :-1], npz["joints"][0, 1:]], axis=1).astype(float))
    assert shapely.intersects(links, shapely.Polygon(npz["obstacles"][0, 0])).any()  # the oracle sees contact at 0
    assert metrics["collision_free"] is False and metrics["first_contact_step"] == 0
    assert metrics["min_clearance"] <= 0 and metrics["min_clearance"] == pytest.approx(npz["clearance"].min(), abs=1e-6)
    assert "CONTACT first at step 0" in stdout


# --- overrides -----------------------------------------------------------------------------------


def test_method_and_parameter_overrides_reach_the_run(base_run, scene_file, tmp_path):
    out = tmp_path / "pinv"
    code, _, stderr = run_cli(
        "run",
        scene_file,
        "--out",
        out,
        "--no-figures",
        "--method",
        "pseudoinverse",
        "--safe-distance",
        "0.55",
        "--rotation-step",
        "7.5",
    )
    assert code == 0, stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == "pseudoinverse"
    assert metrics["safe_distance"] == 0.55 and metrics["rotation_step_deg"] == 7.5
    # the method was used, not just recorded: plain tracking moves the arm differently
    theta = np.load(out / "trajectory.npz")["theta"]
    assert np.max(np.abs(theta - base_run[4]["theta"])) > 1e-3


def test_safe_distance_override_changes_the_motion_and_replaces_old_output(base_run, scene_file, tmp_path):
    out = tmp_path / "wide"
    out.mkdir()
    (out / "stale.txt").write_text("from an earlier run")
    code, _, stderr = run_cli("run", scene_file, "--out", out, "--no-figures", "--safe-distance", "1.0")
    assert code == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.npz"]
    assert [p.name for p in tmp_path.iterdir()] == ["wide"]  # no temporary folders left
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["safe_distance"] == 1.0 and metrics["method"] == "posture"
    theta = np.load(out / "trajectory.npz")["theta"]
    assert np.max(np.abs(theta - base_run[4]["theta"])) > 1e-3  # d_s 1.0 > the 0.3 run's clearance: more escape


def test_run_with_figures_in_the_default_folder(scene_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, stderr = run_cli("run", scene_file)
    assert code == 0, stderr
    out = tmp_path / "runs" / config.load(scene_file).name
    names = {p.name for p in out.iterdir()}
    assert names == {"trajectory.npz", "metrics.json", "snapshots.png", "metrics.png", "episode.gif"}
    for name, magic in (("snapshots.png", b"\x89PNG"), ("metrics.png", b"\x89PNG"), ("episode.gif", b"GIF8")):
        assert (out / name).read_bytes()[:4] == magic, name


@pytest.mark.parametrize("existing", [False, True], ids=["new-folder", "existing-folder"])
def test_a_failure_while_writing_leaves_no_partial_output(scene_file, tmp_path, monkeypatch, existing):
    out = tmp_path / "out"
    if existing:
        out.mkdir()
        (out / "keep.txt").write_text("old result")

    def failing_figures(folder, result, title):
        (folder / "snapshots.png").write_bytes(b"half")
        raise RuntimeError("disk full")

    monkeypatch.setattr(cli_run, "write_figures", failing_figures)
    with pytest.raises(RuntimeError, match="disk full"):
        run_cli("run", scene_file, "--out", out)
    assert [p.name for p in tmp_path.iterdir()] == (["out"] if existing else [])
    if existing:
        assert [p.name for p in out.iterdir()] == ["keep.txt"]
        assert (out / "keep.txt").read_text() == "old result"


# --- refusals ------------------------------------------------------------------------------------


def _scene_with(old, new):
    def write(folder):
        text = FIG6.read_text()
        assert old in text
        path = folder / "bad.toml"
        path.write_text(text.replace(old, new))
        return path

    return write


def _file(content: bytes):
    def write(folder):
        path = folder / "bad.toml"
        path.write_bytes(content)
        return path

    return write


REFUSALS = [
    pytest.param(_scene_with("safe_distance", "safe_distanse"), [], "controller.safe_distanse", id="unknown-key"),
    pytest.param(
        _scene_with("[10.0, 5.5], [4.0, 5.5]", "[7.0, 4.5], [10.0, 5.5], [4.0, 5.5]"),
        [],
        "obstacles[0].vertices",
        id="non-convex",
    ),
    pytest.param(_scene_with("dt = 0.01", "dt = -0.01"), [], "simulation.dt", id="negative-dt"),
    pytest.param(_file(b"[arm\nlengths = 3\n"), [], "not valid TOML", id="not-toml"),
    pytest.param(_file(b"\x89PNG\r\n\x1a\n\x00\x00"), [], "cannot be read", id="binary-file"),
    pytest.param(lambda folder: folder / "missing.toml", [], "cannot be read", id="missing-file"),
    pytest.param(lambda folder: folder, [], "cannot be read", id="a-directory"),
    pytest.param(lambda folder: FIG6, ["--method", "rrt"], "controller.method", id="unknown-method"),
    pytest.param(lambda folder: FIG6, ["--safe-distance", "nan"], "controller.safe_distance", id="nan-ds"),
    pytest.param(lambda folder: FIG6, ["--safe-distance", "-0.3"], "controller.safe_distance", id="negative-ds"),
    pytest.param(
        lambda folder: FIG6, ["--rotation-step", "0"], "controller.rotation_step_deg", id="zero-rotation-step"
    ),
]


@pytest.mark.parametrize("existing", [False, True], ids=["new-out", "existing-out"])
@pytest.mark.parametrize("write, extra, fragment", REFUSALS)
def test_refusal_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, write, extra, fragment, existing):
    source = tmp_path / "in"
    source.mkdir()
    path = write(source)
    parent = tmp_path / "results"
    out = parent / "run"
    if existing:
        out.mkdir(parents=True)
        (out / "metrics.json").write_text("{}\n")
    code = cli.main(["run", str(path), "--out", str(out), *extra])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("jaxposture: error:") and fragment in lines[0], lines[0]
    if existing:
        assert [p.name for p in parent.iterdir()] == ["run"]
        assert [p.name for p in out.iterdir()] == ["metrics.json"]
        assert (out / "metrics.json").read_text() == "{}\n"
    else:
        assert not parent.exists()  # neither the folder nor its parent


def test_module_entry_point_refuses_without_a_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(FIG6.read_text().replace("[[obstacles]]", "[[obstacle]]", 1))
    out = tmp_path / "out"
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    done = subprocess.run(
        [sys.executable, "-m", "jaxposture.cli", "run", str(bad), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.splitlines() == [done.stderr.strip()] and done.stderr.startswith("jaxposture: error: obstacle:")
    assert "did you mean 'obstacles'" in done.stderr
    assert not out.exists()
