"""The viewer's page, served by viser: the live controller (a scenario file) or a saved episode.

:func:`serve` starts the server in background threads and returns the running page
(:class:`~.live_page.LiveViewer` or :class:`~.replay_page.ReplayViewer`: ``.url``, ``.stop()``);
``jaxposture view`` prints the URL and waits for Ctrl-C. The state behind a page is
:class:`~jaxposture.viewer.live.Live` or :class:`~jaxposture.viewer.replay.Replay`; the pages only
draw it and wire the controls. This module and the pages are the only ones that import viser.
"""

from __future__ import annotations

from ..scenarios import Scenario
from .live import Live
from .live_page import LiveViewer
from .replay import Replay
from .replay_page import ReplayViewer


def serve(
    source: Scenario | Replay,
    host: str = "127.0.0.1",
    port: int = 8080,
    method: str | None = None,
    ghost: str | None = None,
    playing: bool | None = None,
) -> LiveViewer | ReplayViewer:
    """Serve ``source`` (a scenario: live; a replay) at http://host:port (port 0: a free one; a
    taken port: the next free one) and return the running viewer; call ``.stop()`` to end it.

    ``playing`` (live): True starts the clock now, False paused, None (default) when the first
    page opens. ``method``, ``ghost``: the live arm's method (default: the file's) and a second
    method drawn translucent beside it."""
    if isinstance(source, Replay):
        return ReplayViewer(source, host, port, playing=False)
    return LiveViewer(Live(source, method=method, ghost=ghost), host, port, playing=playing)


__all__ = ["LiveViewer", "ReplayViewer", "serve"]
