"""The haptic shared control's maths: potentials, guidance, command scaling and cue forces.

The paper's Sec. III C-E (Abi-Farraj et al., IROS 2018), with the misprints of
eq. (14), (21) and (23) corrected as argued in the reference notes
(``paper-notes.md``):

- balance potential, eq. (10)-(11): H_b(p_c) = sum_i mu tan(pi/2 (1 - d_i / d_l_i))^2
  over the support polygon's true edges i (repeated and collinear vertices merged;
  d_i < d_l_i, else 0), with d_i the signed
  horizontal distance of the CoM to edge i (positive inside) and d_l_i the
  distance of the polygon's centroid to it;
- workspace potential, eq. (13)-(14) corrected: per hand h = rho tan(pi/2 (d - d_s) /
  (d_th - d_s))^2 for d_s < d < d_th, 0 below d_s, with d = |p_H - p_Cm|;
- desired state velocity, eq. (16): nu_des = -(grad_nu (H_b + H_d))^T in the paper's
  coordinates nu = (CoM-frame twist [w; v], 25 joint rates), see teleop_drake.robot.kinematics;
- guidance directions, eq. (21) corrected: v_tilde_h = J_h N_bal nu_des (the hand part of
  the feet-preserving descent motion, not its opposite);
- activation, eq. (20): alpha = max_i alpha_i, each alpha_i rising linearly from 0 at its
  activation distance to 1 at the constraint's limit;
- command scaling, eq. (22): v_h = (1 - alpha) R_k v_m where v_tilde_h . R_k v_m < 0;
- cue forces, eq. (23) corrected: F_m = F_max alpha R_k^T v_tilde_h / |v_tilde_h| - B v_m
  (damping opposes motion; the printed ``+ B v_m`` is kept as an option only to show
  that it injects energy).

Clamping. Both potentials are barriers, tan(pi/2 s)^2 with s -> 1 at the limit. The
argument is clamped at s_max = 1 - potential_clamp_fraction; beyond it the potential
continues along its tangent (linearly in s), so the potential and its gradient stay
finite at and past the limit, the gradient keeps pointing away from the constraint,
and the gradient is still the exact derivative of the potential (C^1 everywhere).

Conventions: spatial velocities [w; v] (rad/s, m/s), wrenches [tau; f] (N m, N), world
frame W; 12-vectors stack the right hand, then the left. The master frame M is the
world rotated by R_k^T: robot-frame velocities are R_k v_m, with R_k a yaw rotation
applied to both the angular and the linear part of each hand's twist.
"""

import math
from dataclasses import dataclass

import numpy as np

from teleop_drake.common.errors import UserError
from teleop_drake.common.validation import all_finite, is_number
from teleop_drake.maths.polygon import polygon_area, polygon_centroid, polygon_edges, simplify_convex_polygon
from teleop_drake.maths.results import HapticResult
from teleop_drake.robot.kinematics import FEET, HANDS, KinematicsResults

DAMPING_SIGNS = ("corrected", "printed")


@dataclass
class HapticConfig:
    """Settings of the haptic shared control (defaults in brackets).

    Fields:
        guidance_enabled: give cue forces and scale opposing commands [True]. False:
            damping only, and the operator's commands pass unscaled.
        max_force_N: F_max, the cue force's magnitude at alpha = 1, N [15.0]. The force rendered
            on each handle (cue plus damping) never exceeds it: a device's force is bounded.
        max_torque_N_m: the bound on each handle's torque (damping only), N m [1.5].
        damping_translational_N_s_per_m: B's diagonal for the handles' linear
            velocity, N s/m [4.0].
        damping_rotational_N_m_s_per_rad: B's diagonal for the handles' angular
            velocity, N m s/rad [0.2].
        damping_sign: "corrected" (F = ... - B v_m, removes energy) or "printed" (the
            paper's printed ``+ B v_m``, which injects energy; kept only to show that) ["corrected"].
        balance_gain_mu: mu of eq. (11), dimensionless [1.0].
        workspace_gain_rho: rho of eq. (14), dimensionless [1.0].
        polygon_activation_distance_m: d_p for the polygon's edges: alpha_i rises
            linearly from 0 at this distance (m) from edge i to 1 at polygon_limit_distance_m [0.035].
        polygon_limit_distance_m: d_l for the polygon's edges: alpha_i = 1 at this distance (m)
            inside edge i [0.02: the balancer's CoM margin (CommandLimitsConfig.com_margin_m),
            where it stops the desired CoM: the constraint as the robot keeps it, so the cue and
            the scaling of eq. 22 act before the balancer's clamp does].
        hand_potential_start_m: d_s, the hand-to-CoM distance at which the workspace
            potential starts, m [0.8: beyond the standing keyframe's 0.60 m, so that the
            potential, and the null-space motion it drives, is zero at rest and while the
            hands are short of about 70 cm; the paper's CoM stayed centred until about 60 cm].
        hand_limit_m: d_th, the hand-to-CoM distance limit, m [1.0: the paper's reach, 91 cm,
            puts a hand about 0.86 m ahead of, 0.37 m beside and 0.2 m above the CoM, 0.95 m
            from it; the arm (0.31 + 0.31 + 0.06 m from a shoulder 0.56 m from the CoM) is at
            full stretch near 1.2 m, where the hand tasks become singular].
        hand_activation_distance_m: each hand's alpha rises linearly from 0 at this
            hand-to-CoM distance (m) to 1 at hand_limit_m [0.9].
        potential_clamp_fraction: the barriers' argument s (1 at the limit) is clamped at
            1 - this, i.e. the tan argument at (1 - this) pi/2; beyond it the potential
            continues linearly so that it and its gradient stay finite [0.02].
        master_to_robot_yaw_rad: R_k, the rotation from the master frame to the robot's
            world frame, as a yaw about the vertical, rad [0.0].
    """

    guidance_enabled: bool = True
    max_force_N: float = 15.0
    max_torque_N_m: float = 1.5
    damping_translational_N_s_per_m: float = 4.0
    damping_rotational_N_m_s_per_rad: float = 0.2
    damping_sign: str = "corrected"
    balance_gain_mu: float = 1.0
    workspace_gain_rho: float = 1.0
    polygon_activation_distance_m: float = 0.035
    polygon_limit_distance_m: float = 0.02
    hand_potential_start_m: float = 0.8
    hand_limit_m: float = 1.0
    hand_activation_distance_m: float = 0.9
    potential_clamp_fraction: float = 0.02
    master_to_robot_yaw_rad: float = 0.0


def validate_haptic_config(config: HapticConfig, prefix: str = "haptics") -> None:
    """Raises UserError naming ``{prefix}.{field}`` and its value when a field is out of range."""
    if not isinstance(config.guidance_enabled, bool):
        raise UserError(f"{prefix}.guidance_enabled must be true or false, got {config.guidance_enabled!r}")
    for name in (
        "max_force_N",
        "max_torque_N_m",
        "damping_translational_N_s_per_m",
        "damping_rotational_N_m_s_per_rad",
        "balance_gain_mu",
        "workspace_gain_rho",
        "hand_activation_distance_m",
    ):
        value = getattr(config, name)
        if not (is_number(value) and value >= 0):
            raise UserError(f"{prefix}.{name} must be a finite number >= 0, got {value!r}")
    for name in ("polygon_activation_distance_m", "hand_potential_start_m", "hand_limit_m"):
        value = getattr(config, name)
        if not (is_number(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be a finite number > 0 m, got {value!r}")
    if config.damping_sign not in DAMPING_SIGNS:
        raise UserError(
            f"{prefix}.damping_sign must be one of {', '.join(DAMPING_SIGNS)}, got {config.damping_sign!r}"
        )
    d_l = config.polygon_limit_distance_m
    if not (is_number(d_l) and 0 <= d_l < config.polygon_activation_distance_m):
        raise UserError(
            f"{prefix}.polygon_limit_distance_m must be >= 0 m and below "
            f"{prefix}.polygon_activation_distance_m = {config.polygon_activation_distance_m!r} m, got {d_l!r}"
        )
    if not config.hand_limit_m > config.hand_potential_start_m:
        raise UserError(
            f"{prefix}.hand_limit_m = {config.hand_limit_m!r} m must be greater than "
            f"{prefix}.hand_potential_start_m = {config.hand_potential_start_m!r} m"
        )
    if not config.hand_activation_distance_m < config.hand_limit_m:
        raise UserError(
            f"{prefix}.hand_activation_distance_m = {config.hand_activation_distance_m!r} m must be less than "
            f"{prefix}.hand_limit_m = {config.hand_limit_m!r} m"
        )
    clamp = config.potential_clamp_fraction
    if not (is_number(clamp) and 0 < clamp < 1):
        raise UserError(f"{prefix}.potential_clamp_fraction must be in (0, 1), got {clamp!r}")
    if not is_number(config.master_to_robot_yaw_rad):
        raise UserError(
            f"{prefix}.master_to_robot_yaw_rad must be a finite number, got {config.master_to_robot_yaw_rad!r}"
        )


def _tan2_barrier(s: np.ndarray, gain: float, clamp: float) -> tuple[np.ndarray, np.ndarray]:
    """gain tan(pi/2 s)^2 for 0 < s, 0 for s <= 0, and its derivative d/ds.

    s is clamped at 1 - clamp; past it the value continues along its tangent.
    """
    s_max = 1.0 - clamp
    t = np.tan((0.5 * np.pi) * np.minimum(np.maximum(s, 0.0), s_max))
    slope = gain * np.pi * t * (1.0 + t * t)
    return gain * t * t + slope * np.maximum(s - s_max, 0.0), slope


def polygon_geometry(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(outward unit normals (N, 2), offsets (N,), centroid-to-edge distances d_l (N,)).

    Of the polygon's true edges (teleop_drake.maths.polygon.simplify_convex_polygon): a
    vertex that is no corner (a duplicate, a collinear or nearly collinear point) adds no
    edge, so H_b, a sum over the edges, does not depend on how the polygon is tessellated.
    The half-planes of teleop_drake.maths.polygon.polygon_edges (inside: normals @ p <=
    offsets) and the centroid of polygon_centroid.
    """
    V = np.asarray(vertices, dtype=float)
    if V.ndim != 2 or V.shape[1] != 2 or V.shape[0] < 3:
        raise ValueError(
            f"the support polygon needs an (N, 2) array of N >= 3 vertices (got shape {V.shape})"
        )
    V = simplify_convex_polygon(V)
    if not polygon_area(V) > 0.0:
        raise ValueError("the support polygon must be counter-clockwise with a positive area")
    normals, offsets = polygon_edges(V)
    centroid = polygon_centroid(V)
    return normals, offsets, offsets - normals @ centroid


def reference_balance_terms(
    p_WCm_xy: np.ndarray, vertices: np.ndarray, mu: float, clamp: float, geometry=None
) -> tuple[float, np.ndarray, np.ndarray]:
    """(H_b, dH_b/dp (2,), signed edge distances d_i (N,)); see :func:`balance_potential`.
    geometry: polygon_geometry(vertices) when the caller has it. The equations in numpy: the
    reference the loop's float version (_balance_terms) is tested against."""
    normals, offsets, d_l = polygon_geometry(vertices) if geometry is None else geometry
    d = offsets - normals @ p_WCm_xy
    h, dh_ds = _tan2_barrier(1.0 - d / d_l, mu, clamp)
    # s_i = 1 - d_i / d_l_i and d_i = offset_i - n_i . p, so ds_i/dp = n_i / d_l_i.
    return float(h.sum()), (dh_ds / d_l) @ normals, d


def _tan2_barrier_float(s: float, gain: float, clamp: float) -> tuple[float, float]:
    """_tan2_barrier of one float."""
    s_max = 1.0 - clamp
    t = math.tan((0.5 * math.pi) * min(max(s, 0.0), s_max))
    slope = gain * math.pi * t * (1.0 + t * t)
    return gain * t * t + slope * max(s - s_max, 0.0), slope


def _balance_terms(
    p_WCm_xy: np.ndarray, vertices: np.ndarray, mu: float, clamp: float, geometry=None
) -> tuple[float, np.ndarray, np.ndarray]:
    """reference_balance_terms in floats (the polygon has a few edges)."""
    normals, offsets, d_l = polygon_geometry(vertices) if geometry is None else geometry
    x, y = (float(c) for c in p_WCm_xy[:2])
    H, gx, gy, d = 0.0, 0.0, 0.0, []
    for (nx, ny), o, dl in zip(normals.tolist(), offsets.tolist(), d_l.tolist(), strict=True):
        di = o - (nx * x + ny * y)
        h, dh_ds = _tan2_barrier_float(1.0 - di / dl, mu, clamp)
        H += h
        gx += dh_ds / dl * nx
        gy += dh_ds / dl * ny
        d.append(di)
    return H, np.array((gx, gy)), np.array(d)


def _workspace_terms(
    p_WCm: np.ndarray, P_WH: np.ndarray, d_s: float, d_th: float, rho: float, clamp: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """reference_workspace_terms in floats."""
    cx, cy, cz = (float(c) for c in p_WCm[:3])
    span = d_th - d_s
    h, grad, d = [], [], []
    for px, py, pz in np.asarray(P_WH, float).reshape(-1, 3).tolist():
        rx, ry, rz = px - cx, py - cy, pz - cz
        di = math.sqrt(rx * rx + ry * ry + rz * rz)
        hi, dh_ds = _tan2_barrier_float((di - d_s) / span, rho, clamp)
        scale = dh_ds / (span * di) if di > 0.0 else 0.0
        h.append(hi)
        grad.append((scale * rx, scale * ry, scale * rz))
        d.append(di)
    return np.array(h), np.array(grad).reshape(-1, 3), np.array(d)


def balance_potential(
    p_WCm_xy: np.ndarray, vertices: np.ndarray, mu: float, clamp: float
) -> tuple[float, np.ndarray]:
    """The balance potential H_b, eq. (10)-(11), and its gradient.

    Args:
        p_WCm_xy: (2,) the CoM's horizontal position in the world, m.
        vertices: (N, 2), N >= 3, the support polygon, counter-clockwise, world x-y, m.
        mu: the gain mu (dimensionless).
        clamp: potential_clamp_fraction; the tan argument is clamped at (1 - clamp) pi/2
            and the potential continues linearly past it.

    Returns:
        (H_b, dH_b/dp_xy (2,), per m). H_b is 0 at the polygon's centroid, grows toward
        every edge, and is finite at and past the edges, where minus its gradient
        points inward.
    """
    H, grad, _ = _balance_terms(
        np.asarray(p_WCm_xy, float).reshape(2), np.asarray(vertices, float), mu, clamp
    )
    return H, grad


def reference_workspace_terms(
    p_WCm: np.ndarray, P_WH: np.ndarray, d_s: float, d_th: float, rho: float, clamp: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per hand (rows of P_WH (k, 3)): (h (k,), dh/dp_H (k, 3), distances (k,)). The equations in
    numpy: the reference the loop's float version (_workspace_terms) is tested against."""
    r = P_WH - p_WCm
    d = np.sqrt(np.einsum("ij,ij->i", r, r))
    span = d_th - d_s
    h, dh_ds = _tan2_barrier((d - d_s) / span, rho, clamp)
    # dh_ds is 0 wherever d <= d_s (> 0), so the division is safe where it matters.
    scale = np.divide(dh_ds, span * d, out=np.zeros_like(d), where=d > 0.0)
    return h, scale[:, np.newaxis] * r, d


def workspace_potential(
    p_WCm: np.ndarray, p_WH: np.ndarray, d_s: float, d_th: float, rho: float, clamp: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """One hand's workspace potential h_c, eq. (14) corrected, and its gradients.

    h = rho tan(pi/2 (d - d_s) / (d_th - d_s))^2 for d_s < d < d_th, 0 for d <= d_s,
    finite (continued linearly past the clamp) at and beyond d_th; d = |p_WH - p_WCm|.

    Args:
        p_WCm: (3,) the CoM, world, m. p_WH: (3,) the hand point, world, m.
        d_s, d_th: where the potential starts and the limit, m (d_th > d_s).
        rho: the gain rho. clamp: potential_clamp_fraction.

    Returns:
        (h, dh/dp_H (3,), dh/dp_Cm (3,)), gradients per m; dh/dp_Cm = -dh/dp_H.
    """
    h, grad, _ = _workspace_terms(
        np.asarray(p_WCm, float).reshape(3), np.asarray(p_WH, float).reshape(1, 3), d_s, d_th, rho, clamp
    )
    return float(h[0]), grad[0], -grad[0]


def activation(
    edge_distances_m: np.ndarray,
    hand_distances_m: np.ndarray,
    polygon_activation_distance_m: float,
    hand_activation_distance_m: float,
    hand_limit_m: float,
    polygon_limit_distance_m: float = 0.0,
) -> tuple[float, float, np.ndarray]:
    """The proximity function alpha of eq. (20).

    Args:
        edge_distances_m: (N,) signed distances of the CoM to the polygon's edges,
            positive inside, m.
        hand_distances_m: (2,) hand-to-CoM distances, m.
        polygon_activation_distance_m: d_p: an edge's alpha_i = clip((d_p - d_i) / (d_p - d_l), 0, 1).
        hand_activation_distance_m, hand_limit_m: a hand's alpha =
            clip((d - d_act) / (d_th - d_act), 0, 1).
        polygon_limit_distance_m: d_l, where an edge's alpha_i reaches 1 (m inside the edge).

    Returns:
        (alpha, alpha_polygon, alpha_hands (2,)): alpha = max of all, each in [0, 1],
        0 beyond the activation distances and 1 at (and past) the limits.
    """
    span = polygon_activation_distance_m - polygon_limit_distance_m
    alpha_polygon = min(
        max((polygon_activation_distance_m - float(np.min(edge_distances_m))) / span, 0.0), 1.0
    )
    s = (np.asarray(hand_distances_m, float) - hand_activation_distance_m) / (
        hand_limit_m - hand_activation_distance_m
    )
    alpha_hands = np.minimum(np.maximum(s, 0.0), 1.0)
    return max(alpha_polygon, float(alpha_hands.max())), alpha_polygon, alpha_hands


def _hand_positions(kin: KinematicsResults) -> np.ndarray:
    return np.array([kin.end_effectors[h].X_WE.translation() for h in HANDS])


def _desired_state_velocity(kin: KinematicsResults, dHb_dp_xy: np.ndarray, dHd_dpH: np.ndarray) -> np.ndarray:
    """nu_des from the potentials' gradients (dHd_dpH (2, 3), right then left)."""
    # The hands' potentials depend on p_H - p_Cm, so their CoM gradient is -sum dHd/dp_H.
    nu_des = -(
        dHd_dpH[0] @ kin.end_effectors[HANDS[0]].J_nu[3:6]
        + dHd_dpH[1] @ kin.end_effectors[HANDS[1]].J_nu[3:6]
    )
    nu_des[3:5] -= dHb_dp_xy
    nu_des[3:6] += dHd_dpH[0] + dHd_dpH[1]
    return nu_des


def desired_state_velocity(kin: KinematicsResults, vertices: np.ndarray, config: HapticConfig) -> np.ndarray:
    """nu_des (31,), eq. (16): minus the gradient of H_b + H_d with respect to nu.

    nu_des = -(dH/dp_Cm J_pc + sum_h dH_d/dp_H J_ph)^T with, in the paper's
    coordinates, J_pc = [0_3x3, I_3, 0] (the CoM is the CoM frame's origin; H_b's
    gradient is horizontal) and J_ph the translational rows (3:6) of the hand's J_nu.
    Units: potential per unit of nu (per m in the linear rows, per rad elsewhere).
    """
    _, dHb, _ = _balance_terms(
        kin.p_WCm[:2], np.asarray(vertices, float), config.balance_gain_mu, config.potential_clamp_fraction
    )
    _, dHd, _ = _workspace_terms(
        kin.p_WCm,
        _hand_positions(kin),
        config.hand_potential_start_m,
        config.hand_limit_m,
        config.workspace_gain_rho,
        config.potential_clamp_fraction,
    )
    return _desired_state_velocity(kin, dHb, dHd)


def balance_null_space_motion(kin: KinematicsResults, nu_des: np.ndarray) -> np.ndarray:
    """N_bal nu_des (31,), N_bal = I - J_bal^+ J_bal: nu_des's part that moves neither foot.

    J_bal (12 x 31) stacks the feet's J_nu. Computed as nu_des - J_bal^T (J_bal J_bal^T)^-1
    J_bal nu_des, one 12 x 12 solve (least squares if the feet's Jacobian is singular).
    """
    stack = kin.stack
    if stack is not None and stack.names[:2] == FEET:
        J_bal = stack.J_nu[:12]  # a view: the feet's rows of the kinematics' stack
    else:
        J_bal = np.vstack([kin.end_effectors[f].J_nu for f in FEET])
    y = J_bal @ nu_des
    try:
        lam = np.linalg.solve(J_bal @ J_bal.T, y)
    except np.linalg.LinAlgError:
        lam = np.linalg.lstsq(J_bal @ J_bal.T, y, rcond=None)[0]
    return nu_des - J_bal.T @ lam


def guidance_directions(kin: KinematicsResults, nu_des: np.ndarray) -> np.ndarray:
    """v_tilde (12,), eq. (21) with the sign corrected: v_tilde_h = J_h N_bal nu_des.

    The hands' twists [w; v] (world frame) in the motion that descends H_b + H_d
    without moving the feet; right hand, then left.
    """
    n = balance_null_space_motion(kin, nu_des)
    stack = kin.stack
    if stack is not None and stack.names[2:4] == HANDS:
        return stack.J_nu[12:24] @ n
    return np.concatenate([kin.end_effectors[h].J_nu @ n for h in HANDS])


def reference_scale_commands(v_robot: np.ndarray, v_tilde: np.ndarray, alpha: float) -> np.ndarray:
    """scale_commands written as the equation, in numpy (the reference its fast path is tested
    against). Eq. (22): each hand's command (robot frame) times (1 - alpha) where it opposes v_tilde.

    Args:
        v_robot: (12,) the hands' commanded twists in the robot's world frame, R_k v_m.
        v_tilde: (12,) the guidance directions. alpha: the activation in [0, 1].

    Returns:
        (12,) v_h: hand h's 6-vector is scaled when v_tilde_h . v_robot_h < 0, else unchanged.
    """
    v = np.asarray(v_robot, float).reshape(2, 6)
    opposes = np.einsum("ij,ij->i", np.asarray(v_tilde, float).reshape(2, 6), v) < 0.0
    return (v * np.where(opposes, 1.0 - alpha, 1.0)[:, np.newaxis]).reshape(12)


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def master_to_robot(v_m: np.ndarray, yaw: float) -> np.ndarray:
    """R_k v_m (12,): both hands' [w; v] (master frame) rotated by the yaw R_k into the world.

    master_to_robot(v, -yaw) is the inverse map R_k^T.
    """
    return (np.asarray(v_m, float).reshape(4, 3) @ _yaw_matrix(yaw).T).reshape(12)


def _damping_diagonal(config: HapticConfig) -> np.ndarray:
    b = [config.damping_rotational_N_m_s_per_rad] * 3 + [config.damping_translational_N_s_per_m] * 3
    return np.array(b * 2)


def reference_cue_forces(
    v_tilde: np.ndarray, alpha: float, v_m: np.ndarray, config: HapticConfig
) -> np.ndarray:
    """cue_forces written as the equation, in numpy (the reference its fast path is tested
    against). F_m (12,), eq. (23) corrected: f_m,h = F_max alpha R_k^T v_tilde_h / |v_tilde_h| - B v_m,h.

    The cue is a force along the translational part of v_tilde only; its
    torque part is damping alone. The paper normalises the whole 6-D twist
    v_tilde, which mixes rad/s with m/s (on this robot about half of F_max
    would become a torque of the same number of N m); both potentials depend
    on positions only, so the translational direction carries the whole cue.

    Args:
        v_tilde: (12,) guidance directions, robot world frame. alpha: activation in [0, 1].
        v_m: (12,) the handles' twists [w; v], master frame (rad/s, m/s).
        config: F_max, B (diagonal), damping_sign ("printed": + B v_m), guidance_enabled
            (False: no cue term, damping only), R_k.

    Returns:
        (12,) the handles' wrenches [tau; f] per hand, master frame (N m, N). A hand with
        |v_tilde_h| = 0 gets no cue term. Per hand the force is scaled down to at most F_max
        and the torque to max_torque_N_m (a scaled damper still only dissipates).
    """
    sign = -1.0 if config.damping_sign == "corrected" else 1.0
    F = sign * _damping_diagonal(config) * np.asarray(v_m, float)
    if config.guidance_enabled and alpha > 0.0:
        vt = np.asarray(v_tilde, float).reshape(2, 6).copy()
        vt[:, :3] = 0.0
        norms = np.sqrt(np.einsum("ij,ij->i", vt, vt))[:, np.newaxis]
        unit = np.divide(vt, norms, out=np.zeros_like(vt), where=norms > 0.0)
        F += (config.max_force_N * alpha) * master_to_robot(unit.reshape(12), -config.master_to_robot_yaw_rad)
    for k in range(2):
        for part, bound in (
            (slice(6 * k, 6 * k + 3), config.max_torque_N_m),
            (slice(6 * k + 3, 6 * k + 6), config.max_force_N),
        ):
            norm = math.sqrt(float(F[part] @ F[part]))
            if norm > bound:
                F[part] *= bound / norm
    return F


def scale_commands(v_robot: np.ndarray, v_tilde: np.ndarray, alpha: float) -> np.ndarray:
    """Eq. (22): each hand's command (robot frame) times (1 - alpha) where it opposes v_tilde.

    Args:
        v_robot: (12,) the hands' commanded twists in the robot's world frame, R_k v_m.
        v_tilde: (12,) the guidance directions. alpha: the activation in [0, 1].

    Returns:
        (12,) v_h: hand h's 6-vector is scaled when v_tilde_h . v_robot_h < 0, else unchanged.
        In floats (reference_scale_commands is the same in numpy).
    """
    v = np.asarray(v_robot, float).reshape(12).tolist()
    g = np.asarray(v_tilde, float).reshape(12).tolist()
    out = []
    for k in (0, 6):
        opposes = sum(v[k + j] * g[k + j] for j in range(6)) < 0.0
        out += [x * (1.0 - alpha) for x in v[k : k + 6]] if opposes else v[k : k + 6]
    return np.array(out)


def cue_forces(v_tilde: np.ndarray, alpha: float, v_m: np.ndarray, config: HapticConfig) -> np.ndarray:
    """F_m (12,), eq. (23) corrected: f_m,h = F_max alpha R_k^T v_tilde_h / |v_tilde_h| - B v_m,h.

    The cue is a force along the translational part of v_tilde only; its torque part is damping
    alone (see reference_cue_forces, the same in numpy, for the reasons and the arguments).
    Returns the handles' wrenches [tau; f] per hand, master frame (N m, N); per hand the force is
    scaled down to at most F_max and the torque to max_torque_N_m.
    """
    sign = -1.0 if config.damping_sign == "corrected" else 1.0
    b_r = sign * config.damping_rotational_N_m_s_per_rad
    b_t = sign * config.damping_translational_N_s_per_m
    v = np.asarray(v_m, float).reshape(12).tolist()
    F = [b * x for b, x in zip((b_r, b_r, b_r, b_t, b_t, b_t) * 2, v, strict=True)]
    if config.guidance_enabled and alpha > 0.0:
        g = np.asarray(v_tilde, float).reshape(12).tolist()
        gain = config.max_force_N * alpha
        # R_k^T: the yaw by -master_to_robot_yaw_rad.
        c, s = math.cos(-config.master_to_robot_yaw_rad), math.sin(-config.master_to_robot_yaw_rad)
        for k in (3, 9):
            x, y, z = g[k], g[k + 1], g[k + 2]
            norm = math.sqrt(x * x + y * y + z * z)
            if norm > 0.0:
                x, y, z = x / norm, y / norm, z / norm
                F[k] += gain * (c * x - s * y)
                F[k + 1] += gain * (s * x + c * y)
                F[k + 2] += gain * z
    for k, bound in (
        (0, config.max_torque_N_m),
        (3, config.max_force_N),
        (6, config.max_torque_N_m),
        (9, config.max_force_N),
    ):
        norm = math.sqrt(F[k] * F[k] + F[k + 1] * F[k + 1] + F[k + 2] * F[k + 2])
        if norm > bound:
            scale = bound / norm
            F[k], F[k + 1], F[k + 2] = F[k] * scale, F[k + 1] * scale, F[k + 2] * scale
    return np.array(F)


def compute_haptics(
    kin: KinematicsResults,
    vertices: np.ndarray,
    handle_twists: np.ndarray,
    coupled_handle_twists: np.ndarray,
    config: HapticConfig,
    desired_positions_W: np.ndarray | None = None,
    geometry: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> HapticResult:
    """Everything the HapticFeedback system outputs, for one instant.

    Args:
        kin: the robot's kinematics. vertices: (N, 2) support polygon, world, m.
        handle_twists: (12,) the handles' twists, master frame (for the damping).
        coupled_handle_twists: (12,) the same with a clutched arm zeroed (the command).
        config: the settings.
        desired_positions_W: (9,) the desired CoM, right and left hand positions (world, m),
            or None. Given, nu_des (and the guidance directions along it) is minus the
            potentials' gradient at the desired positions, through the robot's Jacobians:
            the null-space law then descends the potentials on the poses it integrates,
            without the balancer's tracking lag inside that loop (with the gradient taken at
            the measured state, the steep barriers and that lag made a 1 Hz limit cycle at
            full reach). The potentials, alpha and the edge distances are always the
            measured state's.
        geometry: polygon_geometry(vertices) when the caller has it (the block computes it each
            step by its compiled twin, polygon_geometry_kernel), else computed here.
    """
    clamp = config.potential_clamp_fraction
    vertices = np.asarray(vertices, float)
    if geometry is None:
        geometry = polygon_geometry(vertices)
    H_b, dHb, edge_d = _balance_terms(kin.p_WCm[:2], vertices, config.balance_gain_mu, clamp, geometry)
    h_hands, dHd, hand_d = _workspace_terms(
        kin.p_WCm,
        _hand_positions(kin),
        config.hand_potential_start_m,
        config.hand_limit_m,
        config.workspace_gain_rho,
        clamp,
    )
    alpha, alpha_polygon, alpha_hands = activation(
        edge_d,
        hand_d,
        config.polygon_activation_distance_m,
        config.hand_activation_distance_m,
        config.hand_limit_m,
        config.polygon_limit_distance_m,
    )
    if desired_positions_W is not None and all_finite(desired_positions_W):
        p = np.asarray(desired_positions_W, float).reshape(3, 3)
        _, dHb, _ = _balance_terms(p[0, :2], vertices, config.balance_gain_mu, clamp, geometry)
        _, dHd, _ = _workspace_terms(
            p[0],
            p[1:],
            config.hand_potential_start_m,
            config.hand_limit_m,
            config.workspace_gain_rho,
            clamp,
        )
    nu_des = _desired_state_velocity(kin, dHb, dHd)
    v_tilde = guidance_directions(kin, nu_des)
    v_robot = master_to_robot(coupled_handle_twists, config.master_to_robot_yaw_rad)
    command = scale_commands(v_robot, v_tilde, alpha) if config.guidance_enabled else v_robot
    return HapticResult(
        H_b=H_b,
        H_d=float(h_hands.sum()),
        h_hands=h_hands,
        dHb_dp_xy=dHb,
        dHd_dpH=dHd,
        edge_distances_m=edge_d,
        hand_distances_m=hand_d,
        alpha=alpha,
        alpha_polygon=alpha_polygon,
        alpha_hands=alpha_hands,
        nu_des=nu_des,
        v_tilde=v_tilde,
        hand_velocity_command=command,
        feedback_force=cue_forces(v_tilde, alpha, handle_twists, config),
    )
