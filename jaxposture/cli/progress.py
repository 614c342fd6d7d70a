"""Progress of the long commands (compare, sweep, tune, bench): a bar with an ETA on a terminal.

The bar (tqdm) is drawn on stderr only when both stdout and stderr are terminals, so a piped or
redirected run, a CI log, gets the plain ``[jaxposture] …`` lines instead; ``--quiet`` silences
both. Results always go to stdout.
"""

from __future__ import annotations

import sys
from typing import Any

from tqdm import tqdm

from .common import progress as line


def on_terminal() -> bool:
    """True where a bar can be drawn: stdout and stderr both terminals."""
    return all(getattr(stream, "isatty", lambda: False)() for stream in (sys.stdout, sys.stderr))


class Bar:
    """A bar of ``total`` units (``unit``: "cell", "run", "iteration"), with its messages.

    ``update_to(done, total)`` moves it (a chunked batch calls it per chunk; the total may come
    with the first update), ``say(message)`` prints a line above it (or the plain line where no
    bar is drawn), ``close()`` ends it.
    """

    def __init__(self, total: int | None, description: str, unit: str, quiet: bool = False):
        self.quiet = quiet
        self.drawn = not quiet and on_terminal()
        self._bar: Any = None
        if self.drawn:
            # mininterval=0: the bar moves once per chunk or iteration, rarely enough to draw every one.
            self._bar = tqdm(
                total=total, desc=description, unit=unit, file=sys.stderr, mininterval=0, dynamic_ncols=True
            )

    def update_to(self, done: int, total: int | None = None, **postfix: Any) -> None:
        if self._bar is not None:
            if total is not None:
                self._bar.total = total
            if postfix:
                self._bar.set_postfix(postfix, refresh=False)
            self._bar.update(done - self._bar.n)

    def say(self, message: str) -> None:
        if self._bar is not None:
            self._bar.write(f"[jaxposture] {message}", file=sys.stderr)
        elif not self.quiet:
            line(message)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Bar":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def add_quiet(parser) -> None:
    parser.add_argument(
        "--quiet", action="store_true", help="no progress bar or progress lines on stderr (results still on stdout)"
    )
