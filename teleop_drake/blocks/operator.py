"""Human-input sources for the HUG master (teleop_drake.blocks.hug_master): who pushes the handles.

Every source has the outputs the master reads:

    operator_force        12, F_h, world, [tau; f] per arm (N m, N), right then left
    clutch                2, 1.0 = clutched (right, left)
    operator_sample_time  1, s, when the current sample was produced (a source whose
                          SAMPLES_EVERY_STEP is True gives the current time, and the teleop
                          builder leaves the master's input unconnected: the same, without a
                          call into Python a step)

ScriptedOperator and MeshcatOperator are a compliant human arm: a spring-damper from
each handle toward a goal pose the human has in mind, with a limited force,

    f = K (g - p) - D v,   tau = K_r log(q_g q^-1) - D_r w,   |f| <= f_max, |tau| <= tau_max,

so no hand position is scripted on the robot: the human pushes the master, the
master's haptic force really acts on the device, and the human may yield to it. The
scripted operator moves its goals by a script; the Meshcat one by sliders and a
gamepad in the browser. ReplayOperator plays back a recorded operator log.
"""

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex

from teleop_drake.common.errors import UserError
from teleop_drake.common.meshcat_lifetime import hold_meshcat
from teleop_drake.common.operator_log import OperatorLog, load_operator_log
from teleop_drake.common.validation import require_positive
from teleop_drake.maths.human_arm import (
    ARM_GAIN_FIELDS,
    TIME_EPSILON_S,
    HumanArmConfig,
    HumanOperatorConfig,
    MeshcatOperatorConfig,
    ScriptedOperatorConfig,
    ScriptedOperatorLaw,
    active_segment,
    advance_scripted_goal,
    gamepad_goal_velocities,
    validate_human_operator_config,
    validate_meshcat_operator_config,
    validate_scripted_operator_config,
)
from teleop_drake.maths.kernels import human_arm_force_kernel
from teleop_drake.maths.master import ARMS

# ----------------------------------------------------------------------------------------------
# Configuration.


# ----------------------------------------------------------------------------------------------
# Pure functions.


# ----------------------------------------------------------------------------------------------
# Systems.


def _initial_goals(poses: dict[str, RigidTransform]) -> tuple[np.ndarray, np.ndarray]:
    for arm in ARMS:
        if arm not in poses:
            raise UserError(f"initial_handle_poses needs a {arm!r} pose, got keys {sorted(poses)}")
    positions = np.concatenate([poses[arm].translation() for arm in ARMS])
    quaternions = np.concatenate([poses[arm].rotation().ToQuaternion().wxyz() for arm in ARMS])
    return positions, quaternions


class _CompliantHumanArm(LeafSystem):
    """The shared part of ScriptedOperator and MeshcatOperator: inputs, goal state,
    arm gains and the operator_force / goal_positions / operator_sample_time outputs."""

    #: A live human samples every step: operator_sample_time is always the current time.
    SAMPLES_EVERY_STEP = True

    def __init__(
        self, config: HumanArmConfig, initial_handle_poses: dict[str, RigidTransform], time_step_s: float
    ):
        super().__init__()
        require_positive(time_step_s, "time_step_s")
        self._config = config
        self._dt = float(time_step_s)
        positions, quaternions = _initial_goals(initial_handle_poses)
        self._initial_goal_positions = positions
        self.handle_positions_input = self.DeclareVectorInputPort("handle_positions", 6)
        self.handle_quaternions_input = self.DeclareVectorInputPort("handle_quaternions", 8)
        self.handle_twists_input = self.DeclareVectorInputPort("handle_twists", 12)
        self.haptic_force_input = self.DeclareVectorInputPort("haptic_force", 12)
        self.arm_gains_index = self.DeclareNumericParameter(
            BasicVector(np.array([getattr(config, name) for name in ARM_GAIN_FIELDS], float))
        )
        self.goal_quaternions_index = self.DeclareNumericParameter(BasicVector(quaternions))
        self.goal_positions_index = self.DeclareDiscreteState(positions)
        force_prerequisites = {
            self.discrete_state_ticket(self.goal_positions_index),
            self.numeric_parameter_ticket(NumericParameterIndex(self.arm_gains_index)),
            self.numeric_parameter_ticket(NumericParameterIndex(self.goal_quaternions_index)),
        } | {
            self.input_port_ticket(port.get_index())
            for port in (self.handle_positions_input, self.handle_quaternions_input, self.handle_twists_input)
        }
        self.operator_force_output = self.DeclareVectorOutputPort(
            "operator_force", 12, self._calc_operator_force, prerequisites_of_calc=force_prerequisites
        )

    def _declare_common_outputs(self):
        """clutch is declared by the subclass in between, to keep the port order of every source."""
        self.operator_sample_time_output = self.DeclareVectorOutputPort(
            "operator_sample_time",
            1,
            lambda context, out: out.SetAtIndex(0, context.get_time()),
            prerequisites_of_calc={self.time_ticket()},
        )
        self.goal_positions_output = self.DeclareVectorOutputPort(
            "goal_positions",
            6,
            lambda context, out: out.SetFromVector(self.goal_positions(context)),
            prerequisites_of_calc={self.discrete_state_ticket(self.goal_positions_index)},
        )

    def goal_positions(self, context) -> np.ndarray:
        """(6,) the right and left goal positions in ``context``, m."""
        return context.get_discrete_state(self.goal_positions_index).get_value()

    def _calc_operator_force(self, context, out):
        out.SetFromVector(
            human_arm_force_kernel(
                self.goal_positions(context),
                context.get_numeric_parameter(self.goal_quaternions_index).get_value(),
                self.handle_positions_input.EvalBasicVector(context).value(),
                self.handle_quaternions_input.EvalBasicVector(context).value(),
                self.handle_twists_input.EvalBasicVector(context).value(),
                context.get_numeric_parameter(self.arm_gains_index).get_value(),
            )
        )


class ScriptedOperator(_CompliantHumanArm):
    """A scripted human: a compliant arm per hand whose goal follows a script.

    .. pydrake_system::

        name: ScriptedOperator
        input_ports:
        - handle_positions
        - handle_quaternions
        - handle_twists
        - haptic_force
        output_ports:
        - operator_force
        - clutch
        - operator_sample_time
        - goal_positions

    Ports (world frame, right arm then left arm):
        handle_positions: 6, m. handle_quaternions: 8, wxyz. handle_twists: 12, [w; v]
            (rad/s, m/s): the master's handles.
        haptic_force: 12, F_m [tau; f] (N m, N), the cue the master renders (read in the
            update only: it stops or steers the goal).
        operator_force: 12, F_h [tau; f] (N m, N): the compliant arm toward the goals,
            force and torque limited (HumanArmConfig).
        clutch: 2, the active segment's clutch (1.0 = held), right, left.
        operator_sample_time: 1, s, the current time.
        goal_positions: 6, m, the goals the human has in mind.

    State (discrete, period time_step_s): goal positions (6, m); stopped flags (2),
    stored as the time the arm stopped (-1: advancing), so that the next segment starts
    advancing again. Each step a goal moves by goal_velocity dt + follow_cue_gain f_m dt
    unless stopped (advance_scripted_goal). Parameters: arm_gains (6, ARM_GAIN_FIELDS),
    goal_quaternions (8, wxyz: the initial handle orientations, constant).
    """

    def __init__(
        self,
        config: ScriptedOperatorConfig,
        initial_handle_poses: dict[str, RigidTransform],
        time_step_s: float = 0.001,
    ):
        validate_scripted_operator_config(config)
        super().__init__(config, initial_handle_poses, time_step_s)
        self._scripts = {arm: list(getattr(config, arm)) for arm in ARMS}
        self.stopped_index = self.DeclareDiscreteState(-np.ones(2))
        self.clutch_output = self.DeclareVectorOutputPort(
            "clutch", 2, self._calc_clutch, prerequisites_of_calc={self.time_ticket()}
        )
        self._declare_common_outputs()
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, 0.0, self._update)

    def stopped(self, context) -> np.ndarray:
        """(2,) whether each arm has stopped advancing in its current segment (1.0) or not."""
        t = context.get_time()
        stopped_at = context.get_discrete_state(self.stopped_index).get_value()
        flags = np.zeros(2)
        for k, arm in enumerate(ARMS):
            segment = active_segment(self._scripts[arm], t)
            flags[k] = float(segment is not None and stopped_at[k] >= segment.start_s - TIME_EPSILON_S)
        return flags

    def _calc_clutch(self, context, out):
        t = context.get_time()
        values = []
        for arm in ARMS:
            segment = active_segment(self._scripts[arm], t)
            values.append(1.0 if segment is not None and segment.clutch else 0.0)
        out.SetFromVector(values)

    def _update(self, context, discrete_state):
        t = context.get_time()
        goals = np.array(self.goal_positions(context))
        stopped_at = np.array(context.get_discrete_state(self.stopped_index).get_value())
        haptic = np.asarray(self.haptic_force_input.Eval(context), float)
        for k, arm in enumerate(ARMS):
            goal, stopped_at[k] = advance_scripted_goal(
                goals[3 * k : 3 * k + 3],
                float(stopped_at[k]),
                active_segment(self._scripts[arm], t),
                haptic[6 * k : 6 * k + 6],
                t,
                self._dt,
            )
            goals[3 * k : 3 * k + 3] = goal
        discrete_state.get_mutable_vector(self.goal_positions_index).SetFromVector(goals)
        discrete_state.get_mutable_vector(self.stopped_index).SetFromVector(stopped_at)


class HumanOperator(_CompliantHumanArm):
    """The paper's user (HumanOperatorConfig): reaches along x with both hands, feels the cues
    and sees the robot's hands.

    .. pydrake_system::

        name: HumanOperator
        input_ports:
        - handle_positions
        - handle_quaternions
        - handle_twists
        - haptic_force
        - end_effector_positions_W
        output_ports:
        - operator_force
        - clutch
        - operator_sample_time
        - goal_positions

    Ports: as ScriptedOperator's (world frame, right arm then left arm), and
        end_effector_positions_W: 12, m, the robot's right foot, left foot, right hand, left
            hand positions (what the human sees; the hands are used).
        clutch: 2, always 0 (the human does not clutch).

    A step whose handle or hand positions are not finite (a sensor glitch) changes nothing: the
    human holds its goals and judges again at the next finite sample. The human compares the
    handles' motion (master frame) with the hands' (world frame), so it assumes the two frames
    agree (haptics.master_to_robot_yaw_rad = 0, the default).

    State (discrete, period time_step_s): goal positions (6, m); and one vector of 25: whether
    the other hand was given up (1), whether the state below was initialised (1), the
    handles' and the hands' positions at the first update (6 + 6, m), the low-passed
    handle-to-hand offsets (6, m), the held flags (2), the dominant hand's last progress mark
    (its advance along the instruction, m, and when it got there, s), whether the task is done
    (1). Parameters: arm_gains, goal_quaternions.
    """

    def __init__(
        self,
        config: HumanOperatorConfig,
        initial_handle_poses: dict[str, RigidTransform],
        time_step_s: float = 0.001,
    ):
        validate_human_operator_config(config)
        if config.lag_time_constant_s < time_step_s:
            raise UserError(
                f"operator.lag_time_constant_s must be at least the time step ({time_step_s!r} s), "
                f"got {config.lag_time_constant_s!r}"
            )
        super().__init__(config, initial_handle_poses, time_step_s)
        self.end_effector_positions_input = self.DeclareVectorInputPort("end_effector_positions_W", 12)
        # gave up (1), initialised (1), initial handle positions (6), initial hand positions (6),
        # low-passed offsets (6), held flags (2), progress mark (advance, time) (2), done (1).
        self.behaviour_index = self.DeclareDiscreteState(np.zeros(25))
        self._law = ScriptedOperatorLaw(config)
        self.clutch_output = self.DeclareVectorOutputPort(
            "clutch",
            2,
            lambda context, out: out.SetFromVector(np.zeros(2)),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        self._declare_common_outputs()
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, 0.0, self._update)

    def gave_up(self, context) -> bool:
        """Whether the human has given up reaching with the non-dominant hand."""
        return bool(context.get_discrete_state(self.behaviour_index).get_value()[0] > 0.5)

    def done(self, context) -> bool:
        """Whether the human has ended the task (its dominant hand no longer gains ground)."""
        return bool(context.get_discrete_state(self.behaviour_index).get_value()[24] > 0.5)

    def _update(self, context, discrete_state):
        t = context.get_time()
        # The cue is felt (and its input evaluated) only once the task has started, as before.
        started = t >= self._config.start_s - TIME_EPSILON_S
        step = self._law.step(
            context.get_discrete_state(self.behaviour_index).get_value(),
            self.goal_positions(context),
            self.handle_positions_input.EvalBasicVector(context).value(),
            self.end_effector_positions_input.EvalBasicVector(context).value()[6:12],
            self.haptic_force_input.EvalBasicVector(context).value() if started else np.zeros(12),
            t,
            self._initial_goal_positions,
            self._dt,
        )
        if step is None:
            return  # positions not finite: the state stays as it is
        goals, b = step
        # The kernel's arrays, one call each (get_mutable_vector(i).SetFromVector is two).
        discrete_state.set_value(self.goal_positions_index, goals)
        discrete_state.set_value(self.behaviour_index, b)


class MeshcatOperator(_CompliantHumanArm):
    """Interactive teleoperation from the browser: Meshcat sliders and a gamepad move the goals.

    .. pydrake_system::

        name: MeshcatOperator
        input_ports:
        - handle_positions
        - handle_quaternions
        - handle_twists
        - haptic_force
        output_ports:
        - operator_force
        - clutch
        - operator_sample_time
        - goal_positions

    Ports: as ScriptedOperator's (world frame, right arm then left arm); the haptic force
    is not used (the human in front of the browser feels no cue but sees the robot).

    Controls (added at construction; the goal is the initial handle position plus the
    slider offsets plus the gamepad's integrated offset, each offset within
    +-slider_range_m per axis):
        sliders "HUG right x (m)", "HUG right y (m)", "HUG right z (m)", the same for
        "left": offsets of that hand's goal; "HUG right clutch", "HUG left clutch": 0/1.
        Gamepad (standard mapping, read when one is connected): left stick -> the right
        hand's goal velocity in x (stick up = +x, forward) and y (stick left = +y); right
        stick -> the left hand's goal x/y likewise; LB (button 4) / LT (6) -> right hand
        +z / -z; RB (5) / RT (7) -> left hand +z / -z; A (0) held -> clutch the right arm,
        B (1) held -> clutch the left arm (either the slider or the button clutches). Full
        deflection is gamepad_speed_m_s; deflections below gamepad_deadzone are ignored.

    State (discrete, period time_step_s): goal positions (6, m), the gamepad's integrated
    offsets (6, m), the clutch (2). Parameters: arm_gains, goal_quaternions.
    """

    def __init__(
        self,
        meshcat: Meshcat,
        initial_handle_poses: dict[str, RigidTransform],
        config: MeshcatOperatorConfig,
        time_step_s: float = 0.001,
    ):
        validate_meshcat_operator_config(config)
        super().__init__(config, initial_handle_poses, time_step_s)
        # Held so that it is destroyed on its own thread, never by a collection elsewhere.
        self._meshcat = hold_meshcat(meshcat)
        r = config.slider_range_m
        self.offset_slider_names = [f"HUG {arm} {axis} (m)" for arm in ARMS for axis in "xyz"]
        self.clutch_slider_names = [f"HUG {arm} clutch" for arm in ARMS]
        for name in self.offset_slider_names:
            meshcat.AddSlider(name, -r, r, 0.001, 0.0)
        for name in self.clutch_slider_names:
            meshcat.AddSlider(name, 0.0, 1.0, 1.0, 0.0)
        self.gamepad_offsets_index = self.DeclareDiscreteState(np.zeros(6))
        self.clutch_index = self.DeclareDiscreteState(np.zeros(2))
        self.clutch_output = self.DeclareVectorOutputPort(
            "clutch",
            2,
            lambda context, out: out.SetFromVector(context.get_discrete_state(self.clutch_index).get_value()),
            prerequisites_of_calc={self.discrete_state_ticket(self.clutch_index)},
        )
        self._declare_common_outputs()
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, 0.0, self._update)

    def delete_controls(self) -> None:
        """Removes this operator's sliders from Meshcat."""
        for name in self.offset_slider_names + self.clutch_slider_names:
            self._meshcat.DeleteSlider(name, strict=False)

    def _update(self, context, discrete_state):
        config = self._config
        r = config.slider_range_m
        sliders = np.array([self._meshcat.GetSliderValue(name) for name in self.offset_slider_names])
        clutch = np.array(
            [1.0 if self._meshcat.GetSliderValue(name) >= 0.5 else 0.0 for name in self.clutch_slider_names]
        )
        offsets = np.array(context.get_discrete_state(self.gamepad_offsets_index).get_value())
        gamepad = self._meshcat.GetGamepad()
        if gamepad.index is not None:
            velocities, pad_clutch = gamepad_goal_velocities(
                gamepad.axes, gamepad.button_values, config.gamepad_speed_m_s, config.gamepad_deadzone
            )
            offsets = np.clip(offsets + self._dt * velocities, -r, r)
            clutch = np.maximum(clutch, pad_clutch)
        goals = self._initial_goal_positions + np.clip(sliders + offsets, -r, r)
        discrete_state.get_mutable_vector(self.goal_positions_index).SetFromVector(goals)
        discrete_state.get_mutable_vector(self.gamepad_offsets_index).SetFromVector(offsets)
        discrete_state.get_mutable_vector(self.clutch_index).SetFromVector(clutch)


# ----------------------------------------------------------------------------------------------
# The replay of an operator log.


class ReplayOperator(LeafSystem):
    """Replays an operator log by zero-order hold.

    .. pydrake_system::

        name: ReplayOperator
        output_ports:
        - operator_force
        - clutch
        - operator_sample_time

    Ports: operator_force 12 (world, [tau; f] per arm, N m, N), clutch 2, and
    operator_sample_time 1 (s): at time t, the log's last sample k with time_s[k] <= t
    (before the first sample, the first). After the last sample the outputs stay at it
    and operator_sample_time stays at its time, so the master's timeout fires. The
    outputs depend on time only (no state).
    """

    #: A log's samples have their own times (a gap in the log is a timeout).
    SAMPLES_EVERY_STEP = False

    def __init__(self, log):
        """log: an OperatorLog, or the path of an operator log file."""
        super().__init__()
        self._log = log if isinstance(log, OperatorLog) else load_operator_log(log)
        self.operator_force_output = self.DeclareVectorOutputPort(
            "operator_force",
            12,
            lambda context, out: out.SetFromVector(
                self._log.operator_force[self.sample_index(context.get_time())]
            ),
            prerequisites_of_calc={self.time_ticket()},
        )
        self.clutch_output = self.DeclareVectorOutputPort(
            "clutch",
            2,
            lambda context, out: out.SetFromVector(self._log.clutch[self.sample_index(context.get_time())]),
            prerequisites_of_calc={self.time_ticket()},
        )
        self.operator_sample_time_output = self.DeclareVectorOutputPort(
            "operator_sample_time",
            1,
            lambda context, out: out.SetFromVector([self._log.time_s[self.sample_index(context.get_time())]]),
            prerequisites_of_calc={self.time_ticket()},
        )

    @property
    def log(self) -> OperatorLog:
        return self._log

    def sample_index(self, t: float) -> int:
        """The index of the sample held at time t."""
        k = int(np.searchsorted(self._log.time_s, t + TIME_EPSILON_S, side="right")) - 1
        return max(k, 0)
