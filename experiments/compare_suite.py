"""Regenerate the comparisons of docs/comparison.md: every method on held-out scenes of every family.

    python experiments/compare_suite.py [--scenes 1000] [--safety damper]    # planar families
    python experiments/compare_suite.py --dimension 3 [--scenes 300]         # 3-D families

Runs `jaxposture compare [--dimension 3] --scenes N [--safety damper] --out runs/compare[3d]_<N>` and copies its
figures (the success and clearance bars, and for each family where the paper's method loses, that
scene under the paper's method and under the method that succeeds) into figures/ as
compare[3d].png and defeat_<family>_<method>.png.
"""

import argparse
import shutil

from _common import ROOT

from jaxposture import cli

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--dimension", type=int, choices=(2, 3), default=2)
parser.add_argument("--scenes", type=int, help="scenes per family (default 1000 planar, 300 in 3-D)")
parser.add_argument("--safety", choices=("damper",), help="also every method behind the safety filter")
args = parser.parse_args()
scenes = args.scenes or (300 if args.dimension == 3 else 1000)
tag = "3d" if args.dimension == 3 else ""
out = ROOT / "runs" / f"compare{tag}_{scenes}"
safety = ["--safety", args.safety] if args.safety else []
code = cli.main(["compare", "--dimension", str(args.dimension), "--scenes", str(scenes), *safety, "--out", str(out)])
if code == 0:
    figures = ROOT / "figures"
    figures.mkdir(exist_ok=True)
    for old in figures.glob("defeat_*.png"):  # this dimension's old defeats only
        if ("3d_" in old.name) == (args.dimension == 3):
            old.unlink()
    shutil.copy(out / "compare.png", figures / f"compare{tag}.png")
    for png in sorted(out.glob("defeat_*.png")):
        shutil.copy(png, figures / png.name)
raise SystemExit(code)
