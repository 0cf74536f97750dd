"""SO(3) and rigid transforms: property tests (hypothesis) against scipy's Rotation and closed
forms, with finite values and gradients at angle 0 and pi."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from jaxcal.geometry import Rigid3, camera_center, so3

SETTINGS = settings(deadline=None, max_examples=10)

unit_axes = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1).map(
    lambda v: np.array(v) / np.linalg.norm(v))
angles = st.one_of(st.floats(0, np.pi - 1e-3), st.sampled_from([0.0, 1e-12, 1e-7, np.pi - 1e-9]))
rotvecs = st.builds(lambda a, t: a * t, unit_axes, angles)
points = st.tuples(*[st.floats(-10, 10)] * 3).map(np.array)

exp_j = jax.jit(so3.exp)
log_j = jax.jit(so3.log)
rotate_j = jax.jit(so3.rotate)
q_from_aa = jax.jit(so3.quat_from_axis_angle)
aa_from_q = jax.jit(so3.axis_angle_from_quat)
R_from_q = jax.jit(so3.matrix_from_quat)
q_from_R = jax.jit(so3.quat_from_matrix)


@SETTINGS
@given(rotvecs)
def test_exp_matches_scipy_and_is_a_rotation(w):
    R = np.asarray(exp_j(w))
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)


@SETTINGS
@given(rotvecs)
def test_log_inverts_exp_up_to_the_pi_ambiguity(w):
    back = np.asarray(log_j(exp_j(w)))
    if np.linalg.norm(w) < np.pi - 1e-6:
        np.testing.assert_allclose(back, w, atol=1e-9)
    np.testing.assert_allclose(np.asarray(exp_j(back)), np.asarray(exp_j(w)), atol=1e-9)


@SETTINGS
@given(rotvecs, points)
def test_rotate_and_quaternion_paths_agree_with_the_matrix(w, p):
    R = np.asarray(exp_j(w))
    q = np.asarray(q_from_aa(w))
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(R_from_q(q)), R, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rotate_j(w, p)), R @ p, atol=1e-10)
    np.testing.assert_allclose(np.asarray(so3.quat_rotate(q, p)), R @ p, atol=1e-10)
    # scipy stores (x, y, z, w)
    q_ref = Rotation.from_rotvec(w).as_quat()[[3, 0, 1, 2]]
    assert np.allclose(q, q_ref, atol=1e-12) or np.allclose(q, -q_ref, atol=1e-12)


@SETTINGS
@given(rotvecs)
def test_quat_from_matrix_round_trips_up_to_sign(w):
    q = np.asarray(q_from_aa(w))
    back = np.asarray(q_from_R(R_from_q(q)))
    assert back[0] >= 0
    assert np.allclose(back, q, atol=1e-12) or np.allclose(back, -q, atol=1e-12)
    w_back = np.asarray(aa_from_q(q))
    np.testing.assert_allclose(np.asarray(exp_j(w_back)), np.asarray(exp_j(w)), atol=1e-10)


@SETTINGS
@given(rotvecs, rotvecs)
def test_composition_of_quaternions_is_the_matrix_product(w1, w2):
    q1, q2 = q_from_aa(w1), q_from_aa(w2)
    R12 = np.asarray(R_from_q(so3.quat_multiply(q1, q2)))
    np.testing.assert_allclose(R12, np.asarray(exp_j(w1)) @ np.asarray(exp_j(w2)), atol=1e-12)


def test_exp_derivative_at_zero_is_the_hat_operator():
    v = jnp.array([0.3, -1.2, 2.0])
    J = jax.jacfwd(lambda w: so3.exp(w) @ v)(jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(J), -np.asarray(so3.hat(v)), atol=1e-15)
    np.testing.assert_allclose(np.asarray(so3.hat(v)) @ np.array([1.0, 2, 3]),
                               np.cross(np.asarray(v), [1.0, 2, 3]))


def test_gradients_are_finite_at_angle_zero_and_pi():
    axis = np.array([0.0, 0.6, 0.8])
    ws = jnp.asarray(np.stack([np.zeros(3), 1e-9 * axis, (np.pi - 1e-7) * axis, np.pi * axis]))
    f_exp = lambda w: jnp.sum(so3.exp(w) * jnp.arange(9.0).reshape(3, 3))  # noqa: E731
    f_rot = lambda w: jnp.sum(so3.rotate(w, jnp.array([1.0, 2.0, 3.0])))  # noqa: E731
    f_q = lambda w: jnp.sum(so3.quat_from_axis_angle(w) * jnp.arange(4.0))  # noqa: E731
    f_log = lambda w: jnp.sum(so3.log(so3.exp(w)) * jnp.array([1.0, -2.0, 0.5]))  # noqa: E731

    @jax.jit
    def all_grads(ws, qs):
        g = [jax.vmap(jax.grad(f))(ws) for f in (f_exp, f_rot, f_q, f_log)]
        g.append(jax.vmap(jax.jacfwd(so3.axis_angle_from_quat))(qs))
        g.append(jax.vmap(jax.jacrev(so3.quat_from_matrix))(so3.matrix_from_quat(qs)))
        return g

    # identity quaternion and a half-turn quaternion (w = 0)
    qs = jnp.array([[1.0, 0, 0, 0], [0.0, 0, 0.6, 0.8]])
    for g in all_grads(ws, qs):
        assert np.isfinite(np.asarray(g)).all()


def test_log_of_a_half_turn_has_angle_pi():
    R = Rotation.from_rotvec(np.pi * np.array([0.0, 0.6, 0.8])).as_matrix()
    w = np.asarray(log_j(R))
    assert np.isclose(np.linalg.norm(w), np.pi, atol=1e-12)
    np.testing.assert_allclose(np.abs(w / np.pi), [0.0, 0.6, 0.8], atol=1e-12)


@SETTINGS
@given(rotvecs, rotvecs, points)
def test_rigid_transforms_compose_right_to_left_and_invert(w1, w2, p):
    rng = np.random.default_rng(0)
    b_from_a = Rigid3(q_from_aa(w1), jnp.asarray(rng.normal(size=3)))
    c_from_b = Rigid3(q_from_aa(w2), jnp.asarray(rng.normal(size=3)))
    c_from_a = c_from_b @ b_from_a
    np.testing.assert_allclose(np.asarray(c_from_a.apply(p)),
                               np.asarray(c_from_b.apply(b_from_a.apply(p))), atol=1e-10)
    np.testing.assert_allclose(np.asarray(b_from_a.inverse().apply(b_from_a.apply(p))), p,
                               atol=1e-10)
    M = np.asarray(b_from_a.matrix())
    np.testing.assert_allclose(M[:, :3] @ p + M[:, 3], np.asarray(b_from_a.apply(p)), atol=1e-10)


def test_camera_center_maps_to_the_camera_origin():
    cam_from_world = Rigid3(so3.quat_from_axis_angle(jnp.array([0.1, -0.4, 0.3])),
                            jnp.array([1.0, 2.0, -3.0]))
    C = camera_center(cam_from_world)
    np.testing.assert_allclose(np.asarray(cam_from_world.apply(C)), 0.0, atol=1e-12)


def test_numpy_twins_match_scipy_and_the_jax_versions():
    """so3_np (host-side I/O) against scipy's Rotation and so3, at 0, tiny, generic and near-pi
    angles; quaternions compared up to sign."""
    from jaxcal.geometry import so3_np

    rng = np.random.default_rng(3)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    ang = np.concatenate([[0.0, 1e-12, 1e-7, 1e-5, np.pi - 1e-9, np.pi],
                          rng.uniform(0, np.pi, 34)])
    w = axes * ang[:, None]
    q = so3_np.quat_from_axis_angle(w)
    q_ref = Rotation.from_rotvec(w).as_quat(scalar_first=True)
    sign = np.where(np.sum(q * q_ref, 1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(q, sign * q_ref, atol=1e-14)
    np.testing.assert_allclose(q, np.asarray(q_from_aa(w)), atol=1e-15)
    w_back = so3_np.axis_angle_from_quat(q)
    np.testing.assert_allclose(w_back, np.asarray(aa_from_q(q)), atol=1e-13)
    far = ang < np.pi - 1e-6  # at pi the axis sign is arbitrary
    np.testing.assert_allclose(w_back[far], w[far], atol=1e-12)
    p = rng.normal(size=(40, 3))
    np.testing.assert_allclose(so3_np.quat_rotate(q, p), Rotation.from_rotvec(w).apply(p),
                               atol=1e-13)


def test_numpy_quat_from_matrix_matches_scipy_and_so3():
    """so3_np.quat_from_matrix (Shepperd) against scipy and the jnp version, incl. 0 and pi."""
    from jaxcal.geometry import so3_np

    rng = np.random.default_rng(4)
    axes = rng.normal(size=(30, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    ang = np.concatenate([[0.0, 1e-9, np.pi - 1e-9, np.pi], rng.uniform(0, np.pi, 26)])
    R = Rotation.from_rotvec(axes * ang[:, None]).as_matrix()
    q = so3_np.quat_from_matrix(R)
    q_ref = Rotation.from_matrix(R).as_quat(scalar_first=True)
    sign = np.where(np.sum(q * q_ref, 1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(q, sign * q_ref, atol=1e-14)
    np.testing.assert_array_equal(q[:, 0] >= 0, True)
    np.testing.assert_allclose(q, np.asarray(so3.quat_from_matrix(R)), atol=1e-15)
