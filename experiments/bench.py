"""Regenerate figures/bench.png: arm-steps per second against batch size on this machine.

python experiments/bench.py
"""

from _common import ROOT

from jaxposture import cli

(ROOT / "figures").mkdir(exist_ok=True)
raise SystemExit(
    cli.main(["bench", str(ROOT / "configs" / "fig5_static.toml"), "--figure", str(ROOT / "figures" / "bench.png")])
)
