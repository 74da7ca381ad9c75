"""The bimanual haptic master HUG (paper eq. 8): two gravity-compensated handles in Cartesian space.

The paper models each arm of the master as

    M_m(x) xdd + C_m(x, xd) xd = F_m + F_h                                  (eq. 8)

with F_m the haptic force the controller renders and F_h the human's force.
Here each handle is a free 6-D body with a constant diagonal (isotropic) mass and
a viscous friction, the residual friction a gravity-compensated, torque-controlled
light-weight-robot arm leaves at its handle:

    M xdd = F_m + F_h - B_f xd,   M = diag(I_r 1_3, m 1_3),   B_f = diag(b_r 1_3, b 1_3)

(twist order [w; v], wrench order [tau; f]). The configuration-dependent parts of
M_m(x) and the Coriolis term C_m are dropped: at hand speeds (< 1 m/s) they are small
next to the friction, and the paper publishes no model of them.

Integration (one discrete step of dt): friction implicit, position from the new velocity,

    v' = (M/dt + B_f)^-1 (M/dt v + F),   p' = p + dt v',   q' = exp(dt w') q

where q is the handle's orientation (unit quaternion wxyz, world frame) and w the
angular velocity expressed in the world, so the orientation update is the exact
exponential of the rotation vector dt w', applied on the left, then renormalised.

Master frame = the robot's world frame: positions, twists and wrenches are all in
it, without scaling (the rotation map R_k of the paper lives in the coupling).
"""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from teleop_drake.common.errors import UserError

ARMS = ("right", "left")
ARM_STATE_SIZE = 13  # p (3), quaternion wxyz (4), w (3), v (3)
STATE_SIZE = 2 * ARM_STATE_SIZE

FAULT_NONE = 0
FAULT_NON_FINITE_FORCE = 1
FAULT_POSE_JUMP = 2
FAULT_OPERATOR_TIMEOUT = 3


@dataclass
class MasterConfig:
    """The HUG master's model and its safety checks. Every arm has the same parameters.

    Fields (units in the names):
        translational_mass_kg: m, the handle's apparent mass along each world axis.
        rotational_inertia_kg_m2: I_r, the handle's apparent rotational inertia about each axis.
        translational_friction_N_s_per_m: b, viscous friction on the handle's linear velocity.
        rotational_friction_N_m_s_per_rad: b_r, viscous friction on its angular velocity.
        max_speed_m_s: the fastest a handle can move; a step moving a handle further than
            max_speed_m_s * time_step_s is a pose jump (fault 2).
        operator_timeout_s: an operator sample older than this is a timeout (fault 3).
        on_operator_fault: "hold": while a fault is active, and fault_recovery_s after the
            last fault event, the coupled twists are zero (the robot's hands hold their
            pose), then coupling resumes; "stop": the first fault latches for the rest of
            the run.
        fault_recovery_s: with "hold", how long a fault stays active after its last event.
        rearm_max_speed_m_s, rearm_max_angular_speed_rad_s: with "hold", a fault clears only
            once both handles move slower than these (0.1 m/s, 1 rad/s: a hand at rest in a
            person's grip); a handle still flying after a spike does not re-arm the coupling.
        time_step_s: the period of the discrete update, s.

    The defaults are inferred, not published (the paper and HUG's papers give the
    workspace, 1.1 m, and the payload, 20 kg per arm, only). HUG's arms are DLR/KUKA
    light-weight robots (about 14 kg, 7 joints each); under gravity compensation and
    torque control the apparent Cartesian mass of such an arm at its flange is a few kg
    depending on the posture (3 kg taken here), the wrist and handle's apparent
    rotational inertia a few 10^-2 kg m^2 (0.05), and the friction left after friction
    compensation is light: 3 N s/m (a 1 s velocity time constant m / b) and
    0.1 N m s/rad (0.5 s). 3 m/s is above any hand speed of teleoperation and below
    what a one-step glitch produces.
    """

    translational_mass_kg: float = 3.0
    rotational_inertia_kg_m2: float = 0.05
    translational_friction_N_s_per_m: float = 3.0
    rotational_friction_N_m_s_per_rad: float = 0.1
    max_speed_m_s: float = 3.0
    operator_timeout_s: float = 0.2
    on_operator_fault: str = "hold"
    fault_recovery_s: float = 0.2
    rearm_max_speed_m_s: float = 0.1
    rearm_max_angular_speed_rad_s: float = 1.0
    time_step_s: float = 0.001


def validate_master_config(config: MasterConfig, prefix: str = "master") -> None:
    """Raises UserError naming the field when a value is out of range."""
    for name in (
        "translational_mass_kg",
        "rotational_inertia_kg_m2",
        "max_speed_m_s",
        "operator_timeout_s",
        "rearm_max_speed_m_s",
        "rearm_max_angular_speed_rad_s",
        "time_step_s",
    ):
        value = getattr(config, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be positive, got {value!r}")
    for name in ("translational_friction_N_s_per_m", "rotational_friction_N_m_s_per_rad", "fault_recovery_s"):
        value = getattr(config, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise UserError(f"{prefix}.{name} must be >= 0, got {value!r}")
    if config.on_operator_fault not in ("hold", "stop"):
        raise UserError(f"{prefix}.on_operator_fault must be hold or stop, got {config.on_operator_fault!r}")


# ----------------------------------------------------------------------------------------------
# Quaternions (wxyz, Hamilton product), shared with teleop_drake.blocks.operator.


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Hamilton product a b of two quaternions wxyz."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quaternion_exp(rotation_vector: np.ndarray) -> np.ndarray:
    """The unit quaternion wxyz of the rotation by the rotation vector (rad): exp(r / 2)."""
    angle = float(np.linalg.norm(rotation_vector))
    if angle < 1e-12:
        return np.concatenate([[1.0], 0.5 * np.asarray(rotation_vector, float)])
    return np.concatenate(
        [[math.cos(angle / 2)], math.sin(angle / 2) / angle * np.asarray(rotation_vector, float)]
    )


def quaternion_log(q: np.ndarray) -> np.ndarray:
    """The rotation vector (rad, angle in [0, pi]) of the unit quaternion q wxyz."""
    q = np.asarray(q, float)
    if q[0] < 0:
        q = -q
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-12:
        return 2.0 * q[1:]
    return 2.0 * math.atan2(s, q[0]) / s * q[1:]


def rotation_error_quaternion(q_goal: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The rotation vector (rad, world) that turns orientation q into q_goal: log(q_goal q^-1)."""
    q_inv = np.array([q[0], -q[1], -q[2], -q[3]])
    return quaternion_log(quaternion_multiply(q_goal, q_inv))


# ----------------------------------------------------------------------------------------------
# The device model.


def initial_master_state(poses: dict[str, RigidTransform]) -> np.ndarray:
    """The 26-vector of handles at rest at ``poses`` {"right": X_WR, "left": X_WL}."""
    state = np.zeros(STATE_SIZE)
    for k, arm in enumerate(ARMS):
        X = poses[arm]
        i = ARM_STATE_SIZE * k
        state[i : i + 3] = X.translation()
        state[i + 3 : i + 7] = X.rotation().ToQuaternion().wxyz()
    return state


def master_step(state: np.ndarray, F_total: np.ndarray, config: MasterConfig) -> np.ndarray:
    """One step of eq. (8): the 26-vector state after time_step_s under the wrenches F_total.

    state: per arm [p (3, m), quaternion wxyz (4), w (3, rad/s), v (3, m/s)], right then left.
    F_total: (12,) F_m + F_h per arm, [tau; f] (N m, N), world frame.
    """
    state = np.asarray(state, float)
    F_total = np.asarray(F_total, float)
    dt = config.time_step_s
    m, inertia = config.translational_mass_kg, config.rotational_inertia_kg_m2
    b, b_r = config.translational_friction_N_s_per_m, config.rotational_friction_N_m_s_per_rad
    out = np.empty(STATE_SIZE)
    for k in range(2):
        i = ARM_STATE_SIZE * k
        p, q, w, v = state[i : i + 3], state[i + 3 : i + 7], state[i + 7 : i + 10], state[i + 10 : i + 13]
        tau, f = F_total[6 * k : 6 * k + 3], F_total[6 * k + 3 : 6 * k + 6]
        w_next = (inertia / dt * w + tau) / (inertia / dt + b_r)
        v_next = (m / dt * v + f) / (m / dt + b)
        q_next = quaternion_multiply(quaternion_exp(dt * w_next), q)
        out[i : i + 3] = p + dt * v_next
        out[i + 3 : i + 7] = q_next / np.linalg.norm(q_next)
        out[i + 7 : i + 10] = w_next
        out[i + 10 : i + 13] = v_next
    return out


def handle_positions(state: np.ndarray) -> np.ndarray:
    """(6,) right then left handle positions, m."""
    return np.concatenate([state[0:3], state[13:16]])


def handle_quaternions(state: np.ndarray) -> np.ndarray:
    """(8,) right then left handle orientations, quaternion wxyz."""
    return np.concatenate([state[3:7], state[16:20]])


def handle_twists(state: np.ndarray) -> np.ndarray:
    """(12,) right then left handle twists [w; v] (rad/s, m/s), world frame."""
    return np.concatenate([state[7:13], state[20:26]])


def is_pose_jump(state: np.ndarray, state_next: np.ndarray, config: MasterConfig) -> bool:
    """Whether a handle moved further in one step than max_speed_m_s * time_step_s."""
    limit = config.max_speed_m_s * config.time_step_s
    jump = np.abs(handle_positions(state_next) - handle_positions(state)).reshape(2, 3)
    return bool(np.any(~np.isfinite(jump)) or np.any(np.linalg.norm(jump, axis=1) > limit))


def detect_operator_fault(
    F_h: np.ndarray,
    state: np.ndarray,
    state_next: np.ndarray,
    t: float,
    sample_time: float,
    config: MasterConfig,
) -> int:
    """The fault one step shows, the first that applies: 1 non-finite operator force, 2 a pose
    jump, 3 an operator sample older than operator_timeout_s (or a non-finite one); 0 none."""
    if not np.all(np.isfinite(F_h)):
        return FAULT_NON_FINITE_FORCE
    if is_pose_jump(state, state_next, config):
        return FAULT_POSE_JUMP
    if not math.isfinite(sample_time) or t - sample_time > config.operator_timeout_s:
        return FAULT_OPERATOR_TIMEOUT
    return FAULT_NONE


def handles_at_rest(twists: np.ndarray, config: MasterConfig) -> bool:
    """Whether both handles move slower than the re-arming speeds (twists (12,), [w; v] per arm)."""
    t = np.asarray(twists, float).reshape(2, 2, 3)
    return bool(
        np.all(np.linalg.norm(t[:, 1], axis=1) <= config.rearm_max_speed_m_s)
        and np.all(np.linalg.norm(t[:, 0], axis=1) <= config.rearm_max_angular_speed_rad_s)
    )


def update_fault_state(
    code: int,
    last_event_s: float,
    detected: int,
    t: float,
    config: MasterConfig,
    at_rest: bool = True,
) -> tuple[int, float]:
    """The fault state (active code, time of the last fault event) after a step that detected
    ``detected`` at time t: a detection becomes active; with "hold" a fault clears
    fault_recovery_s after its last event once the handles are ``at_rest`` (slower than the
    re-arming speeds: coupling never resumes onto a handle still flying), with "stop" it never
    clears."""
    if detected != FAULT_NONE:
        return detected, t
    if (
        code != FAULT_NONE
        and config.on_operator_fault == "hold"
        and t - last_event_s >= config.fault_recovery_s
        and at_rest
    ):
        return FAULT_NONE, last_event_s
    return code, last_event_s


def coupled_twists(twists: np.ndarray, clutch: np.ndarray, fault_code: int) -> np.ndarray:
    """The twists passed to the robot: zero for a clutched arm (clutch >= 0.5 or non-finite)
    and for both arms while a fault is active."""
    out = np.array(twists, float)
    if fault_code != FAULT_NONE:
        return np.zeros(12)
    for k in range(2):
        c = clutch[k]
        if not math.isfinite(c) or c >= 0.5:
            out[6 * k : 6 * k + 6] = 0.0
    return out


DEVICE_PARAMETERS = (
    "translational_mass_kg",
    "rotational_inertia_kg_m2",
    "translational_friction_N_s_per_m",
    "rotational_friction_N_m_s_per_rad",
)


class HugMaster(LeafSystem):
    """The HUG bimanual haptic master, eq. (8), with the operator-fault dead-man.

    .. pydrake_system::

        name: HugMaster
        input_ports:
        - haptic_force
        - operator_force
        - clutch
        - operator_sample_time
        output_ports:
        - handle_positions
        - handle_quaternions
        - handle_twists
        - coupled_handle_twists
        - operator_fault

    Ports (world frame = the robot's world frame; right arm then left arm):
        haptic_force: 12, F_m, [tau; f] per arm (N m, N), rendered by the controller.
            Non-finite entries are taken as zero.
        operator_force: 12, F_h, [tau; f] per arm (N m, N), the human's. A non-finite
            one is fault 1 and the step uses zero operator force.
        clutch: 2, 1.0 = clutched (right, left): the arm's handle moves freely but is not
            coupled to the robot.
        operator_sample_time: 1, s, when the operator source produced its current sample.
        handle_positions: 6, m. handle_quaternions: 8, wxyz per arm.
        handle_twists: 12, [w; v] per arm (rad/s, m/s).
        coupled_handle_twists: 12, the twists, zero for a clutched arm and for both arms
            while a fault is active (the robot's hands then hold their pose).
        operator_fault: 1, the active fault: 0 none, 1 non-finite operator force, 2 a pose
            jump larger than max_speed_m_s * time_step_s, 3 operator timeout.

    Outputs depend on the state only (clutch aside), so the device has no direct
    feedthrough from its force inputs. A fault detected in the update at t shows from
    t + dt on. The device model always follows master_step (a fault changes only the
    coupling).

    State (discrete, period time_step_s): the 26-vector of master_step (per arm p,
    quaternion wxyz, w, v), and the fault state [active code, time of the last fault
    event (s)]. Parameters: device_parameters (4): translational_mass_kg,
    rotational_inertia_kg_m2, translational_friction_N_s_per_m,
    rotational_friction_N_m_s_per_rad (see MasterConfig for the model and where the
    defaults come from).
    """

    def __init__(self, config: MasterConfig, initial_handle_poses: dict[str, RigidTransform]):
        super().__init__()
        validate_master_config(config)
        for arm in ARMS:
            if arm not in initial_handle_poses:
                raise UserError(
                    f"initial_handle_poses needs a {arm!r} pose, got keys {sorted(initial_handle_poses)}"
                )
        self._config = config
        self.haptic_force_input = self.DeclareVectorInputPort("haptic_force", 12)
        self.operator_force_input = self.DeclareVectorInputPort("operator_force", 12)
        self.clutch_input = self.DeclareVectorInputPort("clutch", 2)
        self.operator_sample_time_input = self.DeclareVectorInputPort("operator_sample_time", 1)
        self.device_parameters_index = self.DeclareNumericParameter(
            BasicVector(np.array([getattr(config, name) for name in DEVICE_PARAMETERS], float))
        )
        self.device_state_index = self.DeclareDiscreteState(initial_master_state(initial_handle_poses))
        self.fault_state_index = self.DeclareDiscreteState(np.zeros(2))
        self.DeclarePeriodicDiscreteUpdateEvent(config.time_step_s, 0.0, self._update)

        state_only = {self.discrete_state_ticket(self.device_state_index)}

        def state_output(name, size, getter):
            return self.DeclareVectorOutputPort(
                name,
                size,
                lambda context, out: out.SetFromVector(getter(self.device_state(context))),
                prerequisites_of_calc=state_only,
            )

        self.handle_positions_output = state_output("handle_positions", 6, handle_positions)
        self.handle_quaternions_output = state_output("handle_quaternions", 8, handle_quaternions)
        self.handle_twists_output = state_output("handle_twists", 12, handle_twists)
        self.coupled_handle_twists_output = self.DeclareVectorOutputPort(
            "coupled_handle_twists",
            12,
            self._calc_coupled_twists,
            prerequisites_of_calc={
                self.discrete_state_ticket(self.device_state_index),
                self.discrete_state_ticket(self.fault_state_index),
                self.input_port_ticket(self.clutch_input.get_index()),
            },
        )
        self.operator_fault_output = self.DeclareVectorOutputPort(
            "operator_fault",
            1,
            lambda context, out: out.SetFromVector(self.fault_state(context)[:1]),
            prerequisites_of_calc={self.discrete_state_ticket(self.fault_state_index)},
        )

    def device_state(self, context) -> np.ndarray:
        """The 26-vector state in ``context``."""
        return context.get_discrete_state(self.device_state_index).get_value()

    def fault_state(self, context) -> np.ndarray:
        """[active fault code, time of the last fault event (s)] in ``context``."""
        return context.get_discrete_state(self.fault_state_index).get_value()

    def set_handle_poses(self, context, poses: dict[str, RigidTransform]) -> None:
        """Puts both handles at rest at ``poses`` in ``context``."""
        context.SetDiscreteState(int(self.device_state_index), initial_master_state(poses))

    def model_config(self, context) -> MasterConfig:
        """The MasterConfig with the device parameters in ``context``."""
        values = context.get_numeric_parameter(int(self.device_parameters_index)).get_value()
        return dataclasses.replace(
            self._config, **dict(zip(DEVICE_PARAMETERS, map(float, values), strict=True))
        )

    def _update(self, context, discrete_state):
        t = context.get_time()
        config = self.model_config(context)
        state = self.device_state(context)
        code, last_event_s = self.fault_state(context)
        F_h = np.asarray(self.operator_force_input.Eval(context), float)
        F_m = np.asarray(self.haptic_force_input.Eval(context), float)
        F_m = np.where(np.isfinite(F_m), F_m, 0.0)
        F_used = F_h if np.all(np.isfinite(F_h)) else np.zeros(12)
        state_next = master_step(state, F_m + F_used, config)
        sample_time = float(self.operator_sample_time_input.Eval(context)[0])
        detected = detect_operator_fault(F_h, state, state_next, t, sample_time, config)
        code, last_event_s = update_fault_state(
            int(code),
            float(last_event_s),
            detected,
            t,
            config,
            handles_at_rest(handle_twists(state_next), config),
        )
        discrete_state.get_mutable_vector(self.device_state_index).SetFromVector(state_next)
        discrete_state.get_mutable_vector(self.fault_state_index).SetFromVector([float(code), last_event_s])

    def _calc_coupled_twists(self, context, out):
        twists = handle_twists(self.device_state(context))
        clutch = np.asarray(self.clutch_input.Eval(context), float)
        out.SetFromVector(coupled_twists(twists, clutch, int(self.fault_state(context)[0])))
