"""Figures from plain NumPy arrays: episodes (planar or spatial, told apart here by the joints'
last axis, 2 or 3) and the charts of metrics, sweeps, throughput, comparisons and tuning."""

from __future__ import annotations

import numpy as np

from . import planar, spatial
from .charts import plot_compare, plot_heatmaps, plot_loss, plot_metrics, plot_throughput
from .common import PathLike


def _kind(joints):
    return spatial if np.shape(joints)[-1] == 3 else planar


def plot_snapshots(path: PathLike, joints, obstacles, active, target, *, link_radius=None, **options) -> None:
    """Snapshots of an episode, as the paper's Figs. 5 and 6 (see :mod:`.planar`, :mod:`.spatial`);
    planar links are drawn as capsules of ``link_radius``, spatial ones as lines."""
    if _kind(joints) is planar:
        options["link_radius"] = link_radius
    _kind(joints).plot_snapshots(path, joints, obstacles, active, target, **options)


def animate(path: PathLike, joints, obstacles, active, target, **options) -> None:
    """An episode as a GIF (see :mod:`.planar`, :mod:`.spatial`)."""
    _kind(joints).animate(path, joints, obstacles, active, target, **options)


__all__ = ["plot_snapshots", "animate", "plot_metrics", "plot_heatmaps", "plot_throughput", "plot_compare", "plot_loss"]
