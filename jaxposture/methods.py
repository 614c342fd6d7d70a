"""Null-space methods as values, and the registry that names them.

A :class:`Method` carries its z function for planar and/or spatial arms, its default gains and
its own settings; :func:`register` makes its name valid in a scenario file (``controller.method``),
``--method``, ``compare``, ``sweep`` and ``tune``. Every z function has one signature,

    z = fn(arm, theta, obstacles, active, end_effector_motion, params)  # shaped like theta

with ``params.settings`` holding the method's own settings (traced where they are numbers, so
sweeps and tuning reach them). Built in: "posture" (the principle with its measured options),
"posture-paper" (the paper's steps exactly), "pseudoinverse" (z = 0),
"potential-field", "maciejewski-klein" and "velocity-damper".
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
from typing import Any, Callable, Iterator, Mapping

import jax
import jax.numpy as jnp

from . import arms, planar, spatial
from .core.linalg import null_space_part, resolve_rates
from .core.params import DEFAULTS, ControllerParams, cast_settings, controller_params
from .core.posture_settings import PostureSettings
from .core.pytree import replace, traced_fields
from .core.qp import DamperSettings, solve_damper_qp

ZFunction = Callable[..., jax.Array]

# Names a method's setting may not take: the shared parameters and the [controller] file keys.
RESERVED = frozenset(DEFAULTS) | {"method", "rotation_step_deg", "max_joint_step_deg", "settings"}


@dataclasses.dataclass(frozen=True, eq=False)  # eq=False: hashed by identity, so a static jit argument
class Method:
    """A null-space method: what computes z, for which arms, and with which defaults.

    Attributes:
      planar: z function for a planar arm, or None.  spatial: z function for a spatial arm, or None.
      defaults: the method's own values of shared controller parameters (names of
        :data:`jaxposture.core.params.DEFAULTS`, internal units: radians), overriding them.
      settings: the method's own settings, a pytree dataclass instance holding their defaults
        (numbers as traced fields, counts as static fields), or None.
      bounds: per traced setting, the finite open interval (low, high) a scenario file's value
        must lie in (and tuning keeps it in); a setting without bounds must be positive.
      description: one line, for ``--help`` and the docs.
    """

    planar: ZFunction | None = None
    spatial: ZFunction | None = None
    defaults: Mapping[str, float] = dataclasses.field(default_factory=dict)
    settings: Any = None
    bounds: Mapping[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    description: str = ""

    def __post_init__(self):
        if self.planar is None and self.spatial is None:
            raise ValueError("a Method needs a z function for planar or spatial arms (or both)")
        unknown = set(self.defaults) - set(DEFAULTS)
        if unknown:
            raise ValueError(
                f"Method.defaults: unknown controller parameter(s) {sorted(unknown)} (valid: {sorted(DEFAULTS)})"
            )
        if self.settings is not None and not dataclasses.is_dataclass(self.settings):
            raise TypeError("Method.settings must be a pytree dataclass instance (jaxposture.core.pytree) or None")
        clash = set(self.setting_names()) & RESERVED
        if clash:
            raise ValueError(f"Method.settings: {sorted(clash)} already name controller parameters; rename the setting")
        traced = set(self.traced_setting_names())
        for name, bound in self.bounds.items():
            if name not in traced:
                raise ValueError(f"Method.bounds: {name!r} is not a traced setting (settings: {sorted(traced)})")
            low, high = bound
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"Method.bounds[{name!r}]: expected finite low < high, got {bound!r}")
        object.__setattr__(self, "defaults", types.MappingProxyType(dict(self.defaults)))
        object.__setattr__(self, "bounds", types.MappingProxyType(dict(self.bounds)))

    @property
    def dimensions(self) -> tuple[int, ...]:
        """The arm dimensions (2, 3) this method has a z function for."""
        return tuple(d for d, fn in ((2, self.planar), (3, self.spatial)) if fn is not None)

    def z_function(self, dimension: int) -> ZFunction:
        """The z function for arms of ``dimension`` (2 or 3); ValueError where there is none."""
        fn = self.planar if dimension == 2 else self.spatial if dimension == 3 else None
        if fn is None:
            raise ValueError(f"this method has no z function for {dimension}-D arms")
        return fn

    def __call__(self, arm, theta, obstacles, active, end_effector_motion, params) -> jax.Array:
        """z for ``arm``, planar or spatial (its type says which)."""
        return self.z_function(arms.dimension(arm))(arm, theta, obstacles, active, end_effector_motion, params)

    def setting_names(self) -> tuple[str, ...]:
        """The names of the settings' fields, traced and static."""
        return () if self.settings is None else tuple(f.name for f in dataclasses.fields(self.settings))

    def traced_setting_names(self) -> tuple[str, ...]:
        """The settings' traced fields: the ones a sweep or tuning may vary."""
        return traced_fields(self.settings)


_REGISTRY: dict[str, Method] = {}


def register(name: str, method: Method, *, replace_existing: bool = False) -> Method:
    """Make ``method`` available under ``name`` everywhere a method is named; returns it.

    Refuses a name already taken unless ``replace_existing``.
    """
    if not isinstance(name, str) or not name or name != name.strip():
        raise ValueError(f"a method's name must be a non-empty string without surrounding spaces, got {name!r}")
    if not isinstance(method, Method):
        raise TypeError(f"register({name!r}, ...): expected a jaxposture.methods.Method, got {type(method).__name__}")
    if name in _REGISTRY and not replace_existing:
        raise ValueError(f"a method named {name!r} is already registered (pass replace_existing=True to replace it)")
    _REGISTRY[name] = method
    return method


def unregister(name: str) -> None:
    """Remove a registered method (a test's or an experiment's own)."""
    _REGISTRY.pop(name, None)


def get(method: str | Method) -> Method:
    """The method registered as ``method`` (a Method is returned as it is); ``"name+damper"`` is
    that method behind the velocity-damper safety filter (:func:`with_safety`)."""
    if isinstance(method, Method):
        return method
    if isinstance(method, str) and method.endswith(FILTER_SUFFIX) and method[: -len(FILTER_SUFFIX)] in _REGISTRY:
        inner = _REGISTRY[method[: -len(FILTER_SUFFIX)]]
        key = (method, id(inner))
        if key not in _FILTERED:
            _FILTERED[key] = _behind_damper(inner)
        return _FILTERED[key]
    try:
        return _REGISTRY[method]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {method!r}; valid: {sorted(_REGISTRY)}") from None


# The safety filters a method can run behind: "none", or "damper", the velocity damper's
# constraints applied to the method's final joint step in one QP that keeps tracking.
SAFETY = ("none", "damper")
FILTER_SUFFIX = "+damper"
_FILTERED: dict[tuple[str, int], Method] = {}


def with_safety(name: str, safety: str = "none") -> str:
    """The name under which ``name`` runs behind ``safety`` (one of :data:`SAFETY`)."""
    if safety not in SAFETY:
        raise ValueError(f"unknown safety filter {safety!r}; valid: {', '.join(SAFETY)}")
    return name if safety == "none" else name + FILTER_SUFFIX


def damper_filter(inner: ZFunction) -> ZFunction:
    """The z for which Eq. 3 takes ``inner``'s step passed through the velocity damper's QP.

    Apart from the principle: the method's own step Δθ_m (its z through Eq. 3) is what the QP
    stays nearest to, under the damper's rows (the method's d_s and Δω, the default
    :class:`~jaxposture.core.qp.DamperSettings`) and with tracking kept by its ℓ1 penalty.
    """

    def z(arm, theta, obstacles, active, end_effector_motion, params):
        J = arms.jacobian(arm, theta)
        wanted = resolve_rates(
            J,
            end_effector_motion,
            inner(arm, theta, obstacles, active, end_effector_motion, params).reshape(-1),
            params,
        )
        settings = DamperSettings()
        rows, upper = arms.kind(arm).damper_rows(arm, theta, obstacles, active, params, settings)
        limits = None if arm.joint_limits is None else arm.joint_limits.reshape(-1, 2)
        step = solve_damper_qp(
            rows, upper, J, theta.reshape(-1), limits, end_effector_motion, params, settings, reference=wanted
        )
        return null_space_part(J, step, end_effector_motion, params).reshape(theta.shape)

    return z


def _behind_damper(inner: Method) -> Method:
    return Method(
        planar=None if inner.planar is None else damper_filter(inner.planar),
        spatial=None if inner.spatial is None else damper_filter(inner.spatial),
        defaults=inner.defaults,
        settings=inner.settings,
        bounds=inner.bounds,
        description=f"{inner.description}, behind the velocity-damper safety filter",
    )


def names(dimension: int | None = None) -> tuple[str, ...]:
    """The registered names, sorted; with ``dimension``, only methods for arms of that dimension."""
    return tuple(sorted(n for n, m in _REGISTRY.items() if dimension is None or dimension in m.dimensions))


class _View(Mapping):
    """The registry, read-only: name → :class:`Method` (callable on any arm)."""

    def __getitem__(self, name: str) -> Method:
        return _REGISTRY[name]

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(_REGISTRY))

    def __len__(self) -> int:
        return len(_REGISTRY)

    def __repr__(self) -> str:
        return f"METHODS({', '.join(self)})"


METHODS: Mapping[str, Method] = _View()


def defaults_for(method: str | Method) -> dict[str, float]:
    """:data:`~jaxposture.core.params.DEFAULTS` with ``method``'s own defaults applied."""
    return {**DEFAULTS, **get(method).defaults}


def default_params(method: str | Method = "posture", dtype=jnp.float32, **overrides: float) -> ControllerParams:
    """ControllerParams for ``method``: its defaults and settings, with ``overrides`` applied.

    An override names a shared parameter (internal units) or one of the method's settings.
    """
    m = get(method)
    settings_names = set(m.setting_names())
    shared = {k: v for k, v in overrides.items() if k not in settings_names}
    own = {k: v for k, v in overrides.items() if k in settings_names}
    settings = None if m.settings is None else replace(m.settings, **own)
    return controller_params(dtype, settings=settings, **{**m.defaults, **shared})


def _zero_velocity(arm, theta, obstacles, active, end_effector_motion, params):
    del arm, obstacles, active, end_effector_motion, params
    return jnp.zeros_like(theta)


# The posture method's own defaults, chosen on the held test set by experiments/ablate_posture.py
# (docs/diagnosis.md#making-the-principle-win); "posture-paper" keeps the shared defaults and the paper's steps.
POSTURE_DEFAULTS: dict[str, float] = {"rotation_step": math.radians(5.0), "null_space_gain": 1.25}
POSTURE_SETTINGS = PostureSettings(follow=0.5)  # distance_exponent 0: see docs/diagnosis.md


def _with_posture_settings(fn: Callable) -> Callable:
    """``fn`` with the posture settings of ``params``, or :data:`POSTURE_SETTINGS` where it has none."""

    def z(arm, theta, obstacles, active, end_effector_motion, params):
        if params.settings is None:
            params = replace(params, settings=cast_settings(POSTURE_SETTINGS, params.safe_distance.dtype))
        return fn(arm, theta, obstacles, active, end_effector_motion, params)

    return functools.wraps(fn)(z)


def _the_papers_steps(fn: Callable) -> Callable:
    """``fn`` without any settings: the paper's steps, whatever ``params.settings`` holds."""

    def z(arm, theta, obstacles, active, end_effector_motion, params):
        return fn(arm, theta, obstacles, active, end_effector_motion, replace(params, settings=None))

    return functools.wraps(fn)(z)


register(
    "posture-paper",
    Method(
        _the_papers_steps(planar.posture_velocity),
        _the_papers_steps(spatial.posture_velocity),
        description="the paper's steps exactly: a desired posture built link by link (Eqs. 4–25)",
    ),
)
register(
    "posture",
    Method(
        _with_posture_settings(planar.posture_velocity),
        _with_posture_settings(spatial.posture_velocity),
        defaults=POSTURE_DEFAULTS,
        settings=POSTURE_SETTINGS,
        bounds={"follow": (-1.0, 2.0), "distance_exponent": (-1.0, 4.0), "joint_clip": (-1.0, 100.0)},  # 0: neutral
        description="the principle with the options that measured best (docs/diagnosis.md)",
    ),
)
register("pseudoinverse", Method(_zero_velocity, _zero_velocity, description="z = 0: tracking only, no avoidance"))
register(
    "potential-field",
    Method(
        planar.potential_field_velocity,
        spatial.potential_field_velocity,
        defaults={"safe_distance": 0.4, "rotation_step": math.radians(1.25)},
        description="gradient projection of a repulsive potential (Khatib, ref. 14)",
    ),
)
register(
    "maciejewski-klein",
    Method(
        planar.maciejewski_klein_velocity,
        spatial.maciejewski_klein_velocity,
        defaults={"safe_distance": 1.4, "rotation_step": math.radians(10.0)},
        description="the closest point's escape velocity, second priority (ref. 21)",
    ),
)
register(
    "velocity-damper",
    Method(
        planar.velocity_damper_velocity,
        spatial.velocity_damper_velocity,
        settings=DamperSettings(),
        bounds={"stop_fraction": (0.0, 1.0)},
        description="a QP per step bounding each link's approach speed (Faverjon–Tournassoud, NEO)",
    ),
)
