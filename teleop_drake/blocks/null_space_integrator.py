"""NullSpaceIntegrator: integrates the hand commands and the CoM law of eq. (19) into the balancer's desired poses (the maths in teleop_drake.maths.null_space)."""

from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer

from teleop_drake.common.validation import all_finite, require_positive
from teleop_drake.maths.command_limits import (
    NO_POLYGON,
    CommandLimitsConfig,
    DesiredPoseLimits,
    initial_pose_references,
    is_float_polygon,
)
from teleop_drake.maths.kernels import (
    com_velocity_command_kernel,
    integrate_desired_poses_in_polygon_kernel,
    integrate_desired_poses_kernel,
    integrator_command_kernel,
    integrator_update_kernel,
    limit_hand_velocity_kernel,
)
from teleop_drake.maths.null_space import (
    NullSpaceConfig,
    com_velocity_command,
    null_space_kernel_settings,
    task_jacobian_and_velocities,
    validate_nullspace_config,
)
from teleop_drake.maths.rotations import pose_to_vector
from teleop_drake.robot.kinematics import FEET, HANDS, KinematicsResults

POSES = ("com", "right_hand", "left_hand")
_FEET_THEN_HANDS = FEET + HANDS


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
        desired_com_pose, desired_right_hand_pose, desired_left_hand_pose: 7 each, the pose
            as (p (m), quaternion wxyz), world: X_WCd (the CoM position, the pelvis's orientation)
            and X_WHd of the hand points; the state itself (the quaternion of unit length to
            round-off; rotations.vector_to_pose gives the RigidTransform).
        com_velocity_command: 6, v_c of eq. (19), [w; v] (rad/s, m/s), from the limited hand
            command (the one the hands integrate).
        desired_positions_W: 9, the desired CoM, right and left hand positions (m), for logs.
        demand_limited: 4, 1.0 where a limit acted in the last step: the desired CoM, right
            hand, left hand pose (teleop_drake.maths.command_limits, the balancer's limits applied to
            the integrated poses, so that a limited demand does not wind up), and the hands'
            velocity command (speed and acceleration limits of NullSpaceConfig).

    The hand commands are limited in speed and acceleration before they are integrated, and
    the integrated poses are kept within the balancer's limits.

    State (discrete, period time_step_s; four groups, 37 in all): the three desired poses as (p,
    quaternion wxyz), 7 each (com, right hand, left hand: the pose ports are these groups); the
    last limited hand velocity command and the limit flags, 12 + 4.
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
        self._pose_limits = DesiredPoseLimits(initial_pose_references(initial_poses), self._limits)
        self._kernel_settings = settings = null_space_kernel_settings(config)
        # The update's constant arguments, gathered once: the hand command's and the CoM law's
        # settings, then the limits' (after the polygon). The fused update needs the CoM law's
        # kernel (a first term other than mass_weighted).
        self._command_constants = (
            settings.hand_speeds, settings.first_term, settings.gain, settings.com_speeds,
            config.integrate_com_orientation, self.time_step_s,
        )  # fmt: skip
        self._fused_update = settings.first_term is not None
        self._polygon_constants = (
            self._pose_limits.config.keep_com_in_polygon,
            self._pose_limits.config.com_margin_m,
            self._pose_limits.M_C0,
            self._pose_limits.M_C0H,
            self._pose_limits.bounds,
        )
        self.robot_kinematics_input = self.DeclareAbstractInputPort(
            "robot_kinematics", AbstractValue.Make(KinematicsResults.__new__(KinematicsResults))
        )
        self.hand_velocity_command_input = self.DeclareVectorInputPort("hand_velocity_command", 12)
        self.desired_state_velocity_input = self.DeclareVectorInputPort("desired_state_velocity", 31)
        # A group per desired pose (7: the pose ports are its state output ports), then the last
        # limited hand command (12) and the limit flags (4).
        self._pose_groups = [self.DeclareDiscreteState(pose_to_vector(initial_poses[n])) for n in POSES]
        self._command_and_flags = self.DeclareDiscreteState(np.zeros(12 + 4))
        self._groups = (*self._pose_groups, self._command_and_flags)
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
        state = {self.discrete_state_ticket(group) for group in self._groups}
        # One cached value a step: the hands' command after the speed and acceleration limits
        # (from the last step's, in the state), which the CoM law's first term and the hands'
        # integration both use, and the CoM law's v_c from it.
        self._step_cache = self.DeclareCacheEntry(
            description="limited hand velocity command and com velocity command",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(
                    _IntegratorStep(np.zeros(12), False, np.zeros(6), np.zeros(6))
                ).Clone,
                calc=self._calc_step,
            ),
            prerequisites_of_calc=inputs | state,
        )
        self.pose_outputs = {
            name: self.DeclareStateOutputPort(f"desired_{name}_pose", group)
            for name, group in zip(POSES, self._pose_groups, strict=True)
        }
        self.com_velocity_command_output = self.DeclareVectorOutputPort(
            "com_velocity_command",
            6,
            lambda context, out: out.SetFromVector(self._step_cache.Eval(context).v_c),
            prerequisites_of_calc={self._step_cache.ticket()},
        )
        self.desired_positions_output = self.DeclareVectorOutputPort(
            "desired_positions_W",
            9,
            lambda context, out: out.SetFromVector(self._desired_positions(context.get_discrete_state())),
            prerequisites_of_calc=state,
        )
        self.demand_limited_output = self.DeclareVectorOutputPort(
            "demand_limited",
            4,
            lambda context, out: out.SetFromVector(
                context.get_discrete_state(self._command_and_flags).get_value()[12:16]
            ),
            prerequisites_of_calc=state,
        )

    def _calc_step(self, context, value):
        """An _IntegratorStep: the limited hand command (an input that is not finite counts as 0,
        and then v_c is 0 too), and v_c with the null-space term's part of it: com_velocity_command's.
        For the kinematics' feet-then-hands stack this is one compiled call
        (integrator_command_kernel, tested equal to the parts); elsewhere (first_term
        mass_weighted, a singular solve, another stack) the parts and the reference."""
        v_h = self.hand_velocity_command_input.EvalBasicVector(context).value()
        last = context.get_discrete_state(self._command_and_flags).get_value()[:12]
        nu_des = self.desired_state_velocity_input.EvalBasicVector(context).value()
        kin = self.robot_kinematics_input.Eval(context)
        settings = self._kernel_settings
        stack = kin.stack
        if stack is not None and stack.names == FEET + HANDS:
            first_term = -1 if settings.first_term is None else settings.first_term
            v_h_limited, hands_limited, v_c, v_null, ok = integrator_command_kernel(
                v_h, last, settings.hand_speeds, self.time_step_s, nu_des, stack.J_nu, first_term,
                settings.gain, settings.com_speeds,
            )  # fmt: skip
            if ok:
                value.set_value(_IntegratorStep(v_h_limited, hands_limited, v_c, v_null))
                return
        finite = all_finite(v_h)
        if not finite:
            v_h = np.zeros(12)
        v_h, hands_limited = limit_hand_velocity_kernel(v_h, last, settings.hand_speeds, self.time_step_s)
        if not (finite and all_finite(nu_des)):
            # Writable zeros: the update's kernel then takes the arrays it always takes.
            value.set_value(_IntegratorStep(v_h, hands_limited, np.zeros(6), np.zeros(6)))
            return
        if settings.first_term is not None:
            J, y = task_jacobian_and_velocities(kin, v_h)
            v_c, v_null, _, _, ok = com_velocity_command_kernel(
                J, y, nu_des, settings.first_term, settings.gain, settings.com_speeds
            )
            if ok:
                value.set_value(_IntegratorStep(v_h, hands_limited, v_c, v_null))
                return
        v_c, first, null = com_velocity_command(kin, v_h, nu_des, self._config)
        # The null-space term's part of v_c (after the saturation of the sum, which scales both).
        total = first + null
        scale = float(v_c @ total) / float(total @ total) if float(total @ total) > 0.0 else 0.0
        value.set_value(_IntegratorStep(v_h, hands_limited, v_c, scale * null))

    def _integrate(self, context, discrete_state):
        """The poses integrated with the step's commands, then limited (integrate_desired_poses_kernel,
        see its docstring). For the feet-then-hands stack and a float polygon (or none) this is one
        compiled call from the inputs (integrator_update_kernel: integrator_command_kernel, then
        integrate_desired_poses_in_polygon_kernel, each tested equal to its parts), without the
        step's cache entry (com_velocity_command's, which the logs read); elsewhere the cache
        entry's commands and the parts."""
        kin = self.robot_kinematics_input.Eval(context)
        polygon = (
            self.support_polygon_input.Eval(context) if self.support_polygon_input.HasValue(context) else None
        )
        limits = self._pose_limits
        discrete = context.get_discrete_state()
        stack = kin.stack
        polygon_arguments = (NO_POLYGON if polygon is None else polygon, *self._polygon_constants)
        if (
            self._fused_update
            and stack is not None
            and stack.names == _FEET_THEN_HANDS
            and (polygon is None or is_float_polygon(polygon))
        ):
            # The four groups' read-only views, as the kernel takes the state (no copy here).
            com, right, left, command = self._groups
            x, ok = integrator_update_kernel(
                discrete.get_vector(com).get_value(),
                discrete.get_vector(right).get_value(),
                discrete.get_vector(left).get_value(),
                discrete.get_vector(command).get_value(),
                self.hand_velocity_command_input.EvalBasicVector(context).value(),
                self.desired_state_velocity_input.EvalBasicVector(context).value(),
                stack.J_nu,
                *self._command_constants,
                kin.pose_stack,
                kin.p_WCm,
                *polygon_arguments,
            )
            if ok:
                self._set_state(discrete_state, x)
                return
        state = np.concatenate([discrete.get_vector(g).get_value() for g in self._groups])
        v_h, hands_limited, v_c, v_null = self._step_cache.Eval(context)
        integrate = (
            state, v_c, v_null, v_h, hands_limited, self._config.integrate_com_orientation, self.time_step_s,
            kin.pose_stack, kin.p_WCm,
        )  # fmt: skip
        if polygon is None or is_float_polygon(polygon):
            x, ok = integrate_desired_poses_in_polygon_kernel(*integrate, *polygon_arguments)
            if ok:
                self._set_state(discrete_state, x)
                return
        mode, inner, centroid = limits.polygon_arguments(polygon)
        x = integrate_desired_poses_kernel(
            *integrate, mode, inner, centroid, limits.M_C0, limits.M_C0H, limits.bounds
        )
        self._set_state(discrete_state, x)

    def _set_state(self, discrete_state, x):
        """The four groups from the kernels' state vector x (37: the poses, the command, the flags)."""
        for k, group in enumerate(self._pose_groups):
            discrete_state.set_value(group, x[7 * k : 7 * k + 7])
        discrete_state.set_value(self._command_and_flags, x[21:37])

    def _desired_positions(self, discrete) -> np.ndarray:
        """The desired CoM's and hands' positions (9, world, m) of the pose groups in ``discrete``."""
        com, right, left = self._pose_groups
        return np.concatenate(
            (
                discrete.get_vector(com).get_value()[:3],
                discrete.get_vector(right).get_value()[:3],
                discrete.get_vector(left).get_value()[:3],
            )
        )


class _IntegratorStep(NamedTuple):
    """One step's cached value: the limited hand command (12), whether a limit acted, v_c (6) and
    the null-space term's part of it (6)."""

    v_h: np.ndarray
    hands_limited: bool
    v_c: np.ndarray
    v_null: np.ndarray
