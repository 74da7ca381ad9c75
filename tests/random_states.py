"""Random robot states for the tests that hold a fast path equal to its reference."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from teleop_drake.robot.model import load_keyframe, set_keyframe


def set_random_posture(plant, context, rng: np.random.Generator) -> None:
    """The plant in ``context`` at a random posture near the keyframe (every joint within 0.3 rad
    of it, within its limits; the pelvis turned by up to 0.2 rad about each axis) with random
    velocities (0.3 rad/s or m/s)."""
    set_keyframe(plant, context, load_keyframe())
    q = plant.GetPositions(context)
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    q[7:] = np.clip(q[7:] + rng.uniform(-0.3, 0.3, len(q) - 7), lower[7:], upper[7:])
    plant.SetPositions(context, q)
    pelvis = plant.GetBodyByName("pelvis")
    turn = RotationMatrix(RollPitchYaw(*rng.uniform(-0.2, 0.2, 3)))
    X_WP = plant.EvalBodyPoseInWorld(context, pelvis)
    plant.SetFreeBodyPose(context, pelvis, RigidTransform(turn @ X_WP.rotation(), X_WP.translation()))
    plant.SetVelocities(context, rng.normal(scale=0.3, size=plant.num_velocities()))
