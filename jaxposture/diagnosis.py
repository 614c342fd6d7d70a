"""Why an episode fails: a rollout that keeps what the summary throws away, and its reading.

:func:`record` runs one planar episode as :func:`jaxposture.rollout.rollout` does (the same
:func:`~jaxposture.step.posture_step`, so the same trajectory) and keeps, per step, every
link–polygon clearance, the null-space share the joint-step bound left, and, for the paper's
method, the two escape angles that Eq. 21 compromised between on each link. :func:`classify`
reads one such record on the host and says where, against what and after what the arm failed.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .core.numerics import safe_sqrt
from .core.params import ControllerParams
from .planar.kinematics import PlanarArm, end_effector
from .planar.obstacles import pair_clearances
from .planar.posture import backward_pass
from .scene import Scene
from .step import posture_step


class Record(NamedTuple):
    """Per-step record of one planar episode (T steps, T+1 states, n links, P polygon slots).

    Attributes:
      theta: (T+1, n) relative joint angles [rad].
      clearance: (T+1, n, P) clearance of every link from every polygon (inf for padding) [length].
      tracking_error: (T+1,) ‖x_e - target‖ [length].
      share: (T,) the null-space share s of each step (0: the joint-step budget was spent on tracking).
      strongest_positive, strongest_negative: (T, n) Eq. 21's two terms per link [rad] (0 where none).
    """

    theta: jax.Array
    clearance: jax.Array
    tracking_error: jax.Array
    share: jax.Array
    strongest_positive: jax.Array
    strongest_negative: jax.Array


def record(scene: Scene, params: ControllerParams, method="posture") -> Record:
    """:class:`Record` of one planar episode under ``method`` (static); the escape angles are
    the paper's backward pass at each step's end-effector motion, whatever ``method`` is."""
    if not isinstance(scene.arm, PlanarArm):
        raise TypeError("diagnosis.record takes planar scenes")
    obstacles = scene.obstacles

    def measure(theta, k):
        c = pair_clearances(scene.arm, theta, obstacles.at(k * scene.dt), obstacles.active)
        e = safe_sqrt(jnp.sum((end_effector(scene.arm, theta) - scene.targets[k]) ** 2))
        return c, e

    def step(theta, k):
        vertices = obstacles.at(k * scene.dt)
        theta_next, info = posture_step(
            scene.arm, vertices, obstacles.active, theta, scene.targets[k], scene.targets[k + 1], params, method
        )
        passed = backward_pass(scene.arm, theta, vertices, obstacles.active, info.end_effector_motion, params)
        c, e = measure(theta_next, k + 1)
        return theta_next, (
            theta_next,
            c,
            e,
            info.null_space_share,
            passed.strongest_positive,
            passed.strongest_negative,
        )

    c0, e0 = measure(scene.theta0, 0)
    _, (theta, c, e, share, positive, negative) = jax.lax.scan(step, scene.theta0, jnp.arange(scene.num_steps))
    return Record(
        theta=jnp.concatenate([scene.theta0[None], theta]),
        clearance=jnp.concatenate([c0[None], c]),
        tracking_error=jnp.concatenate([e0[None], e]),
        share=share,
        strongest_positive=positive,
        strongest_negative=negative,
    )


# How a failure is read (host-side, one episode).
WINDOW = 30  # steps before the failure that "before contact" looks at
SPENT = 0.5  # a mean share below this before the failure: the budget went to tracking first
CANCELLED = 0.25  # |pos + neg| below this fraction of the larger: two escapes cancelled
TRACKING_BOUND = 1e-3  # of the arm's length: the tracking test of success


def sign_changes(theta: np.ndarray) -> int:
    """Sign changes along the relative angles θ_2 … θ_n (|θ| ≤ 1e-3 rad counts as no sign)."""
    signs = np.sign(np.where(np.abs(theta[1:]) > 1e-3, theta[1:], 0.0))
    signs = signs[signs != 0]
    return int(np.sum(signs[1:] != signs[:-1]))


def classify(rec, velocities: np.ndarray, reach: float) -> dict | None:
    """What one episode's :class:`Record` (NumPy arrays) shows, or None when it succeeded.

    Args:
      rec: the record, as NumPy arrays.  velocities: (P, 2) each polygon's velocity.
      reach: the arm's length (the tracking test is error ≤ 1e-3 of it).

    Returns a dict: ``kind`` ("collision" or "tracking"), ``step`` (the first contact, or the
    first step beyond the tracking bound), ``link`` (1-based link that touches first, None for
    tracking), ``base_link`` (link 1 or 2), ``moving`` (the polygon it touches moves),
    ``folds_start`` / ``folds_before`` (sign changes of the relative angles at step 0 and at the
    failure), ``fold_rate`` (their growth per 100 steps), ``share_before`` (the mean null-space
    share s over the :data:`WINDOW` steps before it), ``bound_binds`` (the fraction of those steps
    with s < 1), ``cancelled`` (Eq. 21 cancelled
    two opposite escapes of the touching link in one of those steps).
    """
    contact = np.nonzero(np.min(rec.clearance, axis=(1, 2)) <= 0)[0]
    beyond = np.nonzero(rec.tracking_error > TRACKING_BOUND * reach)[0]
    if contact.size == 0 and beyond.size == 0:
        return None
    collision = contact.size > 0
    step = int(contact[0] if collision else beyond[0])
    link = polygon = None
    if collision:
        link, polygon = np.unravel_index(np.argmin(rec.clearance[step]), rec.clearance[step].shape)
    window = slice(max(step - WINDOW, 0), max(step, 1))
    folds_start, folds_before = sign_changes(rec.theta[0]), sign_changes(rec.theta[step])
    cancelled = False
    if link is not None:
        pos, neg = rec.strongest_positive[window, link], rec.strongest_negative[window, link]
        both = (pos > 0) & (neg < 0)
        cancelled = bool(np.any(both & (np.abs(pos + neg) < CANCELLED * np.maximum(pos, -neg))))
    return {
        "kind": "collision" if collision else "tracking",
        "step": step,
        "link": None if link is None else int(link) + 1,
        "base_link": link is not None and int(link) < 2,
        "moving": polygon is not None and bool(np.any(velocities[polygon] != 0)),
        "folds_start": folds_start,
        "folds_before": folds_before,
        "fold_rate": 100.0 * (folds_before - folds_start) / max(step, 1),
        "share_before": float(np.mean(rec.share[window])),
        "bound_binds": float(np.mean(rec.share[window] < 1.0)),
        "cancelled": cancelled,
    }


CAUSES = ("tracking", "base links", "moving obstacle", "cancelled escapes", "budget spent", "folding", "other")


def cause(failure: dict) -> str:
    """One cause per failure, the first of :data:`CAUSES` that its record shows."""
    if failure["kind"] == "tracking":
        return "tracking"
    if failure["base_link"]:
        return "base links"
    if failure["moving"]:
        return "moving obstacle"
    if failure["cancelled"]:
        return "cancelled escapes"
    if failure["share_before"] < SPENT:
        return "budget spent"
    if failure["folds_before"] > failure["folds_start"]:
        return "folding"
    return "other"
