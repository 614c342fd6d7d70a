"""Shared by the experiment scripts: run a jaxposture command and copy its figures into figures/;
run a script's measurement in a fresh process; time a compile by stage and count its operations."""

import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_and_collect(argv: list[str], out: Path, figures: dict[str, str]) -> None:
    """``jaxposture argv…``, then copy out/<name> to figures/<new name> for each entry."""
    from jaxposture import cli

    status = cli.main(argv)
    if status:
        sys.exit(status)
    (ROOT / "figures").mkdir(exist_ok=True)
    for source, target in figures.items():
        shutil.copyfile(out / source, ROOT / "figures" / target)
        print(f"figures/{target}")


def run_child(script: str, argv: list[str]) -> dict:
    """Run ``python script argv…`` in a fresh process (JAX set up anew) and return the JSON object
    its last line of stdout prints; its stderr passes through, so a child's error shows."""
    script = Path(script).resolve()
    command = [sys.executable, str(script), *argv]
    out = subprocess.run(command, cwd=script.parent, stdout=subprocess.PIPE, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


# What XLA compiles, counted as arithmetic and logic instructions (data movement left out):
# before optimisation and after, where XLA has copied cheap producers into their consumers.
MOVES = {"bitcast", "parameter", "constant", "broadcast", "slice", "get-tuple-element", "reshape", "tuple"}
MOVES |= {"call", "copy", "transpose", "iota", "fusion", "concatenate", "pad"}


def operations(hlo_text):
    return sum(1 for op in re.findall(r"= \S+ (\w[\w-]*)\(", hlo_text) if op not in MOVES)


def timed(name, fn, *args):
    cpu, wall = time.process_time(), time.perf_counter()
    traced = fn.trace(*args)
    traced_at = time.process_time()
    lowered = traced.lower()
    lowered_at = time.process_time()
    compiled = lowered.compile()
    end = time.process_time()
    ops = f"{operations(lowered.as_text(dialect='hlo'))} -> {operations(compiled.as_text())}"
    print(
        f"{name:36s} {end - cpu:7.2f} s CPU {time.perf_counter() - wall:7.2f} s wall"
        f"  (trace {traced_at - cpu:5.2f}, lower {lowered_at - traced_at:5.2f}, XLA {end - lowered_at:5.2f})"
        f"  operations {ops}",
        flush=True,
    )
