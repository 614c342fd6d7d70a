"""What every figure shares: colours, sizes, number formats and saving (NumPy and matplotlib only)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib import colormaps, colors
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401 - re-exported for the figure modules
from matplotlib.figure import Figure

PathLike = str | os.PathLike

DPI = 130
GIF_DPI = 90
LENGTH = "[length units]"

# Time colours: viridis without its last, pale-yellow stretch, which washes out on white.
TIME_CMAP = colors.ListedColormap(colormaps["viridis"](np.linspace(0.0, 0.82, 256)), name="time")
STATIC_FACE, STATIC_EDGE = "0.70", "0.35"
MOVING_COLOUR = "tab:red"  # moving obstacles in the animation (one moment per frame)
SUCCESS_COLOURS = ("#d7301f", "#2b83ba")  # (failure, success): red/blue, safe for red-green CVD


def evenly_spaced(num_steps: int, count: int) -> np.ndarray:
    """Up to ``count`` distinct steps in [0, num_steps), first and last included."""
    if count < 1:
        raise ValueError(f"need at least one step to show, got {count}")
    return np.unique(np.rint(np.linspace(0, num_steps - 1, min(count, num_steps))).astype(int))


def save(fig: Figure, path: PathLike, dpi: float) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=dpi)
    fig.clear()


def si(value: float) -> str:
    """3 significant digits with an SI prefix: 1530 -> '1.53 k'."""
    for factor, prefix in ((1e9, " G"), (1e6, " M"), (1e3, " k")):
        if abs(value) >= factor:
            return f"{value / factor:.3g}{prefix}"
    return f"{value:.3g}"


def fmt(value) -> str:
    if isinstance(value, (int, float, np.integer, np.floating)):
        return f"{value:g}"
    return str(value)
