"""Regenerate figures/fig5_sweep.png: success, clearance and tracking over a d_s × Δω grid.

python experiments/fig5_sweep.py
"""

from _common import ROOT, run_and_collect

out = ROOT / "runs" / "fig5_sweep"
run_and_collect(
    [
        "sweep",
        str(ROOT / "configs" / "fig5_static.toml"),
        "--safe-distance",
        "0.1:1.3:7",
        "--rotation-step",
        "1:25:7",
        "--out",
        str(out),
    ],
    out,
    {"heatmaps.png": "fig5_sweep.png"},
)
