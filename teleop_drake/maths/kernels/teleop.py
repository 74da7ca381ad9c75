"""The teleoperation blocks' steps, compiled: the haptic shared control, the HUG master and the
scripted operator (the null-space integrator's are in teleop_drake.maths.kernels.null_space)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from teleop_drake.common.packed import packed_layout
from teleop_drake.maths.kernels.linear_algebra import (
    dot,
    lu_solve_vector_kernel,
    mat_mul,
    mat_t_vec,
    mat_vec,
)
from teleop_drake.maths.kernels.polygon import polygon_geometry_kernel
from teleop_drake.maths.kernels.rotations import (
    quaternion_error_kernel,
    turn_quaternion_kernel,
)

# --- the haptic shared control ----------------------------------------------------------------------

#: Indices into the ``settings`` array of haptics_kernel (HapticConfig's fields, see there).
HAPTIC_SETTINGS = (
    "balance_gain_mu",
    "potential_clamp_fraction",
    "hand_potential_start_m",
    "hand_limit_m",
    "workspace_gain_rho",
    "polygon_activation_distance_m",
    "hand_activation_distance_m",
    "polygon_limit_distance_m",
    "master_to_robot_yaw_rad",
    "max_force_N",
    "max_torque_N_m",
)


@njit(cache=True, inline="always", error_model="numpy")
def _tan2_barrier(s, gain, clamp):
    """haptics._tan2_barrier_float: (the barrier, its slope)."""
    s_max = 1.0 - clamp
    t = math.tan((0.5 * math.pi) * min(max(s, 0.0), s_max))
    slope = gain * math.pi * t * (1.0 + t * t)
    return gain * t * t + slope * max(s - s_max, 0.0), slope


@njit(cache=True, error_model="numpy")
def _balance_terms(x, y, normals, offsets, d_l, mu, clamp, d):
    """haptics._balance_terms: (H_b, dH_b/dx, dH_b/dy); the edge distances into d."""
    H, gx, gy = 0.0, 0.0, 0.0
    for i in range(normals.shape[0]):
        nx, ny, dl = normals[i, 0], normals[i, 1], d_l[i]
        di = offsets[i] - (nx * x + ny * y)
        h, dh_ds = _tan2_barrier(1.0 - di / dl, mu, clamp)
        H += h
        gx += dh_ds / dl * nx
        gy += dh_ds / dl * ny
        d[i] = di
    return H, gx, gy


@njit(cache=True, error_model="numpy")
def _workspace_terms(c, P, d_s, d_th, rho, clamp, h, grad, d):
    """haptics._workspace_terms for the two hands P (2, 3) and the CoM c, into h (2), grad (2, 3), d (2)."""
    span = d_th - d_s
    for k in range(2):
        rx, ry, rz = P[k, 0] - c[0], P[k, 1] - c[1], P[k, 2] - c[2]
        di = math.sqrt(rx * rx + ry * ry + rz * rz)
        hi, dh_ds = _tan2_barrier((di - d_s) / span, rho, clamp)
        scale = dh_ds / (span * di) if di > 0.0 else 0.0
        h[k] = hi
        grad[k, 0], grad[k, 1], grad[k, 2] = scale * rx, scale * ry, scale * rz
        d[k] = di


def haptics_layout(num_edges: int, num_velocities: int = 31) -> dict[str, tuple[slice, tuple]]:
    """Where haptics_kernel writes each array of its packed result (common.packed.packed_layout;
    50 + num_velocities + num_edges entries): HapticResult's array fields, the edge distances last."""
    return packed_layout(
        (
            ("h_hands", 2),
            ("dHb_dp_xy", 2),
            ("dHd_dpH", (2, 3)),
            ("hand_distances_m", 2),
            ("alpha_hands", 2),
            ("nu_des", num_velocities),
            ("v_tilde", 12),
            ("hand_velocity_command", 12),
            ("feedback_force", 12),
            ("edge_distances_m", num_edges),
        )
    )


@njit(cache=True, error_model="numpy")
def haptics_kernel(
    p_WCm, P_WH, J_nu, normals, offsets, d_l, desired_positions, use_desired,
    handle_twists, coupled_handle_twists, settings, guidance_enabled, damping,
):  # fmt: skip
    """haptics.compute_haptics with the kinematics' stack J_nu (24 x 31: feet, then hands): (H_b,
    the packed arrays (haptics_layout(N, 31): h_hands (2), dH_b/dp_xy (2), dH_d/dp_H (2, 3),
    hand distances (2), alpha_hands (2), nu_des (31), v_tilde (12), the hands' command (12, robot
    frame), the feedback force (12, master frame), the edge distances (N)), alpha, alpha_polygon,
    whether the feet's 12 x 12 solve was non-singular (else the caller takes the reference's least
    squares)).

    P_WH: the hand points (2, 3); normals, offsets, d_l: polygon_geometry; desired_positions (9)
    used for the gradients when use_desired; settings: HAPTIC_SETTINGS; damping (2): the handles'
    rotational and translational damping, signed as cue_forces applies them.
    """
    mu, clamp, d_s, d_th, rho = settings[0], settings[1], settings[2], settings[3], settings[4]
    d_p, d_act, d_lim, yaw, f_max, tau_max = (
        settings[5],
        settings[6],
        settings[7],
        settings[8],
        settings[9],
        settings[10],
    )
    cols = J_nu.shape[1]
    out = np.empty(50 + cols + normals.shape[0])  # haptics_layout(N, cols)
    h_hands, dHb, dHd, hand_d, alpha_hands = (
        out[0:2],
        out[2:4],
        out[4:10].reshape((2, 3)),
        out[10:12],
        out[12:14],
    )
    nu_des, v_tilde = out[14 : 14 + cols], out[14 + cols : 26 + cols]
    command, force, edge_d = out[26 + cols : 38 + cols], out[38 + cols : 50 + cols], out[50 + cols :]
    H_b, gx, gy = _balance_terms(p_WCm[0], p_WCm[1], normals, offsets, d_l, mu, clamp, edge_d)
    _workspace_terms(p_WCm, P_WH, d_s, d_th, rho, clamp, h_hands, dHd, hand_d)
    # Eq. (20): alpha.
    alpha_polygon = min(max((d_p - edge_d.min()) / (d_p - d_lim), 0.0), 1.0)
    for k in range(2):
        alpha_hands[k] = min(max((hand_d[k] - d_act) / (d_th - d_act), 0.0), 1.0)
    alpha = max(alpha_polygon, alpha_hands.max())
    if use_desired:
        scratch_d, scratch_h, scratch_hd = np.empty(normals.shape[0]), np.empty(2), np.empty(2)
        _, gx, gy = _balance_terms(
            desired_positions[0], desired_positions[1], normals, offsets, d_l, mu, clamp, scratch_d
        )
        hands = np.ascontiguousarray(desired_positions[3:]).reshape(2, 3)
        _workspace_terms(desired_positions[:3], hands, d_s, d_th, rho, clamp, scratch_h, dHd, scratch_hd)
    # nu_des (eq. 16): minus the gradient through the hands' translational rows.
    nu_des[:] = 0.0
    for k in range(2):
        r = 15 + 6 * k
        for j in range(cols):
            nu_des[j] -= dHd[k, 0] * J_nu[r, j] + dHd[k, 1] * J_nu[r + 1, j] + dHd[k, 2] * J_nu[r + 2, j]
    nu_des[3] -= gx
    nu_des[4] -= gy
    for j in range(3):
        nu_des[3 + j] += dHd[0, j] + dHd[1, j]
    # v_tilde (eq. 21): the hands' twists in nu_des's part that moves neither foot.
    J_bal = np.ascontiguousarray(J_nu[:12])
    lam, ok = lu_solve_vector_kernel(mat_mul(J_bal, J_bal.T.copy()), mat_vec(J_bal, nu_des))
    n = nu_des - mat_t_vec(J_bal, lam)
    v_tilde[:] = mat_vec(np.ascontiguousarray(J_nu[12:24]), n)
    # The command (eq. 22), robot frame: R_k v_m, scaled where it opposes v_tilde.
    c, s = math.cos(yaw), math.sin(yaw)
    for k in range(4):
        o = 3 * k
        x, y = coupled_handle_twists[o], coupled_handle_twists[o + 1]
        command[o], command[o + 1], command[o + 2] = (
            c * x - s * y,
            s * x + c * y,
            coupled_handle_twists[o + 2],
        )
    if guidance_enabled:
        for k in range(2):
            o = 6 * k
            if dot(v_tilde[o : o + 6], command[o : o + 6]) < 0.0:
                for j in range(6):
                    command[o + j] *= 1.0 - alpha
    # The feedback force (eq. 23 corrected): damping, the cue along v_tilde's translation, capped.
    for k in range(2):
        o = 6 * k
        for j in range(3):
            force[o + j] = damping[0] * handle_twists[o + j]
            force[o + 3 + j] = damping[1] * handle_twists[o + 3 + j]
    if guidance_enabled and alpha > 0.0:
        gain = f_max * alpha
        cm, sm = math.cos(-yaw), math.sin(-yaw)
        for o in (3, 9):
            x, y, z = v_tilde[o], v_tilde[o + 1], v_tilde[o + 2]
            norm = math.sqrt(x * x + y * y + z * z)
            if norm > 0.0:
                x, y, z = x / norm, y / norm, z / norm
                force[o] += gain * (cm * x - sm * y)
                force[o + 1] += gain * (sm * x + cm * y)
                force[o + 2] += gain * z
    for o in range(0, 12, 3):
        bound = tau_max if o % 6 == 0 else f_max
        norm = math.sqrt(force[o] * force[o] + force[o + 1] * force[o + 1] + force[o + 2] * force[o + 2])
        if norm > bound:
            scale = bound / norm
            force[o], force[o + 1], force[o + 2] = (
                force[o] * scale,
                force[o + 1] * scale,
                force[o + 2] * scale,
            )
    dHb[0], dHb[1] = gx, gy
    return H_b, out, alpha, alpha_polygon, ok


@njit(cache=True, error_model="numpy")
def haptics_step_kernel(
    p_WCm, E, J_nu, vertices, desired_positions, has_desired,
    handle_twists, coupled_handle_twists, settings, guidance_enabled, damping,
):  # fmt: skip
    """HapticFeedback's step in one call: the polygon's geometry (polygon_geometry_kernel), then
    haptics_kernel with the hand points from the pose stack E (5, 4, 4: the CoM frame, the feet,
    the hands) and the desired positions (9) used where has_desired and every entry is finite.

    Returns haptics_kernel's tuple; its last entry, ok, is also False where the polygon (N, 2)
    is not one the geometry takes (fewer than 3 vertices, an entry that is not finite, no area,
    an edge without length): the caller then takes the references."""
    finite = vertices.shape[0] >= 3
    for i in range(vertices.shape[0]):
        if not (np.isfinite(vertices[i, 0]) and np.isfinite(vertices[i, 1])):
            finite = False
    if finite:
        normals, offsets, distances, ok = polygon_geometry_kernel(vertices)
    else:
        normals, offsets, distances, ok = np.empty((0, 2)), np.empty(0), np.empty(0), False
    use_desired = has_desired
    for i in range(9):
        if not np.isfinite(desired_positions[i]):
            use_desired = False
    P_WH = np.empty((2, 3))
    for k in range(2):
        for j in range(3):
            P_WH[k, j] = E[3 + k, j, 3]
    if not ok:
        # A stand-in triangle, so that the one call below has arrays of its kinds; the result is
        # flagged not ok and the caller discards it.
        normals, offsets, distances = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]]), np.ones(3), np.ones(3)
    result = haptics_kernel(
        p_WCm, P_WH, J_nu, normals, offsets, distances, desired_positions, use_desired,
        handle_twists, coupled_handle_twists, settings, guidance_enabled, damping,
    )  # fmt: skip
    return result[0], result[1], result[2], result[3], result[4] and ok


# --- the HUG master ---------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def master_update_kernel(state, F_h, F_m, device, dt, t, sample_time, code, last_event_s, safety, hold):
    """HugMaster's update (master.master_update, the reference): (the next 26-vector of master_step,
    the fault code, the time of the last fault event).

    device: (translational_mass_kg, rotational_inertia_kg_m2, translational_friction_N_s_per_m,
    rotational_friction_N_m_s_per_rad); safety: (max_speed_m_s, operator_timeout_s,
    fault_recovery_s, rearm_max_speed_m_s, rearm_max_angular_speed_rad_s); hold: on_operator_fault
    is "hold". A non-finite haptic force entry counts as 0, a non-finite operator force as none.
    """
    m, inertia, b, b_r = device[0], device[1], device[2], device[3]
    operator_finite = True
    for i in range(12):
        if not math.isfinite(F_h[i]):
            operator_finite = False
    F = np.empty(12)
    for i in range(12):
        f = F_m[i] if math.isfinite(F_m[i]) else 0.0
        F[i] = f + F_h[i] if operator_finite else f
    out = np.empty(26)
    for k in range(2):
        i = 13 * k
        for j in range(3):
            w_next = (inertia / dt * state[i + 7 + j] + F[6 * k + j]) / (inertia / dt + b_r)
            v_next = (m / dt * state[i + 10 + j] + F[6 * k + 3 + j]) / (m / dt + b)
            out[i + 7 + j] = w_next
            out[i + 10 + j] = v_next
            out[i + j] = state[i + j] + dt * v_next
        q = turn_quaternion_kernel(state[i + 3 : i + 7], dt * out[i + 7], dt * out[i + 8], dt * out[i + 9])
        out[i + 3], out[i + 4], out[i + 5], out[i + 6] = q
    # detect_operator_fault, then update_fault_state.
    detected = 0
    if not operator_finite:
        detected = 1
    else:
        for i in (0, 13):
            dx, dy, dz = out[i] - state[i], out[i + 1] - state[i + 1], out[i + 2] - state[i + 2]
            if not math.sqrt(dx * dx + dy * dy + dz * dz) <= safety[0] * dt:
                detected = 2
                break
        if detected == 0 and (not math.isfinite(sample_time) or t - sample_time > safety[1]):
            detected = 3
    if detected != 0:
        return out, detected, t
    if code != 0 and hold and t - last_event_s >= safety[2]:
        for i in (7, 20):  # handles_at_rest: angular, then linear, per arm
            if not math.sqrt(out[i] ** 2 + out[i + 1] ** 2 + out[i + 2] ** 2) <= safety[4]:
                return out, code, last_event_s
            if not math.sqrt(out[i + 3] ** 2 + out[i + 4] ** 2 + out[i + 5] ** 2) <= safety[3]:
                return out, code, last_event_s
        return out, 0, last_event_s
    return out, code, last_event_s


# --- the operator's arm ------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def human_arm_force_kernel(goal_positions, goal_quaternions, positions, quaternions, twists, gains):
    """human_arm.human_arm_force: the compliant human arm's force (12,) on both handles, [tau; f]
    per arm (gains: K, D, K_r, D_r, f_max, tau_max)."""
    K, D, K_r, D_r, f_max, tau_max = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5]
    F = np.empty(12)
    for k in range(2):
        e0, e1, e2 = quaternion_error_kernel(
            goal_quaternions[4 * k : 4 * k + 4], quaternions[4 * k : 4 * k + 4]
        )
        o = 6 * k
        F[o] = K_r * e0 - D_r * twists[o]
        F[o + 1] = K_r * e1 - D_r * twists[o + 1]
        F[o + 2] = K_r * e2 - D_r * twists[o + 2]
        for j in range(3):
            F[o + 3 + j] = K * (goal_positions[3 * k + j] - positions[3 * k + j]) - D * twists[o + 3 + j]
        for start, bound in ((o, tau_max), (o + 3, f_max)):
            norm = math.sqrt(F[start] ** 2 + F[start + 1] ** 2 + F[start + 2] ** 2)
            if norm > bound:
                for j in range(3):
                    F[start + j] *= bound / norm
    return F


@njit(cache=True, error_model="numpy")
def scripted_operator_kernel(behaviour, goals, handles, hands, haptic_force, t, start_goals, settings, dt):
    """human_arm.scripted_operator_step: (goals (6), behaviour (25), whether the positions were
    finite; else the first two are the inputs' copies and mean nothing).

    settings: start_s, lag_time_constant_s, held_lag_m, progress_m, done_after_s, reach_speed_m_s,
    yield_gain_m_per_N_s, max_retreat_m, max_lead_m, the dominant arm's index, the time epsilon,
    then the reach direction (3), as ScriptedOperatorLaw packs them."""
    b = behaviour.copy()
    out = goals.copy()
    for i in range(6):
        if not (math.isfinite(handles[i]) and math.isfinite(hands[i])):
            return out, b, False
    start_s, lag_tc, held_lag, progress, done_after = (
        settings[0],
        settings[1],
        settings[2],
        settings[3],
        settings[4],
    )
    reach_speed, yield_gain, max_retreat, max_lead = settings[5], settings[6], settings[7], settings[8]
    dominant, eps = int(settings[9]), settings[10]
    d0, d1, d2 = settings[11], settings[12], settings[13]
    if b[1] < 0.5:
        b[1] = 1.0
        b[2:8] = handles
        b[8:14] = hands
        b[23] = max(start_s, t)
    offset = np.empty(6)
    for i in range(6):
        offset[i] = (handles[i] - b[2 + i]) - (hands[i] - b[8 + i])
        b[14 + i] += (dt / lag_tc) * (offset[i] - b[14 + i])
    held = np.empty(2, np.bool_)
    for k in range(2):
        x, y, z = (
            offset[3 * k] - b[14 + 3 * k],
            offset[3 * k + 1] - b[15 + 3 * k],
            offset[3 * k + 2] - b[16 + 3 * k],
        )
        lag = math.sqrt(x * x + y * y + z * z)
        if not math.isfinite(lag):
            lag = 0.0
        held[k] = lag > 0.5 * held_lag if b[20 + k] > 0.5 else lag > held_lag
    b[20] = 1.0 if held[0] else 0.0
    b[21] = 1.0 if held[1] else 0.0
    if t >= start_s - eps:
        d_norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        k = 3 * dominant
        advance = (
            (hands[k] - b[8 + k]) * d0 + (hands[k + 1] - b[9 + k]) * d1 + (hands[k + 2] - b[10 + k]) * d2
        ) / d_norm
        if not b[22] <= advance - progress:
            if t - b[23] >= done_after - eps:
                b[24] = 1.0
        else:
            b[22], b[23] = advance, t
        # advance_human_goals.
        u0, u1, u2 = d0 / d_norm, d1 / d_norm, d2 / d_norm
        gave_up = b[0] > 0.5 or (held[0] and held[1])
        done = b[24] > 0.5
        for arm in range(2):
            o = 3 * arm
            g0, g1, g2 = out[o], out[o + 1], out[o + 2]
            if done:
                pass
            elif arm == dominant or not gave_up:
                g0, g1, g2 = (
                    g0 + dt * reach_speed * u0,
                    g1 + dt * reach_speed * u1,
                    g2 + dt * reach_speed * u2,
                )
            elif held[dominant] and not held[arm]:
                f = np.empty(3)
                for j in range(3):
                    value = haptic_force[6 * arm + 3 + j]
                    f[j] = value if math.isfinite(value) else 0.0
                g0, g1, g2 = (
                    g0 + dt * yield_gain * f[0],
                    g1 + dt * yield_gain * f[1],
                    g2 + dt * yield_gain * f[2],
                )
                behind = (
                    (g0 - start_goals[o]) * u0
                    + (g1 - start_goals[o + 1]) * u1
                    + (g2 - start_goals[o + 2]) * u2
                )
                behind += max_retreat
                if behind < 0.0:
                    g0, g1, g2 = g0 - behind * u0, g1 - behind * u1, g2 - behind * u2
            e0, e1, e2 = g0 - handles[o], g1 - handles[o + 1], g2 - handles[o + 2]
            norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if norm > max_lead:
                e0, e1, e2 = e0 * (max_lead / norm), e1 * (max_lead / norm), e2 * (max_lead / norm)
            out[o], out[o + 1], out[o + 2] = handles[o] + e0, handles[o + 1] + e1, handles[o + 2] + e2
        b[0] = 1.0 if gave_up else 0.0
    return out, b, True


#: master_update_parts_kernel's packed result: each part's slice and shape (common.packed), and
#: its length; the kernel writes at these offsets, and teleop_drake.maths.master.PACKED is this.
MASTER_LAYOUT = packed_layout(
    (("positions", 6), ("quaternions", 8), ("twists", 12), ("coupled_twists", 12), ("fault", 2))
)
MASTER_PACKED_SIZE = MASTER_LAYOUT["fault"][0].stop
#: Where each part starts in the packed array (constants in the compiled kernel).
_POSITIONS_AT, _QUATERNIONS_AT, _TWISTS_AT, _COUPLED_AT, _FAULT_AT = (
    MASTER_LAYOUT[name][0].start for name in ("positions", "quaternions", "twists", "coupled_twists", "fault")
)


@njit(cache=True, error_model="numpy")
def master_update_parts_kernel(
    positions, quaternions, twists, F_h, F_m, device, dt, t, sample_time, code, last_event_s, safety, hold,
    clutch,
):  # fmt: skip
    """master_update_kernel on the state's parts as HugMaster holds them (the handle positions (6),
    quaternions (8) and twists (12), right then left), packed in one array (MASTER_LAYOUT,
    MASTER_PACKED_SIZE 40): the next positions, quaternions and twists, the coupled twists
    (master.coupled_twists of the next twists, the clutch (2) and the next fault code), the fault
    code and the time of the last fault event. One array, so that the block's update boxes one
    result, not four."""
    state = np.empty(26)
    for k in range(2):
        i = 13 * k
        state[i : i + 3] = positions[3 * k : 3 * k + 3]
        state[i + 3 : i + 7] = quaternions[4 * k : 4 * k + 4]
        state[i + 7 : i + 13] = twists[6 * k : 6 * k + 6]
    out, code, last_event_s = master_update_kernel(
        state, F_h, F_m, device, dt, t, sample_time, code, last_event_s, safety, hold
    )
    packed = np.zeros(MASTER_PACKED_SIZE)
    for k in range(2):
        i = 13 * k
        p, q, w = _POSITIONS_AT + 3 * k, _QUATERNIONS_AT + 4 * k, _TWISTS_AT + 6 * k
        packed[p : p + 3] = out[i : i + 3]
        packed[q : q + 4] = out[i + 3 : i + 7]
        packed[w : w + 6] = out[i + 7 : i + 13]
    if code == 0:
        for k in range(2):
            if math.isfinite(clutch[k]) and clutch[k] < 0.5:
                c, w = _COUPLED_AT + 6 * k, _TWISTS_AT + 6 * k
                packed[c : c + 6] = packed[w : w + 6]
    packed[_FAULT_AT] = code
    packed[_FAULT_AT + 1] = last_event_s
    return packed


# --- the passivity observer -------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def passivity_observer_kernel(E_prev, E_min, previous_force, velocity, force, dt):
    """passivity.passivity_observer_update: (E_k, the least E so far, the force to hold: ``force``,
    or zeros where an entry is not finite). The power's sum runs in order (numpy's dot may pair
    its terms: the two agree to round-off)."""
    power = 0.0
    for i in range(previous_force.shape[0]):
        power += previous_force[i] * velocity[i]
    E = E_prev if not math.isfinite(power) else E_prev + dt * power
    held = force.copy()
    for i in range(force.shape[0]):
        if not math.isfinite(force[i]):
            held[:] = 0.0
            break
    return E, min(E, E_min), held


@njit(cache=True, error_model="numpy")
def passivity_observer_state_kernel(x, velocity, force, dt):
    """passivity_observer_kernel on PassivityObserver's state as it holds it, one vector x
    (n + 2: E, the least E so far, the held force F_k-1 (n)): the next such vector (a new array).
    One array in and one out: the block reads and writes its state in one call each."""
    n = x.shape[0] - 2
    E, E_min, held = passivity_observer_kernel(x[0], x[1], x[2:], velocity, force, dt)
    out = np.empty(n + 2)
    out[0], out[1] = E, E_min
    out[2:] = held
    return out
