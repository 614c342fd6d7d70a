"""The README's Python example runs as written, and its Quickstart is what .ci/run does."""

import os
import re
import subprocess
import sys
from pathlib import Path

from jaxposture.core import compiling

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_python_example_runs_as_written():
    blocks = re.findall(r"```python\n(.*?)```", README, re.S)
    assert blocks, "README has no python example"
    # As a user runs it: without the suite's XLA flag (tests/conftest.py), so under XLA's defaults
    # but where the example itself asks for the package's compiler options.
    flags = os.environ.get("XLA_FLAGS", "").replace(compiling.XLA_FLAG, "").strip()
    env = {**os.environ, "XLA_FLAGS": flags}
    out = subprocess.run([sys.executable, "-c", blocks[0]], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "(801, 10, 2)" in out.stdout


def test_quickstart_is_two_commands_and_ci_runs_them():
    quickstart = README.split("## Quickstart", 1)[1].split("##", 1)[0]
    block = re.findall(r"```bash\n(.*?)```", quickstart, re.S)[0].strip().splitlines()
    assert len(block) == 2 and "jaxposture run" in block[0]
    ci = (ROOT / ".ci" / "run").read_text()
    assert 'pip install --quiet -e ".[test]"' in ci and block[1].strip() in ci
