"""Human-input sources for the HUG master (teleop_drake.blocks.hug_master): who pushes the handles.

Every source has the outputs the master reads:

    operator_force        12, F_h, world, [tau; f] per arm (N m, N), right then left
    clutch                2, 1.0 = clutched (right, left)
    operator_sample_time  1, s, when the current sample was produced

ScriptedOperator and MeshcatOperator are a compliant human arm: a spring-damper from
each handle toward a goal pose the human has in mind, with a limited force,

    f = K (g - p) - D v,   tau = K_r log(q_g q^-1) - D_r w,   |f| <= f_max, |tau| <= tau_max,

so no hand position is scripted on the robot: the human pushes the master, the
master's haptic force really acts on the device, and the human may yield to it. The
scripted operator moves its goals by a script; the Meshcat one by sliders and a
gamepad in the browser. ReplayOperator plays back a recorded operator log.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex

from teleop_drake.blocks.hug_master import ARMS, rotation_error_quaternion
from teleop_drake.common.errors import UserError

TIME_EPSILON_S = 1e-9


# ----------------------------------------------------------------------------------------------
# Configuration.


@dataclass
class ArmScriptSegment:
    """What the scripted human does with one hand from ``start_s`` for ``duration_s``.

    Fields (units in the names):
        start_s: when the segment begins, s (>= 0).
        duration_s: how long it lasts, s; <= 0: until the end of the run.
        goal_velocity_m_s: (3,) how fast the hand's goal advances (world, m/s).
        stop_when_cue_force_above_N: once the haptic force on that arm (the norm of its
            translational part) exceeds this, the human stops advancing the goal for the
            rest of the segment ("until told to stop"); <= 0: never.
        follow_cue_gain_m_per_N_s: the human yields to the cue: the goal also moves along
            the measured haptic force (translational part) at this many m/s per N (>= 0).
        clutch: whether the human holds that arm's clutch during the segment.

    When several segments of an arm are active, the last listed wins; with none active
    the goal stays and the clutch is released.
    """

    start_s: float = 0.0
    duration_s: float = 0.0
    goal_velocity_m_s: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    stop_when_cue_force_above_N: float = 0.0
    follow_cue_gain_m_per_N_s: float = 0.0
    clutch: bool = False


@dataclass
class HumanArmConfig:
    """The compliant human arm model shared by ScriptedOperator and MeshcatOperator.

    Fields (units in the names; isotropic gains):
        arm_stiffness_N_per_m, arm_damping_N_s_per_m: the hand's translational spring-damper.
        arm_rotational_stiffness_N_m_per_rad, arm_rotational_damping_N_m_s_per_rad: its
            rotational spring-damper (toward the initial orientation).
        max_force_N: the norm of the human's force per hand is limited to this.
        max_torque_N_m: the norm of the human's torque per hand is limited to this.
        time_step_s: the period of the discrete update, s.

    The defaults are those of a relaxed human arm holding a handle (stiffness of a few
    hundred N/m, damping ratio near 0.7 on the 3 kg master handle) and the force a human
    comfortably applies for long (60 N).
    """

    arm_stiffness_N_per_m: float = 300.0
    arm_damping_N_s_per_m: float = 40.0
    arm_rotational_stiffness_N_m_per_rad: float = 5.0
    arm_rotational_damping_N_m_s_per_rad: float = 0.5
    max_force_N: float = 60.0
    max_torque_N_m: float = 5.0
    time_step_s: float = 0.001


@dataclass
class ScriptedOperatorConfig(HumanArmConfig):
    """The scripted human: the arm model (HumanArmConfig's fields) and a script per hand.

    Fields:
        right, left: the ArmScriptSegments of each hand.
    """

    right: list[ArmScriptSegment] = field(default_factory=list)
    left: list[ArmScriptSegment] = field(default_factory=list)


@dataclass
class MeshcatOperatorConfig(HumanArmConfig):
    """The interactive human: the arm model (HumanArmConfig's fields) and the browser controls.

    Fields (units in the names):
        slider_range_m: the sliders move each goal by up to this much per axis (m).
        gamepad_speed_m_s: a gamepad stick or button fully pressed moves a goal this fast.
        gamepad_deadzone: stick deflections below this (of 1) are ignored.
    """

    slider_range_m: float = 0.6
    gamepad_speed_m_s: float = 0.1
    gamepad_deadzone: float = 0.1


@dataclass
class HumanOperatorConfig(HumanArmConfig):
    """The paper's user, as one model for every experiment: told to "reach as far as possible
    along x with the hands", and reacting to what it feels and sees.

    The arm model is HumanArmConfig's (a compliant arm toward a goal the human has in mind).
    From ``start_s`` the human moves both goals along ``reach_direction`` at
    ``reach_speed_m_s``, each at most ``max_lead_m`` ahead of its handle (so the human pushes
    with at most K max_lead_m: 300 N/m x 0.07 m = 21 N, more than the cue's F_max = 15 N: the
    cue informs, it does not overpower the human). It keeps pushing as long as the run lasts:
    the reach ends where the robot stops the hand (the command scaling of eq. 22 at alpha = 1,
    the workspace and balance limits), never at a threshold of the human's.

    It sees whether each robot hand follows its handle: the hand's lag is the part of the
    handle-to-hand offset (handle displacement minus hand displacement since the start) that
    built up over about the last ``lag_time_constant_s`` (the offset minus its low-pass), and
    the hand looks held while that lag exceeds ``held_lag_m`` (and until it falls below half
    of it). Its one reaction, the paper's user's in experiment II ("the user then reactively
    started moving the left hand backwards, following the haptic guidance"): once both hands
    look held, pushing on with both gains nothing, and the human gives up reaching with the
    other hand for the rest of the run. From then on, while the ``dominant_hand`` looks held
    and the other hand follows, the human lets the other hand follow the cue it feels (its goal
    moves along the felt force at ``yield_gain_m_per_N_s`` m/s per N), but not more than
    ``max_retreat_m`` behind where it started along the instruction (the human's own body);
    otherwise the other hand stays where it is. With no cue (guidance off) this reaction moves
    nothing. And the human ends the task: once the robot's dominant hand has gained less than
    ``progress_m`` along the instruction in ``done_after_s``, it has reached as far as it can,
    and it stops moving its goals for the rest of the run (a goal still stays within
    ``max_lead_m`` of its handle, so a handle pushed far back drags it along).

    Fields (units in the names):
        start_s: when the human starts reaching, s (>= 0).
        reach_direction: (3,) the instruction's direction in the master frame (normalised).
        reach_speed_m_s: how fast the human moves a goal [0.03: the paper's figures reach
            about 40 cm in 15 s].
        max_lead_m: a goal is at most this far ahead of its handle, m.
        dominant_hand: "right" or "left": the hand the human reaches with first.
        held_lag_m: the lag (m) at which the human sees a robot hand held [0.02: at the
            reaching speed, a hand slowed to a third of its handle's speed for a second].
        lag_time_constant_s: over about how long the human judges the lag, s [1.0].
        yield_gain_m_per_N_s: how readily the given-up hand follows the felt force, m/(N s).
        max_retreat_m: how far behind its start (along the instruction) the human can pull a
            handle back, m [0.4: HUG's handles start about 0.4 m in front of the operator's
            chest].
        done_after_s, progress_m: the human takes its dominant hand's reach as the farthest
            once the hand has gained less than progress_m (m) in done_after_s (s) [5.0, 0.01].
    """

    start_s: float = 0.5
    reach_direction: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])
    reach_speed_m_s: float = 0.03
    max_lead_m: float = 0.07
    dominant_hand: str = "right"
    held_lag_m: float = 0.02
    lag_time_constant_s: float = 1.0
    yield_gain_m_per_N_s: float = 0.005
    max_retreat_m: float = 0.4
    done_after_s: float = 5.0
    progress_m: float = 0.01


ARM_GAIN_FIELDS = (
    "arm_stiffness_N_per_m",
    "arm_damping_N_s_per_m",
    "arm_rotational_stiffness_N_m_per_rad",
    "arm_rotational_damping_N_m_s_per_rad",
    "max_force_N",
    "max_torque_N_m",
)


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def validate_human_arm_config(config: HumanArmConfig, prefix: str = "operator") -> None:
    """Raises UserError naming the field when a gain or limit is not positive."""
    for name in (*ARM_GAIN_FIELDS, "time_step_s"):
        value = getattr(config, name)
        if not (_is_number(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be positive, got {value!r}")


def validate_arm_script(segments: list[ArmScriptSegment], prefix: str) -> None:
    """Raises UserError naming the segment and field when a value is out of range."""
    for i, segment in enumerate(segments):
        where = f"{prefix}[{i}]"
        if not (_is_number(segment.start_s) and segment.start_s >= 0):
            raise UserError(f"{where}.start_s must be >= 0, got {segment.start_s!r}")
        for name in ("duration_s", "stop_when_cue_force_above_N"):
            if not _is_number(getattr(segment, name)):
                raise UserError(f"{where}.{name} must be a finite number, got {getattr(segment, name)!r}")
        velocity = segment.goal_velocity_m_s
        if len(velocity) != 3 or not all(_is_number(v) for v in velocity):
            raise UserError(f"{where}.goal_velocity_m_s must be 3 finite numbers, got {velocity!r}")
        gain = segment.follow_cue_gain_m_per_N_s
        if not (_is_number(gain) and gain >= 0):
            raise UserError(f"{where}.follow_cue_gain_m_per_N_s must be >= 0, got {gain!r}")
        if not isinstance(segment.clutch, bool):
            raise UserError(f"{where}.clutch must be true or false, got {segment.clutch!r}")


def validate_scripted_operator_config(config: ScriptedOperatorConfig, prefix: str = "operator") -> None:
    """Raises UserError naming the field when the arm model or a script segment is invalid."""
    validate_human_arm_config(config, prefix)
    for arm in ARMS:
        validate_arm_script(getattr(config, arm), f"{prefix}.{arm}")


def validate_human_operator_config(config: HumanOperatorConfig, prefix: str = "operator") -> None:
    """Raises UserError naming the field when the arm model or a behaviour setting is invalid."""
    validate_human_arm_config(config, prefix)
    if not (_is_number(config.start_s) and config.start_s >= 0):
        raise UserError(f"{prefix}.start_s must be >= 0, got {config.start_s!r}")
    d = config.reach_direction
    if not (len(d) == 3 and all(_is_number(v) for v in d) and math.hypot(*d) > 0):
        raise UserError(f"{prefix}.reach_direction must be 3 finite numbers, not all 0, got {d!r}")
    for name in (
        "reach_speed_m_s",
        "max_lead_m",
        "held_lag_m",
        "lag_time_constant_s",
        "max_retreat_m",
        "done_after_s",
        "progress_m",
    ):
        value = getattr(config, name)
        if not (_is_number(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be positive, got {value!r}")
    if config.lag_time_constant_s < config.time_step_s:
        raise UserError(
            f"{prefix}.lag_time_constant_s must be at least time_step_s ({config.time_step_s!r} s), "
            f"got {config.lag_time_constant_s!r}"
        )
    if not (_is_number(config.yield_gain_m_per_N_s) and config.yield_gain_m_per_N_s >= 0):
        raise UserError(f"{prefix}.yield_gain_m_per_N_s must be >= 0, got {config.yield_gain_m_per_N_s!r}")
    if config.dominant_hand not in ARMS:
        raise UserError(f"{prefix}.dominant_hand must be one of {ARMS}, got {config.dominant_hand!r}")


def validate_meshcat_operator_config(config: MeshcatOperatorConfig, prefix: str = "operator") -> None:
    """Raises UserError naming the field when the arm model or a control setting is invalid."""
    validate_human_arm_config(config, prefix)
    for name in ("slider_range_m", "gamepad_speed_m_s"):
        value = getattr(config, name)
        if not (_is_number(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be positive, got {value!r}")
    if not (_is_number(config.gamepad_deadzone) and 0 <= config.gamepad_deadzone < 1):
        raise UserError(f"{prefix}.gamepad_deadzone must be in [0, 1), got {config.gamepad_deadzone!r}")


# ----------------------------------------------------------------------------------------------
# Pure functions.


def _limit_norm(x: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(x))
    return x * (limit / norm) if norm > limit else x


def human_arm_force(
    goal_positions: np.ndarray,
    goal_quaternions: np.ndarray,
    positions: np.ndarray,
    quaternions: np.ndarray,
    twists: np.ndarray,
    gains: np.ndarray,
) -> np.ndarray:
    """The compliant human arm's force F_h (12,) on both handles, [tau; f] per arm, world.

    goal_positions, positions: (6,) m; goal_quaternions, quaternions: (8,) wxyz;
    twists: (12,) the handles' [w; v]; gains: (6,) the values of ARM_GAIN_FIELDS.
    """
    K, D, K_r, D_r, f_max, tau_max = gains
    F = np.zeros(12)
    for k in range(2):
        w, v = twists[6 * k : 6 * k + 3], twists[6 * k + 3 : 6 * k + 6]
        error = rotation_error_quaternion(goal_quaternions[4 * k : 4 * k + 4], quaternions[4 * k : 4 * k + 4])
        tau = K_r * error - D_r * w
        f = K * (goal_positions[3 * k : 3 * k + 3] - positions[3 * k : 3 * k + 3]) - D * v
        F[6 * k : 6 * k + 3] = _limit_norm(tau, tau_max)
        F[6 * k + 3 : 6 * k + 6] = _limit_norm(f, f_max)
    return F


def active_segment(segments: list[ArmScriptSegment], t: float) -> ArmScriptSegment | None:
    """The segment active at time t (the last listed of those active), or None."""
    chosen = None
    for segment in segments:
        started = t >= segment.start_s - TIME_EPSILON_S
        ended = segment.duration_s > 0 and t >= segment.start_s + segment.duration_s - TIME_EPSILON_S
        if started and not ended:
            chosen = segment
    return chosen


def advance_scripted_goal(
    goal: np.ndarray,
    stopped_at_s: float,
    segment: ArmScriptSegment | None,
    haptic_force: np.ndarray,
    t: float,
    dt: float,
) -> tuple[np.ndarray, float]:
    """One hand's goal (3,) and stop time (-1: advancing) after the step at time t.

    haptic_force: (6,) that arm's F_m [tau; f]. The human stops for the rest of the
    segment once the norm of f exceeds the segment's threshold; until then the goal
    moves by goal_velocity dt + follow_cue_gain f dt.
    """
    if segment is None:
        return goal, stopped_at_s
    stopped = stopped_at_s >= segment.start_s - TIME_EPSILON_S
    f = np.asarray(haptic_force[3:], float)
    f = np.where(np.isfinite(f), f, 0.0)
    threshold = segment.stop_when_cue_force_above_N
    if not stopped and threshold > 0 and np.linalg.norm(f) > threshold:
        stopped, stopped_at_s = True, t
    if stopped:
        return goal, stopped_at_s
    step = dt * (np.asarray(segment.goal_velocity_m_s, float) + segment.follow_cue_gain_m_per_N_s * f)
    return goal + step, stopped_at_s


def hands_held(lag_m: np.ndarray, was_held: np.ndarray, held_lag_m: float) -> np.ndarray:
    """(2,) bool: which robot hands look held, from their lags (2, 3) m, with hysteresis: held
    from a lag above held_lag_m until it falls below half of it."""
    lag = np.linalg.norm(np.asarray(lag_m, float).reshape(2, 3), axis=1)
    lag = np.where(np.isfinite(lag), lag, 0.0)
    return np.where(np.asarray(was_held, bool), lag > 0.5 * held_lag_m, lag > held_lag_m)


def advance_human_goals(
    goals: np.ndarray,
    gave_up: bool,
    held: np.ndarray,
    handle_positions: np.ndarray,
    start_goals: np.ndarray,
    haptic_force: np.ndarray,
    config: HumanOperatorConfig,
    dt: float,
    done: bool = False,
) -> tuple[np.ndarray, bool]:
    """The human's goals (6,) and whether it has given up reaching with the other hand, after
    one step. See HumanOperatorConfig for the behaviour.

    held: (2,) bool, which robot hands look held (:func:`hands_held`). handle_positions: (6,) m.
    start_goals: (6,) the goals at the start, m. haptic_force: (12,) the felt F_m [tau; f] per
    arm. done: the human has ended the task (no goal advances).
    """
    d = np.asarray(config.reach_direction, float)
    d = d / np.linalg.norm(d)
    dominant = ARMS.index(config.dominant_hand)
    gave_up = bool(gave_up or (held[0] and held[1]))
    out = np.array(goals, float)
    for k in range(2):
        part = slice(3 * k, 3 * k + 3)
        goal = out[part]
        if done:
            pass
        elif k == dominant or not gave_up:
            goal = goal + dt * config.reach_speed_m_s * d
        elif held[dominant] and not held[k]:
            f = np.asarray(haptic_force[6 * k + 3 : 6 * k + 6], float)
            goal = goal + dt * config.yield_gain_m_per_N_s * np.where(np.isfinite(f), f, 0.0)
            behind = float((goal - start_goals[part]) @ d) + config.max_retreat_m
            if behind < 0.0:  # not back past the human's body
                goal = goal - behind * d
        out[part] = handle_positions[part] + _limit_norm(goal - handle_positions[part], config.max_lead_m)
    return out, gave_up


def _gamepad_axis(value: float, deadzone: float) -> float:
    if not math.isfinite(value) or abs(value) < deadzone:
        return 0.0
    return math.copysign((abs(value) - deadzone) / (1.0 - deadzone), value)


def gamepad_goal_velocities(
    axes, buttons, speed_m_s: float, deadzone: float
) -> tuple[np.ndarray, np.ndarray]:
    """The goal velocities (6,) right then left (world, m/s) and clutches (2,) a gamepad
    (standard mapping) commands; see MeshcatOperator for the mapping."""

    def axis(i):
        return _gamepad_axis(float(axes[i]), deadzone) if i < len(axes) else 0.0

    def button(i):
        value = float(buttons[i]) if i < len(buttons) else 0.0
        return value if math.isfinite(value) else 0.0

    right = np.array([-axis(1), -axis(0), button(4) - button(6)])
    left = np.array([-axis(3), -axis(2), button(5) - button(7)])
    clutch = np.array([1.0 if button(0) >= 0.5 else 0.0, 1.0 if button(1) >= 0.5 else 0.0])
    return speed_m_s * np.concatenate([right, left]), clutch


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

    def __init__(self, config: HumanArmConfig, initial_handle_poses: dict[str, RigidTransform]):
        super().__init__()
        self._config = config
        self._dt = config.time_step_s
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
            lambda context, out: out.SetFromVector([context.get_time()]),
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
            human_arm_force(
                self.goal_positions(context),
                context.get_numeric_parameter(self.goal_quaternions_index).get_value(),
                self.handle_positions_input.Eval(context),
                self.handle_quaternions_input.Eval(context),
                self.handle_twists_input.Eval(context),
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

    def __init__(self, config: ScriptedOperatorConfig, initial_handle_poses: dict[str, RigidTransform]):
        validate_scripted_operator_config(config)
        super().__init__(config, initial_handle_poses)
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

    def __init__(self, config: HumanOperatorConfig, initial_handle_poses: dict[str, RigidTransform]):
        validate_human_operator_config(config)
        super().__init__(config, initial_handle_poses)
        self.end_effector_positions_input = self.DeclareVectorInputPort("end_effector_positions_W", 12)
        # gave up (1), initialised (1), initial handle positions (6), initial hand positions (6),
        # low-passed offsets (6), held flags (2), progress mark (advance, time) (2), done (1).
        self.behaviour_index = self.DeclareDiscreteState(np.zeros(25))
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
        config = self._config
        b = np.array(context.get_discrete_state(self.behaviour_index).get_value())
        handles = np.asarray(self.handle_positions_input.Eval(context), float)
        hands = np.asarray(self.end_effector_positions_input.Eval(context), float)[6:12]
        if not (np.all(np.isfinite(handles)) and np.all(np.isfinite(hands))):
            return  # the state stays as it is
        if b[1] < 0.5:
            b[1], b[2:8], b[8:14] = 1.0, handles, hands
            b[23] = max(config.start_s, context.get_time())  # the progress clock starts with the task
        goals = np.array(self.goal_positions(context))
        offset = (handles - b[2:8]) - (hands - b[8:14])
        b[14:20] += (self._dt / config.lag_time_constant_s) * (offset - b[14:20])
        held = hands_held(offset - b[14:20], b[20:22] > 0.5, config.held_lag_m)
        b[20:22] = held
        if context.get_time() >= config.start_s - TIME_EPSILON_S:
            d = np.asarray(config.reach_direction, float)
            k = 3 * ARMS.index(config.dominant_hand)
            advance = float((hands[k : k + 3] - b[8 + k : 11 + k]) @ d) / float(np.linalg.norm(d))
            t = context.get_time()
            if not b[22] <= advance - config.progress_m:  # no new progress (NaN counts as none)
                if t - b[23] >= config.done_after_s - TIME_EPSILON_S:
                    b[24] = 1.0
            else:
                b[22], b[23] = advance, t
            goals, gave_up = advance_human_goals(
                goals,
                b[0] > 0.5,
                held,
                handles,
                self._initial_goal_positions,
                np.asarray(self.haptic_force_input.Eval(context), float),
                config,
                self._dt,
                done=b[24] > 0.5,
            )
            b[0] = float(gave_up)
        discrete_state.get_mutable_vector(self.goal_positions_index).SetFromVector(goals)
        discrete_state.get_mutable_vector(self.behaviour_index).SetFromVector(b)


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
        self, meshcat: Meshcat, initial_handle_poses: dict[str, RigidTransform], config: MeshcatOperatorConfig
    ):
        validate_meshcat_operator_config(config)
        super().__init__(config, initial_handle_poses)
        self._meshcat = meshcat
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
# Operator logs.


@dataclass
class OperatorLog:
    """A recorded operator: time_s (T,) strictly increasing, s; operator_force (T, 12),
    [tau; f] per arm (N m, N); clutch (T, 2)."""

    time_s: np.ndarray
    operator_force: np.ndarray
    clutch: np.ndarray


def _check_log(source: str, time_s, operator_force, clutch) -> OperatorLog:
    time_s = np.asarray(time_s, float)
    operator_force = np.asarray(operator_force, float)
    clutch = np.asarray(clutch, float)
    if time_s.ndim != 1 or len(time_s) < 1:
        raise UserError(f"{source}: time_s must be a non-empty 1-D array, got shape {time_s.shape}")
    if not np.all(np.isfinite(time_s)) or np.any(np.diff(time_s) <= 0):
        raise UserError(f"{source}: time_s must be finite and strictly increasing")
    T = len(time_s)
    if operator_force.shape != (T, 12):
        raise UserError(f"{source}: operator_force must have shape ({T}, 12), got {operator_force.shape}")
    if clutch.shape != (T, 2):
        raise UserError(f"{source}: clutch must have shape ({T}, 2), got {clutch.shape}")
    return OperatorLog(time_s, operator_force, clutch)


def save_operator_log(path, time_s, operator_force, clutch) -> None:
    """Writes an operator log (.npz with arrays time_s, operator_force, clutch).

    Non-finite forces are kept (replaying a fault reproduces it)."""
    log = _check_log(f"operator log {path}", time_s, operator_force, clutch)
    with open(Path(path), "wb") as f:
        np.savez(f, time_s=log.time_s, operator_force=log.operator_force, clutch=log.clutch)


def load_operator_log(path) -> OperatorLog:
    """Reads and checks an operator log written by save_operator_log; errors name the file and field."""
    source = f"operator log {path}"
    try:
        data = np.load(Path(path), allow_pickle=False)
    except FileNotFoundError:
        raise UserError(f"{source}: file not found") from None
    except Exception as e:
        raise UserError(f"{source}: not a readable .npz file ({type(e).__name__}: {e})") from None
    with data:
        arrays = {}
        for name in ("time_s", "operator_force", "clutch"):
            if name not in data.files:
                raise UserError(f"{source}: missing array {name} (has {', '.join(data.files) or 'none'})")
            arrays[name] = data[name]
    return _check_log(source, **arrays)


@dataclass
class ForcePulse:
    """A wrench on the handles, held from ``start_s`` for ``duration_s`` (s).

    wrench: 12, [tau; f] per arm, right then left, world (N m, N). Non-finite entries
    (YAML ``.nan``, ``.inf``) stand for a faulty force sensor.
    """

    start_s: float = 1.0
    duration_s: float = 0.1
    wrench: list[float] = field(default_factory=lambda: [0.0] * 12)


@dataclass
class OperatorDisturbanceConfig:
    """A disturbance in place of a human (``teleop.operator: disturbance``): forces straight on
    the handles, with no grip model, for testing what the loop withstands.

    Fields:
        random_force_rms_N, random_torque_rms_N_m: band-limited random forces and torques,
            rms per axis, on both handles (0: none).
        random_bandwidth_hz: the random signal is white noise through two first-order
            low-passes at this frequency (Hz).
        random_start_s: when the random signal starts (s).
        seed: of the random signal.
        pulses: wrenches held for a while (constant pushes, spikes, non-finite readings),
            added to the random signal.
    """

    random_force_rms_N: float = 0.0
    random_torque_rms_N_m: float = 0.0
    random_bandwidth_hz: float = 3.0
    random_start_s: float = 0.5
    seed: int = 0
    pulses: list[ForcePulse] = field(default_factory=list)


def validate_operator_disturbance_config(
    config: OperatorDisturbanceConfig, prefix: str = "disturbance"
) -> None:
    """Raises UserError naming ``{prefix}.{field}`` and its value when a field is out of range."""
    for name in ("random_force_rms_N", "random_torque_rms_N_m", "random_start_s"):
        value = getattr(config, name)
        if not (_is_number(value) and math.isfinite(value) and value >= 0):
            raise UserError(f"{prefix}.{name} must be a finite number >= 0, got {value!r}")
    if not (_is_number(config.random_bandwidth_hz) and 0 < config.random_bandwidth_hz < math.inf):
        raise UserError(
            f"{prefix}.random_bandwidth_hz must be a positive number, got {config.random_bandwidth_hz!r}"
        )
    for i, pulse in enumerate(config.pulses):
        if len(pulse.wrench) != 12:
            raise UserError(f"{prefix}.pulses[{i}].wrench must have 12 entries, got {len(pulse.wrench)}")
        for name in ("start_s", "duration_s"):
            value = getattr(pulse, name)
            if not (_is_number(value) and math.isfinite(value) and value >= 0):
                raise UserError(f"{prefix}.pulses[{i}].{name} must be a finite number >= 0, got {value!r}")


def band_limited_force(
    steps: int,
    dt: float,
    *,
    seed: int = 7,
    bandwidth_hz: float = 2.0,
    force_rms_N: float = 3.0,
    torque_rms_N_m: float = 0.03,
) -> np.ndarray:
    """(steps, 12) white noise through two first-order low-passes at bandwidth_hz, scaled to
    torque_rms_N_m and force_rms_N per axis ([tau; f] per arm). Behind the grip the defaults move
    the handles at about 0.09 m/s and 0.04 rad/s rms. (With 0.1 N m, 0.14 rad/s rms, the robot
    fell after 2.7 s: the balancer does not hold random hand turns and moves together.)"""
    rng = np.random.default_rng(seed)
    a = dt / (dt + 1.0 / (2 * np.pi * bandwidth_hz))
    white = rng.normal(size=(steps, 12))
    out = np.zeros((steps, 12))
    y1 = y2 = np.zeros(12)
    for k in range(steps):
        y1 = y1 + a * (white[k] - y1)
        y2 = y2 + a * (y1 - y2)
        out[k] = y2
    spread = out.std(axis=0)
    if steps < 2 or not np.all(spread > 0):
        raise UserError(f"band_limited_force: need at least 2 steps, got {steps}")
    out /= spread
    return out * np.array(([torque_rms_N_m] * 3 + [force_rms_N] * 3) * 2)


def operator_disturbance_log(config: OperatorDisturbanceConfig, duration_s: float, dt: float) -> OperatorLog:
    """The disturbance as an operator log (one sample per step of dt over duration_s, no clutch),
    replayed by :class:`ReplayOperator`."""
    steps = int(math.ceil(duration_s / dt)) + 1
    time_s = dt * np.arange(steps)
    force = np.zeros((steps, 12))
    if config.random_force_rms_N > 0 or config.random_torque_rms_N_m > 0:
        start = int(round(config.random_start_s / dt))
        if steps - start >= 2:
            force[start:] = band_limited_force(
                steps - start,
                dt,
                seed=config.seed,
                bandwidth_hz=config.random_bandwidth_hz,
                force_rms_N=config.random_force_rms_N,
                torque_rms_N_m=config.random_torque_rms_N_m,
            )
    for pulse in config.pulses:
        on = (time_s >= pulse.start_s - TIME_EPSILON_S) & (
            time_s < pulse.start_s + pulse.duration_s - TIME_EPSILON_S
        )
        force[on] += np.asarray(pulse.wrench, float)
    return OperatorLog(time_s, force, np.zeros((steps, 2)))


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
