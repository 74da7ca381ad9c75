"""Meshcat's view of a run: where the camera is put."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat

from teleop_drake.maths.camera_framing import framing_camera_pose

#: Room (m, along x) kept in view ahead of each hand when the operator drives them: the
#: paper's hands reach about 0.9 m, from about 0.43 m at the start.
REACH_ROOM_X_M = 0.5
#: The points' extent fills 1/CAMERA_MARGIN of the view: a camera fitted tightly in Meshcat's
#: wide (75 deg) view sits so close that the near hand looms; from further back it does not.
CAMERA_MARGIN = 1.8


def frame_camera(
    meshcat: Meshcat,
    *,
    polygon_W: np.ndarray,
    end_effector_positions_W: np.ndarray,
    p_WCm: np.ndarray,
    reaching: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Points Meshcat's camera at the feet, the support polygon, the CoM and the hands (and,
    when ``reaching``, REACH_ROOM_X_M ahead of the hands), from the robot's right, a little in
    front and above (camera_framing.DEFAULT_VIEW_DIRECTION_W);
    returns the camera position and target (m, world)."""
    polygon = np.asarray(polygon_W, dtype=float).reshape(-1, 2)
    ends = np.asarray(end_effector_positions_W, dtype=float).reshape(-1, 3)
    points = [np.column_stack([polygon, np.zeros(len(polygon))]), ends, np.reshape(p_WCm, (1, 3))]
    if reaching:
        points.append(ends[2:] + np.array([REACH_ROOM_X_M, 0.0, 0.0]))
    p_WC, p_WT = framing_camera_pose(np.vstack(points), aspect_ratio=4.0 / 3.0, margin=CAMERA_MARGIN)
    meshcat.SetCameraPose(camera_in_world=p_WC, target_in_world=p_WT)
    # The world triad at the origin sits on the support polygon and hides it.
    meshcat.SetProperty("/Axes", "visible", False)
    return p_WC, p_WT
