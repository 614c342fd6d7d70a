"""The posture method's own settings: options beyond the paper's steps, measured in docs/diagnosis.md."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .params import ControllerParams
from .pytree import pytree_dataclass, static_field


@pytree_dataclass
class PostureSettings:
    """Options of the posture principle; each one's neutral value gives the paper's step exactly.

    Attributes:
      follow: () α; before its escape, each link of the backward pass is turned by α of the way
        toward where its proximal joint was (FABRIK's backward reach, Aristidou & Lasenby 2011),
        so the reshaping fades along the chain; 0 is Sect. 3's pure translation [1].
      distance_exponent: () p; Δω_i of Eq. 20 is scaled by (d_s / d_ij)^p, d_ij floored at
        d_s/20, so the escape grows as the link closes in (Δω scheduled by distance); 0 is Eq. 20 [1].
      joint_clip: () c; each entry of z is saturated at c · the joint-step bound before Eq. 3,
        so one joint's large reshaping cannot use up the budget of every escape; 0 or less is off [1].
      substeps: static; the backward pass is run this many times per control step, each on
        1/substeps of ẋ_e and Δω from the posture the previous one desired; 1 is the paper.
    """

    follow: jax.Array = 0.0  # type: ignore[assignment]
    distance_exponent: jax.Array = 0.0  # type: ignore[assignment]
    joint_clip: jax.Array = 0.0  # type: ignore[assignment]
    substeps: int = static_field(default=1)


def posture_settings(params: ControllerParams) -> PostureSettings | None:
    """The PostureSettings in ``params``, or None (the paper's steps); refuses another method's."""
    chosen = params.settings
    if chosen is None or isinstance(chosen, PostureSettings):
        return chosen
    raise TypeError(f"the posture method needs PostureSettings, got {type(chosen).__name__}")


def scheduled_closeness(closeness: jax.Array, d: jax.Array, safe_distance: jax.Array, exponent) -> jax.Array:
    """Eq. 20's factor times (d_s / max(d, d_s/20))^p; ``exponent`` None leaves it as the paper's."""
    if exponent is None:
        return closeness
    return closeness * (safe_distance / jnp.maximum(d, safe_distance / 20.0)) ** exponent


def clip_joints(z: jax.Array, params: ControllerParams, settings: PostureSettings | None) -> jax.Array:
    """z with each entry saturated at joint_clip · max_joint_step (unchanged where joint_clip is 0 or no settings)."""
    if settings is None:
        return z
    bound = settings.joint_clip * params.max_joint_step
    return jnp.where(settings.joint_clip > 0, jnp.clip(z, -bound, bound), z)
