"""Rotations by Drake's types (teleop_drake.maths.rotations): the one pose layout and its maths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from teleop_drake.maths.rotations import (
    integrate_pose,
    pose_to_vector,
    rotation_error_floats,
    rotation_error_quaternion,
    turn_quaternion,
    vector_to_pose,
    yaw_of,
)


def _random_rotation(rng) -> RotationMatrix:
    return RotationMatrix(RollPitchYaw(*rng.uniform(-math.pi, math.pi, 3)))


def test_turn_is_the_exponential_on_the_left():
    """Turning q by r gives exp([r]x) R(q) (world-frame turn), a unit quaternion."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        R = _random_rotation(rng)
        r = rng.normal(size=3)
        q = turn_quaternion(R.ToQuaternion().wxyz(), r)
        expected = RotationMatrix(AngleAxis(np.linalg.norm(r), r / np.linalg.norm(r))) @ R
        np.testing.assert_allclose(RotationMatrix(Quaternion(q)).matrix(), expected.matrix(), atol=1e-12)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)


def test_rotation_error_undoes_the_turn():
    """The error from q to its turn by r (|r| < pi) is r; from q to itself 0; a non-unit q is
    normalised first."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = _random_rotation(rng).ToQuaternion().wxyz()
        r = rng.normal(size=3)
        r *= rng.uniform(0.0, 3.0) / np.linalg.norm(r)
        np.testing.assert_allclose(rotation_error_quaternion(turn_quaternion(q, r), q), r, atol=1e-9)
        np.testing.assert_allclose(rotation_error_quaternion(q, 1.001 * q), 0.0, atol=1e-12)


def test_integrate_pose_moves_and_turns():
    """One step moves the position by dt v and turns the orientation by dt w."""
    X = RigidTransform(RollPitchYaw(0.1, -0.4, 0.8), [0.3, -0.2, 1.0])
    x = pose_to_vector(X)
    twist = np.array([0.5, -1.0, 2.0, 0.1, 0.2, -0.3])
    p, q = integrate_pose(x[:3], x[3:], twist, 0.01)
    np.testing.assert_allclose(p, X.translation() + 0.01 * twist[3:], atol=1e-15)
    np.testing.assert_allclose(rotation_error_quaternion(q, x[3:]), 0.01 * twist[:3], atol=1e-12)


def test_pose_vector_round_trip_and_yaw():
    """pose_to_vector and vector_to_pose are inverse (7-vector: p, quaternion wxyz); yaw_of is the
    heading of the x axis."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        X = RigidTransform(_random_rotation(rng), rng.normal(size=3))
        x = pose_to_vector(X)
        assert x.shape == (7,)
        np.testing.assert_allclose(vector_to_pose(x).GetAsMatrix4(), X.GetAsMatrix4(), atol=1e-12)
    assert yaw_of(RotationMatrix.MakeZRotation(0.7)) == pytest.approx(0.7)
    assert yaw_of(RotationMatrix(RollPitchYaw(0.2, 0.1, -1.1))) == pytest.approx(-1.1)


def test_float_rotation_error_equals_drakes():
    """rotation_error_floats (the loop's fast path) gives rotation_error_quaternion (Drake's
    AngleAxis of q_goal q^-1) to 1e-9 rad on random quaternions of any length, equal ones and
    opposite signs of the same orientation (zero error)."""
    rng = np.random.default_rng(7)
    for i in range(500):
        q_goal = rng.normal(size=4)
        q = q_goal * rng.choice([-2.0, 0.5, 1.0]) if i % 5 == 0 else rng.normal(size=4)
        np.testing.assert_allclose(
            rotation_error_floats(q_goal, q), rotation_error_quaternion(q_goal, q), rtol=0, atol=1e-9
        )
