"""`jaxposture bench` end to end on a tiny batch: every figure it prints is measured, and positive."""

import contextlib
import io
import json

from jaxposture import cli


def test_bench_prints_measured_figures_as_json():
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = cli.main(["bench", "--batch", "2", "--steps", "3", "--json"])
    assert code == 0
    report = json.loads(out.getvalue().strip().splitlines()[-1])
    assert report["batch"] == 2 and report["steps"] == 3 and report["device"]
    for key in ("arm_steps_per_s", "compile_s", "step_latency_us", "step_latency_p90_us", "loop_arm_steps_per_s"):
        assert report[key] > 0, key
    assert "Python loop over arms" in out.getvalue()
