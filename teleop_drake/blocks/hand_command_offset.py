"""Input ports for analysing the closed loop: a hand command offset and a push at the pelvis.

``build_teleop_diagram(..., analysis_ports=True)`` inserts these two blocks so that the
frequency response from a hand command to the robot's hand and from a push to the CoM can
be linearised and swept (teleop_drake.analysis.frequency). With zero inputs both are the identity:
the loop behaves exactly as without them.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

HANDS = ("right_hand", "left_hand")


def offset_pose(x_WH: np.ndarray, offset_W: np.ndarray) -> np.ndarray:
    """The pose x_WH (7: p (m), quaternion wxyz, world) moved by offset_W (3, m, world),
    orientation unchanged."""
    out = np.array(x_WH, float)
    out[:3] += np.asarray(offset_W, float)
    return out


class HandCommandOffset(LeafSystem):
    """Adds a position offset to the desired hand poses on their way to the balancer.

    .. pydrake_system::

        name: HandCommandOffset
        input_ports:
        - desired_right_hand_pose
        - desired_left_hand_pose
        - hand_position_offset
        output_ports:
        - commanded_right_hand_pose
        - commanded_left_hand_pose

    Ports:
        desired_<hand>_pose: 7, X_WHd as (p (m), quaternion wxyz), world: the null-space
            integrator's desired hand pose.
        hand_position_offset: 6, p_HdHc_W for the right then the left hand, world frame, m.
        commanded_<hand>_pose: 7, X_WHc, the desired pose moved by the offset, orientation
            unchanged. Direct feedthrough.

    No state.
    """

    def __init__(self):
        super().__init__()
        self.pose_inputs = {name: self.DeclareVectorInputPort(f"desired_{name}_pose", 7) for name in HANDS}
        self.hand_position_offset_input = self.DeclareVectorInputPort("hand_position_offset", 6)
        self.pose_outputs = {}
        for k, name in enumerate(HANDS):
            self.pose_outputs[name] = self.DeclareVectorOutputPort(
                f"commanded_{name}_pose",
                7,
                lambda context, out, k=k, name=name: out.SetFromVector(
                    offset_pose(
                        self.pose_inputs[name].EvalBasicVector(context).value(),
                        self.hand_position_offset_input.EvalBasicVector(context).value()[3 * k : 3 * k + 3],
                    )
                ),
            )
