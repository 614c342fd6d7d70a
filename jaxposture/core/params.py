"""Controller parameters: every number a user may sweep or tune, as traced leaves."""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp

from .pytree import pytree_dataclass, replace


@pytree_dataclass
class ControllerParams:
    """Parameters of one control step. All fields are traced: new values never recompile.

    Attributes:
      safe_distance: () d_s, clearance below which a link is rotated away (Eq. 20) [length].
      rotation_step: () or (n,) Δω_i, escape rotation per step (Eq. 20) [rad].
      null_space_gain: () gain on z before the null-space projection of Eq. 3 [1].
      tracking_gain: () feedback gain on the end-effector error; 1 is dead-beat [1].
      damping: () largest damping λ of the damped least-squares J⁺ near singularities [length].
      singular_threshold: () smallest singular value of J below which damping turns on [length].
      max_joint_step: () bound on |Δθ_i| per control step [rad].
      settings: the method's own settings (a pytree dataclass of numbers, or None), see
        :class:`jaxposture.methods.Method`.
    """

    safe_distance: jax.Array
    rotation_step: jax.Array
    null_space_gain: jax.Array
    tracking_gain: jax.Array
    damping: jax.Array
    singular_threshold: jax.Array
    max_joint_step: jax.Array
    settings: Any = None


# The shared defaults; docs/methods.md has the measurement behind them.
DEFAULTS = dict(
    safe_distance=0.7,
    rotation_step=math.radians(10.0),
    null_space_gain=1.5,
    tracking_gain=1.0,
    damping=0.05,
    singular_threshold=0.1,
    max_joint_step=math.radians(2.0),
)


def cast_settings(settings: Any, dtype) -> Any:
    """``settings`` with every floating-point leaf as a ``dtype`` array (static fields untouched)."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype), settings)


def controller_params(dtype=jnp.float32, settings: Any = None, **overrides: float) -> ControllerParams:
    """ControllerParams from :data:`DEFAULTS`, with ``overrides`` (same names) applied.

    ``settings`` (a method's own settings, see :class:`jaxposture.methods.Method`) is cast to
    ``dtype`` and kept; :func:`jaxposture.methods.default_params` fills it from a method's name.
    """
    unknown = set(overrides) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"unknown controller parameter(s): {sorted(unknown)}")
    values = {**DEFAULTS, **overrides}
    params = ControllerParams(**{k: jnp.asarray(v, dtype) for k, v in values.items()})
    return params if settings is None else replace(params, settings=cast_settings(settings, dtype))
