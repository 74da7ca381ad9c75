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

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

from teleop_drake.common.errors import UserError
from teleop_drake.common.validation import all_finite, require_non_negative, require_positive
from teleop_drake.maths.kernels import master_update_kernel, master_update_parts_kernel
from teleop_drake.maths.kernels.teleop import MASTER_LAYOUT
from teleop_drake.maths.rotations import turn_quaternion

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


def validate_master_config(config: MasterConfig, prefix: str = "master") -> None:
    """Raises UserError naming the field when a value is out of range."""
    for name in (
        "translational_mass_kg",
        "rotational_inertia_kg_m2",
        "max_speed_m_s",
        "operator_timeout_s",
        "rearm_max_speed_m_s",
        "rearm_max_angular_speed_rad_s",
    ):
        require_positive(getattr(config, name), f"{prefix}.{name}")
    for name in ("translational_friction_N_s_per_m", "rotational_friction_N_m_s_per_rad", "fault_recovery_s"):
        require_non_negative(getattr(config, name), f"{prefix}.{name}")
    if config.on_operator_fault not in ("hold", "stop"):
        raise UserError(f"{prefix}.on_operator_fault must be hold or stop, got {config.on_operator_fault!r}")


def initial_master_state(poses: dict[str, RigidTransform]) -> np.ndarray:
    """The 26-vector of handles at rest at ``poses`` {"right": X_WR, "left": X_WL}."""
    state = np.zeros(STATE_SIZE)
    for k, arm in enumerate(ARMS):
        X = poses[arm]
        i = ARM_STATE_SIZE * k
        state[i : i + 3] = X.translation()
        state[i + 3 : i + 7] = X.rotation().ToQuaternion().wxyz()
    return state


def master_step(
    state: np.ndarray, F_total: np.ndarray, config: MasterConfig, time_step_s: float
) -> np.ndarray:
    """One step of eq. (8): the 26-vector state after time_step_s (s) under the wrenches F_total.

    state: per arm [p (3, m), quaternion wxyz (4), w (3, rad/s), v (3, m/s)], right then left.
    F_total: (12,) F_m + F_h per arm, [tau; f] (N m, N), world frame.
    """
    state = np.asarray(state, float)
    F_total = np.asarray(F_total, float)
    dt = time_step_s
    m, inertia = config.translational_mass_kg, config.rotational_inertia_kg_m2
    b, b_r = config.translational_friction_N_s_per_m, config.rotational_friction_N_m_s_per_rad
    out = np.empty(STATE_SIZE)
    for k in range(2):
        i = ARM_STATE_SIZE * k
        p, q, w, v = state[i : i + 3], state[i + 3 : i + 7], state[i + 7 : i + 10], state[i + 10 : i + 13]
        tau, f = F_total[6 * k : 6 * k + 3], F_total[6 * k + 3 : 6 * k + 6]
        w_next = (inertia / dt * w + tau) / (inertia / dt + b_r)
        v_next = (m / dt * v + f) / (m / dt + b)
        out[i : i + 3] = p + dt * v_next
        out[i + 3 : i + 7] = turn_quaternion(q, dt * w_next)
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


def master_state(positions: np.ndarray, quaternions: np.ndarray, twists: np.ndarray) -> np.ndarray:
    """The 26-vector from its parts (the inverse of handle_positions, handle_quaternions and
    handle_twists): per arm p (3), quaternion wxyz (4), twist [w; v] (6)."""
    state = np.empty(STATE_SIZE)
    for k in range(2):
        i = ARM_STATE_SIZE * k
        state[i : i + 3] = positions[3 * k : 3 * k + 3]
        state[i + 3 : i + 7] = quaternions[4 * k : 4 * k + 4]
        state[i + 7 : i + 13] = twists[6 * k : 6 * k + 6]
    return state


def is_pose_jump(state: np.ndarray, state_next: np.ndarray, config: MasterConfig, time_step_s: float) -> bool:
    """Whether a handle moved further in one step (time_step_s, s) than max_speed_m_s * time_step_s
    (or to a position that is not finite)."""
    limit = config.max_speed_m_s * time_step_s
    before, after = handle_positions(state).tolist(), handle_positions(state_next).tolist()
    for k in (0, 3):
        dx, dy, dz = (after[k + j] - before[k + j] for j in range(3))
        distance = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not distance <= limit:  # NaN too
            return True
    return False


def detect_operator_fault(
    F_h: np.ndarray,
    state: np.ndarray,
    state_next: np.ndarray,
    t: float,
    sample_time: float,
    config: MasterConfig,
    time_step_s: float,
) -> int:
    """The fault one step shows, the first that applies: 1 non-finite operator force, 2 a pose
    jump, 3 an operator sample older than operator_timeout_s (or a non-finite one); 0 none."""
    if not all_finite(F_h):
        return FAULT_NON_FINITE_FORCE
    if is_pose_jump(state, state_next, config, time_step_s):
        return FAULT_POSE_JUMP
    if not math.isfinite(sample_time) or t - sample_time > config.operator_timeout_s:
        return FAULT_OPERATOR_TIMEOUT
    return FAULT_NONE


def handles_at_rest(twists: np.ndarray, config: MasterConfig) -> bool:
    """Whether both handles move slower than the re-arming speeds (twists (12,), [w; v] per arm)."""
    t = np.asarray(twists, float).reshape(12).tolist()
    for i, bound in ((0, config.rearm_max_angular_speed_rad_s), (3, config.rearm_max_speed_m_s)):
        for k in (i, i + 6):
            if not math.sqrt(t[k] * t[k] + t[k + 1] * t[k + 1] + t[k + 2] * t[k + 2]) <= bound:
                return False
    return True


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
    and for both arms while a fault is active (the reference of master_update_parts_kernel's
    coupled twists)."""
    out = np.array(twists, float)
    if fault_code != FAULT_NONE:
        return np.zeros(12)
    for k in range(2):
        c = clutch[k]
        if not math.isfinite(c) or c >= 0.5:
            out[6 * k : 6 * k + 6] = 0.0
    return out


def master_update(
    state: np.ndarray,
    F_h: np.ndarray,
    F_m: np.ndarray,
    config: MasterConfig,
    time_step_s: float,
    t: float,
    sample_time: float,
    code: int,
    last_event_s: float,
) -> tuple[np.ndarray, int, float]:
    """HugMaster's update at time t, the reference (kernels.master_update_kernel is its compiled
    twin): (the next state of master_step, the fault code, the time of the last fault event).

    F_h: the operator's wrenches (a non-finite one is not applied, and is fault 1); F_m: the
    haptic force (a non-finite entry counts as 0); sample_time: when the operator source made
    its current sample; code, last_event_s: the fault state before the step."""
    F_m = np.asarray(F_m, float)
    if not all_finite(F_m):
        F_m = np.where(np.isfinite(F_m), F_m, 0.0)
    F_total = F_m + F_h if all_finite(F_h) else F_m
    state_next = master_step(state, F_total, config, time_step_s)
    detected = detect_operator_fault(F_h, state, state_next, t, sample_time, config, time_step_s)
    code, last_event_s = update_fault_state(
        int(code),
        float(last_event_s),
        detected,
        t,
        config,
        handles_at_rest(handle_twists(state_next), config),
    )
    return state_next, code, last_event_s


class MasterLaw:
    """master_update with the config's numbers as arrays, computed by master_update_kernel (its
    compiled twin, tested equal to it): HugMaster's per-step path."""

    def __init__(self, config: MasterConfig):
        self.device = np.array(
            [
                config.translational_mass_kg,
                config.rotational_inertia_kg_m2,
                config.translational_friction_N_s_per_m,
                config.rotational_friction_N_m_s_per_rad,
            ],
            float,
        )
        self.safety = np.array(
            [
                config.max_speed_m_s,
                config.operator_timeout_s,
                config.fault_recovery_s,
                config.rearm_max_speed_m_s,
                config.rearm_max_angular_speed_rad_s,
            ],
            float,
        )
        self.hold = config.on_operator_fault == "hold"

    def _step_arguments(self, F_h, F_m, time_step_s, t, sample_time, code, last_event_s) -> tuple:
        """The kernels' arguments after the state: the forces, the device, the clocks, the fault."""
        return (
            F_h,
            F_m,
            self.device,
            time_step_s,
            t,
            sample_time,
            int(code),
            float(last_event_s),
            self.safety,
            self.hold,
        )

    def update(self, state, F_h, F_m, time_step_s, t, sample_time, code, last_event_s):
        """master_update(state, F_h, F_m, config, time_step_s, t, sample_time, code, last_event_s)."""
        return master_update_kernel(
            state, *self._step_arguments(F_h, F_m, time_step_s, t, sample_time, code, last_event_s)
        )

    def update_packed(
        self,
        positions,
        quaternions,
        twists,
        F_h,
        F_m,
        time_step_s,
        t,
        sample_time,
        code,
        last_event_s,
        clutch,
    ) -> np.ndarray:
        """update on the state's parts (handle_positions, handle_quaternions and handle_twists of
        it), with the clutch (2), in one array (40, master_update_parts_kernel's layout, PACKED):
        the next state's three parts, the coupled twists of the next state (coupled_twists with
        the next fault code), the fault code, the time of the last fault event."""
        arguments = self._step_arguments(F_h, F_m, time_step_s, t, sample_time, code, last_event_s)
        return master_update_parts_kernel(positions, quaternions, twists, *arguments, clutch)


#: master_update_parts_kernel's packed result: each part's slice (HugMaster writes its state
#: groups from these views), from the kernels' MASTER_LAYOUT.
PACKED = {name: part for name, (part, _) in MASTER_LAYOUT.items()}
