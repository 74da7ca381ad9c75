"""The support polygon as a system: from the feet's actual poses, every step."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from teleop_drake.maths.polygon import FootContact, support_polygon
from teleop_drake.maths.rotations import yaw_of
from teleop_drake.maths.wrench_distribution import CopRectangle
from teleop_drake.robot.kinematics import FEET, KinematicsResults

#: Size of the padded vertex vector output (at most this many vertices).
MAX_POLYGON_VERTICES = 16
#: How far (m, rad) the feet's planar poses may be from those of the last computed polygon for it
#: to be reused.
_MEMO_TOLERANCE = 1e-9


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


@dataclass(frozen=True)
class _PolygonMemo:
    """The support polygon (N, 2) and the feet's planar poses (x, y, yaw per foot) it is for."""

    key: tuple
    polygon: np.ndarray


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
        self._f_min_N = f_min_N
        self._weight_N = weight_N
        self.robot_kinematics_input = self.DeclareAbstractInputPort(
            "robot_kinematics", AbstractValue.Make(KinematicsResults.__new__(KinematicsResults))
        )
        ticket = {self.input_port_ticket(self.robot_kinematics_input.get_index())}
        self._polygon_cache = self.DeclareCacheEntry(
            description="support polygon",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(_PolygonMemo((), np.zeros((0, 2)))).Clone, calc=self._calc_polygon
            ),
            prerequisites_of_calc=ticket,
        )
        after = {self._polygon_cache.ticket()}
        self.support_polygon_output = self.DeclareAbstractOutputPort(
            "support_polygon_W",
            alloc=lambda: AbstractValue.Make(np.zeros((0, 2))),
            calc=lambda context, output: output.set_value(self._polygon_cache.Eval(context).polygon),
            prerequisites_of_calc=after,
        )
        self.support_polygon_vertices_output = self.DeclareVectorOutputPort(
            "support_polygon_vertices_W",
            2 * MAX_POLYGON_VERTICES,
            self._calc_padded,
            prerequisites_of_calc=after,
        )

    def _calc_polygon(self, context, value):
        """The polygon, memoised in the cache entry's own value (in the Context, so every
        context has its own): the feet rarely move, and the polygon is reused while their
        planar poses are within _MEMO_TOLERANCE (m, rad) of those it was computed for. So the
        value is a function of the feet's poses to within 1e-9 m and rad (not exactly, as
        Drake's cache contract asks; far below the polygon's own 0.1 mm vertex tolerance)."""
        kin = self.robot_kinematics_input.Eval(context)
        key = []
        for name in FEET:
            M = kin.end_effectors[name].X_WE.GetAsMatrix4().tolist()
            key += (M[0][3], M[1][3], math.atan2(M[1][0], M[0][0]))
        memo = value.get_value()
        if len(memo.key) != len(key) or any(
            not abs(a - b) <= _MEMO_TOLERANCE for a, b in zip(key, memo.key, strict=True)
        ):
            feet = foot_contacts_from_kinematics(kin, self._cops)
            polygon = support_polygon(feet, self._f_min_N, self._weight_N)
            polygon.flags.writeable = False  # shared by the outputs: read-only
            value.set_value(_PolygonMemo(tuple(key), polygon))

    def _calc_padded(self, context, output):
        vertices = self._polygon_cache.Eval(context).polygon[:MAX_POLYGON_VERTICES]
        padded = np.full(2 * MAX_POLYGON_VERTICES, np.nan)
        padded[: 2 * len(vertices)] = vertices.ravel()
        output.SetFromVector(padded)
