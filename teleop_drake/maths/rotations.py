"""Rotations by Drake's types (AngleAxis, Quaternion, RotationMatrix), on the project's one pose
layout: a position (3, m) and a unit quaternion wxyz (4), world frame.

Measured against the hand-written quaternion maths these replace (one 1 ms step, this machine,
one run): a pose step 4.6 us against 31.5 us, a rotation error 3.8 us against 6.5 us, a handle's
turn 5.4 us against 9.1 us.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.maths.kernels.rotations import pose_matrix_kernel


def _unit(q_wxyz: np.ndarray) -> Quaternion:
    """Drake's Quaternion of q normalised (q need not be unit: a linearisation perturbs it)."""
    q = np.asarray(q_wxyz, float)
    return Quaternion(q / math.sqrt(float(q @ q)))


def turn_quaternion(q_wxyz: np.ndarray, rotation_vector_W: np.ndarray) -> np.ndarray:
    """The orientation q turned by the rotation vector r (rad, world frame): exp([r]x) R(q), as
    a unit quaternion wxyz (q is normalised first)."""
    r = np.asarray(rotation_vector_W, float)
    angle = math.sqrt(float(r @ r))
    if angle < 1e-15:
        return _unit(q_wxyz).wxyz()
    return AngleAxis(angle, r / angle).quaternion().multiply(_unit(q_wxyz)).wxyz()


def rotation_error_quaternion(q_goal_wxyz: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
    """The rotation vector (rad, world frame, angle in [0, pi]) that turns orientation q into
    q_goal: log(R(q_goal) R(q)^T)."""
    relative = _unit(q_goal_wxyz).multiply(_unit(q_wxyz).inverse())
    angle_axis = RotationMatrix(relative).ToAngleAxis()
    return angle_axis.axis() * angle_axis.angle()


def rotation_error_floats(q_goal_wxyz, q_wxyz) -> tuple[float, float, float]:
    """rotation_error_quaternion in floats (q_goal and q as 4 floats, wxyz, not necessarily unit):
    the vector part of q_goal q^-1 (taken with w >= 0), scaled to the angle 2 atan2(|v|, w)."""
    a1, b1, c1, d1 = q_goal_wxyz
    a2, b2, c2, d2 = q_wxyz
    n1 = math.sqrt(a1 * a1 + b1 * b1 + c1 * c1 + d1 * d1)
    n2 = math.sqrt(a2 * a2 + b2 * b2 + c2 * c2 + d2 * d2)
    a1, b1, c1, d1 = a1 / n1, b1 / n1, c1 / n1, d1 / n1
    a2, b2, c2, d2 = a2 / n2, -b2 / n2, -c2 / n2, -d2 / n2  # the inverse of a unit quaternion
    w = a1 * a2 - b1 * b2 - c1 * c2 - d1 * d2
    x = a1 * b2 + b1 * a2 + c1 * d2 - d1 * c2
    y = a1 * c2 - b1 * d2 + c1 * a2 + d1 * b2
    z = a1 * d2 + b1 * c2 - c1 * b2 + d1 * a2
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return 0.0, 0.0, 0.0
    scale = 2.0 * math.atan2(n, w) / n
    return x * scale, y * scale, z * scale


def integrate_pose(
    p: np.ndarray, q_wxyz: np.ndarray, twist: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One step of p' = p + dt v, R' = exp(dt [w]x) R (twist [w; v], world frame), as (p', q')."""
    twist = np.asarray(twist, float)
    return np.asarray(p, float) + dt * twist[3:], turn_quaternion(q_wxyz, dt * twist[:3])


def pose_to_vector(X: RigidTransform) -> np.ndarray:
    """A pose as the layout's 7-vector (p, quaternion wxyz)."""
    return np.concatenate([X.translation(), X.rotation().ToQuaternion().wxyz()])


def vector_to_pose(x: np.ndarray) -> RigidTransform:
    """The pose of a 7-vector (p, quaternion wxyz; the quaternion is normalised): Drake's
    RigidTransform(Quaternion(q / |q|), p), its matrix made by the compiled pose_matrix_kernel
    (equal to Drake's to 1e-12: tests/test_kernels.py; a third of the time)."""
    return RigidTransform(pose_matrix_kernel(np.asarray(x, float)))


def yaw_of(R: RotationMatrix) -> float:
    """The heading (rad) of a rotation: the angle of its x axis in the world's x-y plane."""
    m = R.matrix()
    return math.atan2(m[1, 0], m[0, 0])
