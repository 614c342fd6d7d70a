"""Shared by the figure scripts: run a jaxposture command, copy its figures into figures/."""

import shutil
import sys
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
