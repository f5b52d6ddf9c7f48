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
