"""A saved episode for the replay viewer: what ``jaxposture run`` wrote, indexed by step and time.

A run folder holds ``trajectory.npz`` (joints, targets, obstacle vertices and the per-step
metrics, :func:`jaxposture.episode.simulate`) and ``metrics.json`` (the episode's summary and its
dt); a bare ``trajectory.npz`` replays at dt = 0.01 s unless a metrics.json lies beside it.
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..scenarios import ConfigError

REQUIRED = ("joints", "target", "obstacles", "active", "clearance", "tracking_error")
DEFAULT_DT = 0.01


class Frame(NamedTuple):
    """State ``step`` of the episode and its metrics.

    ``z_norm`` and ``joint_speed`` are those of the step that leaves this state (θ_step →
    θ_step+1), None at the last state.
    """

    step: int
    time: float
    joints: np.ndarray  # (n+1, d)
    obstacles: np.ndarray  # (P, V, d) vertices
    target: np.ndarray  # (d,)
    clearance: float
    tracking_error: float
    z_norm: float | None
    joint_speed: float | None


class Replay:
    """An episode's arrays (as trajectory.npz holds them) and its metrics.json (or {})."""

    def __init__(self, arrays: dict[str, np.ndarray], metrics: dict[str, Any] | None = None, name: str = ""):
        missing = [k for k in REQUIRED if k not in arrays]
        if missing:
            raise ConfigError(f"{name or 'trajectory'}: not a trajectory written by `jaxposture run` (no {missing[0]})")
        self.arrays = {k: np.asarray(v) for k, v in arrays.items()}
        self.metrics = dict(metrics or {})
        self.name = name
        joints = self.arrays["joints"]
        if joints.ndim != 3 or joints.shape[-1] not in (2, 3) or len(joints) < 1:
            raise ConfigError(f"{name or 'trajectory'}: joints must be (T+1, n+1, 2 or 3), got {joints.shape}")
        for key in ("target", "obstacles", "clearance", "tracking_error"):
            if len(self.arrays[key]) != len(joints):
                raise ConfigError(
                    f"{name or 'trajectory'}: {key} has {len(self.arrays[key])} steps, joints {len(joints)}"
                )
        dt = self.metrics.get("dt")
        self.dt = float(dt) if isinstance(dt, (int, float)) and dt > 0 and math.isfinite(dt) else DEFAULT_DT

    @property
    def num_states(self) -> int:
        """T+1: the start and one state after each of the T steps."""
        return len(self.arrays["joints"])

    @property
    def dimension(self) -> int:
        return int(self.arrays["joints"].shape[-1])

    @property
    def duration(self) -> float:
        return (self.num_states - 1) * self.dt

    def index(self, step: float) -> int:
        """The state index nearest ``step``, clamped to 0 … T."""
        if not math.isfinite(step):
            return 0 if step < 0 else self.num_states - 1
        return int(min(max(round(step), 0), self.num_states - 1))

    def index_at(self, time: float) -> int:
        """The state at ``time`` [s] after the start (nearest step, clamped)."""
        return self.index(time / self.dt)

    def time_of(self, index: int) -> float:
        return self.index(index) * self.dt

    def frame(self, step: float) -> Frame:
        """The state nearest ``step`` and its metrics."""
        i = self.index(step)
        a = self.arrays
        last = i >= self.num_states - 1
        per_step = lambda key: None if last or key not in a else float(a[key][i])
        return Frame(
            step=i,
            time=i * self.dt,
            joints=a["joints"][i],
            obstacles=a["obstacles"][i],
            target=a["target"][i],
            clearance=float(a["clearance"][i]),
            tracking_error=float(a["tracking_error"][i]),
            z_norm=per_step("z_norm"),
            joint_speed=per_step("joint_speed"),
        )

    def advance(self, step: float, elapsed: float, speed: float = 1.0) -> tuple[float, bool]:
        """Playback: the (fractional) step ``elapsed`` wall seconds after ``step`` at ``speed``
        times real time, and whether the end was reached (playback then stops there)."""
        nxt = step + max(elapsed, 0.0) * max(speed, 0.0) / self.dt
        end = self.num_states - 1
        return (float(end), True) if nxt >= end else (nxt, False)

    def active(self) -> np.ndarray:
        return np.asarray(self.arrays["active"], bool)


def load(path: str | Path) -> Replay:
    """A run folder (holding trajectory.npz) or a trajectory.npz; a refusal is one ConfigError line."""
    path = Path(path)
    if path.is_dir():
        npz = path / "trajectory.npz"
        if not npz.is_file():
            raise ConfigError(f"{path}: no trajectory.npz in this folder (`jaxposture run` writes one)")
    else:
        npz = path
    try:
        with np.load(npz, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise ConfigError(f"{npz}: cannot be read as a trajectory ({error.__class__.__name__}: {error})") from None
    metrics = {}
    beside = npz.parent / "metrics.json"
    if beside.is_file():
        try:
            metrics = json.loads(beside.read_text())
        except (OSError, ValueError) as error:
            raise ConfigError(f"{beside}: cannot be read ({error.__class__.__name__}: {error})") from None
        if not isinstance(metrics, dict):
            raise ConfigError(f"{beside}: expected a JSON object")
    return Replay(arrays, metrics, name=str(path))
