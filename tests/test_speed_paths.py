"""The control step's speed paths agree with the reference computations they replace.

* ``geometry.turning_terms`` (lever and sine of the escape normal, no witness points) against
  :func:`geometry.escape_terms` (itself checked against the full signed distance and shapely).
* :func:`posture.escape_angles` against Eq. (18)/(20) written out from escape_terms, as the
  control step computed them before.
* ``numerics.wrap_by_rounding`` against :func:`numerics.wrap_angle`.
* the polygons' edge rows made once (``geometry.edge_rows``) against each pair's own.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from shapely.geometry import MultiPoint

from jaxposture.core import numerics
from jaxposture.planar import geometry, posture


def _pairs(n=3000, seed=0, vertices=8):
    """Random segments against random convex polygons (either winding, padded to ``vertices``)."""
    rng = np.random.default_rng(seed)
    polys = []
    for _ in range(n):
        hull = np.asarray(MultiPoint(rng.normal(size=(rng.integers(3, vertices + 1), 2))).convex_hull.exterior.coords)[
            :-1
        ]
        hull = hull[::-1] if rng.random() < 0.5 else hull
        polys.append(np.concatenate([hull, np.repeat(hull[-1:], vertices - len(hull), 0)]))
    p0 = rng.normal(size=(n, 2)) * 1.5
    p1 = p0 + rng.normal(size=(n, 2))
    p1[:100] = p0[:100]  # points
    return jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(np.array(polys))


def test_turning_terms_match_escape_terms():
    p0, p1, V = _pairs()
    d, lever, sine_num, sine_den = map(np.asarray, jax.jit(jax.vmap(geometry.turning_terms))(p0, p1, V))
    ed, hx, hy, nx, ny = map(np.asarray, jax.jit(jax.vmap(geometry.escape_terms))(p0, p1, V))
    p0, p1 = np.asarray(p0), np.asarray(p1)  # the checks below on the host, not op by op in JAX
    np.testing.assert_allclose(d, ed, atol=1e-12)  # float64
    sep = np.asarray(ed > 1e-9)
    assert sep.sum() > 1000 and (~sep).sum() > 300  # both regimes are exercised
    assert np.all((lever >= 0) & (lever <= 1))
    s = p1 - p0
    h = p1 - lever[:, None] * s  # h = p1 - lever s
    np.testing.assert_allclose(h, np.stack([hx, hy], -1), atol=1e-9)
    length = np.linalg.norm(s, axis=1)
    line = length > 0
    sine = (s[:, 0] * ny - s[:, 1] * nx) / np.where(line, length, 1.0)  # ŝ × n̂
    np.testing.assert_allclose(sine_num[line] / sine_den[line], sine[line], atol=1e-9)


def _per_polygon(fn, p0, p1, vertices, rows):
    """fn of one segment against polygons (P, V, 2), with the polygons' edge rows made once (as
    posture.escape_angles and the damper do) or not (None)."""
    return jax.vmap(fn, in_axes=(None, None, 0, None if rows is None else 1))(p0, p1, vertices, rows)


def _both_ways(fn):
    return jax.jit(
        jax.vmap(
            lambda a, b, v: (_per_polygon(fn, a, b, v, None), _per_polygon(fn, a, b, v, geometry.edge_rows(v))),
            in_axes=(0, 0, None),
        )
    )


def test_edge_rows_give_the_same_values():
    """The edge rows are only a faster route: the same values, up to the rounding of a row made in
    a kernel of its own (XLA may then contract a multiply-add differently; a moment of size up to
    11 here is at most 9e-16 apart, an ulp or so). (Derivatives cannot differ: the JVP rules take
    the rows' value only, and differentiate closed forms of the vertices.) Four zero-length
    segments and twenty segments, each against the same 24 polygons."""
    p0, p1, V = _pairs(n=120, seed=3, vertices=4)
    pick = np.r_[0:4, 100:120]  # _pairs makes its first 100 segments points
    p0, p1, V = p0[pick], p1[pick], V[pick]
    point = np.asarray(jnp.all(p0 == p1, axis=1))[:, None] & np.ones(len(pick), bool)  # (segment, polygon)
    for fn in (geometry.turning_terms, geometry.escape_terms):
        without, with_rows = map(lambda xs: [np.asarray(x) for x in xs], _both_ways(fn)(p0, p1, V))
        d = without[0]
        assert 50 < np.sum(d <= 0) < d.size - 200 and np.sum(point) == 4 * len(pick)  # contact, clear, points
        for i, (a, b) in enumerate(zip(without, with_rows)):
            if fn is geometry.turning_terms and i == 1:  # a point's lever is arbitrary: h = p1 either way
                a, b = a[~point], b[~point]
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-14)  # float64


# One compiled program per dtype for all the contact cases (eager dispatch compiled every primitive).
_turning_gradient = jax.jit(jax.grad(lambda *x: sum(geometry.turning_terms(*x)), argnums=(0, 1, 2)))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_turning_terms_have_finite_gradients_at_contact(dtype):
    square = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], dtype)
    cases = [([1.0, 0.5], [2.0, 0.5]), ([0.5, 0.5], [0.5, 0.5]), ([1.0, 1.0], [2.0, 2.0]),
             ([0.2, 0.5], [1.5, 0.5]), ([2.0, 1.0], [2.0, 1.0]), ([1.0, 2.0], [3.0, 0.0])]  # fmt: skip
    for a, b in cases:
        a, b = jnp.asarray(a, dtype), jnp.asarray(b, dtype)
        grads = _turning_gradient(a, b, square)
        assert all(g.dtype == dtype and np.all(np.isfinite(g)) for g in grads), (a, b)


def _reference_escape_angles(pivot, orientation, vertices, active, radius, safe_distance, rotation_step):
    """Eqs. (18), (20) from escape_terms' witness point and normal: lever = ‖A - h‖."""
    dist, hx, hy, nx, ny = jax.vmap(geometry.escape_terms, in_axes=(None, None, 0))(
        pivot - orientation, pivot, vertices
    )
    d = dist - radius
    lever = jnp.sqrt((pivot[0] - hx) ** 2 + (pivot[1] - hy) ** 2)
    grad = -2.0 * lever * (orientation[0] * ny - orientation[1] * nx) / jnp.sum(orientation**2)
    closeness = 1.0 - (jnp.maximum(d, 0.0) / safe_distance) ** 2
    near = (d < safe_distance) & active
    return jnp.where(near, grad * closeness * rotation_step, 0.0), jnp.where(active, d, jnp.inf)


@pytest.mark.parametrize("dtype, atol", [(jnp.float64, 1e-12), (jnp.float32, 5e-5)])
def test_escape_angles_match_eq18_from_escape_terms(dtype, atol):
    """Links of length 0.5-2 around eight polygons, a third of them within d_s, some inside."""
    rng = np.random.default_rng(1)
    _, _, V = _pairs(8, seed=2)
    V = jnp.asarray(np.asarray(V) * 1.5, dtype)
    active = jnp.asarray([True] * 7 + [False])
    n = 4000
    angle = rng.uniform(-np.pi, np.pi, n)
    orientation = rng.uniform(0.5, 2.0, (n, 1)) * np.stack([np.cos(angle), np.sin(angle)], -1)
    pivot = rng.uniform(-4, 4, (n, 2))
    args = (jnp.asarray(pivot, dtype), jnp.asarray(orientation, dtype))
    params = (V, active, dtype(0.05), dtype(0.7), dtype(0.17))
    fast = jax.jit(jax.vmap(lambda a, o: posture.escape_angles(a, o, *params)))(*args)
    reference = jax.jit(jax.vmap(lambda a, o: _reference_escape_angles(a, o, *params)))(*args)
    acting = np.asarray(reference[0] != 0)
    assert acting.mean() > 0.03 and np.any(np.asarray(reference[1]) < 0)
    np.testing.assert_allclose(fast[1], reference[1], atol=1e-12 if dtype == jnp.float64 else 1e-6)
    np.testing.assert_allclose(fast[0], reference[0], atol=atol)  # angles up to 2 Δω = 0.34 rad


@jax.jit
def _wrap_both(x):
    """Both wraps and the fast one's derivative, as one program (as the control step runs them,
    compiled; eager dispatch compiled every primitive separately)."""
    return numerics.wrap_by_rounding(x), numerics.wrap_angle(x), jax.vmap(jax.grad(numerics.wrap_by_rounding))(x)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_wrap_by_rounding_matches_wrap_angle(dtype):
    pi = float(np.asarray(np.pi, dtype))  # π rounded to dtype
    x = jnp.asarray(np.concatenate([np.linspace(-20, 20, 40001), [np.pi, -np.pi, pi, -pi, 0.0]]), dtype)
    fast, reference, slope = _wrap_both(x)
    assert fast.dtype == reference.dtype == dtype
    gap = np.abs(np.asarray(fast, np.float64) - np.asarray(reference, np.float64))
    gap = np.minimum(gap, 2 * np.pi - gap)  # equal as angles (±π are the same angle)
    np.testing.assert_array_less(gap, 8 * np.finfo(dtype).eps * 20)
    assert np.all((np.asarray(fast) > -pi) & (np.asarray(fast) <= pi))  # (-π, π]
    small = np.abs(np.asarray(x)) < 3.0
    np.testing.assert_array_equal(np.asarray(fast)[small], np.asarray(x)[small])  # exact there
    np.testing.assert_array_equal(slope, 1.0)
