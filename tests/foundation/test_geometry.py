import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vservo.vision import (
    as_pose,
    exp_twist,
    inv_T,
    log_T,
    make_T,
    skew,
    thetau,
    thetau_to_R,
    twist_transform,
    wrap_angle,
)

finite = st.floats(-2.0, 2.0, allow_nan=False)
twists = st.lists(finite, min_size=6, max_size=6).map(np.array)
# rotations below pi so that log is unique
small_twists = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(np.array)


@given(twists)
def test_inverse_composes_to_identity(v):
    T = exp_twist(v)
    np.testing.assert_allclose(inv_T(T) @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(T @ inv_T(T), np.eye(4), atol=1e-12)


@given(small_twists)
def test_exp_log_round_trip(v):
    np.testing.assert_allclose(log_T(exp_twist(v)), v, atol=1e-9)


@given(twists)
def test_exp_matches_matrix_exponential(v):
    from scipy.linalg import expm

    M = np.zeros((4, 4))
    M[:3, :3] = skew(v[3:])
    M[:3, 3] = v[:3]
    np.testing.assert_allclose(exp_twist(v), expm(M), atol=1e-10)


@settings(max_examples=50)
@given(twists, small_twists)
def test_twist_transform_against_finite_motion(pose_v, v_b):
    """A body twist in b, moved to a with aVb, produces the same motion of frame b seen from a."""
    aTb = exp_twist(pose_v)
    eps = 1e-6
    # motion of b by its body twist: aTb' = aTb exp(v_b eps); the same motion as a twist in a
    # (left-multiplied, "spatial"): aTb' = exp(v_a eps) aTb  with v_a = aVb v_b
    v_a = twist_transform(aTb) @ v_b
    lhs = aTb @ exp_twist(v_b * eps)
    rhs = exp_twist(v_a * eps) @ aTb
    np.testing.assert_allclose((lhs - aTb) / eps, (rhs - aTb) / eps, atol=1e-5)


def test_twist_transform_reference_values():
    aTb = make_T(np.eye(3), [1.0, 2.0, 3.0])
    V = twist_transform(aTb)
    # pure rotation about z of b, seen from a: a linear velocity w x (-t)... = [t]x R w
    w = np.array([0, 0, 1.0, 0, 0, 0])[[3, 4, 5, 0, 1, 2]]  # (0,0,0, 0,0,1)
    np.testing.assert_allclose(V @ w, [2.0, -1.0, 0.0, 0.0, 0.0, 1.0], atol=1e-12)


@given(st.floats(-100, 100, allow_nan=False))
def test_wrap_angle_range(a):
    w = wrap_angle(a)
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(a), atol=1e-9) and np.isclose(np.sin(w), np.sin(a), atol=1e-9)


def test_wrap_angle_pi_maps_to_minus_pi():
    assert wrap_angle(np.pi) == -np.pi
    np.testing.assert_allclose(wrap_angle(np.array([0.0, 3 * np.pi, -np.pi])), [0.0, -np.pi, -np.pi])


def test_thetau_round_trip():
    tu = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(thetau(thetau_to_R(tu)), tu, atol=1e-12)


def test_as_pose_rejects_bad_input():
    with pytest.raises(ValueError, match=r"wTc: expected shape \(4, 4\), got \(3, 3\)"):
        as_pose(np.eye(3), "wTc")
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(ValueError, match="wTc: rotation block"):
        as_pose(bad, "wTc")
    bad = np.eye(4)
    bad[3, 0] = 1
    with pytest.raises(ValueError, match="last row"):
        as_pose(bad, "wTc")


# ---------------------------------------------------------------- closed forms against scipy
def _rotations_near(theta_values, seed=0):
    """Rotation vectors of the given angles about random axes (seeded)."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(len(theta_values), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * np.asarray(theta_values)[:, None]


_ANGLES = np.concatenate(
    [
        [0.0, 1e-12, 1e-9, 1e-6, 9.9e-5, 1e-4, 1.01e-4, 1e-3, 0.1, 1.0, 2.0, 3.0],
        np.pi - np.array([1e-2, 1.01e-3, 1e-3, 0.99e-3, 1e-4, 1e-6, 1e-9, 1e-12]),
        np.random.default_rng(1).uniform(0, np.pi, 200),
    ]
)


def test_thetau_and_rodrigues_match_scipy_near_zero_and_pi():
    from scipy.spatial.transform import Rotation

    for tu in _rotations_near(_ANGLES):
        R_ref = Rotation.from_rotvec(tu).as_matrix()
        R = thetau_to_R(tu)
        np.testing.assert_allclose(R, R_ref, atol=2e-15, rtol=0)
        got, ref = thetau(R_ref), Rotation.from_matrix(R_ref).as_rotvec()
        th = np.linalg.norm(ref)
        if np.pi - th < 1e-7:
            # at pi, u and -u are the same rotation: compare up to the sign, and the rotation
            assert min(np.linalg.norm(got - ref), np.linalg.norm(got + ref)) < 1e-7, (tu, got, ref)
            np.testing.assert_allclose(thetau_to_R(got), R_ref, atol=1e-12)
        else:
            np.testing.assert_allclose(got, ref, atol=1e-11, rtol=0)


def test_exact_pi_rotations():
    from scipy.spatial.transform import Rotation

    for axis in np.eye(3).tolist() + [[1, 1, 0], [1, -1, 1], [0, -3, 4]]:
        u = np.asarray(axis, float) / np.linalg.norm(axis)
        R = 2 * np.outer(u, u) - np.eye(3)  # rotation by pi about u
        tu = thetau(R)
        assert np.isclose(np.linalg.norm(tu), np.pi, atol=1e-12)
        np.testing.assert_allclose(thetau_to_R(tu), R, atol=1e-12)
        np.testing.assert_allclose(Rotation.from_rotvec(tu).as_matrix(), R, atol=1e-12)


def test_exp_log_match_matrix_exponential_near_zero_and_pi():
    from scipy.linalg import expm, logm

    rng = np.random.default_rng(2)
    for w in _rotations_near(_ANGLES[np.pi - 1e-6 > _ANGLES], seed=3):
        v = np.concatenate([rng.uniform(-1, 1, 3), w])
        M = np.zeros((4, 4))
        M[:3, :3] = skew(w)
        M[:3, 3] = v[:3]
        T = exp_twist(v)
        np.testing.assert_allclose(T, expm(M), atol=1e-12)
        np.testing.assert_allclose(log_T(T), v, atol=1e-7 if np.pi - np.linalg.norm(w) < 1e-3 else 1e-10)
        if 1e-3 < np.linalg.norm(w) < 3.0:  # logm is accurate away from 0 and pi
            L = np.real(logm(T))
            np.testing.assert_allclose(log_T(T), np.concatenate([L[:3, 3], [L[2, 1], L[0, 2], L[1, 0]]]), atol=1e-8)
