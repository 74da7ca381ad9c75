"""The operator models' maths and configuration: the compliant human arm (a spring-damper from each
handle toward a goal the human has in mind), the script, the human's reach and reactions, the
gamepad (teleop_drake.blocks.operator has the systems)."""

import math
from dataclasses import dataclass, field

import numpy as np

from teleop_drake.common.errors import UserError
from teleop_drake.common.validation import all_finite, is_number
from teleop_drake.maths.kernels import scripted_operator_kernel
from teleop_drake.maths.master import ARMS
from teleop_drake.maths.rotations import rotation_error_floats, rotation_error_quaternion

TIME_EPSILON_S = 1e-9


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


def validate_human_arm_config(config: HumanArmConfig, prefix: str = "operator") -> None:
    """Raises UserError naming the field when a gain or limit is not positive."""
    for name in ARM_GAIN_FIELDS:
        value = getattr(config, name)
        if not (is_number(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be positive, got {value!r}")


def validate_arm_script(segments: list[ArmScriptSegment], prefix: str) -> None:
    """Raises UserError naming the segment and field when a value is out of range."""
    for i, segment in enumerate(segments):
        where = f"{prefix}[{i}]"
        if not (is_number(segment.start_s) and segment.start_s >= 0):
            raise UserError(f"{where}.start_s must be >= 0, got {segment.start_s!r}")
        for name in ("duration_s", "stop_when_cue_force_above_N"):
            if not is_number(getattr(segment, name)):
                raise UserError(f"{where}.{name} must be a finite number, got {getattr(segment, name)!r}")
        velocity = segment.goal_velocity_m_s
        if len(velocity) != 3 or not all(is_number(v) for v in velocity):
            raise UserError(f"{where}.goal_velocity_m_s must be 3 finite numbers, got {velocity!r}")
        gain = segment.follow_cue_gain_m_per_N_s
        if not (is_number(gain) and gain >= 0):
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
    if not (is_number(config.start_s) and config.start_s >= 0):
        raise UserError(f"{prefix}.start_s must be >= 0, got {config.start_s!r}")
    d = config.reach_direction
    if not (len(d) == 3 and all(is_number(v) for v in d) and math.hypot(*d) > 0):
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
        if not (is_number(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be positive, got {value!r}")
    if not (is_number(config.yield_gain_m_per_N_s) and config.yield_gain_m_per_N_s >= 0):
        raise UserError(f"{prefix}.yield_gain_m_per_N_s must be >= 0, got {config.yield_gain_m_per_N_s!r}")
    if config.dominant_hand not in ARMS:
        raise UserError(f"{prefix}.dominant_hand must be one of {ARMS}, got {config.dominant_hand!r}")


def validate_meshcat_operator_config(config: MeshcatOperatorConfig, prefix: str = "operator") -> None:
    """Raises UserError naming the field when the arm model or a control setting is invalid."""
    validate_human_arm_config(config, prefix)
    for name in ("slider_range_m", "gamepad_speed_m_s"):
        value = getattr(config, name)
        if not (is_number(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be positive, got {value!r}")
    if not (is_number(config.gamepad_deadzone) and 0 <= config.gamepad_deadzone < 1):
        raise UserError(f"{prefix}.gamepad_deadzone must be in [0, 1), got {config.gamepad_deadzone!r}")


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
    """The compliant human arm's force F_h (12,) on both handles, [tau; f] per arm, world: per
    arm tau = K_r e_R - D_r w and f = K (p_goal - p) - D v, each scaled down to its bound.

    goal_positions, positions: (6,) m; goal_quaternions, quaternions: (8,) wxyz;
    twists: (12,) the handles' [w; v]; gains: (6,) the values of ARM_GAIN_FIELDS. In floats
    (reference_human_arm_force is the same in numpy).
    """
    K, D, K_r, D_r, f_max, tau_max = (float(g) for g in gains)
    goal_p, p, goal_q, q, V = (
        np.asarray(x, float).ravel().tolist()
        for x in (goal_positions, positions, goal_quaternions, quaternions, twists)
    )
    F = []
    for k in range(2):
        e = rotation_error_floats(goal_q[4 * k : 4 * k + 4], q[4 * k : 4 * k + 4])
        tau = [K_r * e[j] - D_r * V[6 * k + j] for j in range(3)]
        f = [K * (goal_p[3 * k + j] - p[3 * k + j]) - D * V[6 * k + 3 + j] for j in range(3)]
        for x, bound in ((tau, tau_max), (f, f_max)):
            norm = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
            F += [c * (bound / norm) for c in x] if norm > bound else x
    return np.array(F)


def reference_human_arm_force(
    goal_positions: np.ndarray,
    goal_quaternions: np.ndarray,
    positions: np.ndarray,
    quaternions: np.ndarray,
    twists: np.ndarray,
    gains: np.ndarray,
) -> np.ndarray:
    """human_arm_force written as the equations, in numpy (the reference its fast path is tested
    against). The compliant human arm's force F_h (12,) on both handles, [tau; f] per arm, world.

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


def scripted_operator_step(
    behaviour: np.ndarray,
    goals: np.ndarray,
    handles: np.ndarray,
    hands: np.ndarray,
    haptic_force: np.ndarray,
    t: float,
    start_goals: np.ndarray,
    config: HumanOperatorConfig,
    dt: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """ScriptedOperator's update at time t, the reference (kernels.scripted_operator_kernel is its
    compiled twin): (the goals (6), the behaviour state (25)) after one step, or None when the
    handle or hand positions are not finite (the human then holds everything as it is).

    behaviour: the 25-vector of ScriptedOperator's state; handles (6) and hands (6): the handles'
    and the robot hands' positions (m); haptic_force (12): the felt F_m; start_goals (6): the
    goals at the start."""
    b = np.array(behaviour, float)
    if not (all_finite(handles) and all_finite(hands)):
        return None
    if b[1] < 0.5:
        b[1], b[2:8], b[8:14] = 1.0, handles, hands
        b[23] = max(config.start_s, t)  # the progress clock starts with the task
    goals = np.array(goals, float)
    offset = (handles - b[2:8]) - (hands - b[8:14])
    b[14:20] += (dt / config.lag_time_constant_s) * (offset - b[14:20])
    held = hands_held(offset - b[14:20], b[20:22] > 0.5, config.held_lag_m)
    b[20:22] = held
    if t >= config.start_s - TIME_EPSILON_S:
        d = np.asarray(config.reach_direction, float)
        k = 3 * ARMS.index(config.dominant_hand)
        advance = float((hands[k : k + 3] - b[8 + k : 11 + k]) @ d) / float(np.linalg.norm(d))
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
            start_goals,
            np.asarray(haptic_force, float),
            config,
            dt,
            done=b[24] > 0.5,
        )
        b[0] = float(gave_up)
    return goals, b


class ScriptedOperatorLaw:
    """scripted_operator_step with the config as an array, computed by scripted_operator_kernel
    (its compiled twin, tested equal to it): ScriptedOperator's per-step path."""

    def __init__(self, config: HumanOperatorConfig):
        d = np.asarray(config.reach_direction, float)
        self.settings = np.array(
            [
                config.start_s,
                config.lag_time_constant_s,
                config.held_lag_m,
                config.progress_m,
                config.done_after_s,
                config.reach_speed_m_s,
                config.yield_gain_m_per_N_s,
                config.max_retreat_m,
                config.max_lead_m,
                float(ARMS.index(config.dominant_hand)),
                TIME_EPSILON_S,
                *d,
            ],
            float,
        )

    def step(self, behaviour, goals, handles, hands, haptic_force, t, start_goals, dt):
        """scripted_operator_step(behaviour, goals, handles, hands, haptic_force, t, start_goals, config, dt)."""
        goals, b, ok = scripted_operator_kernel(
            behaviour, goals, handles, hands, haptic_force, t, start_goals, self.settings, dt
        )
        return (goals, b) if ok else None
