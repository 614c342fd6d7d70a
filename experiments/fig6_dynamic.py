"""Regenerate figures/fig6_dynamic_*.png and figures/fig6_dynamic.gif from configs/fig6_dynamic.toml.

python experiments/fig6_dynamic.py
"""

from _common import ROOT, run_and_collect

out = ROOT / "runs" / "fig6_dynamic"
run_and_collect(
    ["run", str(ROOT / "configs" / "fig6_dynamic.toml"), "--out", str(out)],
    out,
    {
        "snapshots.png": "fig6_dynamic_snapshots.png",
        "metrics.png": "fig6_dynamic_metrics.png",
        "episode.gif": "fig6_dynamic.gif",
    },
)
