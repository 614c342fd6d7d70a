"""Progress bars: drawn (with an ETA) where stdout and stderr are terminals, plain lines where they
are not, nothing with --quiet; a chunked sweep moves its bar once per chunk."""

import contextlib
import io
import re

import pytest

from jaxposture import cli
from jaxposture.cli import progress

SCENE = """
name = "tiny"
[arm]
lengths = [1.0, 1.0, 1.0]
initial_angles_deg = [0, 0, 0]
[path]
waypoints = [[3.0, 0.0], [2.0, 1.0]]
steps = 20
[[obstacles]]
vertices = [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0]]
"""
BAR = re.compile(r"\d+/\d+ \[\d\d:\d\d<\d\d:\d\d")  # tqdm's "done/total [elapsed<remaining"


class Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def run_cli(argv, tty_out: bool, tty_err: bool):
    stdout, stderr = Stream(tty_out), Stream(tty_err)
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = cli.main([str(a) for a in argv])
    return code, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "tiny.toml"
    path.write_text(SCENE)
    return path


def sweep(scene_file, tmp_path, *extra, tty_out=True, tty_err=True):
    argv = ["sweep", scene_file, "--safe-distance", "0.1:0.3:3", "--rotation-step", "10", "--chunk", "1"]
    return run_cli([*argv, "--out", tmp_path / "out", "--no-figures", *extra], tty_out, tty_err)


def test_a_terminal_gets_a_bar_that_moves_per_chunk(scene_file, tmp_path):
    code, stdout, stderr = sweep(scene_file, tmp_path)
    assert code == 0
    shown = list(dict.fromkeys(m.group(0).split()[0] for m in BAR.finditer(stderr)))  # each state, in order
    assert shown == ["1/3", "2/3", "3/3"]
    assert "[jaxposture] sweeping 3 cells" in stderr
    assert not BAR.search(stdout) and "cells collision-free" in stdout


def test_off_a_terminal_the_lines_stay_and_no_bar_is_drawn(scene_file, tmp_path):
    for tty_out, tty_err in ((False, True), (False, False), (True, False)):
        code, stdout, stderr = sweep(scene_file, tmp_path, tty_out=tty_out, tty_err=tty_err)
        assert code == 0 and not BAR.search(stderr) and "\r" not in stderr
        assert "[jaxposture] 1/3 cells" in stderr and "[jaxposture] 3/3 cells" in stderr


def test_quiet_silences_bar_and_lines(scene_file, tmp_path):
    for tty in (True, False):
        code, stdout, stderr = sweep(scene_file, tmp_path, "--quiet", tty_out=tty, tty_err=tty)
        assert code == 0 and stderr == "" and "cells collision-free" in stdout


@pytest.mark.parametrize("command", ["compare", "sweep", "tune", "bench"])
def test_every_long_command_takes_quiet(command):
    with pytest.raises(SystemExit), contextlib.redirect_stdout(io.StringIO()) as out:
        cli.main([command, "--help"])
    assert "--quiet" in out.getvalue()


def test_the_bar_takes_its_total_late_and_shows_an_eta(monkeypatch):
    stderr = Stream(True)
    monkeypatch.setattr("sys.stdout", Stream(True))
    monkeypatch.setattr("sys.stderr", stderr)
    with progress.Bar(None, "compare", "run") as bar:
        assert bar.drawn
        bar.update_to(1, 4)
        bar.say("a line above the bar")
        bar.update_to(4, 4, loss="0.5")
    text = stderr.getvalue()
    assert "1/4 [" in text and "4/4 [" in text and "loss=0.5" in text and "[jaxposture] a line above the bar" in text
    monkeypatch.setattr("sys.stdout", Stream(False))
    assert not progress.on_terminal() and not progress.Bar(3, "x", "run").drawn
