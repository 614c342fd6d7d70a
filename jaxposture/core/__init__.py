"""The shared numeric core, below both arm kinds: NaN-safe helpers, pytrees, parameters, J⁺ and
Eq. 3's rate resolution, the velocity damper's QP, and how the package compiles its programs."""
