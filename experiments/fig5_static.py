"""Regenerate figures/fig5_static_*.png and figures/fig5_static.gif from configs/fig5_static.toml, with
"posture" (the principle with its measured options) and "posture-paper" (the paper's steps).

python experiments/fig5_static.py
"""

from _common import ROOT, run_and_collect

for method, suffix in (("posture", ""), ("posture-paper", "_paper")):
    out = ROOT / "runs" / f"fig5_static{suffix}"
    figures = {"snapshots.png": f"fig5_static{suffix}_snapshots.png", "metrics.png": f"fig5_static{suffix}_metrics.png"}
    if method == "posture":
        figures["episode.gif"] = "fig5_static.gif"
    run_and_collect(
        ["run", str(ROOT / "configs" / "fig5_static.toml"), "--method", method, "--out", str(out)], out, figures
    )
