"""The viewer: a live controller or a saved episode, in the browser (``jaxposture view``).

:mod:`.live` and :mod:`.replay` hold the state the page shows and changes, without the browser;
:mod:`.meshes` the geometry drawn; :mod:`.app` serves the viser pages (:mod:`.page`,
:mod:`.live_page`, :mod:`.replay_page`), imported only where a page is served, so the package
imports without viser, an optional extra: ``pip install "jaxposture[viewer]"``.
"""

from __future__ import annotations

from pathlib import Path

from .. import scenarios
from ..scenarios import Scenario
from . import replay
from .live import SLIDERS, Live
from .replay import Replay

FIG5 = Path(__file__).resolve().parents[1] / "scenes" / "fig5_static.toml"


def load(source: str | Path | None) -> Scenario | Replay:
    """What ``jaxposture view SOURCE`` shows: a scenario file (live), a folder written by
    ``jaxposture run`` or a trajectory.npz (replay); None is the built-in Fig. 5 scene."""
    if source is None:
        return scenarios.load(FIG5)
    path = Path(source)
    if path.is_dir() or path.suffix == ".npz":
        return replay.load(path)
    return scenarios.load(path)


__all__ = ["FIG5", "SLIDERS", "Live", "Replay", "load"]
