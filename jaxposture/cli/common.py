"""What every subcommand shares: the built-in scenes, loading, and messages on stderr."""

from __future__ import annotations

import sys
from pathlib import Path

from .. import scenarios

BUILTIN = Path(__file__).resolve().parents[1] / "scenes"


def progress(message: str) -> None:
    """A progress line on stderr (results go to stdout)."""
    print(f"[jaxposture] {message}", file=sys.stderr, flush=True)


def load_or_builtin(path: str | None) -> scenarios.Scenario:
    """The scenario file at ``path``, or the built-in Fig. 5 scene."""
    return scenarios.load(path if path else BUILTIN / "fig5_static.toml")
