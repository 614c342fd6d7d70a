"""3-D posture generation: Eq. 23 by hand against autodiff, and the velocity's invariants.

Most checks use spheres as the obstacle (exact and trivial distance), through the ``distance``
argument; the convex-polyhedron path of geometry3d is checked at the end.

The suite is compile-bound: device work goes through module-level jitted functions (eager calls
compile op by op), except where a test compares against eager on purpose.
"""

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxposture as jp
from jaxposture.core.params import controller_params
from jaxposture.spatial import kinematics as spatial
from jaxposture.spatial import obstacles as spatial_obstacles
from jaxposture.spatial import posture as posture3d


def _safe_norm(v):
    sq = jnp.sum(v * v)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def sphere_terms(p0, p1, sphere):
    """Stand-in pair function: (d, h, normal) of segment [p0, p1] and a sphere (centre, radius)."""
    centre, radius = sphere
    seg = p1 - p0
    seg_sq = jnp.dot(seg, seg)
    t = jnp.clip(jnp.dot(centre - p0, seg) / jnp.where(seg_sq > 0, seg_sq, 1.0), 0.0, 1.0)
    h = p0 + t * seg
    gap = _safe_norm(h - centre)
    # A normal for h = centre (the centre on the segment): any unit vector across the segment.
    x_axis, y_axis = jnp.eye(3, dtype=seg.dtype)[:2]
    helper = jnp.where(jnp.abs(seg[0]) < 0.9 * _safe_norm(seg), x_axis, y_axis)
    side = jnp.cross(seg, helper)
    side = side / jnp.where(_safe_norm(side) > 0, _safe_norm(side), 1.0)
    normal = jnp.where(gap > 0, (h - centre) / jnp.where(gap > 0, gap, 1.0), side)
    return gap - radius, h, normal


def _spheres(centres, radii):
    return jnp.asarray(centres, jnp.float64).reshape(-1, 3), jnp.asarray(radii, jnp.float64).reshape(-1)


PARAMS = controller_params(jnp.float64)
ARM = spatial.SpatialArm(lengths=jnp.array([1.2, 1.1, 1.0, 0.9, 0.8, 0.7, 0.6]), base=jnp.zeros(3))
THETA = jnp.array([[0.3, 0.4], [0.5, 0.8], [-0.4, 0.35], [0.2, 0.3], [0.6, -0.3], [-0.2, 0.4], [0.1, 0.3]])
NOWHERE = _spheres([[0.0, 0.0, 100.0], [0.0, 0.0, -100.0]], [0.1, 0.1])  # P = 2 everywhere

velocity = jax.jit(functools.partial(posture3d.posture_velocity, distance=sphere_terms))
orientations = jax.jit(functools.partial(posture3d.desired_orientations, distance=sphere_terms))
clearance = jax.jit(functools.partial(spatial_obstacles.clearance, distance=sphere_terms))
joint_angles = jax.jit(spatial.joint_angles)
joint_positions = jax.jit(spatial.joint_positions)
link_vectors = jax.jit(spatial.link_vectors)
end_effector = jax.jit(spatial.end_effector)
link_distance = jax.jit(lambda p0, p1, s: jax.vmap(sphere_terms, in_axes=(None, None, 0))(p0, p1, s)[0])


@functools.partial(jax.jit, static_argnames="link")
def _beside(arm, theta, link, offset, radius=0.2):
    """Two spheres: one ``offset`` off the middle of ``link`` (0-based), perpendicular, one far."""
    H = spatial.joint_positions(arm, theta)
    O = H[link + 1] - H[link]
    side = jnp.cross(O, jnp.array([0.3, -0.5, 0.8]))
    side = side / jnp.linalg.norm(side)
    centre = (H[link] + H[link + 1]) / 2 + (offset + radius) * side
    return _spheres(jnp.stack([centre, jnp.array([0.0, 0.0, 100.0])]), [radius, 0.1])


@jax.jit
@functools.partial(jax.vmap, in_axes=(0, 0, 0, 0))
def _grad_eq19(angles, pivot, lever, k):
    return jax.grad(posture3d.squared_distance)(angles, pivot, lever, k)


_directions = jax.jit(jax.vmap(spatial.direction))


@jax.jit
@functools.partial(jax.vmap, in_axes=(0, 0, 0, 0))
def _eq23_by_hand(orientation, lever, normal, axis):
    """Eq. 23 by hand and the tilt axis the velocity uses, for a batch (one program)."""
    used = posture3d.tilt_axis(orientation, jnp.array([1.0, 0, 0]))
    return posture3d.scaled_gradient(orientation, lever, normal, axis), used


def test_eq23_by_hand_matches_grad_of_the_rotated_distance():
    rng = np.random.default_rng(0)
    m = 200
    length = rng.uniform(0.5, 3.0, m)
    angles = np.stack([rng.uniform(-np.pi, np.pi, m), rng.uniform(0.05, np.pi - 0.05, m)], axis=1)
    pivot, k = rng.normal(size=(m, 3)), 3 * rng.normal(size=(m, 3))
    lever = rng.uniform(0.0, 1.0, m) * length
    grad = _grad_eq19(jnp.asarray(angles), jnp.asarray(pivot), jnp.asarray(lever), jnp.asarray(k))
    # All m at once (elementwise, as one at a time): O, h, d and the axis on the host.
    O = length[:, None] * np.asarray(_directions(jnp.asarray(angles[:, 0]), jnp.asarray(angles[:, 1])))
    h = pivot - (lever / length)[:, None] * O
    d = np.linalg.norm(h - k, axis=1)
    axis = np.stack([-np.sin(angles[:, 0]), np.cos(angles[:, 0]), np.zeros(m)], axis=1)  # R_z(θ̃_1) ŷ
    by_hand, used = _eq23_by_hand(
        jnp.asarray(O), jnp.asarray(lever), jnp.asarray((h - k) / d[:, None]), jnp.asarray(axis)
    )
    np.testing.assert_allclose(by_hand * (d * length)[:, None], grad, rtol=1e-9, atol=1e-12)
    # The axis the velocity uses agrees away from the pole, to the √ε / sin θ̃_2 of its blend.
    np.testing.assert_allclose(used, axis, atol=1e-6)


def test_eq23_matches_derivative_of_the_true_sphere_distance():
    """Envelope theorem: turning the link about its distal end changes d² as Eq. 23 says."""
    rng = np.random.default_rng(1)
    sphere = (jnp.array([0.3, -0.2, 0.5]), jnp.asarray(0.4))

    @jax.jit
    def terms(angles, length, pivot):
        """d, Eq. 23 by hand and autodiff's ∂(d²)/∂θ̃, in one program."""

        def d_sq(a):
            return sphere_terms(pivot - length * spatial.direction(a[0], a[1]), pivot, sphere)[0] ** 2

        O = length * spatial.direction(angles[0], angles[1])
        d, h, normal = sphere_terms(pivot - O, pivot, sphere)
        axis = jnp.array([-jnp.sin(angles[0]), jnp.cos(angles[0]), 0.0])
        by_hand = posture3d.scaled_gradient(O, jnp.linalg.norm(pivot - h), normal, axis) * d * length
        return d, by_hand, jax.grad(d_sq)(angles)

    checked = 0
    while checked < 50:
        pivot = jnp.asarray(rng.uniform(-2, 2, 3))
        length = rng.uniform(0.5, 2.0)
        angles = jnp.asarray([rng.uniform(-np.pi, np.pi), rng.uniform(0.1, np.pi - 0.1)])
        d, by_hand, d_sq_grad = terms(angles, length, pivot)
        if d < 0.05:
            continue
        np.testing.assert_allclose(by_hand, d_sq_grad, rtol=1e-6, atol=1e-9)
        checked += 1


@pytest.mark.parametrize("straight", [False, True])
def test_without_obstacles_and_motion_the_posture_is_kept(straight):
    theta = THETA.at[:, 1].set(0.0) if straight else THETA  # straight: every θ_2 = 0 (singular)
    z = velocity(ARM, theta, NOWHERE, jnp.array([True, True]), jnp.zeros(3), PARAMS)
    assert z.shape == (7, 2)
    np.testing.assert_allclose(z, 0.0, atol=1e-7)


def test_without_obstacles_the_distal_links_keep_their_orientation_and_the_base_stays():
    motion = jnp.array([-0.02, 0.01, 0.015])
    O_d, closest = map(np.asarray, orientations(ARM, THETA, NOWHERE, jnp.array([True, True]), motion, PARAMS))
    O = np.asarray(link_vectors(ARM, THETA))  # host arithmetic below: no op compiles
    np.testing.assert_allclose(O_d[2:], O[2:], atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(O_d, axis=1), ARM.lengths, atol=1e-12)
    assert np.all(np.isinf(closest[:2])) and np.all(closest[2:] > 50)
    z = velocity(ARM, THETA, NOWHERE, jnp.array([True, True]), motion, PARAMS)
    theta_z = np.asarray(THETA) + np.asarray(z)
    # θ + z realises the translated posture: the end-effector moves by ẋ_e, the base stays.
    moved = np.asarray(end_effector(ARM, theta_z)) - np.asarray(end_effector(ARM, THETA))
    np.testing.assert_allclose(moved, motion, atol=1e-7)
    np.testing.assert_allclose(np.asarray(link_vectors(ARM, theta_z))[2:], O[2:], atol=1e-7)


@pytest.mark.parametrize("link", [4, 6])
def test_a_link_near_an_obstacle_turns_away(link):
    spheres = _beside(ARM, THETA, link, offset=0.2)
    active = jnp.array([True, True])
    H = np.asarray(joint_positions(ARM, THETA))  # host arithmetic below: no op compiles
    O = H[1:] - H[:-1]
    O_d, closest = map(np.asarray, orientations(ARM, THETA, spheres, active, jnp.zeros(3), PARAMS))
    # The link is first translated by ẋ_{i+1} = Σ_{j>i} (O_j - O_j^d) (Eq. 5 with ẋ_e = 0),
    # then turned about its distal end.
    pivot = H[link + 1] + np.sum(O[link + 1 :] - O_d[link + 1 :], axis=0)
    before = link_distance(pivot - O[link], pivot, spheres)[0]
    after = link_distance(pivot - O_d[link], pivot, spheres)[0]
    np.testing.assert_allclose(closest[link], before, atol=1e-12)
    if link == 6:
        np.testing.assert_allclose(before, 0.2, atol=1e-12)  # the last link is not translated
    assert after > before + 0.01, (before, after)
    # A padded (inactive) slot never acts.
    z_padded = velocity(ARM, THETA, spheres, jnp.array([False, True]), jnp.zeros(3), PARAMS)
    np.testing.assert_allclose(z_padded, 0.0, atol=1e-7)
    # Beyond d_s nothing turns.
    far = velocity(ARM, THETA, _beside(ARM, THETA, link, offset=0.75), active, jnp.zeros(3), PARAMS)
    np.testing.assert_allclose(far, 0.0, atol=1e-7)


@jax.jit
def _loss_grad(theta, spheres, params):
    def loss(th, p):
        motion = jnp.array([0.01, 0.0, 0.0])
        z = posture3d.posture_velocity(ARM, th, spheres, jnp.array([True, True]), motion, p, sphere_terms)
        return jnp.sum(z**2)

    return jax.grad(loss, argnums=(0, 1))(theta, params)


def test_values_and_gradients_are_finite_at_contact_inside_at_ds_and_straight():
    straight = THETA.at[:, 1].set(0.0)
    for theta in (THETA, straight):
        for offset in (0.0, -0.1, 0.7, 0.3):  # touching, penetrating, exactly at d_s, near
            spheres = _beside(ARM, theta, 4, offset)
            z = velocity(ARM, theta, spheres, jnp.array([True, True]), jnp.zeros(3), PARAMS)
            g_theta, g_params = _loss_grad(theta, spheres, PARAMS)
            assert np.all(np.isfinite(z)), offset
            assert np.all(np.isfinite(g_theta)), offset
            assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g_params)), offset
        assert np.isfinite(g_params.safe_distance)
    # Centre exactly on the link axis (no direction from h - k): the fallback normal acts.
    H = np.asarray(joint_positions(ARM, THETA))
    on_axis = _spheres([(H[4] + H[5]) / 2, [0.0, 0.0, 100.0]], [0.1, 0.1])
    assert np.all(np.isfinite(velocity(ARM, THETA, on_axis, jnp.array([True, True]), jnp.zeros(3), PARAMS)))
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(_loss_grad(THETA, on_axis, PARAMS)))


def test_vmap_equals_a_loop_and_jit_equals_eager():
    rng = np.random.default_rng(2)
    thetas = THETA[None] + jnp.asarray(rng.normal(scale=0.1, size=(3, 7, 2)))
    spheres = _beside(ARM, THETA, 4, offset=0.1)
    active, motion = jnp.array([True, True]), jnp.array([0.01, -0.02, 0.0])
    batched = jax.jit(jax.vmap(velocity, in_axes=(None, 0, None, None, None, None)))(
        ARM, thetas, spheres, active, motion, PARAMS
    )
    for theta, z in zip(thetas, batched):
        np.testing.assert_allclose(z, velocity(ARM, theta, spheres, active, motion, PARAMS), atol=1e-12)
    eager = posture3d.posture_velocity(ARM, thetas[0], spheres, active, motion, PARAMS, sphere_terms)
    np.testing.assert_allclose(batched[0], eager, atol=1e-12)


def test_float32_matches_float64():
    def f32(tree):
        return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), tree)

    spheres, active, motion = _beside(ARM, THETA, 4, offset=0.1), jnp.array([True, True]), jnp.array([0.01, 0, 0])
    z64 = velocity(ARM, THETA, spheres, active, motion, PARAMS)
    z32 = velocity(f32(ARM), f32(THETA), f32(spheres), active, f32(motion), controller_params(jnp.float32))
    assert z32.dtype == jnp.float32
    np.testing.assert_allclose(z32, z64, atol=2e-3)  # float32, with its √ε32 ≈ 3e-4 rad blends


step = jax.jit(jp.posture_step, static_argnames="method")
# The methods with the sphere pair function: a method is a value, passed to the step as it is.
SPHERE_METHODS = {
    "posture": jp.Method(spatial=functools.partial(posture3d.posture_velocity, distance=sphere_terms)),
    "pseudoinverse": jp.METHODS["pseudoinverse"],
}


@pytest.mark.parametrize("method", ["posture", "pseudoinverse"])
def test_step_tracks_the_target_and_stays_in_the_limits(method):
    limits = np.broadcast_to(np.array([[-0.7, 0.7], [-0.9, 0.9]]), (7, 2, 2))  # host arithmetic: no op compiles
    arm = spatial.SpatialArm(lengths=ARM.lengths, base=ARM.base, joint_limits=jnp.asarray(limits))
    target = np.asarray(end_effector(arm, THETA))
    next_target = target + np.array([0.01, -0.01, 0.005])
    spheres = _beside(arm, THETA, 4, offset=0.1)
    active = jnp.array([True, True])
    theta_next, info = step(arm, spheres, active, THETA, target, next_target, PARAMS, method=SPHERE_METHODS[method])
    assert theta_next.shape == (7, 2) and info.z.shape == (7, 2) and info.end_effector_motion.shape == (3,)
    # Eq. 3 is first order: the null-space share drifts the tip by O(|Δθ|²), |Δθ_i| ≤ 2°.
    drift = 3e-3 if method == "posture" else 1e-4
    np.testing.assert_allclose(end_effector(arm, theta_next), next_target, atol=drift)
    assert np.max(np.abs(info.joint_step)) <= float(PARAMS.max_joint_step) + 1e-12
    theta_next = np.asarray(theta_next)
    assert np.all(theta_next >= limits[..., 0]) and np.all(theta_next <= limits[..., 1])
    # The posture velocity's θ^d = θ + z is clipped into the limits too.
    desired = np.asarray(THETA) + np.asarray(info.z)
    assert np.all(desired >= limits[..., 0] - 1e-12) and np.all(desired <= limits[..., 1] + 1e-12)
    if method == "posture":
        assert np.any(np.abs(desired) == 0.7), "here the unclipped θ^d_1 leaves the limits"
    with pytest.raises(ValueError):
        jp.posture_step(arm, spheres, active, THETA, target, next_target, PARAMS, "nope")


@pytest.mark.skipif(
    not os.environ.get("JAXPOSTURE_SLOW"),
    reason="compiling spatial.geometry.escape_terms inside the step takes ~40-70 s; JAXPOSTURE_SLOW=1 runs it",
)
def test_convex_polyhedron_obstacles_by_default():
    """The default pair function, spatial.geometry.escape_terms, on a box above the last link."""
    from jaxposture.spatial import geometry as geometry3d

    H = spatial.joint_positions(ARM, THETA)
    centre = np.asarray(H[6] + H[7]) / 2 + np.array([0.0, 0.0, 0.45])
    corners = centre + 0.4 * np.array(list(np.ndindex(2, 2, 2))) - 0.2
    box = jax.tree.map(jnp.asarray, geometry3d.pad_polyhedra([geometry3d.prepare_polyhedron(corners)]))
    active = jnp.array([True])
    O_d, closest = desired_orientations(ARM, THETA, box, active, jnp.zeros(3), PARAMS)
    # The last link turned about H_8: the same pair as link 7 of the arm with that orientation
    # from H_7, against the box moved by H_7 + O^d_7 - H_8 (one compiled function for both).
    turned = joint_angles(jnp.concatenate([spatial.link_vectors(ARM, THETA)[:6], O_d[6:]]), THETA)
    moved = geometry3d.translate_polyhedron(box, (H[6] + O_d[6] - H[7])[None])
    _, closest_turned = desired_orientations(ARM, turned, moved, active, jnp.zeros(3), PARAMS)
    before, after = closest[6], closest_turned[6]
    assert 0 < before < PARAMS.safe_distance and after > before + 0.01, (before, after)
    z = joint_angles(O_d, THETA) - THETA
    assert np.all(np.isfinite(z)) and np.any(np.abs(z) > 1e-3)


desired_orientations = jax.jit(posture3d.desired_orientations)
