"""HapticFeedback: the task-relevant haptic feedback block (the maths in teleop_drake.maths.haptics)."""

from operator import attrgetter

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from teleop_drake.maths.haptics import (
    HapticConfig,
    HapticResult,
    polygon_geometry,
    validate_haptic_config,
)
from teleop_drake.maths.haptics_law import HapticsLaw
from teleop_drake.maths.kernels.polygon import polygon_geometry_kernel
from teleop_drake.robot.kinematics import KinematicsResults


class HapticFeedback(LeafSystem):
    """The haptic shared control: potentials, guidance, command scaling and cue forces.

    .. pydrake_system::

        name: HapticFeedback
        input_ports:
        - robot_kinematics
        - support_polygon_W
        - handle_twists
        - coupled_handle_twists
        - desired_positions_W
        output_ports:
        - hand_velocity_command
        - feedback_force
        - alpha
        - balance_potential
        - workspace_potential
        - guidance_direction
        - desired_state_velocity

    Ports:
        robot_kinematics: abstract KinematicsResults (CoM, hand points, J_nu).
        support_polygon_W: abstract numpy array (N, 2), N >= 3, the support polygon's
            vertices counter-clockwise, world x-y, m.
        handle_twists: 12, the master handles' twists [w; v], right then left, master
            frame (world rotated by R_k^T), rad/s and m/s.
        coupled_handle_twists: 12, the same but zero for a clutched arm or during an
            operator fault: what the robot's hands should follow.
        desired_positions_W: 9, the desired CoM, right and left hand positions (world, m), from
            the null-space integrator's state; optional: when connected, nu_des and the
            guidance directions are taken at these positions (compute_haptics).
        hand_velocity_command: 12, v_h, robot world frame (rad/s, m/s): R_k times the
            coupled twists, scaled by (1 - alpha) per hand where they oppose the guidance
            (eq. 22); with guidance off, R_k times the coupled twists unscaled.
        feedback_force: 12, F_m (eq. 23 corrected), the handles' wrenches [tau; f], master
            frame (N m, N).
        alpha: 1, the activation in [0, 1] (eq. 20).
        balance_potential: 1, H_b (eq. 10-11), dimensionless.
        workspace_potential: 1, H_d (eq. 13-14 corrected), both hands' sum, dimensionless.
        guidance_direction: 12, v_tilde (eq. 21 corrected), robot world frame.
        desired_state_velocity: 31, nu_des (eq. 16), paper coordinates nu.

    All outputs come from one cache entry that depends on the inputs only.
    """

    def __init__(self, config: HapticConfig):
        super().__init__()
        validate_haptic_config(config)
        self._config = config
        self._law = HapticsLaw(config)
        self.robot_kinematics_input = self.DeclareAbstractInputPort(
            "robot_kinematics", AbstractValue.Make(KinematicsResults.__new__(KinematicsResults))
        )
        self.support_polygon_input = self.DeclareAbstractInputPort(
            "support_polygon_W", AbstractValue.Make(np.zeros((0, 2)))
        )
        self.handle_twists_input = self.DeclareVectorInputPort("handle_twists", 12)
        self.coupled_handle_twists_input = self.DeclareVectorInputPort("coupled_handle_twists", 12)
        self.desired_positions_input = self.DeclareVectorInputPort("desired_positions_W", 9)
        inputs = (
            self.robot_kinematics_input,
            self.support_polygon_input,
            self.handle_twists_input,
            self.coupled_handle_twists_input,
            self.desired_positions_input,
        )
        self._result_cache = self.DeclareCacheEntry(
            description="haptic feedback",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(_placeholder_result()).Clone, calc=self._calc_result
            ),
            prerequisites_of_calc={self.input_port_ticket(p.get_index()) for p in inputs},
        )
        after = {self._result_cache.ticket()}

        def vector_output(name, size, getter):
            return self.DeclareVectorOutputPort(
                name,
                size,
                lambda context, out: out.SetFromVector(getter(self._result_cache.Eval(context))),
                prerequisites_of_calc=after,
            )

        # attrgetter for the ports read every step: no second Python frame per call.
        self.hand_velocity_command_output = vector_output(
            "hand_velocity_command", 12, attrgetter("hand_velocity_command")
        )
        self.feedback_force_output = vector_output("feedback_force", 12, attrgetter("feedback_force"))
        self.alpha_output = vector_output("alpha", 1, lambda r: [r.alpha])
        self.balance_potential_output = vector_output("balance_potential", 1, lambda r: [r.H_b])
        self.workspace_potential_output = vector_output("workspace_potential", 1, lambda r: [r.H_d])
        self.guidance_direction_output = vector_output("guidance_direction", 12, lambda r: r.v_tilde)
        self.desired_state_velocity_output = vector_output("desired_state_velocity", 31, attrgetter("nu_des"))

    @property
    def config(self) -> HapticConfig:
        return self._config

    @staticmethod
    def _geometry(vertices) -> tuple:
        """polygon_geometry of the input polygon: its compiled twin (polygon_geometry_kernel,
        equal to it: tests/test_kernels.py), or the reference where the polygon is not one (which
        raises, naming what is wrong)."""
        V = np.asarray(vertices, float)
        if V.ndim == 2 and V.shape[0] >= 3 and V.shape[1] == 2 and np.isfinite(V).all():
            normals, offsets, distances, ok = polygon_geometry_kernel(V)
            if ok:
                return normals, offsets, distances
        return tuple(np.array(part, float) for part in polygon_geometry(V))

    def _calc_result(self, context, value):
        value.set_value(
            self._law.compute_from_polygon(
                self.robot_kinematics_input.Eval(context),
                self.support_polygon_input.Eval(context),
                self.handle_twists_input.EvalBasicVector(context).value(),
                self.coupled_handle_twists_input.EvalBasicVector(context).value(),
                self.desired_positions_input.EvalBasicVector(context).value()
                if self.desired_positions_input.HasValue(context)
                else None,
                self._geometry,
            )
        )


def _placeholder_result() -> HapticResult:
    z2, z12 = np.zeros(2), np.zeros(12)
    return HapticResult(
        0.0, 0.0, z2, z2, np.zeros((2, 3)), np.zeros(0), z2, 0.0, 0.0, z2, np.zeros(31), z12, z12, z12
    )
