"""The support polygon as a system: from the feet's actual poses, every step."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from teleop_drake.common.errors import UserError
from teleop_drake.maths.kernels.polygon import support_polygon_kernel
from teleop_drake.maths.polygon import FootContact, support_polygon
from teleop_drake.maths.rotations import yaw_of
from teleop_drake.maths.wrench_distribution import CopRectangle
from teleop_drake.robot.kinematics import FEET, KinematicsResults

#: Size of the padded vertex vector output (at most this many vertices).
MAX_POLYGON_VERTICES = 16


def foot_contacts_from_kinematics(kin: KinematicsResults, cops: list[CopRectangle]) -> list[FootContact]:
    """The feet's planar sole poses (x, y, yaw) from the kinematics, with their CoP rectangles."""
    feet = []
    for name, cop in zip(FEET, cops, strict=True):
        X_WS = kin.end_effectors[name].X_WE
        p = X_WS.translation()
        feet.append(
            FootContact(
                x_m=float(p[0]),
                y_m=float(p[1]),
                yaw_rad=yaw_of(X_WS.rotation()),
                cop_x_min_m=cop.x_min_m,
                cop_x_max_m=cop.x_max_m,
                cop_y_min_m=cop.y_min_m,
                cop_y_max_m=cop.y_max_m,
            )
        )
    return feet


class SupportPolygon(LeafSystem):
    """Outputs the static support polygon from the contact model.

    .. pydrake_system::

        name: SupportPolygon
        input_ports:
        - robot_kinematics
        output_ports:
        - support_polygon_W
        - support_polygon_vertices_W

    Ports:
        robot_kinematics: abstract KinematicsResults (the sole frames' poses).
        support_polygon_W: abstract numpy array (N, 2), the vertices counter-clockwise,
            world x-y, m (teleop_drake.maths.polygon.support_polygon).
        support_polygon_vertices_W: 2 * MAX_POLYGON_VERTICES, the same flattened
            (x0, y0, x1, y1, ...) and padded with NaN, for logging.

    Both feet are assumed flat on the ground (the polygon uses their x, y and yaw).
    """

    def __init__(self, cops: list[CopRectangle], f_min_N: float, weight_N: float):
        super().__init__()
        self._cops = list(cops)
        if len(self._cops) != len(FEET):
            raise UserError(f"cops: one CoP rectangle per foot {FEET} is needed, got {len(self._cops)}")
        self._f_min_N = f_min_N
        self._weight_N = weight_N
        # The reference checks the rectangles and the forces (UserError naming the field): once
        # here, on the feet at the origin; the kernel then takes them as arrays.
        corners = [(c.x_min_m, c.x_max_m, c.y_min_m, c.y_max_m) for c in self._cops]
        support_polygon([FootContact(0.0, 0.0, 0.0, *c) for c in corners], f_min_N, weight_N)
        self._cop_array = np.array(corners, float)
        self._eps = float(f_min_N) / float(weight_N)
        self.robot_kinematics_input = self.DeclareAbstractInputPort(
            "robot_kinematics", AbstractValue.Make(KinematicsResults.__new__(KinematicsResults))
        )
        ticket = {self.input_port_ticket(self.robot_kinematics_input.get_index())}
        # The output port's own cache holds the polygon (no separate cache entry: one Python call
        # per step fewer); the padded output evaluates this port.
        self.support_polygon_output = self.DeclareAbstractOutputPort(
            "support_polygon_W",
            alloc=lambda: AbstractValue.Make(np.zeros((0, 2))),
            calc=self._calc_polygon,
            prerequisites_of_calc=ticket,
        )
        self.support_polygon_vertices_output = self.DeclareVectorOutputPort(
            "support_polygon_vertices_W",
            2 * MAX_POLYGON_VERTICES,
            self._calc_padded,
            prerequisites_of_calc={self.support_polygon_output.cache_entry().ticket()},
        )

    def _calc_polygon(self, context, value):
        """The polygon of the feet's sole poses now: support_polygon_kernel, the compiled
        support_polygon (equal to it: tests/test_kernels.py), every step. A foot pose that is not
        finite goes to the reference, which raises a UserError naming the field."""
        kin = self.robot_kinematics_input.Eval(context)
        polygon, ok = support_polygon_kernel(kin.pose_stack[1:3], self._cop_array, self._eps)
        if not ok:
            polygon = support_polygon(
                foot_contacts_from_kinematics(kin, self._cops), self._f_min_N, self._weight_N
            )
        polygon.flags.writeable = False  # shared by the outputs: read-only
        value.set_value(polygon)

    def _calc_padded(self, context, output):
        vertices = self.support_polygon_output.Eval(context)[:MAX_POLYGON_VERTICES]
        padded = np.full(2 * MAX_POLYGON_VERTICES, np.nan)
        padded[: 2 * len(vertices)] = vertices.ravel()
        output.SetFromVector(padded)
