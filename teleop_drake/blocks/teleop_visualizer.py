"""Meshcat drawing of the teleoperation: the hand targets, a ghost of the two master
handles, and the haptic cue forces as arrows on them."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatCone, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from teleop_drake.common.meshcat_lifetime import hold_meshcat

ARMS = ("right", "left")
#: Length (m) of a cue arrow per newton of cue force: F_max (15 N) draws 30 cm.
ARROW_M_PER_N = 0.02
#: The cue arrow's shaft radius and its head's length and base radius (m).
ARROW_SHAFT_RADIUS_M = 0.012
ARROW_HEAD_LENGTH_M = 0.06
ARROW_HEAD_RADIUS_M = 0.03
ARROW_RGBA = Rgba(1.0, 0.45, 0.0, 0.95)


def rotation_z_to(direction: np.ndarray) -> RotationMatrix:
    """A rotation taking the z axis onto ``direction`` (unit)."""
    z = np.array([0.0, 0.0, 1.0])
    d = direction / np.linalg.norm(direction)
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(z @ d)
    if s < 1e-12:
        return RotationMatrix() if c > 0 else RotationMatrix.MakeXRotation(np.pi)
    return RotationMatrix(AngleAxis(np.arctan2(s, c), axis / s))


class TeleopVisualizer(LeafSystem):
    """Draws the hand targets, the master handles (ghost) and their cue-force arrows.

    .. pydrake_system::

        name: TeleopVisualizer
        input_ports:
        - desired_positions_W
        - handle_positions
        - handle_quaternions
        - feedback_force

    Ports:
        desired_positions_W: 9, the desired CoM, right and left hand positions (world, m).
        handle_positions: 6, the master handles' positions (m; the master's workspace
            is drawn where the robot's is: no scaling).
        handle_quaternions: 8, their orientations (wxyz, right then left).
        feedback_force: 12, F_m per arm [tau; f] (N m, N); the arrow shows f from the
            handle, its shaft ARROW_M_PER_N long per newton, its head on the shaft's end
            (no head below 0.5 N).

    Objects are created once and moved every ``publish_period_s`` (with the
    context time as time_in_recording, so a Meshcat recording replays them).
    """

    def __init__(self, meshcat: Meshcat, *, publish_period_s: float = 1.0 / 30.0, prefix: str = "teleop"):
        super().__init__()
        # Held so that it is destroyed on its own thread, never by a collection elsewhere.
        self._meshcat = hold_meshcat(meshcat)
        self._prefix = f"/{prefix.strip('/')}"
        self.desired_positions_input = self.DeclareVectorInputPort("desired_positions_W", 9)
        self.handle_positions_input = self.DeclareVectorInputPort("handle_positions", 6)
        self.handle_quaternions_input = self.DeclareVectorInputPort("handle_quaternions", 8)
        self.feedback_force_input = self.DeclareVectorInputPort("feedback_force", 12)
        # What was last sent to Meshcat (an external side effect, not the system's state).
        self._sent_head_visible: dict[str, bool] = {}
        self.DeclarePeriodicPublishEvent(publish_period_s, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)
        for arm in ARMS:
            meshcat.SetObject(f"{self._prefix}/target/{arm}", Sphere(0.025), Rgba(0.1, 0.6, 1.0, 0.5))
            meshcat.SetObject(
                f"{self._prefix}/master/{arm}/handle", Box(0.04, 0.04, 0.12), Rgba(0.3, 0.3, 0.9, 0.35)
            )
            # The arrow's length is a scale on a child node (SetTransform resets scale).
            meshcat.SetObject(
                f"{self._prefix}/cue/{arm}/length/shaft", Cylinder(ARROW_SHAFT_RADIUS_M, 1.0), ARROW_RGBA
            )
            meshcat.SetTransform(f"{self._prefix}/cue/{arm}/length/shaft", RigidTransform([0.0, 0.0, 0.5]))
            # A cone with its apex at the origin, opening along +z: turned so that its apex
            # points along the arrow, its base on the shaft's end.
            meshcat.SetObject(
                f"{self._prefix}/cue/{arm}/tip/head/cone",
                MeshcatCone(ARROW_HEAD_LENGTH_M, ARROW_HEAD_RADIUS_M, ARROW_HEAD_RADIUS_M),
                ARROW_RGBA,
            )
            meshcat.SetTransform(
                f"{self._prefix}/cue/{arm}/tip/head/cone",
                RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, ARROW_HEAD_LENGTH_M]),
            )

    def _publish(self, context):
        t = context.get_time()
        desired = self.desired_positions_input.Eval(context)
        positions = self.handle_positions_input.Eval(context)
        quaternions = self.handle_quaternions_input.Eval(context)
        force = self.feedback_force_input.Eval(context)
        for k, arm in enumerate(ARMS):
            target = desired[3 + 3 * k : 6 + 3 * k]
            if np.all(np.isfinite(target)):
                self._meshcat.SetTransform(f"{self._prefix}/target/{arm}", RigidTransform(target), t)
            p = positions[3 * k : 3 * k + 3]
            q = quaternions[4 * k : 4 * k + 4]
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and np.linalg.norm(q) > 0):
                continue
            R = RotationMatrix(Quaternion(q / np.linalg.norm(q)))
            self._meshcat.SetTransform(f"{self._prefix}/master/{arm}", RigidTransform(R, p), t)
            f = force[6 * k + 3 : 6 * k + 6]
            magnitude = float(np.linalg.norm(f)) if np.all(np.isfinite(f)) else 0.0
            length = max(magnitude * ARROW_M_PER_N, 1e-4)
            rotation = rotation_z_to(f) if magnitude > 1e-9 else RotationMatrix()
            self._meshcat.SetTransform(f"{self._prefix}/cue/{arm}", RigidTransform(rotation, p), t)
            self._meshcat.SetProperty(f"{self._prefix}/cue/{arm}/length", "scale", [1.0, 1.0, length], t)
            self._meshcat.SetTransform(f"{self._prefix}/cue/{arm}/tip", RigidTransform([0.0, 0.0, length]), t)
            head = magnitude > 0.5
            if head != self._sent_head_visible.get(arm):  # sent on change only, not every frame
                self._meshcat.SetProperty(f"{self._prefix}/cue/{arm}/tip", "visible", head, t)
                self._sent_head_visible[arm] = head
