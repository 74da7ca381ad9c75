"""PushSource: external pushes on the robot's bodies, from a scenario's schedule."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import LeafSystem


class PushSource(LeafSystem):
    """External pushes on bodies, for the plant's ``applied_spatial_force`` input.

    .. pydrake_system::

        name: PushSource
        output_ports:
        - applied_spatial_forces

    Port: abstract list of ExternallyAppliedSpatialForce, each a force (world, N)
    at a body's origin while its push lasts.
    """

    def __init__(self, plant: MultibodyPlant, pushes):
        super().__init__()
        self._pushes = []
        for push in pushes:
            body = plant.GetBodyByName(push.body)
            self._pushes.append(
                (body.index(), np.asarray(push.force_N, float), push.start_s, push.duration_s)
            )
        self.applied_spatial_forces_output = self.DeclareAbstractOutputPort(
            "applied_spatial_forces",
            alloc=lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            calc=self._calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def _calc(self, context, output):
        t = context.get_time()
        forces = []
        for body_index, f_W, start, duration in self._pushes:
            if start <= t < start + duration:
                force = ExternallyAppliedSpatialForce()
                force.body_index = body_index
                force.p_BoBq_B = np.zeros(3)
                force.F_Bq_W = SpatialForce(tau=np.zeros(3), f=f_W)
                forces.append(force)
        output.set_value(forces)
