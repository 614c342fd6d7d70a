"""Charts that do not depend on the arm's dimension: clearance and tracking over an episode,
sweep heat maps, throughput, the method comparison and the tuning loss."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from matplotlib import colormaps, colors, ticker
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .common import DPI, LENGTH, SUCCESS_COLOURS, PathLike, fmt, save, si


def plot_metrics(
    path: PathLike,
    clearance,
    tracking_error,
    safe_distance: float,
    *,
    dt: float | None = None,
    title: str | None = None,
    dpi: float = DPI,
) -> None:
    """Clearance (with d_s and contact lines) and tracking error against step or time.

    Args:
      path: output PNG.
      clearance: (T+1,) smallest link–obstacle distance per step; negative = penetration;
        non-finite values (no active obstacle) are left out.
      tracking_error: (T+1,) ‖end-effector − target‖ per step; drawn on a log scale when it has
        positive values (zeros, e.g. at the start, are then left out).
      safe_distance: d_s [length units].
      dt: seconds per step; if given the x axis is time [s].
      title: figure title; by default a one-line factual summary of both curves.
      dpi: output resolution.
    """
    clearance = np.asarray(clearance, dtype=float)
    tracking_error = np.asarray(tracking_error, dtype=float)
    if clearance.ndim != 1 or tracking_error.shape != clearance.shape:
        raise ValueError(
            f"clearance and tracking_error must be equal (T+1,) arrays, got "
            f"{clearance.shape} and {tracking_error.shape}"
        )
    safe_distance = float(safe_distance)
    x = np.arange(clearance.size) * (1.0 if dt is None else float(dt))
    x_label = "step" if dt is None else "time [s]"

    fig = Figure(figsize=(9.0, 6.0), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)

    finite = np.isfinite(clearance)
    summary = []
    if finite.any():
        worst = int(np.flatnonzero(finite)[np.argmin(clearance[finite])])
        lowest = clearance[worst]
        top.plot(x, clearance, color="tab:blue", linewidth=1.6, label="clearance")
        low = min(0.0, lowest)
        high = max(safe_distance, float(np.max(clearance[finite])))
        span = max(high - low, 1e-9)
        top.set_ylim(low - 0.08 * span, high + 0.08 * span)
        top.axhspan(top.get_ylim()[0], 0.0, color="tab:red", alpha=0.08, linewidth=0, label="penetration (< 0)")
        top.plot(
            x[worst],
            lowest,
            marker="v",
            color="black",
            markersize=7,
            linestyle="none",
            label=f"minimum {lowest:.3g} at {x_label} {fmt(x[worst])}",
        )
        verdict = (
            "never below $d_s$" if lowest >= safe_distance else "dips below $d_s$" if lowest >= 0.0 else "penetrates"
        )
        summary.append(f"clearance min {lowest:.3g} ({verdict})")
    else:
        top.text(
            0.5,
            0.5,
            "no finite clearance (no active obstacle)",
            transform=top.transAxes,
            ha="center",
            va="center",
            color="0.4",
        )
        top.set_ylim(-0.2 * max(safe_distance, 1e-9), 1.5 * max(safe_distance, 1e-9))
    top.axhline(
        safe_distance,
        color="tab:orange",
        linestyle="--",
        linewidth=1.3,
        label=f"safe distance $d_s$ = {safe_distance:g}",
    )
    top.axhline(0.0, color="tab:red", linewidth=1.0, label="contact (0)")
    top.set_ylabel(f"clearance {LENGTH}")
    top.set_title("smallest link–obstacle distance", fontsize=10)
    top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)

    positive = np.isfinite(tracking_error) & (tracking_error > 0)
    if positive.any():
        bottom.plot(
            x, np.where(positive, tracking_error, np.nan), color="tab:purple", linewidth=1.4, label="tracking error"
        )
        bottom.set_yscale("log")
    else:
        bottom.plot(x, tracking_error, color="tab:purple", linewidth=1.4, label="tracking error")
    if np.isfinite(tracking_error).any():
        largest = float(np.nanmax(np.where(np.isfinite(tracking_error), tracking_error, np.nan)))
        bottom.axhline(largest, color="0.5", linestyle=":", linewidth=1.0, label=f"maximum {largest:.2g}")
        summary.append(f"max tracking error {largest:.2g}")
    bottom.set_ylabel(f"tracking error ‖x$_e$ − x$_d$‖ {LENGTH}")
    bottom.set_xlabel(x_label)
    bottom.set_title("end-effector distance from its path point", fontsize=10)
    bottom.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    for ax in (top, bottom):
        ax.grid(True, which="major", linewidth=0.4, alpha=0.6)
        ax.set_xlim(x[0], x[-1] if x.size > 1 else x[0] + 1)

    default = f"$d_s$ = {safe_distance:g}: " + "; ".join(summary) if summary else "Episode metrics"
    fig.suptitle(title or default)
    save(fig, path, dpi)


def plot_heatmaps(
    path: PathLike,
    x_values,
    y_values,
    maps: Mapping[str, np.ndarray],
    *,
    x_label: str,
    y_label: str,
    title: str,
    annotate: bool | None = None,
    dpi: float = DPI,
) -> None:
    """One heatmap panel per entry of ``maps`` over a grid of two swept parameters.

    Boolean maps (e.g. "success") get two colours with a labelled colorbar; numeric maps that
    change sign (e.g. "min clearance", negative = penetration) get a diverging map centred at 0;
    other numeric maps get viridis. NaN cells are light grey. Ticks carry the swept values.

    Args:
      path: output PNG.
      x_values: (nx,) values along the x axis (columns).
      y_values: (ny,) values along the y axis (rows).
      maps: name → (ny, nx) array; rows follow y_values, columns x_values.
      x_label, y_label: axis labels, with units (e.g. "Δω [deg]", "d_s [length units]").
      title: figure title; say what the reader should see.
      annotate: write each cell's value in it; by default when the grid has ≤ 144 cells.
      dpi: output resolution.
    """
    x_values, y_values = list(x_values), list(y_values)
    if not maps:
        raise ValueError("maps is empty: nothing to plot")
    shape = (len(y_values), len(x_values))
    for name, values in maps.items():
        if np.shape(values) != shape:
            raise ValueError(f"map {name!r} must be (len(y_values), len(x_values)) = {shape}, got {np.shape(values)}")
    if annotate is None:
        annotate = shape[0] * shape[1] <= 144

    ncols = min(len(maps), 3)
    nrows = math.ceil(len(maps) / ncols)
    fig = Figure(figsize=(4.4 * ncols + 0.4, 3.9 * nrows + 0.5), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[len(maps) :]:
        ax.set_visible(False)

    for ax, (name, values) in zip(axes, maps.items()):
        values = np.asarray(values)
        if values.dtype == bool:
            data = values.astype(float)
            cmap = colors.ListedColormap(SUCCESS_COLOURS)
            norm = colors.BoundaryNorm([-0.5, 0.5, 1.5], 2)
        else:
            data = values.astype(float)
            finite = data[np.isfinite(data)]
            low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            if low == high:
                low, high = low - 0.5, high + 0.5
            if low < 0.0 < high:
                cmap, norm = colormaps["RdBu"], colors.TwoSlopeNorm(0.0, low, high)
            else:
                cmap, norm = colormaps["viridis"], colors.Normalize(low, high)
        cmap = cmap.with_extremes(bad="0.85")
        image = ax.imshow(
            np.ma.masked_invalid(data), origin="lower", cmap=cmap, norm=norm, aspect="auto", interpolation="nearest"
        )
        bar = fig.colorbar(image, ax=ax, shrink=0.9)
        if values.dtype == bool:
            bar.set_ticks([0, 1], labels=["no", "yes"])
        bar.set_label(name)

        step_x = max(1, math.ceil(len(x_values) / 10))
        step_y = max(1, math.ceil(len(y_values) / 12))
        ax.set_xticks(range(0, len(x_values), step_x), labels=[fmt(v) for v in x_values[::step_x]])
        ax.set_yticks(range(0, len(y_values), step_y), labels=[fmt(v) for v in y_values[::step_y]])
        ax.set_xlabel(x_label)
        ax.set_ylabel(y_label)
        ax.set_title(name, fontsize=10)
        if annotate:
            for (i, j), value in np.ndenumerate(data):
                if values.dtype == bool:
                    text = "✓" if value else "✗"
                elif np.isfinite(value):
                    text = f"{value:.2g}"
                else:
                    text = "n/a"
                rgb = cmap(norm(value))[:3] if np.isfinite(value) else (0.85,) * 3
                luminance = 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]
                ax.text(
                    j,
                    i,
                    text,
                    ha="center",
                    va="center",
                    fontsize=10 if values.dtype == bool else 7,
                    color="black" if luminance > 0.5 else "white",
                )
    fig.suptitle(title)
    save(fig, path, dpi)


def plot_throughput(
    path: PathLike,
    batch_sizes,
    arm_steps_per_s,
    *,
    loop_arm_steps_per_s: float | None = None,
    title: str,
    dpi: float = DPI,
) -> None:
    """Throughput against batch size on log–log axes, with an optional Python-loop baseline.

    Args:
      path: output PNG.
      batch_sizes: (m,) episodes run together in one batched call.
      arm_steps_per_s: (m,) arm-steps (one control step of one arm) per second of wall time; or a
        mapping label → (m,) array to compare several series (e.g. devices or methods). NaN marks
        a point that was not measured.
      loop_arm_steps_per_s: throughput of the plain Python loop, drawn as a horizontal line; each
        series' legend entry then gives its best speed-up over it.
      title: figure title; say what the reader should see.
      dpi: output resolution.
    """
    batch_sizes = np.asarray(batch_sizes, dtype=float)
    series = dict(arm_steps_per_s) if isinstance(arm_steps_per_s, Mapping) else {"batched": arm_steps_per_s}
    series = {label: np.asarray(values, dtype=float) for label, values in series.items()}
    if batch_sizes.ndim != 1 or np.any(batch_sizes <= 0):
        raise ValueError(f"batch_sizes must be a 1-D array of positive sizes, got {batch_sizes}")
    for label, values in series.items():
        if values.shape != batch_sizes.shape:
            raise ValueError(f"series {label!r} must have shape {batch_sizes.shape}, got {values.shape}")
        if np.any(values[np.isfinite(values)] <= 0):
            raise ValueError(f"series {label!r} has non-positive throughput (log axes)")

    loop = None if loop_arm_steps_per_s is None else float(loop_arm_steps_per_s)
    if loop is not None and not loop > 0:
        raise ValueError(f"loop_arm_steps_per_s must be positive, got {loop}")

    fig = Figure(figsize=(7.0, 4.8), layout="constrained")
    ax = fig.add_subplot()
    measured = [values[np.isfinite(values)] for values in series.values()]
    for (label, values), finite in zip(series.items(), measured):
        if loop is not None and finite.size:  # the speed-up goes in the legend: never overlaps
            speedup = float(finite.max()) / loop
            label += f" (best: {speedup:,.0f}× the loop)" if speedup >= 10 else f" (best: {speedup:.2g}× the loop)"
        ax.plot(batch_sizes, values, marker="o", linewidth=1.6, markersize=6, label=label)
    if loop is not None:
        ax.axhline(loop, color="0.35", linestyle="--", linewidth=1.3, label=f"Python loop: {si(loop)} arm-steps/s")
        measured.append(np.array([loop]))
    measured = np.concatenate(measured)
    ax.set_xscale("log")
    ax.set_yscale("log")
    if measured.size:  # room above the top point and below the loop line
        ax.set_ylim(measured.min() / 1.8, measured.max() * 1.8)
    ax.xaxis.set_major_locator(ticker.FixedLocator(batch_sizes))
    ax.xaxis.set_major_formatter(ticker.FixedFormatter([fmt(b) for b in batch_sizes]))
    ax.xaxis.set_minor_locator(ticker.NullLocator())
    if len(batch_sizes) > 8:
        ax.tick_params(axis="x", labelrotation=45)
    ax.grid(True, which="major", linewidth=0.5, alpha=0.6)
    ax.grid(True, which="minor", axis="y", linewidth=0.3, alpha=0.3)
    ax.set_xlabel("batch size [episodes per call]")
    ax.set_ylabel("throughput [arm-steps / s]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=9)
    save(fig, path, dpi)


def plot_compare(path: PathLike, rows, *, title: str, dpi: float = DPI) -> None:
    """Grouped bars, one group per scene family and one bar per method: success rate (left) and
    mean minimum clearance (right), as ``jaxposture compare`` measured them.

    Args:
      path: output PNG.
      rows: the rows of :func:`jaxposture.compare.compare`: dicts with at least ``family``,
        ``method``, ``success`` in [0, 1] and ``mean_min_clearance`` [length].
      title: figure title; say what the reader should see.
      dpi: output resolution.
    """
    rows = list(rows)
    if not rows:
        raise ValueError("plot_compare needs at least one row")
    families = list(dict.fromkeys(r["family"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    value = {(r["family"], r["method"]): r for r in rows}
    fig = Figure(figsize=(11.0, 4.4), layout="constrained")
    axes = fig.subplots(1, 2)
    width = 0.8 / len(methods)
    x = np.arange(len(families))
    palette = colormaps["tab10"]
    for ax, key, label in (
        (axes[0], "success", "success rate [1]"),
        (axes[1], "mean_min_clearance", f"mean minimum clearance {LENGTH}"),
    ):
        for m, method in enumerate(methods):
            heights = [value[(f, method)][key] if (f, method) in value else np.nan for f in families]
            bars = ax.bar(
                x + (m - (len(methods) - 1) / 2) * width, heights, width * 0.92, label=method, color=palette(m % 10)
            )
            if key == "success":
                ax.bar_label(
                    bars, labels=[f"{h:.2f}" if np.isfinite(h) else "" for h in heights], fontsize=6, padding=1
                )
        ax.set_xticks(x, families)
        ax.set_ylabel(label)
        ax.grid(True, axis="y", linewidth=0.4, alpha=0.5)
        ax.axhline(0.0, color="0.2", linewidth=0.8)
    axes[0].set_ylim(0, 1.08)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(methods), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    save(fig, path, dpi)


def plot_loss(path, losses: list[float], title: str) -> None:
    """Loss against iteration, one PNG at ``path`` (Agg canvas, no pyplot)."""
    fig = Figure(figsize=(6.0, 3.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(np.arange(len(losses)), losses, marker="o", markersize=3, label="loss of the current parameters")
    ax.axhline(losses[0], color="0.5", linestyle="--", linewidth=1, label="defaults (iteration 0)")
    ax.xaxis.set_major_locator(ticker.MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    ax.set_xlabel("iteration")
    ax.set_ylabel("training loss [1]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
