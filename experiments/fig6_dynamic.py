"""Regenerate figures/fig6_dynamic_*.png and figures/fig6_dynamic.gif from configs/fig6_dynamic.toml, with
"posture" (the principle with its measured options) and "posture-paper" (the paper's steps).

python experiments/fig6_dynamic.py
"""

from _common import ROOT, run_and_collect

for method, suffix in (("posture", ""), ("posture-paper", "_paper")):
    out = ROOT / "runs" / f"fig6_dynamic{suffix}"
    figures = {
        "snapshots.png": f"fig6_dynamic{suffix}_snapshots.png",
        "metrics.png": f"fig6_dynamic{suffix}_metrics.png",
    }
    if method == "posture":
        figures["episode.gif"] = "fig6_dynamic.gif"
    run_and_collect(
        ["run", str(ROOT / "configs" / "fig6_dynamic.toml"), "--method", method, "--out", str(out)], out, figures
    )
