"""Regenerate figures/fig5_static_*.png and figures/fig5_static.gif from configs/fig5_static.toml.

python experiments/fig5_static.py
"""

from _common import ROOT, run_and_collect

out = ROOT / "runs" / "fig5_static"
run_and_collect(
    ["run", str(ROOT / "configs" / "fig5_static.toml"), "--out", str(out)],
    out,
    {
        "snapshots.png": "fig5_static_snapshots.png",
        "metrics.png": "fig5_static_metrics.png",
        "episode.gif": "fig5_static.gif",
    },
)
