"""Scripted inputs for tests and scenarios: desired-pose schedules and external pushes."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from teleop_drake.maths.rotations import pose_to_vector


def minimum_jerk(s: float) -> float:
    """The minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 on [0, 1], clamped outside."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def scheduled_offset(moves, target: str, t: float) -> np.ndarray:
    """The summed position offset (m) of every move of ``target`` at time t."""
    offset = np.zeros(3)
    for move in moves:
        if move.target != target:
            continue
        if move.duration_s <= 0:
            fraction = 1.0 if t >= move.start_s else 0.0
        else:
            fraction = minimum_jerk((t - move.start_s) / move.duration_s)
        offset += fraction * np.asarray(move.offset_m, float)
    return offset


class ScriptedTargets(LeafSystem):
    """Desired CoM and hand poses: the initial poses moved by a schedule of ramps.

    .. pydrake_system::

        name: ScriptedTargets
        output_ports:
        - desired_com_pose
        - desired_right_hand_pose
        - desired_left_hand_pose

    Ports: 7 each, X_WCd and X_WHd as (p (m), quaternion wxyz), world (the balancer's pose
    ports); orientations stay at the initial ones. The schedule is a list of scenario
    ``TargetMove``s.
    """

    TARGETS = (
        ("desired_com_pose", "com"),
        ("desired_right_hand_pose", "right_hand"),
        ("desired_left_hand_pose", "left_hand"),
    )

    def __init__(self, initial: dict[str, RigidTransform], moves):
        super().__init__()
        self._initial = dict(initial)
        self._moves = list(moves)
        self.outputs = {}
        for port_name, target in self.TARGETS:
            self.outputs[target] = self.DeclareVectorOutputPort(
                port_name,
                7,
                lambda context, output, target=target: output.SetFromVector(
                    pose_to_vector(self._pose(target, context.get_time()))
                ),
                prerequisites_of_calc={self.time_ticket()},
            )

    def _pose(self, target: str, t: float) -> RigidTransform:
        """The target's pose at time t (s)."""
        X0 = self._initial[target]
        return RigidTransform(X0.rotation(), X0.translation() + scheduled_offset(self._moves, target, t))
