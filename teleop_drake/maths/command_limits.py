"""Limits on what the robot is asked to do: demands it cannot meet are limited, not obeyed.

Whatever the source of the balancer's desired poses (the teleoperation loop, scripted
targets, a user's scenario), they pass through :func:`limit_desired_poses` before the
balancer tracks them, and the null-space integrator applies the same limits to the poses it
integrates (so that a limited demand does not wind up). The limits, each a physical bound:

- the desired CoM's ground projection stays ``com_margin_m`` inside every edge of the support
  polygon (with ``keep_com_in_polygon``, the default; a teleoperation loop with its guidance off
  drops it, see :func:`effective_limits`): a CoM held at the edge leaves no CoP margin to stop it (balance-bounds.md: the
  capture point must stay inside; with 2 cm and the pendulum's 3.2 rad/s, a CoM moving at up
  to 6 cm/s can still be stopped);
- the desired CoM is at most ``max_com_position_error_m`` from the actual one (unless the CoM
  itself is outside the inner polygon or the height band: those come first and pull the desired
  CoM in further): the CoM spring
  (3000 N/m) asks a horizontal force K e at the CoM, which the feet can give only with their
  CoP moved K e h / (m g) = 3.8 e (h = 0.94 m): 2 cm asks 7.5 cm, the polygon's reach from its
  centroid (5 cm) and a little more, so that a CoM off centre is still pulled back at full
  strength;
- the desired CoM frame (the pelvis) is tilted at most ``max_com_tilt_rad`` from its initial
  orientation, and the desired CoM is at most ``max_com_height_change_m`` above or below its
  initial height: the null-space law raises the CoM toward far hands, and the legs, bent at
  the keyframe (knees 0.7 rad), would stretch to their singularity;
- a desired hand position is at most ``max_hand_position_error_m`` from the hand, and its
  orientation at most ``max_hand_rotation_error_rad`` from the hand's: the hand spring (800
  N/m, 20 N m/rad) then pulls with at most 24 N and 6 N m, and a target the hand cannot reach
  stays one leash ahead of it instead of running away;
- a desired hand position is at most ``max_hand_reach_m`` from the CoM: beyond the arm's
  reach (0.31 + 0.31 + 0.06 m from a shoulder about 0.56 m from the CoM, so about 1.2 m at
  full stretch), pulling harder only tips the robot;
- a desired hand pose stays in the hand's workspace: within ``hand_workspace_radius_m`` of
  its initial position and ``max_hand_turn_rad`` of its initial orientation, both taken in
  the CoM frame (so the workspace turns with the body). Outside it the 6-joint arm meets its
  singularities (a stretched elbow aligns the shoulder and wrist yaw axes, which then spin)
  and its joint limits; the paper's farthest reach (91.4 cm, about 0.5 m ahead of the
  keyframe's hands, some of it from the pelvis pitching forward) is inside it.

Each limit reports whether it acted (the ``demand_limited`` flags), so a run can say that it
limited a demand.
"""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.common.errors import UserError
from teleop_drake.common.memo import memoize_on_values
from teleop_drake.common.validation import require_non_negative, require_positive
from teleop_drake.maths.kernels import (
    LIMIT_FIELDS,
    POLYGON_CENTROID,
    POLYGON_NONE,
    POLYGON_PROJECT,
    limit_desired_poses_kernel,
)
from teleop_drake.maths.kernels.polygon import polygon_centroid_kernel, shrink_polygon_kernel
from teleop_drake.maths.polygon import polygon_centroid


@dataclass
class CommandLimitsConfig:
    """The bounds on the balancer's desired poses (units in the names); see the module docstring.

    Fields:
        com_margin_m: the desired CoM stays this far inside every support-polygon edge [0.02].
        max_com_position_error_m: the desired CoM is at most this far from the CoM [0.02].
        max_com_height_change_m: the desired CoM is at most this far above or below its initial
            height [0.02].
        max_com_tilt_rad: the desired CoM frame turns at most this far from its initial
            orientation [0.8: a far reach needs the pelvis pitched by about 0.5 rad].
        max_hand_position_error_m: a desired hand position is at most this far from the hand [0.03].
        max_hand_rotation_error_rad: a desired hand orientation is at most this far from the
            hand's [0.3].
        max_hand_reach_m: a desired hand position is at most this far from the CoM [1.1].
        hand_workspace_radius_m: a desired hand position is at most this far from its initial
            position in the CoM frame [0.7].
        max_hand_turn_rad: a desired hand orientation is at most this far from its initial
            orientation in the CoM frame [0.7].
        keep_com_in_polygon: the balance restrictions: the desired CoM kept com_margin_m
            inside the polygon, and the hands' share of the feet's support falling to 0 as the
            CoM nears an edge (the balancer) [True]. False gives the paper's experiment I, "the
            user given unrestricted control over the hands": the teleoperation loop turns them
            off with its guidance (:func:`effective_limits`); every other limit stays.
    """

    com_margin_m: float = 0.02
    max_com_position_error_m: float = 0.02
    max_com_height_change_m: float = 0.02
    max_com_tilt_rad: float = 0.8
    max_hand_position_error_m: float = 0.03
    max_hand_rotation_error_rad: float = 0.3
    max_hand_reach_m: float = 1.1
    hand_workspace_radius_m: float = 0.7
    max_hand_turn_rad: float = 0.7
    keep_com_in_polygon: bool = True


def effective_limits(
    config: CommandLimitsConfig, teleop_enabled: bool, guidance_enabled: bool
) -> CommandLimitsConfig:
    """The limits a loop applies: ``config``, without the balance restrictions when the
    teleoperation loop runs with its guidance off (the paper's experiment I: no cues, no command
    scaling and no restriction of the commands near a constraint). A copy; config is unchanged."""
    if teleop_enabled and not guidance_enabled and config.keep_com_in_polygon:
        return dataclasses.replace(config, keep_com_in_polygon=False)
    return config


def validate_command_limits_config(config: CommandLimitsConfig, prefix: str = "limits") -> None:
    """Raises UserError naming ``{prefix}.{field}`` and its value when a bound is not positive."""
    for name in (
        "max_com_position_error_m",
        "max_com_height_change_m",
        "max_com_tilt_rad",
        "max_hand_position_error_m",
        "max_hand_rotation_error_rad",
        "max_hand_reach_m",
        "hand_workspace_radius_m",
        "max_hand_turn_rad",
    ):
        require_positive(getattr(config, name), f"{prefix}.{name}")
    if not isinstance(config.keep_com_in_polygon, bool):
        raise UserError(
            f"{prefix}.keep_com_in_polygon must be true or false, got {config.keep_com_in_polygon!r}"
        )
    require_non_negative(config.com_margin_m, f"{prefix}.com_margin_m")


#: A bound counts as holding within this relative tolerance: a vector clamped to a limit has a
#: norm a rounding above it, and must not count as limited again (the flags would chatter).
_ROUND_OFF = 1e-9


def clamp_norm(x: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    """(x scaled down to norm ``limit`` if longer (beyond round-off), whether it was)."""
    norm = math.sqrt(float(x @ x))
    if norm <= limit * (1.0 + _ROUND_OFF):
        return x, False
    return x * (limit / norm), True


def shrink_polygon(vertices: np.ndarray, margin_m: float) -> np.ndarray | None:
    """The points of the convex CCW polygon at least ``margin_m`` inside every edge (a convex
    polygon, its vertices CCW), or None when nothing is left. The polygon is clipped by each
    edge's half-plane moved inward (Sutherland-Hodgman), so short edges that vanish are handled.
    Read-only: memoised on the vertices and the margin (teleop_drake.common.memo)."""
    return _shrink_polygon(np.asarray(vertices, float).reshape(-1, 2), float(margin_m))


@memoize_on_values()
def _shrink_polygon(V: np.ndarray, margin_m: float) -> np.ndarray | None:
    if len(V) < 3:
        return None
    d = np.roll(V, -1, axis=0) - V
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 0.0
    normals = np.column_stack([d[keep, 1], -d[keep, 0]]) / length[keep, None]  # outward
    offsets = np.einsum("ij,ij->i", normals, V[keep]) - margin_m
    poly = [tuple(v) for v in V]
    for n, o in zip(normals, offsets, strict=True):
        clipped = []
        for i, p in enumerate(poly):
            q = poly[(i + 1) % len(poly)]
            sp, sq = n[0] * p[0] + n[1] * p[1] - o, n[0] * q[0] + n[1] * q[1] - o
            if sp <= 0.0:
                clipped.append(p)
            if (sp < 0.0 < sq) or (sq < 0.0 < sp):
                t = sp / (sp - sq)
                clipped.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        poly = clipped
        if len(poly) < 3:
            return None
    out = np.array(poly)
    X, Xn = out - out[0], np.roll(out, -1, axis=0) - out[0]
    if 0.5 * float(np.sum(X[:, 0] * Xn[:, 1] - Xn[:, 0] * X[:, 1])) <= 0.0:
        return None
    return out


def project_into_polygon(p: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, bool]:
    """(the point of the convex CCW polygon nearest to p (2,), whether p was outside)."""
    V, d, dd = _edge_vectors(np.asarray(vertices, float).reshape(-1, 2))
    x, y = float(p[0]), float(p[1])
    # Inside (or on the boundary, to round-off: a point projected there stays unflagged).
    if all(
        dx * (y - vy) - dy * (x - vx) >= -1e-12 * dl
        for (vx, vy), (dx, dy), dl in zip(V.tolist(), d.tolist(), dd.tolist(), strict=True)
    ):
        return p, False
    rel = np.array([x, y]) - V
    t = np.clip(np.einsum("ij,ij->i", rel, d) / dd, 0.0, 1.0)
    candidates = V + t[:, None] * d
    k = int(np.argmin(np.sum((candidates - (x, y)) ** 2, axis=1)))
    return candidates[k], True


@memoize_on_values()
def _edge_vectors(V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the vertices, the edge vectors V[i+1] - V[i], their squared lengths)."""
    d = np.roll(V, -1, axis=0) - V
    return V.copy(), d, np.einsum("ij,ij->i", d, d)


def limit_rotation(
    R_WD: RotationMatrix, R_WB: RotationMatrix, max_angle_rad: float
) -> tuple[RotationMatrix, bool]:
    """(R_WD turned back toward R_WB so that they differ by at most max_angle_rad, whether it was)."""
    angle_axis = (R_WD @ R_WB.inverse()).ToAngleAxis()
    if angle_axis.angle() <= max_angle_rad * (1.0 + _ROUND_OFF) + 1e-12:
        return R_WD, False
    return RotationMatrix(AngleAxis(max_angle_rad, angle_axis.axis())) @ R_WB, True


def limit_com_pose(
    X_WCd: RigidTransform,
    p_WCm: np.ndarray,
    polygon_W: np.ndarray | None,
    X_WC0: RigidTransform,
    config: CommandLimitsConfig,
) -> tuple[RigidTransform, bool]:
    """(the desired CoM frame pose within the limits, whether a limit acted).

    p_WCm: the CoM (3,), m. polygon_W: the support polygon (N, 2), or None (no polygon limit).
    X_WC0: the CoM frame's initial pose (the tilt and height limits' reference).
    """
    R_WC0 = X_WC0.rotation()
    # The leash first, then the polygon: a CoM outside the inner polygon is pulled back into it.
    p = np.array(X_WCd.translation())
    error, limited = clamp_norm(p - p_WCm, config.max_com_position_error_m)
    p = p_WCm + error
    if config.keep_com_in_polygon and polygon_W is not None and len(polygon_W) >= 3:
        inner = shrink_polygon(polygon_W, config.com_margin_m)
        if inner is None:  # no room for the margin: the polygon's centroid
            p_xy, moved = polygon_centroid(polygon_W), True
        else:
            p_xy, moved = project_into_polygon(p[:2], inner)
        if moved:
            p[:2] = p_xy
            limited = True
    z0 = X_WC0.translation()[2]
    z = min(max(p[2], z0 - config.max_com_height_change_m), z0 + config.max_com_height_change_m)
    if z != p[2]:
        p[2] = z
        limited = True
    R, turned = limit_rotation(X_WCd.rotation(), R_WC0, config.max_com_tilt_rad)
    if not limited and not turned:
        return X_WCd, False
    return RigidTransform(R, p), True


def limit_hand_pose(
    X_WHd: RigidTransform,
    X_WH: RigidTransform,
    p_WCm: np.ndarray,
    X_WH0: RigidTransform,
    config: CommandLimitsConfig,
) -> tuple[RigidTransform, bool]:
    """(the desired hand pose within the hand's workspace (centred on X_WH0, its initial pose
    carried along with the CoM frame), the reach from the CoM p_WCm and the leash of the hand
    X_WH, whether a limit acted). The leash is applied last: it always holds."""
    p = X_WHd.translation()
    offset, outside = clamp_norm(p - X_WH0.translation(), config.hand_workspace_radius_m)
    p = X_WH0.translation() + offset
    reach, beyond = clamp_norm(p - p_WCm, config.max_hand_reach_m)
    p = p_WCm + reach
    p_H = X_WH.translation()
    error, leashed = clamp_norm(p - p_H, config.max_hand_position_error_m)
    p = p_H + error
    R, turned_far = limit_rotation(X_WHd.rotation(), X_WH0.rotation(), config.max_hand_turn_rad)
    R, turned = limit_rotation(R, X_WH.rotation(), config.max_hand_rotation_error_rad)
    if not (outside or beyond or leashed or turned_far or turned):
        return X_WHd, False
    return RigidTransform(R, p), True


def limit_desired_poses(
    X_WCd: RigidTransform,
    X_WHd: dict[str, RigidTransform],
    X_WC: RigidTransform,
    p_WCm: np.ndarray,
    X_WH: dict[str, RigidTransform],
    polygon_W: np.ndarray | None,
    X_C0: dict[str, RigidTransform],
    config: CommandLimitsConfig,
) -> tuple[RigidTransform, dict[str, RigidTransform], np.ndarray]:
    """The desired CoM frame and hand poses within the limits, and the flags (3: com, right hand,
    left hand; 1.0 where a limit acted).

    X_WC, p_WCm, X_WH: where the CoM frame, the CoM and the hands are now. polygon_W: the support
    polygon (N, 2) or None. X_C0: the initial poses, "com" (X_WC0: its orientation is the tilt
    and height limits' reference) and per hand its pose in the initial CoM frame (X_C0H0, the centre of its
    workspace, carried along with the CoM frame X_WC).
    """
    com, com_limited = limit_com_pose(X_WCd, p_WCm, polygon_W, X_C0["com"], config)
    hands, flags = {}, [float(com_limited)]
    for name in ("right_hand", "left_hand"):
        hands[name], hand_limited = limit_hand_pose(X_WHd[name], X_WH[name], p_WCm, X_WC @ X_C0[name], config)
        flags.append(float(hand_limited))
    return com, hands, np.array(flags)


def initial_pose_references(initial_poses: dict[str, RigidTransform]) -> dict[str, RigidTransform]:
    """The X_C0 of :func:`limit_desired_poses` from the initial desired poses (world frame) of
    "com" (the CoM frame) and the hands."""
    X_WC0 = initial_poses["com"]
    out = {"com": X_WC0}
    for name in ("right_hand", "left_hand"):
        out[name] = X_WC0.inverse() @ initial_poses[name]
    return out


#: No support polygon, as the compiled paths take it (0 x 2).
NO_POLYGON = np.zeros((0, 2))
_NO_CENTROID = np.zeros(2)


def is_float_polygon(polygon_W) -> bool:
    """Whether polygon_W is an (N, 2) float64 array, as the compiled paths take a polygon."""
    return (
        isinstance(polygon_W, np.ndarray)
        and polygon_W.ndim == 2
        and polygon_W.shape[1] == 2
        and polygon_W.dtype == _FLOAT64
    )


#: The native float64 dtype: compared with a dtype, not the type np.float64 (which numpy would
#: make a dtype at every comparison).
_FLOAT64 = np.dtype(np.float64)


class DesiredPoseLimits:
    """limit_desired_poses on pose matrices, with its references and bounds as arrays: the
        per-step path of the balancer and the null-space integrator. The limits are
        limit_desired_poses_kernel, its compiled twin (teleop_drake.maths.kernels); the polygon shrunk
        by the margin, and its centroid, are shrink_polygon_kernel and polygon_centroid_kernel (the
    compiled shrink_polygon and polygon_centroid; the references where those report a polygon they
    cannot take).

        X_C0: as for limit_desired_poses (initial_pose_references); config: the limits.
    """

    def __init__(self, X_C0: dict[str, RigidTransform], config: CommandLimitsConfig):
        self.config = config
        self.bounds = np.array([float(getattr(config, name)) for name in LIMIT_FIELDS])
        self.M_C0 = np.ascontiguousarray(X_C0["com"].GetAsMatrix4())  # Eigen's is column-major
        self.M_C0H = np.stack([X_C0[name].GetAsMatrix4() for name in ("right_hand", "left_hand")])

    def apply(
        self, D: np.ndarray, E: np.ndarray, p_WCm: np.ndarray, polygon_W: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(the limited desired poses (3, 4, 4), the flags (3)), as limit_desired_poses.

        D: the desired CoM frame, right and left hand poses (3, 4, 4); E: the kinematics'
        pose_stack (5, 4, 4: the CoM frame, the feet, the hands now); p_WCm: the CoM (3);
        polygon_W: the support polygon (N, 2) or None. An unlimited pose is D's, bit for bit."""
        mode, inner, centroid = self.polygon_arguments(polygon_W)
        return limit_desired_poses_kernel(
            D, E[0], p_WCm, E[3:5], mode, inner, centroid, self.M_C0, self.M_C0H, self.bounds
        )

    def polygon_arguments(self, polygon_W: np.ndarray | None) -> tuple[int, np.ndarray, np.ndarray]:
        """The kernel's (polygon_mode, inner, centroid) for this support polygon (N, 2) or None."""
        config = self.config
        if config.keep_com_in_polygon and polygon_W is not None and len(polygon_W) >= 3:
            V = np.asarray(polygon_W, float)
            if V.ndim == 2 and V.shape[1] == 2:
                shrunk, ok = shrink_polygon_kernel(V, config.com_margin_m)
                if ok:
                    return POLYGON_PROJECT, shrunk, _NO_CENTROID
                centroid, ok = polygon_centroid_kernel(V)
                if ok:
                    return POLYGON_CENTROID, NO_POLYGON, centroid
            shrunk = shrink_polygon(polygon_W, config.com_margin_m)
            if shrunk is None:
                return POLYGON_CENTROID, NO_POLYGON, np.array(polygon_centroid(polygon_W), float)
            return POLYGON_PROJECT, np.array(shrunk, float), _NO_CENTROID
        return POLYGON_NONE, NO_POLYGON, _NO_CENTROID
