"""Regenerate figures/spatial_{static,dynamic}[_paper]_*.png and figures/spatial_{static,dynamic}.gif
from configs/spatial_static.toml and configs/spatial_dynamic.toml (the 3-D scenes), with "posture"
and, in the *_paper_* figures, "posture-paper" (the paper's steps).

    python experiments/spatial.py
"""

from _common import ROOT, run_and_collect

for name in ("spatial_static", "spatial_dynamic"):
    for method, suffix in (("posture", ""), ("posture-paper", "_paper")):
        out = ROOT / "runs" / f"{name}{suffix}"
        figures = {"snapshots.png": f"{name}{suffix}_snapshots.png", "metrics.png": f"{name}{suffix}_metrics.png"}
        if method == "posture":
            figures["episode.gif"] = f"{name}.gif"
        run_and_collect(
            ["run", str(ROOT / "configs" / f"{name}.toml"), "--method", method, "--out", str(out)], out, figures
        )
