"""Regenerate figures/tune_fig5_loss.png: the training loss as adam tunes the gains on Fig. 5.

    python experiments/tune_fig5.py

Also prints defaults against tuned values on held-out suite scenes (runs/tune_fig5/history.json).
"""

from _common import ROOT, run_and_collect

out = ROOT / "runs" / "tune_fig5"
run_and_collect(
    ["tune", str(ROOT / "configs" / "fig5_static.toml"), "--iterations", "20", "--out", str(out)],
    out,
    {"loss.png": "tune_fig5_loss.png"},
)
