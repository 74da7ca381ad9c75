"""Where to put a viewer's camera so that a set of points is in view.

Meshcat's default camera is three.js's perspective camera with a vertical field of
view of 75 degrees (meshcat's ``Viewer.create_camera``); its orbit controls turn the
camera about a target point. ``framing_camera_pose`` places the camera along a chosen
viewing direction, aimed at the middle of the points' extent across the view, and far
enough back that every point is inside both the vertical and the horizontal field of view.
"""

from __future__ import annotations

import numpy as np

#: Meshcat's (three.js's) default vertical field of view, rad.
MESHCAT_VERTICAL_FIELD_OF_VIEW_RAD = np.deg2rad(75.0)

#: From the robot's right (it faces +x), a little in front and above: its reach along x and
#: its legs are seen side on, and the hands do not hide the feet.
DEFAULT_VIEW_DIRECTION_W = np.array([0.5, -1.0, 0.65])


def camera_basis(view_direction_W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unit vectors (forward, right, up) of a camera looking along ``-view_direction_W``
    with the world's z axis up; ``view_direction_W`` must not be vertical."""
    direction = np.asarray(view_direction_W, dtype=float).reshape(3)
    norm = float(np.linalg.norm(direction))
    if not np.isfinite(norm) or norm <= 0.0:
        raise ValueError(f"view_direction_W must be a non-zero finite vector, got {view_direction_W!r}")
    forward = -direction / norm
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:
        raise ValueError(f"view_direction_W must not be vertical, got {view_direction_W!r}")
    right /= np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def framing_camera_pose(
    points_W: np.ndarray,
    *,
    view_direction_W: np.ndarray = DEFAULT_VIEW_DIRECTION_W,
    vertical_field_of_view_rad: float = MESHCAT_VERTICAL_FIELD_OF_VIEW_RAD,
    aspect_ratio: float = 1.0,
    margin: float = 1.1,
) -> tuple[np.ndarray, np.ndarray]:
    """The camera position p_WC and target p_WT (both m, world) that frame ``points_W``.

    Args:
        points_W: (N, 3) points to keep in view, world frame, m.
        view_direction_W: from the target towards the camera (any length > 0, not vertical);
            the camera's up is the world's +z.
        vertical_field_of_view_rad: the camera's vertical field of view, in (0, pi).
        aspect_ratio: the view's width over its height.
        margin: the half-widths the points need are enlarged by this factor (>= 1).

    The target is the middle of the points' extent across the view (along the camera's
    right and up axes); the camera backs off along ``view_direction_W`` until every
    point, its extent across the view enlarged by ``margin``, is inside both the vertical
    and the horizontal field of view. So every point is in view, and at least one is at
    1/margin of the way from the centre to the edge of the view.
    """
    points = np.asarray(points_W, dtype=float).reshape(-1, 3)
    if points.shape[0] == 0 or not np.all(np.isfinite(points)):
        raise ValueError(f"points_W must be finite and non-empty, got {points_W!r}")
    if not 0.0 < vertical_field_of_view_rad < np.pi:
        raise ValueError(f"vertical_field_of_view_rad must be in (0, pi), got {vertical_field_of_view_rad}")
    if not (np.isfinite(aspect_ratio) and aspect_ratio > 0.0):
        raise ValueError(f"aspect_ratio must be positive, got {aspect_ratio}")
    if not (np.isfinite(margin) and margin >= 1.0):
        raise ValueError(f"margin must be at least 1, got {margin}")
    forward, right, up = camera_basis(view_direction_W)
    tan_vertical = np.tan(0.5 * vertical_field_of_view_rad)
    tan_horizontal = tan_vertical * aspect_ratio
    # Centre the extent across the view (right and up), then back off until it fits.
    along_right, along_up = points @ right, points @ up
    p_WT = 0.5 * (points.min(axis=0) + points.max(axis=0))
    p_WT = (
        p_WT
        + right * (0.5 * (along_right.min() + along_right.max()) - p_WT @ right)
        + up * (0.5 * (along_up.min() + along_up.max()) - p_WT @ up)
    )
    relative = points - p_WT
    depth_offset = relative @ forward
    needed = np.maximum(
        margin * np.abs(relative @ right) / tan_horizontal, margin * np.abs(relative @ up) / tan_vertical
    )
    # A point at depth D + depth_offset in front of a camera D behind the target is in view
    # when its offsets across the view are within that depth times the tangents.
    distance = max(float(np.max(needed - depth_offset)), 0.1)
    return p_WT - distance * forward, p_WT
