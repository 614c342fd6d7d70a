"""Strict JAX settings for the whole suite (as in diffrax/equinox).

float64 is enabled so that oracles can be matched tightly; tests that check
float32 behaviour cast their inputs explicitly and state a float32 tolerance.
"""

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
