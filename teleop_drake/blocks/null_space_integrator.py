"""NullSpaceIntegrator: integrates the hand commands and the CoM law of eq. (19) into the balancer's desired poses (the maths in teleop_drake.maths.null_space)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer

from teleop_drake.common.validation import all_finite, require_positive
from teleop_drake.maths.command_limits import (
    CommandLimitsConfig,
    initial_pose_references,
    limit_desired_poses,
    limit_rotation,
)
from teleop_drake.maths.null_space import (
    NullSpaceConfig,
    blocked_null_space_fraction,
    com_velocity_command,
    limit_hand_velocity,
    validate_nullspace_config,
)
from teleop_drake.maths.rotations import integrate_pose, pose_to_vector, vector_to_pose
from teleop_drake.robot.kinematics import HANDS, KinematicsResults

POSES = ("com", "right_hand", "left_hand")


class NullSpaceIntegrator(LeafSystem):
    """Integrates the hand commands and the CoM law into the balancer's desired poses.

    .. pydrake_system::

        name: NullSpaceIntegrator
        input_ports:
        - robot_kinematics
        - hand_velocity_command
        - desired_state_velocity
        - support_polygon_W
        output_ports:
        - desired_com_pose
        - desired_right_hand_pose
        - desired_left_hand_pose
        - com_velocity_command
        - desired_positions_W
        - demand_limited

    Ports:
        robot_kinematics: abstract KinematicsResults.
        hand_velocity_command: 12, v_h of the right and left hand, [w; v], world (rad/s, m/s).
        desired_state_velocity: 31, nu_des (eq. 16), paper coordinates.
        support_polygon_W: abstract numpy array (N, 2), the support polygon (world x-y, m);
            optional (unconnected: no polygon limit on the desired CoM).
        desired_com_pose, desired_right_hand_pose, desired_left_hand_pose: abstract
            RigidTransforms (world, m), from the state.
        com_velocity_command: 6, v_c of eq. (19), [w; v] (rad/s, m/s), from the limited hand
            command (the one the hands integrate).
        desired_positions_W: 9, the desired CoM, right and left hand positions (m), for logs.
        demand_limited: 4, 1.0 where a limit acted in the last step: the desired CoM, right
            hand, left hand pose (teleop_drake.maths.command_limits, the balancer's limits applied to
            the integrated poses, so that a limited demand does not wind up), and the hands'
            velocity command (speed and acceleration limits of NullSpaceConfig).

    The hand commands are limited in speed and acceleration before they are integrated, and
    the integrated poses are kept within the balancer's limits.

    State (discrete, period time_step_s, one vector of 37): the three desired poses as (p,
    quaternion wxyz), 21; the last limited hand velocity command, 12; the limit flags, 4.
    """

    def __init__(
        self,
        config: NullSpaceConfig,
        initial_poses: dict[str, RigidTransform],
        limits: CommandLimitsConfig | None = None,
        time_step_s: float = 0.001,
    ):
        super().__init__()
        validate_nullspace_config(config)
        require_positive(time_step_s, "time_step_s")
        self.time_step_s = float(time_step_s)
        self._config = config
        self._limits = limits if limits is not None else CommandLimitsConfig()
        self._X_C0 = initial_pose_references(initial_poses)
        self.robot_kinematics_input = self.DeclareAbstractInputPort(
            "robot_kinematics", AbstractValue.Make(KinematicsResults.__new__(KinematicsResults))
        )
        self.hand_velocity_command_input = self.DeclareVectorInputPort("hand_velocity_command", 12)
        self.desired_state_velocity_input = self.DeclareVectorInputPort("desired_state_velocity", 31)
        # One group: the poses (21), the last limited hand command (12), the limit flags (4).
        self._poses = self.DeclareDiscreteState(
            np.concatenate([*(pose_to_vector(initial_poses[n]) for n in POSES), np.zeros(12 + 4)])
        )
        self.support_polygon_input = self.DeclareAbstractInputPort(
            "support_polygon_W", AbstractValue.Make(np.zeros((0, 2)))
        )
        self.DeclarePeriodicDiscreteUpdateEvent(self.time_step_s, 0.0, self._integrate)
        inputs = {
            self.input_port_ticket(p.get_index())
            for p in (
                self.robot_kinematics_input,
                self.hand_velocity_command_input,
                self.desired_state_velocity_input,
            )
        }
        state = {self.discrete_state_ticket(self._poses)}
        # The hands' command after the speed and acceleration limits (from the last step's, in the
        # state): the CoM law's first term and the hands' integration both use this one.
        self._hand_command_cache = self.DeclareCacheEntry(
            description="limited hand velocity command",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make((np.zeros(12), False, True)).Clone, calc=self._calc_hand_command
            ),
            prerequisites_of_calc={self.input_port_ticket(self.hand_velocity_command_input.get_index())}
            | state,
        )
        self._command_cache = self.DeclareCacheEntry(
            description="com velocity command",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make((np.zeros(6), np.zeros(6))).Clone, calc=self._calc_command
            ),
            prerequisites_of_calc=inputs | {self._hand_command_cache.ticket()},
        )
        self.pose_outputs = {}
        for i, name in enumerate(POSES):
            self.pose_outputs[name] = self.DeclareAbstractOutputPort(
                f"desired_{name}_pose",
                alloc=lambda: AbstractValue.Make(RigidTransform()),
                calc=lambda context, out, i=i: out.set_value(
                    vector_to_pose(context.get_discrete_state(self._poses).get_value()[7 * i : 7 * i + 7])
                ),
                prerequisites_of_calc=state,
            )
        self.com_velocity_command_output = self.DeclareVectorOutputPort(
            "com_velocity_command",
            6,
            lambda context, out: out.SetFromVector(self._command_cache.Eval(context)[0]),
            prerequisites_of_calc={self._command_cache.ticket()},
        )
        self.desired_positions_output = self.DeclareVectorOutputPort(
            "desired_positions_W",
            9,
            lambda context, out: out.SetFromVector(
                context.get_discrete_state(self._poses).get_value()[:21].reshape(3, 7)[:, :3].ravel()
            ),
            prerequisites_of_calc=state,
        )
        self.demand_limited_output = self.DeclareVectorOutputPort(
            "demand_limited",
            4,
            lambda context, out: out.SetFromVector(
                context.get_discrete_state(self._poses).get_value()[33:37]
            ),
            prerequisites_of_calc=state,
        )

    def _calc_hand_command(self, context, value):
        """(the limited hand command (12), whether a limit acted, whether the input was finite:
        one that is not counts as 0)."""
        v_h = self.hand_velocity_command_input.Eval(context)
        finite = all_finite(v_h)
        if not finite:
            v_h = np.zeros(12)
        last = context.get_discrete_state(self._poses).get_value()[21:33]
        value.set_value((*limit_hand_velocity(v_h, last, self._config, self.time_step_s), finite))

    def _calc_command(self, context, value):
        kin = self.robot_kinematics_input.Eval(context)
        v_h, _, finite = self._hand_command_cache.Eval(context)
        if not finite:
            value.set_value((np.zeros(6), np.zeros(6)))
            return
        nu_des = self.desired_state_velocity_input.Eval(context)
        if not all_finite(nu_des):
            value.set_value((np.zeros(6), np.zeros(6)))
            return
        v_c, first, null = com_velocity_command(kin, v_h, nu_des, self._config)
        # The null-space term's part of v_c (after the saturation of the sum, which scales both).
        total = first + null
        scale = float(v_c @ total) / float(total @ total) if float(total @ total) > 0.0 else 0.0
        value.set_value((v_c, scale * null))

    def _integrate(self, context, discrete_state):
        x = context.get_discrete_state(self._poses).get_value().copy()
        dt = self.time_step_s
        v_c, v_null = self._command_cache.Eval(context)
        v_c = v_c.copy()
        if not self._config.integrate_com_orientation:
            v_c[:3] = 0.0
        v_h, hands_limited, _ = self._hand_command_cache.Eval(context)
        com_start = x[0:7].copy()
        twists = (v_c, v_h[:6], v_h[6:])
        for i, twist in enumerate(twists):
            p, q = integrate_pose(x[7 * i : 7 * i + 3], x[7 * i + 3 : 7 * i + 7], twist, dt)
            x[7 * i : 7 * i + 3] = p
            x[7 * i + 3 : 7 * i + 7] = q
        # The balancer's limits on the integrated poses: a demand it would limit does not wind up.
        kin = self.robot_kinematics_input.Eval(context)
        polygon = (
            self.support_polygon_input.Eval(context) if self.support_polygon_input.HasValue(context) else None
        )
        com, hands, pose_limited = limit_desired_poses(
            vector_to_pose(x[0:7]),
            {"right_hand": vector_to_pose(x[7:14]), "left_hand": vector_to_pose(x[14:21])},
            kin.X_WC,
            kin.p_WCm,
            {name: kin.end_effectors[name].X_WE for name in HANDS},
            polygon,
            self._X_C0,
            self._limits,
        )
        if pose_limited[0] and self._config.integrate_com_orientation:
            # The null-space term's turn goes as far as its CoM step was kept.
            kept = blocked_null_space_fraction(x[0:3], com.translation(), v_null[3:], dt)
            if kept < 1.0:
                turn = v_c.copy()
                turn[:3] -= (1.0 - kept) * v_null[:3]
                turn[3:] = 0.0
                _, q = integrate_pose(com_start[0:3], com_start[3:7], turn, dt)
                com = RigidTransform(
                    limit_rotation(
                        vector_to_pose(np.concatenate([com.translation(), q])).rotation(),
                        self._X_C0["com"].rotation(),
                        self._limits.max_com_tilt_rad,
                    )[0],
                    com.translation(),
                )
        for i, X in enumerate((com, hands["right_hand"], hands["left_hand"])):
            if pose_limited[i]:
                x[7 * i : 7 * i + 7] = pose_to_vector(X)
        x[21:33] = v_h
        x[33:37] = [*pose_limited, float(hands_limited)]
        discrete_state.get_mutable_vector(self._poses).SetFromVector(x)
